"""Quality of the bundled FLEX model on a fixed held-out synthetic set.

    python benchmarks/flex_quality.py [--weights assets/flex_default.pt] [--frames 96]

Held-out set: every motion-library scene x seeds 20000-20003 (never used in training,
whose seeds are < 10,000), 4 moving cameras, both subjects, the first ``--frames`` frames.
For 1-4 views (the first k cameras), exact 2D and simulated-detector 2D, prints:
MPJPE (mm, the paper's per-sequence bone rescale), metric MPJPE (raw output), PA-MPJPE,
acceleration error (mm/frame^2), bone-length error (mm), and for 4 views the averaged
monocular variant (4 single-view runs: shared rotations and bones averaged, each view's
own root rotation) next to the fused model.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from eval import metrics as M
from eval.baselines import averaged_monocular

SEEDS = range(20000, 20004)


def held_out(frames: int):
    from synth.motion.library import SCENES
    from synth.training import generate, sample_window
    for scene in sorted(SCENES):
        for seed in SEEDS:
            ps = generate(scene, seed, frames, 4)
            for s in range(2):
                for det in ("gt", "sim"):
                    rng = np.random.default_rng(seed * 10 + s)
                    yield scene, det, sample_window(ps, rng, frames, 4, detector=det, subject=s, start=0, views=[0, 1, 2, 3])


def main():
    import flex
    p = argparse.ArgumentParser()
    p.add_argument("--weights", default=None)
    p.add_argument("--frames", type=int, default=96)
    p.add_argument("--json", default=None, help="also write the table as JSON here")
    a = p.parse_args()
    model = flex.load(a.weights)
    rows = {}
    for scene, det, item in held_out(a.frames):
        kp, gt = item["kp"], item["joints_cam"].astype(float)
        for k in (1, 2, 3, 4):
            out = model.reconstruct(kp[:k])
            pr, g = out.joints3d, gt[:k]
            r = rows.setdefault((det, f"FLEX {k} view{'s' if k > 1 else ''}"), [])
            r.append([M.mpjpe(pr, g), M.mpjpe_metric(pr, g), M.pa_mpjpe(pr, g), M.accel_error(pr, g),
                      M.bone_length_error(pr, g)])
        pr = averaged_monocular(model, kp)
        rows.setdefault((det, "averaged monocular (4 views)"), []).append(
            [M.mpjpe(pr, gt), M.mpjpe_metric(pr, gt), M.pa_mpjpe(pr, gt), M.accel_error(pr, gt), M.bone_length_error(pr, gt)])
    cols = ("MPJPE", "metric MPJPE", "PA-MPJPE", "accel mm/f^2", "bone err")
    table = {}
    for det in ("gt", "sim"):
        print(f"\n2D: {'exact (GT)' if det == 'gt' else 'simulated detector'}  ({len(rows[(det, 'FLEX 1 view')])} sequences)")
        print(f"{'method':30s} " + " ".join(f"{c:>13s}" for c in cols))
        for (d, name), vals in rows.items():
            if d != det:
                continue
            m = np.mean(vals, axis=0)
            table[f"{det}/{name}"] = dict(zip(cols, [round(float(x), 2) for x in m]))
            print(f"{name:30s} " + " ".join(f"{x:13.1f}" for x in m))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(table, f, indent=1)


if __name__ == "__main__":
    main()
