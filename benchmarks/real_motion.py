"""FLEX on real motion it never trained on: held-out mocap clips, scored clip by clip.

    python benchmarks/real_motion.py [--split test|validation] [--weights W.pt] [--frames 250]
                                     [--all] [--no-fit] [--json out.json] [--mocap ../shared/mocap]

Clips: ``flex.data.split_real_clips`` on ``--mocap`` (whole clips; captured pairs never
straddle roles). Test (for reporting): CMU 94_04 and aclstm 14 (held out of every shipped
model's training) and Bandai-Namco take 006; validation (for choosing settings): CMU
run-5 held-out clips and Bandai-Namco take 005. By default one Bandai clip per action
(10 actions, styles in turn) plus every CMU clip of the split; ``--all`` takes all of them.

Each clip: subject 0 of a "crossing" scene performs the clip's first ``--frames`` frames
at 25 fps (the whole clip when shorter), filmed by the scene's 4 moving cameras; seeds in
the validation (20,000+) or test (30,000+) namespace. 2D: exact and the calibrated
simulated detector. Rows: the network with 1 and 4 views, the network + multi-view fit
with 4 views. MPJPE is the paper's (one bone rescale per clip), mm; also PA-MPJPE.
Printed per clip, then the mean over clips per source and overall, and the 1 -> 4 view
gain of the network.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from geometry import metrics as M
from geometry.camera import camera_to_subject, subject_frame_rotation

ROOT = Path(__file__).resolve().parents[1]
FPS = 25.0
SEED0 = {"validation": 20_500, "test": 30_500}  # inside synth.seeds' VALIDATION / TEST ranges


def pick_clips(files, take_all: bool) -> list:
    """CMU clips all; Bandai-Namco one per action (styles in turn) unless ``take_all``."""
    files = sorted(files)
    if take_all:
        return files
    cmu = [f for f in files if "cmu" in Path(f).parts]
    bandai, by_action = [], {}
    for f in files:
        if Path(f).stem.startswith("dataset-2_"):
            by_action.setdefault(Path(f).parent.name, []).append(f)
    for i, action in enumerate(sorted(by_action)):
        clips = by_action[action]
        bandai.append(clips[i % len(clips)])
    other = [f for f in files if f not in cmu and f not in bandai and not Path(f).stem.startswith("dataset-2_")]
    return cmu + bandai + other


def clip_window(path, seed: int, frames: int, det: str):
    from synth.detector_sim import detector_profile
    from flex.data import generate, sample_window
    ps = generate("crossing", seed, frames, 4, fps=FPS, bvh=(str(path),), min_frames=32)
    T = ps.visibility.shape[2]
    rng = np.random.default_rng(seed)
    return sample_window(ps, rng, T, 4, detector=det, subject=0, start=0, views=[0, 1, 2, 3],
                         noise=detector_profile("calibrated"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="benchmarks/real_motion.py", description=__doc__.split("\n")[0])
    p.add_argument("--split", choices=("test", "validation"), default="test")
    p.add_argument("--weights", default=None, help="FLEX weights (default: the bundled ones)")
    p.add_argument("--frames", type=int, default=250, help="frames per clip at 25 fps (default 250)")
    p.add_argument("--all", action="store_true", help="every clip of the split (default: CMU + one Bandai per action)")
    p.add_argument("--no-fit", action="store_true", help="network only")
    p.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"))
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    if a.frames < 32:
        print(f"error: --frames must be >= 32, got {a.frames}", file=sys.stderr)
        return 2
    import flex
    from tqdm import tqdm
    from flex.data import split_real_clips
    try:
        split = split_real_clips(a.mocap)
    except FileNotFoundError as e:
        print(f"error: {e} (--mocap: the folder holding cmu/ and bandai/)", file=sys.stderr)
        return 2
    clips = pick_clips(getattr(split, a.split), a.all)
    model = flex.load(a.weights)
    rows = []
    for i, path in enumerate(tqdm(clips, desc=f"{a.split} clips")):
        src = "cmu" if "cmu" in Path(path).parts else "bandai" if Path(path).stem.startswith("dataset-2_") else "other"
        for det in ("gt", "sim"):
            item = clip_window(path, SEED0[a.split] + i, a.frames, det)
            kp = item["kp"]
            gt = camera_to_subject(item["joints_cam"].astype(float), subject_frame_rotation(item["root_cam"].astype(float)))
            runs = [("FLEX 1 view", 1, False), ("FLEX 4 views", 4, False)] + ([] if a.no_fit else [("FLEX + fit 4 views", 4, True)])
            for name, k, refine in runs:
                out = model.reconstruct(kp[:k], refine=refine)
                rows.append({"clip": Path(path).stem, "source": src, "det": det, "method": name, "frames": int(kp.shape[1]),
                             "mpjpe": M.mpjpe(out.joints3d, gt[:k]), "pa_mpjpe": M.pa_mpjpe(out.joints3d, gt[:k])})
    methods = [r["method"] for r in rows[:3 if not a.no_fit else 2]]
    print(f"\n{a.split} clips: {len(clips)} ({', '.join(Path(c).stem for c in clips)})")
    summary = {}
    for det in ("gt", "sim"):
        print(f"\n2D: {'exact' if det == 'gt' else 'calibrated simulated detector'} -- MPJPE / PA-MPJPE mm, mean over clips")
        print(f"{'source':10s} {'clips':>5s} " + " ".join(f"{m:>22s}" for m in methods))
        for src in ("cmu", "bandai", "other", "all"):
            sel = [r for r in rows if r["det"] == det and (src == "all" or r["source"] == src)]
            if not sel:
                continue
            cells = []
            for m in methods:
                v = [r for r in sel if r["method"] == m]
                mp, pa = float(np.mean([r["mpjpe"] for r in v])), float(np.mean([r["pa_mpjpe"] for r in v]))
                summary[f"{det}/{src}/{m}"] = {"mpjpe": round(mp, 1), "pa_mpjpe": round(pa, 1), "clips": len(v)}
                cells.append(f"{mp:10.1f} / {pa:9.1f}")
            print(f"{src:10s} {len(sel) // len(methods):5d} " + " ".join(f"{c:>22s}" for c in cells))
        one, four = summary[f"{det}/all/FLEX 1 view"]["mpjpe"], summary[f"{det}/all/FLEX 4 views"]["mpjpe"]
        summary[f"{det}/gain_1_to_4_views"] = round(1 - four / one, 3)
        print(f"network 1 -> 4 views: {one:.1f} -> {four:.1f} mm, gain {100 * (1 - four / one):.0f}%")
    if a.json:
        Path(a.json).write_text(json.dumps({"split": a.split, "weights": a.weights or "bundled", "frames": a.frames,
                                            "clips": [str(c) for c in clips], "summary": summary, "rows": rows}, indent=1))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
