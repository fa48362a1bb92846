"""Which part of a detector's 2D error costs FLEX + fit? Rearranged errors, refitted.

Per sequence (true identities, no tracking in the way), the detector's error is taken from
where it aims (its keypoints, ``synth.detector_sim.detector_keypoints_2d`` with the
calibrated offsets), in units of the person's 2D body size per view and frame, and split
into its **per-series mean** (one 2D vector per subject, view and keypoint over the
sequence) and the **residual** around it. Each variant puts a rearranged error back on the
aim (missed detections stay missed, confidences travel with their errors) and reruns FLEX
and FLEX + fit: ``as-is`` (the detector's output itself), ``no-mean`` (the means removed),
``mean-only`` (the residual removed), ``mean-clip`` (the means longer than ``--clip`` body
sizes shortened to it), ``mean-sign`` (each mean given a random sign), ``shift`` (every
view's error moved half the sequence in time); defined in
``benchmarks.detector_error.rearrange``.

Measured on the validation sequences (``docs/real_detector.md``, "What the sim still
lacks"): BlazePose's fit cost is in its per-series means, not in their direction or
coherence, while the simulated detector's means cost it nothing: the question a better
simulated detector has to answer. ``--source sim`` runs the same on the calibrated sim.

    python benchmarks/error_anatomy.py datasets/detector_calibration datasets/tracking_validation
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.detector_error import VARIANTS, rearrange, sequence_errors  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("roots", nargs="+", help="rendered sequences, or folders of them, with mediapipe detections cached")
    p.add_argument("--source", choices=("mediapipe", "sim"), default="mediapipe",
                   help="whose error to take apart: BlazePose's, or the calibrated simulated detector's")
    p.add_argument("--clip", type=float, default=0.03, help="mean-clip: longest series mean kept, body sizes")
    p.add_argument("--json", default=None, help="write the per-sequence numbers here")
    a = p.parse_args()
    if not (np.isfinite(a.clip) and a.clip > 0):
        sys.exit(f"error: --clip {a.clip}: expected a length > 0 in body sizes")
    import torch
    from tqdm import tqdm

    import flex
    from eval.mediapipe_detector import has_views
    from eval.pipeline import EvalConfig, detector_offsets, run_detector
    from eval.run import EvalError, find_sequences
    from flex.fit import FitConfig
    from geometry.detections import body_size_px
    from synth.detector_sim import detector_keypoints_2d, keypoint_offsets
    from synth.io import read_sequence

    try:
        seqs = [q for r in a.roots for q in find_sequences(Path(r))]
    except EvalError as e:
        sys.exit(f"error: {e}")
    torch.set_num_threads(1)
    model = flex.load()
    fit = FitConfig(keypoint_offsets=detector_offsets("mediapipe"))
    offsets = keypoint_offsets("calibrated")
    detector = EvalConfig(detector=a.source, appearance=False)  # the evaluator's detectors, true identities
    per_seq = {v: {} for v in VARIANTS}
    for q in tqdm(seqs, desc="sequences", unit="sequence"):
        d = read_sequence(q)
        C = d.gt["visibility"].shape[1]
        if a.source == "mediapipe" and not has_views(q, C):
            sys.exit(f"error: {q} has no rendered views; --source mediapipe needs BlazePose on the frames")
        kp = run_detector(d, detector)[0]
        aim = detector_keypoints_2d(d.gt, d.cameras, offsets)
        size = body_size_px(aim)[..., None, None]
        detected = (np.nan_to_num(kp[..., 2]) > 0) & np.isfinite(kp[..., :2]).all(-1) & np.isfinite(aim).all(-1)
        err = np.where(detected[..., None], (kp[..., :2] - aim) / size, np.nan)
        conf = np.where(detected, kp[..., 2], 0.0)
        rng = np.random.default_rng(0)
        for how in VARIANTS:
            e2, c2 = rearrange(err, conf, how, rng, a.clip)
            ok = np.isfinite(e2).all(-1) & (c2 > 0)
            k2 = np.concatenate([aim + np.nan_to_num(e2) * size, c2[..., None]], axis=-1)
            k2[~ok] = (np.nan, np.nan, 0.0)
            per_seq[how][q.name] = sequence_errors(model, d, k2, fit)
    w = max(len(q.name) for q in seqs)
    print(f"\n{a.source}: FLEX / FLEX + fit MPJPE (mm, bone-rescaled, true identities) with the error rearranged")
    print(f"{'sequence':{w}s}  " + "  ".join(f"{v:>13s}" for v in VARIANTS))
    for q in seqs:
        print(f"{q.name:{w}s}  " + "  ".join(f"{per_seq[v][q.name][0]:5.1f} / {per_seq[v][q.name][1]:5.1f}" for v in VARIANTS))
    means = {v: np.mean(list(per_seq[v].values()), axis=0).tolist() for v in VARIANTS}
    print(f"{'mean':{w}s}  " + "  ".join(f"{means[v][0]:5.1f} / {means[v][1]:5.1f}" for v in VARIANTS))
    if a.json:
        Path(a.json).write_text(json.dumps({"source": a.source, "clip": a.clip, "per_sequence_mm": per_seq,
                                            "mean_mm": means}, indent=1))
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
