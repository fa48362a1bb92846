"""Why FLEX's network fails on real footage, one controlled change at a time.

    python benchmarks/real_footage.py [--footage ../shared/footage/pose2sim_single] [--weights W] [--json F]

Every row is scored against the same calibrated reference: a RANSAC triangulation of the
footage's own tracked BlazePose 2D with its real calibration (``flex.video --calib``,
flex.people.calibrated), MPJPE per view in the subject-centred frame with the paper's bone rescale,
and PA-MPJPE, for the network alone and FLEX + fit:

1. **real 2D**: ``flex.video --people 1 --calib`` on the real videos (BlazePose in tracked
   crops), with and without ``--no-refine``;
2. **the real motion, the real cameras, exact 2D**: the reference itself projected through the
   real calibration (distortion included) and given to FLEX: what the network makes of this
   motion seen from these cameras when the 2D is perfect;
3. **the same with the calibrated simulated detector's noise** (synth.detector_sim, every
   joint visible, seeded): what BlazePose-like noise adds;
   Then row 2 with one thing changed at a time (25 fps; our moving rigs or static lab rigs
   around the same motion instead of the real cameras), the network alone;
4. **our motion through the real cameras, exact 2D**: the generator's boxing and dance
   filmed by the twin of the rig (``synth.render --rig``, labels only, 150 frames, 2 test
   seeds) and scored by ``eval.run --detector gt`` (FLEX's numbers against the true motion):
   the cameras alone, without the real motion.

Whichever row is far above the one before it is what training must cover. The reference has
its own error (its reprojection median is printed): rows 2-3 compare FLEX with the reference
exactly (it is their truth), rows 1 and 4 are not comparable to each other in that respect.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

TEST_SEEDS = (33200, 33201)  # synth.seeds.TEST: never tuned on


def flex_video(footage: Path, out: Path, weights, refine: bool) -> dict:
    vids = [str(p) for p in sorted(footage.glob("cam*.mp4"))]
    cmd = [sys.executable, "-m", "flex.video", *vids, "--people", "1", "--calib", str(footage / "Calib.qca.txt"),
           "--out", str(out)] + ([] if refine else ["--no-refine"]) + (["--weights", str(weights)] if weights else [])
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"flex.video failed: {p.stderr.strip().splitlines()[-1]}")
    return json.loads((out / "summary.json").read_text())


def replayed(footage: Path, video_out: Path, weights, noise: bool, seed: int = 0) -> dict:
    """Rows 2-3: the reference projected through the real cameras, given to FLEX."""
    import flex
    from flex.people import calibrated as CAL
    from flex.fit import FitConfig
    from geometry.calibration import read_calibration
    from synth.detector_sim import detector_profile, simulate_detections
    cal = read_calibration(footage / "Calib.qca.txt")
    X = np.load(video_out / "reference0.npz")["joints3d_world"]  # (T, 17, 3)
    have = np.isfinite(X).all(-1).all(-1)
    order = list(range(cal.n_cams))
    uv = CAL.reproject(np.where(have[:, None, None], X, 0.0), cal, order)  # (C, T, 17, 2)
    kp = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1)
    kp[:, ~have] = np.nan
    if noise:
        vis = np.zeros((1,) + uv.shape[:-1], np.uint8)
        kp = simulate_detections(uv[None], vis, np.random.default_rng(seed), detector_profile("calibrated"),
                                 image_size=tuple(int(v) for v in cal.image_size[0]))[0]
        kp[:, ~have] = np.nan
    model = flex.load(weights)
    out = {}
    for name, refine in (("network", False), ("flex_fit", True)):
        o = model.reconstruct(kp, refine=refine, fit=FitConfig())
        vm = np.asarray(o.view_mask, bool) & have[None]
        out[name] = CAL.flex_vs_reference(o.joints3d, vm, X, cal, order)
    return out


def replayed_variants(video_out: Path, weights, seeds=(0, 1)) -> dict:
    """Row 2 with one thing changed at a time (the network alone, exact 2D, against the
    reference): resampled to 25 fps; filmed by our moving broadcast rigs (synth.cameras.make_rig)
    or by static lab rigs (studio_rig, 640 x 480) around the same motion instead of the real cameras."""
    import flex
    from geometry import metrics as M
    from geometry.camera import subject_truth
    from geometry.camera import project_points
    from synth.cameras import make_rig, studio_rig
    X = np.load(video_out / "reference0.npz")["joints3d_world"]
    have = np.isfinite(X).all(-1).all(-1)
    idx = np.where(have)[0]
    X = X[idx[np.abs(np.arange(len(X))[:, None] - idx[None]).argmin(1)]]  # gaps: the nearest frame
    T = len(X)
    t25 = np.arange(0, (T - 1) / 60, 1 / 25)
    X25 = np.stack([np.stack([np.interp(t25, np.arange(T) / 60, X[:, j, k]) for k in range(3)], -1)
                    for j in range(17)], 1)
    X25 = X25 - np.array([X25[:, 0, 0].mean(), X25[:, 0, 1].mean(), 0.0])  # about the origin, on the floor
    model = flex.load(weights)

    def net(Xw, K, R, t):
        uv, _ = project_points(Xw[None], K, R, t)
        kp = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1)
        o = model.reconstruct(kp, refine=False)
        gt, _ = subject_truth(Xw, R, t)
        return {"mpjpe_mm": round(M.mpjpe(o.joints3d, gt, o.view_mask), 1),
                "pa_mpjpe_mm": round(M.pa_mpjpe(o.joints3d, gt, o.view_mask), 1)}
    out = {}
    for s in seeds:
        rig = make_rig(4, X25[None], 25.0, rng=np.random.default_rng(s))
        out[f"25 fps, our moving rig (seed {s})"] = net(X25, rig.K, rig.R, rig.t)
        st = studio_rig(4, X25[None], 25.0, np.random.default_rng(s), image_size=(640, 480))
        out[f"25 fps, a static lab rig (seed {s})"] = net(X25, st.K, st.R, st.t)
    return out


def our_motion_twin(footage: Path, tmp: Path, weights) -> dict:
    """Row 4: our scenes filmed by the twin of the rig, exact 2D, scored against the truth."""
    spec = tmp / "twin.yaml"
    spec.write_text(f"name: twin\nscenes: [boxing, dance]\nseeds: {list(TEST_SEEDS)}\nframes: 150\nengine: labels\n"
                    f"rig: {footage / 'Calib.qca.txt'}\n")
    for cmd in ([sys.executable, "-m", "synth.dataset", str(spec), "--out", str(tmp / "twin_ds"), "--workers", "2"],
                [sys.executable, "-m", "eval.run", str(tmp / "twin_ds"), "--out", str(tmp / "twin_eval"), "--detector",
                 "gt", "--association", "oracle", "--no-views-ablation", "--no-true-identity"]
                + (["--weights", str(weights)] if weights else [])):
        p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
        if p.returncode not in (0, 1):
            raise SystemExit(f"{cmd[2]} failed: {p.stderr.strip().splitlines()[-1]}")
    rep = json.loads((tmp / "twin_eval" / "report.json").read_text())
    seqs = rep["sequences"]
    return {m: {"mpjpe_mm": round(float(np.mean([e["methods"][m]["mpjpe_mm"] for e in seqs.values()])), 1),
                "pa_mpjpe_mm": round(float(np.mean([e["methods"][m]["pa_mpjpe_mm"] for e in seqs.values()])), 1),
                "per_sequence_mpjpe_mm": {n: round(e["methods"][m]["mpjpe_mm"], 1) for n, e in seqs.items()}}
            for m in ("flex", "flex_fit")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--footage", type=Path, default=REPO.parent / "shared" / "footage" / "pose2sim_single")
    p.add_argument("--weights", default=None)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    if not (a.footage / "Calib.qca.txt").is_file():
        print(f"error: no footage with a Calib.qca.txt at {a.footage}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        real = {k: flex_video(a.footage, tmp / k, a.weights, refine=(k == "flex_fit")) for k in ("network", "flex_fit")}
        ref = real["flex_fit"]["calibrated"]["people"][0]
        rows = {"1 real 2D (BlazePose)": {k: v["calibrated"]["people"][0]["flex_vs_reference"] for k, v in real.items()},
                "2 real motion, real cameras, exact 2D": replayed(a.footage, tmp / "flex_fit", a.weights, noise=False),
                "3 ... with calibrated simulated noise": replayed(a.footage, tmp / "flex_fit", a.weights, noise=True),
                "4 our motion, real cameras (twin), exact 2D": our_motion_twin(a.footage, tmp, a.weights)}
        variants = replayed_variants(tmp / "flex_fit", a.weights)
    res = {"footage": str(a.footage), "weights": a.weights or "bundled",
           "reference_reprojection_median_px": ref["reprojection_median_px"], "rows": rows,
           "row_2_network_one_change_at_a_time": variants}
    print(json.dumps(res, indent=1))
    print(f"\nreference: RANSAC triangulation of the tracked BlazePose 2D, reprojection median "
          f"{ref['reprojection_median_px']} px")
    print(f"{'row':48s} {'network MPJPE / PA':>20s} {'FLEX + fit MPJPE / PA':>24s}")
    for name, r in rows.items():
        n, f = r.get("network", r.get("flex")), r["flex_fit"]
        nm = n.get("mean_mpjpe_mm", n.get("mpjpe_mm"))
        npa = n.get("mean_pa_mpjpe_mm", n.get("pa_mpjpe_mm"))
        fm = f.get("mean_mpjpe_mm", f.get("mpjpe_mm"))
        fpa = f.get("mean_pa_mpjpe_mm", f.get("pa_mpjpe_mm"))
        print(f"{name:48s} {nm:>10} / {npa:<8} {fm:>12} / {fpa:<8}")
    print("row 2, the network, one change at a time:")
    for name, r in variants.items():
        print(f"  {name:44s} {r['mpjpe_mm']:>8} / {r['pa_mpjpe_mm']}")
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
