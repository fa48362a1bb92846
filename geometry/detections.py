"""What counts as detected in 2D keypoints (x px, y px, confidence), and how big a person
is in 2D: one definition each for the detector loop, the tracker, the evaluator and FLEX's
inference.

A person's 2D size (px), by what it measures; each is the unit of something it was tuned in,
so they are kept apart rather than made one:

* :func:`body_size_px`: the diagonal of the joints' extent (~1.05 x a standing body's pixel
  height): the simulated detector's error unit, the detection-error gates, the epipolar and
  RANSAC gates;
* :func:`joint_spread_px`: 4 x the median distance of one pose's joints to their centroid
  (~ the height of a standing body, robust to a few wild joints): the robust tracker's gates;
* :func:`torso_length_px`: mid-shoulder to mid-hip: the crop boxes, limb thickness and
  duplicate test of BlazePose's 33 landmarks, the 17-joint body masks of appearance;
* :func:`pelvis_distance_median_px`: the median distance of the joints to the pelvis over a
  track: the motion cues (cross-view motion agreement, ``--offsets auto``);
* :func:`weighted_rms_radius_px`: the confidence-weighted RMS distance of the joints to their
  weighted centroid: FLEX's per-frame residual in the camera-free association.

(FLEX's own input normalisation, ``flex.normalize``, has its size too: part of the model.)
"""
from __future__ import annotations

import warnings

import numpy as np

#: a person is detected (a tracked detection, a usable view-frame for FLEX) when at least
#: this many of its joints are
MIN_JOINTS = 4


def detected_joints(kp, min_conf: float = 0.0) -> np.ndarray:
    """(...) bool: the joints of ``kp`` (..., 17, 3) whose confidence is above ``min_conf``
    (NaN confidence counts as 0)."""
    return np.nan_to_num(np.asarray(kp, float)[..., 2]) > min_conf


def detected_person(kp, min_conf: float = 0.0) -> np.ndarray:
    """(...) bool over the leading axes of ``kp`` (..., 17, 3): at least :data:`MIN_JOINTS`
    detected joints."""
    return detected_joints(kp, min_conf).sum(-1) >= MIN_JOINTS


def usable_joints(kp) -> np.ndarray:
    """(..., 17) bool: the joints of ``kp`` (..., 17, 3) with confidence > 0 and finite x, y
    (what the trackers and the identity scoring use; :func:`detected_joints` reads the
    confidence alone)."""
    kp = np.asarray(kp)
    return (kp[..., 2] > 0) & np.isfinite(kp[..., :2]).all(-1)


# --- how big a person is in 2D (px) ---------------------------------------------------------
def body_size_px(joints2d) -> np.ndarray:
    """(S, C, T, 17, 2) px -> (S, C, T) body size px: the diagonal of the axis-aligned extent
    of the subject's finite projected joints (in frame or not) in that view and frame.

    Where fewer than two joints are finite (or the extent is under 1 px) the median size of
    that subject in that view over time is used, then the median over everything, then 1.
    """
    j2d = np.asarray(joints2d, dtype=float)
    fin = np.isfinite(j2d).all(-1)
    lo = np.where(fin[..., None], j2d, np.inf).min(axis=-2)
    hi = np.where(fin[..., None], j2d, -np.inf).max(axis=-2)
    with np.errstate(invalid="ignore"):
        size = np.hypot(*np.moveaxis(hi - lo, -1, 0))
    ok = (fin.sum(-1) >= 2) & np.isfinite(size) & (size >= 1.0)
    if ok.all():
        return size
    masked = np.where(ok, size, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN views
        per_view = np.nanmedian(masked, axis=-1, keepdims=True)
    size = np.where(ok, size, np.broadcast_to(per_view, size.shape))
    good = np.isfinite(size)
    fallback = float(np.median(size[good])) if good.any() else 1.0
    return np.where(good, size, fallback)


def joint_spread_px(kp) -> float:
    """2D size of one pose (17, 3) in px: 4 x the median distance of its usable joints
    (:func:`usable_joints`) to their centroid (~ the height of a standing body); NaN with
    fewer than 3 joints."""
    ok = usable_joints(kp)
    if ok.sum() < 3:
        return float("nan")
    xy = kp[ok, :2]
    return 4.0 * float(np.median(np.linalg.norm(xy - xy.mean(0), axis=-1)))


def torso_length_px(xy, shoulders, hips) -> float:
    """Mid-shoulder to mid-hip distance (px) of one person's points ``xy`` (N, 2 or more),
    ``shoulders`` and ``hips`` the index pairs of the two shoulders and the two hips."""
    return float(np.hypot(*(0.5 * (xy[shoulders[0]] + xy[shoulders[1]]) - 0.5 * (xy[hips[0]] + xy[hips[1]]))))


def pelvis_distance_median_px(xy, axis=None, include_pelvis: bool = False):
    """The median distance (px) of the joints of ``xy`` (..., 17, 2; NaN where missing,
    left out) to the pelvis (joint 0) over ``axis`` (None: all). ``include_pelvis``: the
    pelvis's own zero distance counts too (``flex.video``'s alignment signal, as measured);
    without it, the other 16 joints only (the cross-view motion agreement)."""
    rel = xy - xy[..., :1, :]
    return np.nanmedian(np.linalg.norm(rel if include_pelvis else rel[..., 1:, :], axis=-1), axis=axis)


def weighted_rms_radius_px(xy, w) -> np.ndarray:
    """(...) the confidence-weighted RMS distance of the joints ``xy`` (..., 17, 2) to their
    weighted centroid, weights ``w`` (..., 17) (0 where missing; xy there finite)."""
    wsum = np.maximum(w.sum(-1), 1e-9)
    x0 = xy - (xy * w[..., None]).sum(-2, keepdims=True) / wsum[..., None, None]
    return np.sqrt((w * (x0 ** 2).sum(-1)).sum(-1) / wsum)
