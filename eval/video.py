"""Scoring ``python -m flex.video`` against a rendered sequence's ground truth, which the
video command (:mod:`flex.people.video`) never sees (``benchmarks/video_vs_eval.py``)."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from geometry import metrics as M
from geometry.camera import subject_truth
from synth.io import read_sequence


def score_against_sequence(out_dir, seq_dir) -> dict:
    """Score ``flex.video`` output against a rendered sequence's ground truth (which the
    video path never saw): each output person is matched to the true subject it fits best
    (the lower-error one-to-one matching), MPJPE (mm, the paper's bone rescale) over the
    view-frames the person was detected in, as :func:`eval.pipeline.evaluate_sequence`
    scores FLEX. Needs the sequence's views in camera order and no offsets."""
    d = read_sequence(seq_dir)
    X, cams = d.gt["joints3d_world"], d.cameras
    S = X.shape[0]
    people = [np.load(p) for p in sorted(Path(out_dir).glob("person*.npz"))]
    T = people[0]["joints3d"].shape[1]
    gts = [subject_truth(X[s, :T], cams["R"][:, :T], cams["t"][:, :T])[0] for s in range(S)]
    err = np.array([[M.mpjpe(p["joints3d"], g, valid=p["view_mask"]) for g in gts] for p in people])
    best = min(itertools.permutations(range(S), len(people)), key=lambda perm: sum(err[k, s] for k, s in enumerate(perm)))
    return {"per_person_mpjpe_mm": [round(float(err[k, s]), 1) for k, s in enumerate(best)],
            "true_subject": list(best), "mpjpe_mm": round(float(np.mean([err[k, s] for k, s in enumerate(best)])), 1)}
