"""How much of FLEX's error comes from the body model, and what a fine-tune on realistic bodies changes.

    python benchmarks/body_gap.py --weights A.pt B.pt ... [--seeds 20000 2] [--frames 96] [--json OUT]

The same scenes and cameras (every motion-library scene x seeds, both subjects, 4 moving
cameras, exact 2D) generated twice: with the capsule mannequins the training pool uses
(`flex.data.generate(body="capsule")`) and with the realistic bodies every render uses
(`body="human"`, synth.human). For each weights file: the network's MPJPE (paper's bone
rescale, subject-centred frames) with 1 and 4 views on each body, the gap, and the joints
that carry it; and the bodies' bone lengths side by side (what the network's input
proportions look like on each). Settings are chosen on validation seeds (the default);
report on test seeds (``--seeds 30000 2``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from geometry.camera import camera_to_subject, subject_frame_rotation  # noqa: E402
from geometry.metrics import mpjpe, pa_mpjpe, scale_to_gt_bones  # noqa: E402
from geometry.skeleton import BONE_NAMES, H36M_JOINTS, bone_lengths_from_joints  # noqa: E402

BODIES = ("capsule", "human")


def windows(body: str, seeds, frames: int):
    """(scene, seed, subject, window) with exact 2D of 4 views, for one body model."""
    from flex.data import generate, sample_window
    from synth.motion.library import SCENES
    for scene in sorted(SCENES):
        for seed in seeds:
            ps = generate(scene, seed, frames, 4, body=body)
            for s in range(2):
                rng = np.random.default_rng(seed * 10 + s)
                yield scene, seed, s, sample_window(ps, rng, frames, 4, detector="gt", subject=s, start=0,
                                                    views=[0, 1, 2, 3])


def evaluate(models: dict, seeds, frames: int, progress=True) -> dict:
    from geometry.progress import progress_bar
    from synth.motion.library import SCENES
    out = {name: {b: {"1v": [], "4v": [], "pa4v": [], "joint4v": []} for b in BODIES} for name in models}
    bones = {b: [] for b in BODIES}
    for body in BODIES:
        items = windows(body, seeds, frames)
        for scene, seed, s, w in progress_bar(items, total=len(SCENES) * len(seeds) * 2, desc=f"{body} bodies",
                                              disable=not progress):
            gt_cam = w["joints_cam"].astype(float)
            gt = camera_to_subject(gt_cam, subject_frame_rotation(w["root_cam"].astype(float)))
            bones[body].append(bone_lengths_from_joints(gt[0]).mean(0))
            for name, model in models.items():
                r1 = model.reconstruct(w["kp"][:1], refine=False).joints3d
                r4 = model.reconstruct(w["kp"], refine=False).joints3d
                rec = out[name][body]
                rec["1v"].append(mpjpe(r1, gt[:1]))
                rec["4v"].append(mpjpe(r4, gt))
                rec["pa4v"].append(pa_mpjpe(r4, gt))
                err = np.linalg.norm(scale_to_gt_bones(r4, gt) - gt, axis=-1)  # (K, T, 17) m
                rec["joint4v"].append(1000.0 * err.mean(axis=(0, 1)))
    table = {"seeds": list(seeds), "frames": frames, "weights": {}, "bone_lengths_m": {}}
    for body in BODIES:
        table["bone_lengths_m"][body] = [round(float(x), 4) for x in np.mean(bones[body], axis=0)]
    for name in models:
        t = {}
        for body in BODIES:
            rec = out[name][body]
            t[body] = {"mpjpe_1v": round(float(np.mean(rec["1v"])), 1), "mpjpe_4v": round(float(np.mean(rec["4v"])), 1),
                       "pa_mpjpe_4v": round(float(np.mean(rec["pa4v"])), 1),
                       "per_joint_4v": [round(float(x), 1) for x in np.mean(rec["joint4v"], axis=0)]}
        gap = np.array(t["human"]["per_joint_4v"]) - np.array(t["capsule"]["per_joint_4v"])
        order = np.argsort(-gap)[:4]
        t["gap_4v"] = round(t["human"]["mpjpe_4v"] - t["capsule"]["mpjpe_4v"], 1)
        t["largest_joint_gaps_4v"] = {H36M_JOINTS[j]: round(float(gap[j]), 1) for j in order}
        table["weights"][name] = t
    return table


def main(argv=None) -> int:
    import flex
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--weights", nargs="+", default=[None], help="weights files (default: the bundled ones)")
    p.add_argument("--seeds", type=int, nargs=2, default=(20000, 2), metavar=("FIRST", "COUNT"),
                   help="scene seeds (default 20000 2: validation; test seeds are 30000+)")
    p.add_argument("--frames", type=int, default=96)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    if a.seeds[0] < 10_000 or a.seeds[1] < 1:
        p.error(f"--seeds FIRST COUNT: FIRST must be >= 10000 (seeds below are the old training pool's); got {a.seeds}")
    models = {}
    for w in a.weights:
        name = "bundled" if w is None else Path(w).stem if Path(w).stem != "weights" else Path(w).parent.name
        models[name] = flex.load(w)
    table = evaluate(models, range(a.seeds[0], a.seeds[0] + a.seeds[1]), a.frames)
    print(f"\nexact 2D, network only, MPJPE mm (seeds {a.seeds[0]}-{a.seeds[0] + a.seeds[1] - 1}, {a.frames} frames)")
    print(f"{'weights':24s} {'capsule 1v / 4v':>16s} {'human 1v / 4v':>16s} {'gap 4v':>7s}  largest joint gaps (4 views)")
    for name, t in table["weights"].items():
        c, h = t["capsule"], t["human"]
        gaps = ", ".join(f"{k} {v:+.0f}" for k, v in t["largest_joint_gaps_4v"].items())
        print(f"{name:24s} {c['mpjpe_1v']:7.1f} / {c['mpjpe_4v']:5.1f} {h['mpjpe_1v']:7.1f} / {h['mpjpe_4v']:5.1f} "
              f"{t['gap_4v']:+7.1f}  {gaps}")
    cb, hb = np.array(table["bone_lengths_m"]["capsule"]), np.array(table["bone_lengths_m"]["human"])
    print("bone lengths, human / capsule: " + ", ".join(f"{n} {x:.2f}" for n, x in zip(BONE_NAMES, hb / np.maximum(cb, 1e-9))))
    if a.json:
        Path(a.json).write_text(json.dumps(table, indent=1))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
