"""2D error of a detector against the ground-truth 2D joints, by visibility class.

Computed by the pipeline for every detector (sim, gt, mediapipe) on the detections with
their true identities (before the evaluator hides them), so the three can be compared in
one table (``python -m eval.run ROOT --detector sim,gt,mediapipe``).

Per visibility class of ``gt.npz`` (0 visible, 1 self-occluded, 2 occluded by the other
person; 3 = outside the image is not scored): the number of ground-truth joints, the
detection rate (share with confidence > 0 and finite coordinates; BlazePose returns all its
landmarks for a person it finds, so for mediapipe this is the person-level rate), the share
detected with confidence >= 0.5, and over the detected
ones the median and mean pixel error and the same relative to the subject's 2D body size
(:func:`geometry.detections.body_size_px`), plus the share of all the class's joints that
are detected within 10% of the body size ("good").
"""
from __future__ import annotations

import warnings

import numpy as np

from geometry.detections import body_size_px

CLASSES = {0: "visible", 1: "self_occluded", 2: "other_occluded"}
CLASS_LABELS = {"visible": "visible", "self_occluded": "self-occluded", "other_occluded": "other-person-occluded"}
GOOD_FRAC = 0.10
CONFIDENT = 0.5
#: a detection is one of the person it is labelled with only if the median error of its
#: detected joints is at most this many body sizes (the diagonal of the person's 2D joint
#: extent, ~1.1 x its height: 0.2 is ~35 cm on an adult); beyond, it is a false detection
#: (a "person" made of parts of both, or of the background). On BlazePose's tracked boxes
#: of the calibration set 2.8% of the labelled detections are beyond it, 92% within 0.06.
MATCH_GATE = 0.2


def joint_errors(kp, joints2d, visibility) -> dict:
    """Raw errors of one sequence: {class: {"n": joints, "px": errors of the detected ones,
    "rel": the same / body size, "conf": their confidences}}. ``kp`` (S, C, T, 17, 3) with true identities."""
    kp = np.asarray(kp, float)
    j2 = np.asarray(joints2d, float)
    vis = np.asarray(visibility)
    size = body_size_px(j2)[..., None]
    det = (np.nan_to_num(kp[..., 2]) > 0) & np.isfinite(kp[..., :2]).all(-1)
    err = np.linalg.norm(kp[..., :2] - j2, axis=-1)
    out = {}
    for code, name in CLASSES.items():
        sel = (vis == code) & np.isfinite(j2).all(-1)
        ok = sel & det & np.isfinite(err)
        out[name] = {"n": int(sel.sum()), "px": err[ok], "rel": (err / size)[ok], "conf": kp[..., 2][ok]}
    return out


def matches_person(kp, joints2d, gate: float = MATCH_GATE) -> np.ndarray:
    """(S, C, T) bool: the detection ``kp[s, c, t]`` is a detection of subject ``s`` (median
    error of its detected joints <= ``gate`` body sizes); False also where there is no
    detection. For identity scoring only: a detector with identities attached (mediapipe's
    tracked boxes are labelled by pose, one-to-one) labels every detection, also one that
    is nobody; scoring such a false detection as its label's identity counted ID switches
    that are false positives (eval.identity.shuffle_people's ``unmatched``).
    ``kp`` (S, C, T, 17, 3), ``joints2d`` (S, C, T, 17, 2) px."""
    kp = np.asarray(kp, float)
    j2 = np.asarray(joints2d, float)
    det = (np.nan_to_num(kp[..., 2]) > 0) & np.isfinite(kp[..., :2]).all(-1) & np.isfinite(j2).all(-1)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # rows without a detected joint: NaN, no match
        median = np.nanmedian(np.where(det, np.linalg.norm(kp[..., :2] - j2, axis=-1), np.nan), axis=-1)
    return det.any(-1) & (median <= gate * body_size_px(j2))


def summarize(raw_list) -> dict:
    """Pool raw errors of several sequences into the JSON-ready table."""
    table = {}
    for name in CLASSES.values():
        n = sum(r[name]["n"] for r in raw_list)
        px = np.concatenate([r[name]["px"] for r in raw_list]) if raw_list else np.zeros(0)
        rel = np.concatenate([r[name]["rel"] for r in raw_list]) if raw_list else np.zeros(0)
        conf = np.concatenate([r[name]["conf"] for r in raw_list]) if raw_list else np.zeros(0)
        has = px.size > 0
        table[name] = {
            "n_joints": int(n),
            "detection_rate": float(px.size / n) if n else None,
            "confident_rate": float((conf >= CONFIDENT).sum() / n) if n else None,
            "median_px": float(np.median(px)) if has else None,
            "mean_px": float(np.mean(px)) if has else None,
            "median_body_frac": float(np.median(rel)) if has else None,
            "good_rate": float((rel < GOOD_FRAC).sum() / n) if n else None,
        }
    return table


def md_rows(label: str, table: dict) -> list[list[str]]:
    """report.md rows (one per class) of one detector's table."""
    def f(v, fmt):
        return "-" if v is None else format(v, fmt)
    rows = []
    for name, e in table.items():
        rows.append([label, CLASS_LABELS[name], str(e["n_joints"]), f(e["detection_rate"], ".3f"),
                     f(e["confident_rate"], ".3f"), f(e["median_px"], ".1f"),
                     f(e["mean_px"], ".1f"), f(e["median_body_frac"], ".3f"), f(e["good_rate"], ".3f")])
    return rows


MD_HEADER = ["detector", "GT visibility", "joints", "detection rate", f"confidence >= {CONFIDENT}", "median px", "mean px",
             "median / body size", f"detected within {GOOD_FRAC:.0%} of body size"]
