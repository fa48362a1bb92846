"""``flex.video`` on a rendered sequence's videos vs ``eval.run --detector mediapipe`` on it.

    python benchmarks/video_vs_eval.py SEQ_DIR [--no-refine] [--out DIR]

flex.video gets only ``SEQ_DIR/views/cam*.mp4`` (no ground truth, no cameras); its
per-person output is then scored against the sequence's ground truth
(:func:`eval.video.score_against_sequence`). The evaluator's real-detector path
(:func:`eval.pipeline.evaluate_sequence`, mediapipe, robust tracker) runs on the same
sequence and is scored the same way (MPJPE over detected view-frames). Prints both, their
ratio (the issue's goal: within 5%), whether both people were found in every view, and
flex.video's time split.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("seq_dir")
    p.add_argument("--no-refine", action="store_true")
    p.add_argument("--out", default=None, help="where flex.video writes (default: a temporary folder)")
    a = p.parse_args(argv)
    import flex
    from geometry import metrics as M
    from eval.pipeline import EvalConfig, evaluate_sequence
    from eval.video import score_against_sequence
    from flex.video import main as video_main
    from synth.io import read_sequence
    seq = Path(a.seq_dir)
    C = len(list((seq / "views").glob("cam*.mp4")))
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp()) / "motion"
    argv_v = [str(seq / "views" / f"cam{c}.mp4") for c in range(C)] + ["--out", str(out), "--overwrite"]
    if a.no_refine:
        argv_v.append("--no-refine")
    if video_main(argv_v) != 0:
        return 1
    v = score_against_sequence(out, seq)
    summary = json.loads((out / "summary.json").read_text())
    res = evaluate_sequence(read_sequence(seq), flex.load(), EvalConfig(detector="mediapipe", views_ablation=False))
    key = "flex" if a.no_refine else "flex_fit"
    ev = [M.mpjpe(sr.preds[key], sr.gt, valid=sr.present) for sr in res.subjects]
    e_mean = float(np.mean(ev))
    print(f"\n{seq.name}: {'FLEX' if a.no_refine else 'FLEX + fit'} MPJPE (mm, detected view-frames)")
    print(f"  flex.video (videos only): {v['mpjpe_mm']:.1f} per person {v['per_person_mpjpe_mm']}")
    print(f"  eval.run mediapipe:       {e_mean:.1f} per person {[round(x, 1) for x in ev]}")
    print(f"  ratio video / eval: {v['mpjpe_mm'] / e_mean:.3f}")
    found = [s["found_share_per_view"] for s in summary["people"]]
    print(f"  found share per person per view: {found}; both in every view: "
          f"{all(min(f) > 0 for f in found)}")
    print(f"  timings: {summary['timings_s']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
