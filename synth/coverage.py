"""``python -m synth.coverage CALIB``: what a calibrated rig will see of two interacting people.

Before recording: the rig of CALIB (geometry.calibration; placed as ``synth.render --rig``
places it, synth.rig_twin) films our scenes (default boxing and dance: two people in place
and two people moving around each other), labels only, with realistic bodies. For each
scene it reports

* per camera: the share of joint-frames visible, self-occluded, hidden by the other person
  and outside the image;
* per joint: the share of frames it is seen by 0, 1 and 2+ cameras (a joint needs two to be
  triangulated), and per camera and joint the share of frames it is visible (coverage.json);
* per camera removed: the share of joint-frames seen by 2+ cameras without it (the camera
  whose loss hurts most is named);

in OUT/coverage.json and OUT/coverage.md, and OUT/coverage.png: the rig from above (cameras,
their fields of view on the floor, the people's paths) and the per-joint shares.

    python -m synth.coverage ../shared/footage/pose2sim_single/Calib.qca.txt --out coverage/
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from geometry.calibration import CalibrationError, read_calibration, shared_point
from geometry.cli import CliError, OneLineParser
from geometry.files import atomic_folder
from geometry.skeleton import H36M_JOINTS

from .motion.library import SCENES, make_scene
from .rig_twin import AXES, RigError, twin_rig
from .visibility import OTHER_OCCLUDED, OUT_OF_FRAME, SELF_OCCLUDED, VISIBLE

DEFAULT_SCENES = ("boxing", "dance")


def scene_coverage(visibility: np.ndarray, names: list[str]) -> dict:
    """The numbers of one scene from its visibility codes (S, C, T, 17)."""
    v = np.asarray(visibility)
    S, C, T, J = v.shape
    per_cam = {}
    for c, n in enumerate(names):
        vc = v[:, c]
        per_cam[n] = {k: round(float((vc == code).mean()), 4) for k, code in
                      (("visible", VISIBLE), ("self_occluded", SELF_OCCLUDED), ("other_occluded", OTHER_OCCLUDED),
                       ("out_of_frame", OUT_OF_FRAME))}
    seen = (v == VISIBLE).sum(1)  # (S, T, J) cameras seeing each joint
    per_joint = {j: {"0": round(float((seen[..., k] == 0).mean()), 4), "1": round(float((seen[..., k] == 1).mean()), 4),
                     "2+": round(float((seen[..., k] >= 2).mean()), 4)} for k, j in enumerate(H36M_JOINTS)}
    removal = {}
    for c, n in enumerate(names):
        rest = (np.delete(v, c, axis=1) == VISIBLE).sum(1)
        removal[n] = round(float((rest >= 2).mean()), 4)
    per_cam_joint = {n: {j: round(float((v[:, c, :, k] == VISIBLE).mean()), 4) for k, j in enumerate(H36M_JOINTS)}
                     for c, n in enumerate(names)}
    return {"per_camera": per_cam, "per_joint_cameras_seeing": per_joint, "per_camera_joint_visible": per_cam_joint,
            "seen_by_2plus": round(float((seen >= 2).mean()), 4), "seen_by_0": round(float((seen == 0).mean()), 4),
            "seen_by_2plus_without_camera": removal,
            "camera_whose_loss_hurts_most": min(removal, key=removal.get) if len(names) > 1 else None}


def run(calib, scenes=DEFAULT_SCENES, frames: int = 250, fps: float = 25.0, seed: int = 0, up=None, stage=None):
    """Every scene's coverage for the rig of ``calib``; (report dict, per-scene drawing data)."""
    from .sequence import build_sequence  # deferred: pulls numba's visibility kernels (synth.generate says why)
    cal = read_calibration(calib)
    out, draw = {"calibration": str(calib), "cameras": list(cal.names), "frames": frames, "fps": fps, "seed": seed,
                 "scenes": {}}, {}
    for name in scenes:
        scene = make_scene(name, seed, frames, fps)
        roots = np.stack([c.joints3d()[:, 0] for c in scene.clips])
        rig, info = twin_rig(cal, frames, up=up, stage=stage, centre_xy=roots[..., :2].mean(axis=(0, 1)))
        seq = build_sequence(scene, rig.n_cams, image_size=rig.image_size, rig=rig)
        out["scenes"][name] = scene_coverage(seq.visibility, cal.names) | {"placement": {
            k: info[k] for k in ("up_from", "stage_file_xy", "camera_heights_m", "notes")}}
        draw[name] = {"roots": roots, "rig": rig, "info": info}
    out["shared_point_file_m"] = shared_point(cal).round(3).tolist()
    return out, draw, cal


def report_md(rep: dict) -> str:
    cams = rep["cameras"]
    lines = ["# Coverage of your rig", "", f"Calibration `{rep['calibration']}`; cameras {', '.join(cams)}; "
             f"{rep['frames']} frames at {rep['fps']:g} fps, seed {rep['seed']}, realistic bodies, labels only "
             "(synth.render --rig places the people the same way).", ""]
    for name, sc in rep["scenes"].items():
        pl = sc["placement"]
        lines += [f"## {name}", "", f"Placed at file floor point {pl['stage_file_xy']} m (up: {pl['up_from']}). "
                  f"Joint-frames seen by 2+ cameras: **{sc['seen_by_2plus']:.1%}**, by none: {sc['seen_by_0']:.1%}. "
                  f"Losing {sc['camera_whose_loss_hurts_most']} hurts most.", ""]
        lines += [f"- {n}" for n in pl["notes"]]
        lines += ["| camera | visible | self-occluded | hidden by the other | outside the image | 2+ views without it |",
                  "|---|---|---|---|---|---|"]
        for n in cams:
            p = sc["per_camera"][n]
            lines.append(f"| {n} | {p['visible']:.3f} | {p['self_occluded']:.3f} | {p['other_occluded']:.3f} | "
                         f"{p['out_of_frame']:.3f} | {sc['seen_by_2plus_without_camera'][n]:.3f} |")
        lines += ["", "| joint | seen by 0 | 1 | 2+ cameras |", "|---|---|---|---|"]
        for j, d in sc["per_joint_cameras_seeing"].items():
            lines.append(f"| {j} | {d['0']:.3f} | {d['1']:.3f} | {d['2+']:.3f} |")
        lines.append("")
    lines += ["![coverage](coverage.png)", ""]
    return "\n".join(lines)


def plot(rep: dict, draw: dict, path: Path) -> None:
    import matplotlib  # deferred: only the plot needs it
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(draw)
    fig, axes = plt.subplots(1, 1 + len(names), figsize=(5 + 5 * len(names), 5))
    ax = axes[0]
    first = draw[names[0]]["rig"]
    centres = np.stack([-(first.R[c, 0].T @ first.t[c, 0]) for c in range(first.n_cams)])
    for c in range(first.n_cams):
        K, R = first.K[c, 0], first.R[c, 0]
        w, h = first.image_size
        for u in (0.0, w):  # the field of view's edges on the floor plane's directions
            ray = R.T @ np.linalg.solve(K, [u, h / 2, 1.0])
            d = ray[:2] / max(np.linalg.norm(ray[:2]), 1e-9)
            ax.plot([centres[c, 0], centres[c, 0] + 4 * d[0]], [centres[c, 1], centres[c, 1] + 4 * d[1]],
                    color=f"C{c}", lw=0.8, alpha=0.6)
        ax.plot(*centres[c, :2], "^", color=f"C{c}", ms=9, label=rep["cameras"][c])
    for k, (name, dd) in enumerate(draw.items()):
        for s in range(dd["roots"].shape[0]):
            ax.plot(dd["roots"][s, :, 0], dd["roots"][s, :, 1], ls="-" if k == 0 else "--", color="k",
                    alpha=0.7 - 0.3 * s, lw=1.2, label=f"{name}, person {s}")
    ax.set_aspect("equal")
    ax.set_title("the rig from above (our world: Z up, metres)", fontsize=9)
    ax.margins(0.12)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3)
    ax.grid(alpha=0.3)
    for ax, name in zip(axes[1:], names):
        pj = rep["scenes"][name]["per_joint_cameras_seeing"]
        js = list(pj)
        b0 = np.array([pj[j]["0"] for j in js])
        b1 = np.array([pj[j]["1"] for j in js])
        b2 = np.array([pj[j]["2+"] for j in js])
        x = np.arange(len(js))
        ax.bar(x, b2, color="tab:green", label="2+ cameras")
        ax.bar(x, b1, bottom=b2, color="tab:orange", label="1 camera")
        ax.bar(x, b0, bottom=b2 + b1, color="tab:red", label="none")
        ax.set_xticks(x, js, rotation=70, fontsize=7)
        ax.set_ylim(0, 1)
        ax.set_title(f"{name}: share of frames each joint is seen by", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m synth.coverage", description=__doc__.split("\n")[0], error_class=CliError)
    p.add_argument("calib", help="a calibration: Pose2Sim/anipose .toml, Qualisys .qca.txt, EasyMocap folder, cameras.npz")
    p.add_argument("--scene", action="append", default=None,
                   help=f"scene to film ({', '.join(SCENES)}); repeat for several (default: {' and '.join(DEFAULT_SCENES)})")
    p.add_argument("--frames", type=int, default=250, help="frames per scene (default 250)")
    p.add_argument("--seed", type=int, default=0, help="the scenes' seed (default 0)")
    p.add_argument("--up", default=None, help=f"the file's up axis ({', '.join(AXES)}; default: from the cameras)")
    p.add_argument("--stage", nargs=2, type=float, default=None, metavar=("X", "Y"),
                   help="where the people stand, metres on the file's floor (default: where the cameras look)")
    p.add_argument("--out", default="coverage", help="report folder (default coverage/; replaced if it holds a coverage report)")
    try:
        a = p.parse_args(argv)
        scenes = a.scene or list(DEFAULT_SCENES)
        bad = [s for s in scenes if s not in SCENES]
        if bad:
            raise CliError(f"unknown --scene {bad[0]!r}; choose from: {', '.join(SCENES)}")
        if not 25 <= a.frames <= 10_000:
            raise CliError(f"--frames must be in 25..10000, got {a.frames}")
        out = Path(a.out)
        if out.exists() and not (out / "coverage.json").is_file():
            raise CliError(f"{out} exists and is not a coverage report; choose another --out")
        t0 = time.perf_counter()
        rep, draw, _ = run(a.calib, scenes, frames=a.frames, seed=a.seed, up=a.up, stage=a.stage)
        rep["seconds"] = round(time.perf_counter() - t0, 1)
        with atomic_folder(out) as tmp:
            (tmp / "coverage.json").write_text(json.dumps(rep, indent=1))
            (tmp / "coverage.md").write_text(report_md(rep))
            plot(rep, draw, tmp / "coverage.png")
    except (CliError, CalibrationError, RigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for name, sc in rep["scenes"].items():
        print(f"{name}: joint-frames seen by 2+ cameras {sc['seen_by_2plus']:.1%}, by none {sc['seen_by_0']:.1%}; "
              f"losing {sc['camera_whose_loss_hurts_most']} hurts most "
              f"({sc['seen_by_2plus_without_camera'][sc['camera_whose_loss_hurts_most']]:.1%} without it)")
    print(f"wrote {out}/coverage.md, coverage.json and coverage.png in {rep['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
