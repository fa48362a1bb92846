"""Does the simulated detector cost FLEX what BlazePose costs it? Per sequence, true identities.

    python benchmarks/sim_agreement.py ROOT [ROOT ...] [--variant NAME=FIELD*K,FIELD=V ...] [--json FILE]

Each ROOT is a rendered sequence or a folder of them with mediapipe detections cached
(``python -m eval.run ROOT --detector mediapipe`` or ``benchmarks/calibrate_detector.py``
leave them beside each sequence). For every sequence: FLEX and FLEX + fit (bundled weights,
4 views, BlazePose's keypoint offsets in the fit) on BlazePose's detections and on the
calibrated simulated detector's, both with the true identities (tracking and association
are left out: this measures the detector model, not the trackers), and the ratio sim /
BlazePose. Prints per sequence and, per variant, the median over sequences of
``|sim / BlazePose - 1|`` and how many are within 15% (issue 13's goal is stated on the
evaluator's full pipeline, ``benchmarks/real_path.py``; this is the part of it the detector
profile controls).

``--variant`` adds simulated detectors derived from the calibrated profile, to ask what
a change of the profile would do before refitting it: ``shared_3d_m*5`` multiplies a field
(every value of a per-keypoint or per-class one), ``temporal_sigma_frames=2`` sets one;
several changes are separated by commas, e.g. ``--variant shared5=shared_3d_m*5``. Choose
settings on validation sequences only (``synth.seeds``: the calibration and tracking sets).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.detector_error import parse_variant, sequence_errors, summary  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("roots", nargs="+", help="rendered sequences, or folders of them, with mediapipe detections cached")
    p.add_argument("--variant", action="append", default=[], help="NAME=FIELD*K,FIELD=V: a profile derived from the calibrated one")
    p.add_argument("--json", default=None, help="write the per-sequence numbers and the summaries here")
    a = p.parse_args()
    import torch
    from tqdm import tqdm

    import flex
    from eval.mediapipe_detector import detect_sequence, has_views
    from eval.pipeline import _seq_rng, detector_offsets
    from eval.run import EvalError, find_sequences
    from flex.fit import FitConfig
    from synth.detector_sim import detector_profile, keypoint_offsets, simulate_sequence
    from synth.io import read_sequence

    base = detector_profile("calibrated")
    try:
        variants = [("sim", base)] + [parse_variant(v, base) for v in a.variant]
    except ValueError as e:
        sys.exit(f"error: {e}")
    try:
        seqs = [q for r in a.roots for q in find_sequences(Path(r))]
    except EvalError as e:
        sys.exit(f"error: {e}")
    torch.set_num_threads(1)  # the fit runs on one thread anyway (flex.fit)
    model = flex.load()
    fit = FitConfig(keypoint_offsets=detector_offsets("mediapipe"))
    offsets = keypoint_offsets("calibrated")
    per_seq = {"mediapipe": {}} | {n: {} for n, _ in variants}
    for q in tqdm(seqs, desc="sequences", unit="sequence"):
        d = read_sequence(q)
        S, C, T = d.gt["visibility"].shape[:3]
        if not has_views(q, C):
            sys.exit(f"error: {q} has no rendered views; this benchmark needs BlazePose on the frames")
        kp_mp = detect_sequence(q, S, C, T, boxes="tracks")[0]
        per_seq["mediapipe"][q.name] = sequence_errors(model, d, kp_mp, fit)
        for name, prof in variants:
            kp = simulate_sequence(d.gt, d.cameras, _seq_rng(q.name, 0, "detector"), prof, offsets=offsets,
                                   image_size=tuple(d.meta["image_size"]))
            per_seq[name][q.name] = sequence_errors(model, d, kp, fit)
    w = max(len(q.name) for q in seqs)
    print(f"\n{'sequence':{w}s}  " + "  ".join(f"{n + ' FLEX / fit':>22s}" for n in per_seq))
    for q in seqs:
        print(f"{q.name:{w}s}  " + "  ".join(f"{v[q.name][0]:10.1f} / {v[q.name][1]:9.1f}" for v in per_seq.values()))
    sums = {n: summary(per_seq, n) for n, _ in variants}
    print("\nmedian |sim / BlazePose - 1| (FLEX / FLEX + fit), within 15%, mean ratio:")
    for n, s in sums.items():
        print(f"  {n:16s} {s['median_dev'][0]:.2f} / {s['median_dev'][1]:.2f}   "
              f"{s['within_15pct'][0]}/{s['n']}, {s['within_15pct'][1]}/{s['n']}   {s['mean_ratio'][0]:.2f} / {s['mean_ratio'][1]:.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"per_sequence_mm": per_seq, "summary": sums,
                                            "variants": {n: a.variant[i - 1] if i else "calibrated"
                                                         for i, (n, _) in enumerate(variants)}}, indent=1))
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
