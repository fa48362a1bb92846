"""Your capture rig in the studio: calibration round trips, aniposelib reading our TOML, the
synthetic twin of the Pose2Sim demo rig, its coverage report, and the real footage scored
against its calibration.

    python benchmarks/rig.py [--footage ../shared/footage/pose2sim_single] [--anipose-python PY] [--json F]
                             [--skip-video]

* **round trips**: a 4-camera rig with all five distortion coefficients -> TOML, Qualisys,
  EasyMocap, cameras.npz -> read back: the largest difference in K, R, t, distortion (goal
  1e-9); the demo's Calib.qca.txt -> TOML -> read back.
* **aniposelib** (``--anipose-python``: a Python with ``aniposelib`` installed, e.g. a separate
  venv: ``python -m venv /tmp/ani && /tmp/ani/bin/pip install aniposelib``): it loads our
  TOML of the demo rig (``aniposelib.cameras.CameraGroup.load``) and projects 1,000 points;
  the largest difference to our projection (goal 1e-6 px).
* **twin**: ``synth.render --rig Calib.qca.txt --labels-only`` for boxing and dance (250
  frames): the ground truth reprojected through the file's cameras (goal < 1e-6 px) and the
  share of frames both people are entirely inside every camera's image.
* **coverage**: ``python -m synth.coverage Calib.qca.txt`` wall time (goal < 60 s).
* **real footage** (unless ``--skip-video``): ``python -m flex.video cam01..04.mp4 --people 1
  --calib Calib.qca.txt``: the calibrated reference's reprojection median (goal <= 15 px),
  FLEX vs it per view, and the extra time of --calib (goal < 10 s).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

ANIPOSE_SNIPPET = """
import json, sys, numpy as np
from aniposelib.cameras import CameraGroup
g = CameraGroup.load(sys.argv[1])
X = np.load(sys.argv[2])
uv = g.project(X)  # (C, N, 2)
np.save(sys.argv[3], uv)
print(json.dumps({"names": g.get_names()}))
"""


def round_trips(tmp: Path, qca: Path | None) -> dict:
    from geometry import calibration as CB
    cal = CB.ring_rig(4)
    out = {}
    for name in ("calib.toml", "calib.qca.txt", "easymocap", "cameras.npz"):
        back = CB.read_calibration(CB.write_calibration(cal, tmp / name))
        out[name] = max(float(np.abs(getattr(back, k) - getattr(cal, k)).max()) for k in ("K", "R", "t", "dist"))
    res = {"max_abs_difference": out}
    if qca is not None:
        demo = CB.read_calibration(qca)
        back = CB.read_calibration(CB.write_calibration(demo, tmp / "demo.toml"))
        res["demo_qca_toml_max_abs_difference"] = max(float(np.abs(getattr(back, k) - getattr(demo, k)).max())
                                                      for k in ("K", "R", "t", "dist"))
    return res


def anipose(tmp: Path, qca: Path, python: str) -> dict:
    from geometry import calibration as CB
    demo = CB.read_calibration(qca)
    toml = CB.write_calibration(demo, tmp / "demo_for_anipose.toml")
    X = np.random.default_rng(0).normal(CB.shared_point(demo), 0.6, (1000, 3))
    np.save(tmp / "X.npy", X)
    (tmp / "ani.py").write_text(ANIPOSE_SNIPPET)
    p = subprocess.run([python, str(tmp / "ani.py"), str(toml), str(tmp / "X.npy"), str(tmp / "uv.npy")],
                       capture_output=True, text=True)
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or ["?"])[-1]}
    theirs = np.load(tmp / "uv.npy")
    ours, _ = demo.project(X)
    return {"names": json.loads(p.stdout.strip().splitlines()[-1])["names"], "points": len(X),
            "max_abs_difference_px": float(np.abs(theirs - ours).max())}


def twin(tmp: Path, qca: Path, scenes=("boxing", "dance"), frames: int = 250) -> dict:
    from geometry.calibration import read_calibration
    from synth.io import read_sequence
    cal = read_calibration(qca)
    out = {}
    for sc in scenes:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "synth.render", "--scene", sc, "--rig", str(qca), "--labels-only",
                            "--frames", str(frames), "--out", str(tmp / "twin")], cwd=REPO, capture_output=True, text=True)
        if p.returncode != 0:
            out[sc] = {"error": p.stderr.strip().splitlines()[-1]}
            continue
        d = read_sequence(tmp / "twin" / f"{sc}_s0")
        m = d.meta["rig"]
        A, t = np.array(m["R_ours_file"]), np.array(m["t_ours_file"])
        X = d.gt["joints3d_world"]
        Xf = np.einsum("ij,stnj->stni", A.T, X - t)
        uv, _ = cal.project(Xf.reshape(-1, 3))
        uv = np.moveaxis(uv.reshape((cal.n_cams,) + X.shape[:3] + (2,)), 0, 1)  # (S, C, T, 17, 2)
        j2 = d.gt["joints2d"]
        w, h = d.meta["image_size"]
        inside = ((j2[..., 0] >= 0) & (j2[..., 0] < w) & (j2[..., 1] >= 0) & (j2[..., 1] < h)).all(-1)  # (S, C, T)
        out[sc] = {"seconds": round(time.perf_counter() - t0, 1),
                   "reprojection_max_abs_difference_px": float(np.nanmax(np.abs(uv - j2))),
                   "both_inside_every_camera_share": round(float(inside.all(0).all(0).mean()), 3),
                   "both_inside_share_per_camera": inside.all(0).mean(-1).round(3).tolist(),
                   "occluded_share": d.meta["occlusion"]["occluded_share"], "placement": {
                       k: m[k] for k in ("up_from", "stage_file_xy", "camera_heights_m")}}
    return out


def coverage(tmp: Path, qca: Path) -> dict:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "synth.coverage", str(qca), "--out", str(tmp / "coverage")], cwd=REPO,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1]}
    rep = json.loads((tmp / "coverage" / "coverage.json").read_text())
    return {"wall_s": round(wall, 1), "scenes": {k: {x: v[x] for x in ("seen_by_2plus", "seen_by_0",
                                                                      "camera_whose_loss_hurts_most")}
                                                for k, v in rep["scenes"].items()}}


def video(tmp: Path, footage: Path) -> dict:
    vids = [str(footage / f"cam0{i}.mp4") for i in range(1, 5)]
    runs = {}
    for name, extra in (("plain", []), ("calib", ["--calib", str(footage / "Calib.qca.txt")])):
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "flex.video", *vids, "--people", "1", "--out", str(tmp / name), *extra],
                           cwd=REPO, capture_output=True, text=True)
        if p.returncode != 0:
            return {"error": p.stderr.strip().splitlines()[-1]}
        s = json.loads((tmp / name / "summary.json").read_text())
        runs[name] = {"wall_s": round(time.perf_counter() - t0, 1), "timings_s": s["timings_s"], "summary": s}
    sec = runs["calib"]["summary"]["calibrated"]
    pr = sec["people"][0]
    return {"wall_s": {k: v["wall_s"] for k, v in runs.items()},
            "calibrated_s": runs["calib"]["timings_s"].get("calibrated_s"),
            "reference_reprojection_median_px": pr["reprojection_median_px"],
            "reference_reprojection_median_px_per_view": pr["reprojection_median_px_per_view"],
            "flex_vs_reference": pr["flex_vs_reference"],
            "identity_consistent_share_per_view": pr["identity_consistent_share_per_view"],
            "notes": sec["notes"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--footage", type=Path, default=REPO.parent / "shared" / "footage" / "pose2sim_single")
    p.add_argument("--anipose-python", default=None)
    p.add_argument("--skip-video", action="store_true")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    qca = a.footage / "Calib.qca.txt"
    have = qca.is_file()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        res = {"round_trips": round_trips(tmp, qca if have else None)}
        if have:
            if a.anipose_python:
                res["aniposelib"] = anipose(tmp, qca, a.anipose_python)
            res["twin"] = twin(tmp, qca)
            res["coverage"] = coverage(tmp, qca)
            if not a.skip_video:
                res["real_footage"] = video(tmp, a.footage)
        else:
            res["footage"] = f"not found at {a.footage}: only the round trips were run"
    print(json.dumps(res, indent=1))
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
