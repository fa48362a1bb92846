"""Shared fixtures and markers for the test suite.

- ``mocap_dir``: the real motion capture, ``../shared/mocap`` beside the repository or
  ``$FLEX_MOCAP_DIR``; never committed (DEVELOPERS.md). A test marked
  ``@pytest.mark.mocap("cmu", "bandai")`` is skipped, with the path in the reason, when any of
  those source folders is absent (a fresh clone elsewhere still runs the rest).
- ``write_file(name, text) -> Path``: a text file in the test's ``tmp_path``.
- ``mixamo_text(prefix, spine2, frames) -> str``: a small Mixamo-named BVH figure.
- ``visible_on_own_mask(seq_dir) -> (hits, n)``: of the n in-image joints labelled visible
  (every subject, camera and frame of a rendered sequence), how many lie on their own
  subject's instance-mask pixel.
- ``pytest -m "not slow"`` is the fast loop (see the markers in pyproject.toml); CI runs all.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

MOCAP_SOURCES = ("cmu", "bandai")


def _mocap_dir() -> Path:
    env = os.environ.get("FLEX_MOCAP_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "mocap"


def pytest_runtest_setup(item):
    for mark in item.iter_markers("mocap"):
        wanted = mark.args or ("cmu",)
        bad = [s for s in wanted if s not in MOCAP_SOURCES]
        if bad:
            raise pytest.UsageError(f"@pytest.mark.mocap: unknown source(s) {bad}; accepted: {MOCAP_SOURCES}")
        missing = [s for s in wanted if not (_mocap_dir() / s).is_dir()]
        if missing:
            pytest.skip(f"mocap {'/'.join(missing)} not found at {_mocap_dir()} (set FLEX_MOCAP_DIR to the folder "
                        f"holding {', '.join(s + '/' for s in missing)})")


def pytest_collection_modifyitems(config, items):
    """Every test that builds or renders a Blender scene is also ``slow`` (seconds to
    minutes each), so ``pytest -m "not slow"`` leaves them out of the fast loop."""
    for item in items:
        if item.get_closest_marker("blender") and not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    return _mocap_dir()


@pytest.fixture
def write_file(tmp_path):
    def write(name: str, text: str) -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p
    return write


def _mixamo_text(prefix="mixamorig:", spine2=True, frames=3) -> str:
    """A small Mixamo-named T-pose figure (cm, Y up, facing +Z, left = +X) walking slowly
    along +Z; without ``spine2`` the thorax is Spine1."""
    sp = [("Spine", "Hips", (0, 10, 0)), ("Spine1", "Spine", (0, 12, 0))]
    top = "Spine1"
    if spine2:
        sp.append(("Spine2", "Spine1", (0, 12, 0)))
        top = "Spine2"
    joints = [("Hips", None, (0, 95, 0))] + sp + [("Neck", top, (0, 15, 0)), ("Head", "Neck", (0, 10, 0))]
    for side, s in (("Left", 1), ("Right", -1)):
        joints += [(f"{side}Shoulder", top, (s * 5, 10, 0)), (f"{side}Arm", f"{side}Shoulder", (s * 12, 0, 0)),
                   (f"{side}ForeArm", f"{side}Arm", (s * 28, 0, 0)), (f"{side}Hand", f"{side}ForeArm", (s * 25, 0, 0)),
                   (f"{side}UpLeg", "Hips", (s * 9, -5, 0)), (f"{side}Leg", f"{side}UpLeg", (0, -42, 0)),
                   (f"{side}Foot", f"{side}Leg", (0, -42, 0)), (f"{side}ToeBase", f"{side}Foot", (0, -5, 12))]
    kids = {}
    for n, p, _ in joints:
        kids.setdefault(p, []).append(n)
    off = {n: o for n, _, o in joints}
    out = ["HIERARCHY"]

    def emit(n, d):
        i = "  " * d
        out.append(f"{i}{'ROOT' if d == 0 else 'JOINT'} {prefix}{n}")
        out.append(i + "{")
        out.append(f"{i}  OFFSET {off[n][0]} {off[n][1]} {off[n][2]}")
        out.append(f"{i}  CHANNELS " + ("6 Xposition Yposition Zposition " if d == 0 else "3 ")
                   + "Zrotation Xrotation Yrotation")
        for c in kids.get(n, []):
            emit(c, d + 1)
        if n not in kids:
            out.extend([f"{i}  End Site", f"{i}  {{", f"{i}    OFFSET 0 2 0", f"{i}  }}"])
        out.append(i + "}")

    emit("Hips", 0)
    n_ch = 6 + 3 * (len(joints) - 1)
    out += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    for f in range(frames):
        row = np.zeros(n_ch)
        row[:3] = (0, 95, 3.0 * f)
        out.append(" ".join(f"{v:g}" for v in row))
    return "\n".join(out) + "\n"


@pytest.fixture(scope="session")
def mixamo_text():
    return _mixamo_text


def _visible_on_own_mask(seq_dir) -> tuple[int, int]:
    from synth.io import read_sequence
    d = read_sequence(seq_dir)
    j2, vis = d.gt["joints2d"], d.gt["visibility"]  # (S, C, T, 17, 2), (S, C, T, 17)
    hits = n = 0
    for c in range(vis.shape[1]):
        m = np.load(Path(seq_dir) / "masks" / f"cam{c}.npz")["mask"]  # (T, H, W) subject index + 1
        H, W = m.shape[1:]
        for s in range(vis.shape[0]):
            for t in range(vis.shape[2]):
                for j in np.nonzero(vis[s, c, t] == 0)[0]:
                    u, v = np.round(j2[s, c, t, j]).astype(int)
                    if 0 <= u < W and 0 <= v < H:
                        n += 1
                        hits += int(m[t, v, u] == s + 1)
    return hits, n


@pytest.fixture(scope="session")
def visible_on_own_mask():
    return _visible_on_own_mask
