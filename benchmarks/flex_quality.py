"""Quality of the bundled FLEX model on a fixed held-out synthetic set.

    python benchmarks/flex_quality.py [--weights assets/flex_default.pt] [--frames 96] [--no-fit] [--seeds 20000 4]
                                      [--json table.json] [--plot mpjpe_vs_views.png]

Held-out set: every motion-library scene x seeds 20000-20003 (never used in training,
whose seeds are < 10,000), 4 moving cameras, both subjects, the first ``--frames`` frames.
For 1-4 views (the first k cameras), exact 2D and simulated-detector 2D, prints for the
network alone ("FLEX") and the network followed by the multi-view 2D fit of
:mod:`flex.fit` ("FLEX + fit"): MPJPE (mm, the paper's per-sequence bone rescale), metric
MPJPE (raw output), PA-MPJPE, acceleration error (mm/frame^2), bone-length error (mm), and
MPJPE in the camera frame after :meth:`flex.api.FlexOutput.to_camera_frame` with the true
intrinsics; for 4 views also the averaged monocular variant (4 single-view network runs:
shared rotations and bones averaged, each view's own root rotation).

Ground truth is expressed in each view's subject-centred frame (the camera turned to look
at the root, :func:`geometry.camera.subject_frame_rotation`): without intrinsics, 2D fixes
a body's orientation relative to the ray that sees it, not to the optical axis; on this
set the difference alone (6.4 deg mean off-axis angle) is ~30 mm of camera-frame MPJPE.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from geometry import metrics as M
from eval.baselines import averaged_monocular
from geometry.camera import camera_to_subject, subject_frame_rotation

SEEDS = range(20000, 20004)  #: the held-out set the tables in assets/flex_default.md use
COLS = ("MPJPE", "metric MPJPE", "PA-MPJPE", "accel mm/f^2", "bone err", "MPJPE cam frame")


def held_out(frames: int, seeds=SEEDS):
    from synth.motion.library import SCENES
    from flex.data import generate, sample_window
    for scene in sorted(SCENES):
        for seed in seeds:
            ps = generate(scene, seed, frames, 4)
            for s in range(2):
                for det in ("gt", "sim"):
                    rng = np.random.default_rng(seed * 10 + s)
                    yield scene, det, sample_window(ps, rng, frames, 4, detector=det, subject=s, start=0, views=[0, 1, 2, 3])


def scores(pred, gt, pred_cam=None, gt_cam=None) -> list[float]:
    cam = M.mpjpe(pred_cam, gt_cam) if pred_cam is not None else float("nan")
    return [M.mpjpe(pred, gt), M.mpjpe_metric(pred, gt), M.pa_mpjpe(pred, gt), M.accel_error(pred, gt),
            M.bone_length_error(pred, gt), cam]


def plot_views(table: dict, path) -> None:
    """MPJPE against the number of views, network vs network + fit, both 2D sources."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    ks = (1, 2, 3, 4)
    for det, style in (("gt", "-"), ("sim", "--")):
        for fit, colour in (("", "tab:blue"), (" + fit", "tab:red")):
            ys = [table.get(f"{det}/FLEX{fit} {k} view{'s' if k > 1 else ''}", {}).get("MPJPE") for k in ks]
            if any(y is None for y in ys):
                continue
            ax.plot(ks, ys, style, marker="o", color=colour,
                    label=f"FLEX{fit}, {'exact' if det == 'gt' else 'simulated'} 2D")
    ax.set_xticks(ks)
    ax.set_xlabel("views")
    ax.set_ylabel("MPJPE (mm, bone-rescaled)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("held-out synthetic set, subject-centred frames", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    import flex
    from tqdm import tqdm
    p = argparse.ArgumentParser()
    p.add_argument("--weights", default=None)
    p.add_argument("--frames", type=int, default=96)
    p.add_argument("--no-fit", action="store_true", help="network only (skip the multi-view 2D fit rows)")
    p.add_argument("--seeds", type=int, nargs=2, default=(SEEDS.start, len(SEEDS)), metavar=("FIRST", "COUNT"),
                   help="held-out seeds (default 20000 4: validation namespace, synth.seeds; the shipped weights' training seeds are < 10,000)")
    p.add_argument("--json", default=None, help="also write the table as JSON here")
    p.add_argument("--plot", default=None, help="also plot MPJPE against the number of views here (PNG)")
    a = p.parse_args()
    if a.seeds[0] < 10_000 or a.seeds[1] < 1:
        p.error(f"--seeds FIRST COUNT: FIRST must be >= 10000 (training uses seeds < 10,000) and COUNT >= 1; got {a.seeds}")
    seeds = range(a.seeds[0], a.seeds[0] + a.seeds[1])
    model = flex.load(a.weights)
    rows, fit_s, fit_n = {}, 0.0, 0
    from synth.motion.library import SCENES
    for scene, det, item in tqdm(held_out(a.frames, seeds), total=len(SCENES) * len(seeds) * 4, desc="held-out windows"):
        kp, gt_cam = item["kp"], item["joints_cam"].astype(float)
        gt = camera_to_subject(gt_cam, subject_frame_rotation(item["root_cam"].astype(float)))
        for k in (1, 2, 3, 4):
            for refine in ((False,) if a.no_fit else (False, True)):
                t0 = time.perf_counter()
                out = model.reconstruct(kp[:k], refine=refine)
                if refine:
                    fit_s, fit_n = fit_s + time.perf_counter() - t0, fit_n + k * a.frames
                name = f"FLEX{' + fit' if refine else ''} {k} view{'s' if k > 1 else ''}"
                rows.setdefault((det, name), []).append(
                    scores(out.joints3d, gt[:k], out.to_camera_frame(item["K_cam"][:k]), gt_cam[:k]))
        pr = averaged_monocular(model, kp)
        rows.setdefault((det, "averaged monocular (4 views)"), []).append(scores(pr, gt))
    table = {}
    for det in ("gt", "sim"):
        print(f"\n2D: {'exact (GT)' if det == 'gt' else 'simulated detector'}  ({len(rows[(det, 'FLEX 1 view')])} sequences)")
        print(f"{'method':30s} " + " ".join(f"{c:>15s}" for c in COLS))
        for (d, name), vals in sorted(rows.items(), key=lambda kv: ("fit" in kv[0][1], "mono" in kv[0][1], kv[0][1])):
            if d != det:
                continue
            m = np.mean(vals, axis=0)
            table[f"{det}/{name}"] = dict(zip(COLS, [round(float(x), 2) for x in m]))
            print(f"{name:30s} " + " ".join(f"{x:15.1f}" for x in m))
    if fit_n:
        print(f"\nfit time: {1000 * fit_s / fit_n:.1f} ms per frame and view")
        table["fit_ms_per_frame_view"] = round(1000 * fit_s / fit_n, 2)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(table, f, indent=1)
    if a.plot:
        plot_views(table, a.plot)
        print(f"wrote {a.plot}")


if __name__ == "__main__":
    main()
