"""Tracking without identities: per-view trackers and the cross-view association of their
tracks without cameras (no ground truth read here).

A real detector reports the people of each frame in no particular order. Each view is
tracked alone, by the FLEX paper's naive nearest-pose rule (:func:`track_view`) or by the
robust tracker (:func:`track_view_robust`: motion prediction, gates, re-identification by
appearance); :func:`associate_views` then decides which track of each view is which person
for the whole sequence (scored by caller-supplied cues such as FLEX's multi-view
consistency and :func:`motion_disagreement`; ``flex.people.association.association_cues``).
Two people are associated per frame by :mod:`flex.people.association`. Scoring all this
against the true identities is the evaluator's (``eval.identity``).

Data layout (C cameras, T frames, 17 H36M joints, keypoints ``x px, y px, confidence``;
a missing joint has x = y = NaN and confidence 0, as in the detector's output):

* ``dets[c][t]``: (N, 17, 3) float array, the N people detected in camera ``c`` at frame
  ``t``, in any order (N may be 0: shape (0, 17, 3)).
* ``tracks``: (n_tracks, T, 17, 3) per view; ``assigned``: (n_tracks, T) int, the row of
  ``dets[c][t]`` each track took at frame t, -1 for none.
* an *assignment* (view-to-subject association): (C, n) int array, ``assignment[c, k]``
  is the track index of view ``c`` that is taken as subject ``k``.
"""
from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from geometry.detections import joint_spread_px, pelvis_distance_median_px, usable_joints
from geometry.skeleton import N_JOINTS, PELVIS

from .appearance import distance as app_distance
from .appearance import median_descriptor
from .appearance import merge as app_merge


# --- helpers --------------------------------------------------------------------------------
def _empty_kp(shape) -> np.ndarray:
    out = np.full(tuple(shape) + (N_JOINTS, 3), np.nan)
    out[..., 2] = 0.0
    return out


def _as_frame(d, t) -> np.ndarray:
    a = np.asarray(d, dtype=float)
    if a.size == 0:
        return np.zeros((0, N_JOINTS, 3))
    if a.ndim != 3 or a.shape[1:] != (N_JOINTS, 3):
        raise ValueError(f"dets_c[{t}]: expected (N, {N_JOINTS}, 3), got {a.shape}")
    return a


def _pose_x(kp: np.ndarray) -> np.ndarray:
    """(N, 17, 3) -> (N,) horizontal position: pelvis x, else the mean x of detected joints."""
    ok = usable_joints(kp)
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_x = np.nanmean(np.where(ok, kp[..., 0], np.nan), axis=-1)
    return np.where(ok[:, PELVIS], kp[:, PELVIS, 0], mean_x)


def pose_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise pose distance in px: (n, 17, 3) x (m, 17, 3) -> (n, m).

    The mean Euclidean distance over the joints both poses detect (confidence > 0); a pair
    sharing no joint falls back to the distance between the centroids of their detected
    joints (inf if either has none).
    """
    oa, ob = usable_joints(a), usable_joints(b)
    both = oa[:, None] & ob[None]  # (n, m, 17)
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(a[:, None, :, :2] - b[None, :, :, :2], axis=-1)
    d = np.where(both, d, 0.0)
    n = both.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = d.sum(-1) / n
        ca = np.where(oa[..., None], a[..., :2], 0.0).sum(1) / oa.sum(1)[:, None]
        cb = np.where(ob[..., None], b[..., :2], 0.0).sum(1) / ob.sum(1)[:, None]
    cent = np.linalg.norm(ca[:, None] - cb[None], axis=-1)
    cent = np.where(np.isfinite(cent), cent, np.inf)
    return np.where(n > 0, mean, cent)


def track_features(assigned: np.ndarray, feats_c: Sequence) -> np.ndarray:
    """(n_tracks, T) rows taken (:func:`track_view`) and a view's per-frame (N_t, F)
    descriptors -> (n_tracks, T, F) each track's descriptor per frame (NaN where none)."""
    assigned = np.asarray(assigned)
    n, T = assigned.shape
    F = next((np.asarray(f).shape[-1] for f in feats_c if np.asarray(f).size), 0)
    out = np.full((n, T, F), np.nan)
    for k, t in zip(*np.nonzero(assigned >= 0)):
        out[k, t] = np.asarray(feats_c[t], dtype=float)[assigned[k, t]]
    return out


# --- 1. the per-view trackers: the naive nearest-pose rule and the robust one ----------
def track_view(dets_c: Sequence, n_tracks: int = 2, max_gap: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """The paper's naive nearest-pose tracker for one view.

    Frame by frame, the detections are assigned to the *live* tracks by the Hungarian
    algorithm (``scipy.optimize.linear_sum_assignment``) on the cost
    :func:`pose_distance` (px) between each track's last detected pose and each detection.
    A track that gets no detection keeps its last pose as its reference for up to
    ``max_gap`` missed frames (a gap of ``max_gap`` frames is bridged); after that it is
    free again. Detections left over (more detections than live tracks, e.g. at the first
    frame, where every track is free) start free tracks in order of increasing index,
    left to right by pelvis x (mean x of the detected joints where the pelvis is missed).
    Detections with no confident joint are ignored.

    Args:
        dets_c: length-T sequence of (N_t, 17, 3) arrays (one view's ``dets[c]``).
        n_tracks: number of tracks (people expected).
        max_gap: frames a track may miss and still be matched against its last pose.

    Returns:
        ``(tracks, assigned)``: tracks (n_tracks, T, 17, 3) with the assigned detection
        per frame (x = y = NaN, confidence 0 where the track has none); assigned
        (n_tracks, T) int, the row of ``dets_c[t]`` taken by the track, -1 for none.
    """
    if n_tracks < 1:
        raise ValueError(f"n_tracks: expected >= 1, got {n_tracks}")
    if max_gap < 0:
        raise ValueError(f"max_gap: expected >= 0, got {max_gap}")
    T = len(dets_c)
    tracks = _empty_kp((n_tracks, T))
    assigned = np.full((n_tracks, T), -1, dtype=np.int64)
    last_pose = _empty_kp((n_tracks,))
    last_t = np.full(n_tracks, -1, dtype=np.int64)  # -1: never started
    for t in range(T):
        d = _as_frame(dets_c[t], t)
        usable = np.flatnonzero(usable_joints(d).any(-1)) if len(d) else np.zeros(0, np.int64)
        live = np.flatnonzero((last_t >= 0) & (t - last_t - 1 <= max_gap))
        taken: dict[int, int] = {}
        if len(live) and len(usable):
            cost = pose_distance(last_pose[live], d[usable])
            cost = np.where(np.isfinite(cost), cost, 1e12)
            r, k = linear_sum_assignment(cost)
            taken.update({int(live[i]): int(usable[j]) for i, j in zip(r, k)})
        left = np.setdiff1d(usable, list(taken.values()))
        if len(left):
            free = np.setdiff1d(np.arange(n_tracks), live)
            left = left[np.argsort(_pose_x(d[left]), kind="stable")]
            taken.update({int(f): int(j) for f, j in zip(free, left)})
        for k, j in taken.items():
            tracks[k, t] = d[j]
            assigned[k, t] = j
            last_pose[k] = d[j]
            last_t[k] = t
    return tracks, assigned


@dataclass(frozen=True)
class RobustTracking:
    """Settings of :func:`track_view_robust`, chosen on the validation namespace (the
    detector-calibration set, specs/detector_calibration.yaml, mediapipe tracked boxes:
    32 settings of appearance weight 0-2, gates and motion on/off; ID switches over its 6
    sequences x 4 views: naive rule 14, worst view 10; these defaults 8, worst view 4; scored
    as since 2026-12-18, false detections as false positives: naive 8 / 4, robust 4 / 4).

    Costs are relative: pose distance (px) over the track's 2D body size
    (:func:`geometry.detections.joint_spread_px`: its median joint-to-centroid distance x 4,
    ~ the body's height), appearance as the Hellinger
    distance of :mod:`flex.people.appearance` descriptors in [0, 1]."""

    #: a detection farther than this (body sizes, from the track's predicted pose) cannot
    #: continue the track ...
    gate_pose: float = 0.6
    #: ... plus this much per missed frame (the person moved while unseen)
    gate_pose_per_frame: float = 0.05
    #: appearance distance above which a detection cannot continue a track
    gate_appearance: float = 0.45
    #: weight of the appearance distance against the relative pose distance
    w_appearance: float = 2.0
    #: frames a track may miss and still be continued by pose (afterwards: re-identified
    #: by appearance only, any distance away)
    max_gap: int = 10
    #: running-appearance update rate per matched frame
    appearance_rate: float = 0.1
    #: predict each track's pose with its centroid velocity (False: the last pose, as the naive rule)
    motion: bool = True


def _centroid(kp: np.ndarray) -> np.ndarray:
    ok = usable_joints(kp)
    return kp[ok, :2].mean(0) if ok.any() else np.full(2, np.nan)


def track_view_robust(dets_c: Sequence, feats_c: Sequence | None = None, n_tracks: int = 2,
                      cfg: RobustTracking = RobustTracking()) -> tuple[np.ndarray, np.ndarray]:
    """Per-view tracking that survives a real detector: the naive rule of :func:`track_view`
    plus motion prediction, gating, track birth and re-identification by appearance.

    Frame by frame, each started track predicts its pose (last pose moved by its centroid
    velocity over the missed frames). The cost of track k taking detection j is the pose
    distance from the prediction over the track's body size plus ``w_appearance`` x the
    appearance distance between the track's running descriptor and the detection's
    (``feats_c``; without features, or where either side has none, the pose alone).
    Pairs beyond the gates are forbidden: pose beyond ``gate_pose + gate_pose_per_frame x
    gap`` body sizes, or appearance beyond ``gate_appearance``. A track that missed more
    than ``max_gap`` frames is *lost*: it is no longer gated by pose and is re-identified by
    appearance alone (without features: by pose, ungated, as the naive tracker does). The
    Hungarian algorithm picks the cheapest allowed matching. A detection left over goes to a
    started track that got nothing this frame (re-identification, ungated: the detector
    reports distinct people, so it is one of them), the closest in appearance (in relative
    pose without features); the rest start the tracks never started yet (birth, left to
    right as in :func:`track_view`). More detections than tracks: the extra ones are left
    unassigned.

    Args:
        dets_c: length-T sequence of (N_t, 17, 3) arrays.
        feats_c: None, or length-T sequence of (N_t, F) appearance descriptors (NaN allowed).
        n_tracks: number of tracks (people expected).
        cfg: :class:`RobustTracking`.

    Returns:
        ``(tracks, assigned)`` as :func:`track_view`.
    """
    if n_tracks < 1:
        raise ValueError(f"n_tracks: expected >= 1, got {n_tracks}")
    T = len(dets_c)
    if feats_c is not None and len(feats_c) != T:
        raise ValueError(f"feats_c: expected {T} frames like dets_c, got {len(feats_c)}")
    tracks = _empty_kp((n_tracks, T))
    assigned = np.full((n_tracks, T), -1, dtype=np.int64)
    last_pose = _empty_kp((n_tracks,))
    last_t = np.full(n_tracks, -1, dtype=np.int64)
    vel = np.zeros((n_tracks, 2))
    scale = np.full(n_tracks, np.nan)
    app = None
    BIG = 1e6
    for t in range(T):
        d = _as_frame(dets_c[t], t)
        f = None
        if feats_c is not None and len(d):
            f = np.asarray(feats_c[t], dtype=float).reshape(len(d), -1)
            if app is None:
                app = np.full((n_tracks, f.shape[1]), np.nan)
        usable = np.flatnonzero(usable_joints(d).any(-1)) if len(d) else np.zeros(0, np.int64)
        started = np.flatnonzero(last_t >= 0)
        taken: dict[int, int] = {}
        if len(started) and len(usable):
            gap = t - last_t[started]                      # >= 1
            pred = last_pose[started].copy()
            if cfg.motion:
                pred[..., :2] += (vel[started] * np.minimum(gap, cfg.max_gap)[:, None])[:, None, :]
            rel = pose_distance(pred, d[usable]) / np.maximum(scale[started], 1.0)[:, None]
            lost = gap > cfg.max_gap
            if f is not None:
                a = app_distance(app[started][:, None, :], f[usable][None, :, :])
            else:
                a = np.full(rel.shape, np.nan)
            has_a = np.isfinite(a)
            cost = rel + cfg.w_appearance * np.where(has_a, a, 0.0)
            # lost tracks: appearance only where there is one
            cost = np.where(lost[:, None] & has_a, cfg.w_appearance * a + 1.0, cost)
            allowed = np.isfinite(rel)
            allowed &= lost[:, None] | (rel <= (cfg.gate_pose + cfg.gate_pose_per_frame * (gap - 1))[:, None])
            allowed &= ~has_a | (a <= cfg.gate_appearance)
            cost = np.where(allowed, cost, BIG)
            r, k = linear_sum_assignment(cost)
            taken.update({int(started[i]): int(usable[j]) for i, j in zip(r, k) if cost[i, j] < BIG})
        left = np.setdiff1d(usable, list(taken.values()))
        idle = np.setdiff1d(started, list(taken))
        if len(left) and len(idle):
            # re-identification: the detector reports distinct people, so a detection no track
            # could take by the gates is one of the started tracks that got nothing: the
            # closest in appearance (by relative pose without features), ungated
            rel = pose_distance(last_pose[idle], d[left]) / np.maximum(np.nan_to_num(scale[idle], nan=1.0), 1.0)[:, None]
            a = (app_distance(app[idle][:, None, :], f[left][None, :, :]) if f is not None
                 else np.full(rel.shape, np.nan))
            cost = np.where(np.isfinite(a), a, 0.0) + 1e-3 * np.nan_to_num(rel, nan=1e3, posinf=1e3)
            r, k = linear_sum_assignment(cost)
            taken.update({int(idle[i]): int(left[j]) for i, j in zip(r, k)})
            left = np.setdiff1d(usable, list(taken.values()))
        if len(left):
            free = np.flatnonzero(last_t < 0)
            left = left[np.argsort(_pose_x(d[left]), kind="stable")]
            taken.update({int(fr): int(j) for fr, j in zip(free, left)})
        for k, j in taken.items():
            tracks[k, t] = d[j]
            assigned[k, t] = j
            c_new = _centroid(d[j])
            if last_t[k] >= 0 and t - last_t[k] <= cfg.max_gap:
                c_old = _centroid(last_pose[k])
                v = (c_new - c_old) / (t - last_t[k])
                if np.isfinite(v).all():
                    vel[k] = 0.5 * vel[k] + 0.5 * v
            else:
                vel[k] = 0.0
            sc = joint_spread_px(d[j])
            if np.isfinite(sc):
                scale[k] = sc if not np.isfinite(scale[k]) else 0.7 * scale[k] + 0.3 * sc
            if f is not None:
                app[k] = app_merge(app[k], f[j], 1.0 if last_t[k] < 0 else cfg.appearance_rate)
            last_pose[k] = d[j]
            last_t[k] = t
    return tracks, assigned


def appearance_disagreement(subject_feats: np.ndarray) -> float:
    """Camera-free cue that several views' tracks are one person: the mean, over view
    pairs, of the appearance distance between the tracks' median descriptors (clothes look
    alike from every side; lighting changes less than a different outfit). Lower = more
    alike; NaN if fewer than two views have a descriptor.

    subject_feats: (C, T, F) one hypothesised subject's descriptors in every view."""
    med = np.stack([median_descriptor(v) for v in np.asarray(subject_feats, float)])
    vals = [app_distance(med[a], med[b]) for a in range(len(med)) for b in range(a + 1, len(med))]
    vals = [v for v in vals if np.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def track_views(dets, feats=None, n_tracks: int = 2, robust: "RobustTracking | None" = None) -> list[tuple]:
    """Every view tracked alone: ``[(tracks, assigned)]`` per view (``dets[c]``, ``feats[c]``
    per view, as the detector gives them) by :func:`track_view_robust` with ``robust``'s
    settings, or by the naive :func:`track_view` where ``robust`` is None."""
    if robust is None:
        return [track_view(d, n_tracks=n_tracks) for d in dets]
    return [track_view_robust(d, None if feats is None else feats[c], n_tracks=n_tracks, cfg=robust)
            for c, d in enumerate(dets)]


# --- 2. cross-view association -------------------------------------------------------------
def check_views(tracks_per_view) -> tuple[list[np.ndarray], int]:
    views = [np.asarray(v, dtype=float) for v in tracks_per_view]
    if not views:
        raise ValueError("tracks_per_view: expected at least one view")
    n = views[0].shape[0]
    for c, v in enumerate(views):
        if v.ndim != 4 or v.shape[0] != n or v.shape[2:] != (N_JOINTS, 3) or v.shape[1] != views[0].shape[1]:
            raise ValueError(f"tracks_per_view[{c}]: expected ({n}, T, {N_JOINTS}, 3) like view 0, got {v.shape}")
    return views, n


def stack_views(views: list[np.ndarray], assignment: np.ndarray) -> list[np.ndarray]:
    """Per subject k: the (C, T, ...) stack of track ``assignment[c, k]`` of each view
    (keypoints (n, T, 17, 3) -> (C, T, 17, 3); features (n, T, F) -> (C, T, F))."""
    C, n = assignment.shape
    T = views[0].shape[1]
    out = []
    for k in range(n):
        if views[0].ndim == 4:
            s = _empty_kp((C, T))
        else:
            s = np.full((C, T) + views[0].shape[2:], np.nan)
        for c in range(C):
            if assignment[c, k] >= 0:
                s[c] = views[c][assignment[c, k]]
        out.append(s)
    return out


def associate_views(tracks_per_view: list[np.ndarray], score_fn: Callable[..., float],
                    return_assignment: bool = False, features_per_view: list[np.ndarray] | None = None):
    """Decide which track of each view is which person, without cameras.

    Every view-to-view assignment is tried with view 0 fixed as the reference: each other
    view's n tracks are permuted in all n! ways, (n!)^(C-1) hypotheses (for 2 tracks per
    view: keep or swap, 2^(C-1)). The hypothesis with the lowest score wins (ties: the
    first in order, the identity first; non-finite scores never win).

    Args:
        tracks_per_view: C arrays (n, T, 17, 3), the tracks of each view (:func:`track_view`).
        score_fn: ``score_fn(subjects) -> float`` or a tuple of floats (several cues),
            lower is better; ``subjects`` is a list of n arrays (C, T, 17, 3), subject k's
            keypoints in every view under the hypothesis. It must not modify its input.
            With several cues, each is standardised over the hypotheses (zero mean, unit
            std) and the hypothesis with the lowest sum wins, so cues on different scales
            weigh the same and a cue that cannot tell the hypotheses apart (std ~0) drops out.
        return_assignment: also return the chosen (C, n) assignment.
        features_per_view: optional C arrays (n, T, F), the tracks' appearance
            (:func:`track_features`); then ``score_fn(subjects, subject_feats)`` is called
            with ``subject_feats`` the n arrays (C, T, F) under the hypothesis.

    Returns:
        list of n arrays (C, T, 17, 3), one per subject (subject k is view 0's track k);
        with ``return_assignment``, ``(subjects, assignment)``.
    """
    views, n = check_views(tracks_per_view)
    C = len(views)
    n_hyp = math.factorial(n) ** (C - 1)
    if n_hyp > 100_000:
        raise ValueError(f"associate_views: {n_hyp} hypotheses ({n} tracks, {C} views) is too many")
    hyps, scores = [], []
    for perms in itertools.product(itertools.permutations(range(n)), repeat=C - 1):
        assignment = np.array([tuple(range(n))] + list(perms), dtype=np.int64).reshape(C, n)
        hyps.append(assignment)
        args = (stack_views(views, assignment),)
        if features_per_view is not None:
            args += (stack_views(features_per_view, assignment),)
        scores.append(np.atleast_1d(np.asarray(score_fn(*args), dtype=float)))
    S = np.stack(scores)  # (n_hyp, n_cues)
    ok = np.isfinite(S).all(1)
    if not ok.any():
        raise ValueError("associate_views: score_fn gave no finite score for any hypothesis")
    if S.shape[1] > 1:
        mu, sd = S[ok].mean(0), S[ok].std(0)
        Z = np.where(sd > 1e-12 * np.maximum(np.abs(mu), 1.0), (S - mu) / np.maximum(sd, 1e-300), 0.0)
        total = Z.sum(1)
    else:
        total = S[:, 0]
    total = np.where(ok, total, np.inf)
    best = hyps[int(np.argmin(total))]
    subjects = stack_views(views, best)
    return (subjects, best) if return_assignment else subjects


def motion_disagreement(subject_kp: np.ndarray, min_frames: int = 5) -> float:
    """Camera-free cue that two views' tracks are the same person: their 2D motion happens
    at the same moments. Per view, each joint's root-relative 2D speed per frame divided by
    the track's median 2D body size (:func:`geometry.detections.pelvis_distance_median_px`,
    so zoom and distance drop out); for every view pair
    and joint, the Pearson correlation of those speed series over the frames both views
    detect. Returns minus the frame-weighted mean correlation (lower = more alike; NaN if
    no pair has ``min_frames`` common frames). Two people rarely move at the same moments
    (a boxer punches while the other slips); two walkers with similar gait can, so this is
    combined with FLEX's multi-view consistency rather than used alone.

    subject_kp: (C, T, 17, 3) one hypothesised subject's keypoints in every view.
    """
    kp = np.asarray(subject_kp, dtype=float)
    C = kp.shape[0]
    prof = []
    for c in range(C):
        xy = kp[c, ..., :2].copy()
        xy[~(np.nan_to_num(kp[c, ..., 2]) > 0)] = np.nan
        rel = xy - xy[:, PELVIS:PELVIS + 1]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN tracks give NaN, handled below
            size = pelvis_distance_median_px(xy)
        prof.append(np.linalg.norm(np.diff(rel, axis=0), axis=-1) / (size if size > 0 else np.nan))  # (T-1, 17)
    tot, n = 0.0, 0
    for a in range(C):
        for b in range(a + 1, C):
            for j in range(1, N_JOINTS):
                x, y = prof[a][:, j], prof[b][:, j]
                m = np.isfinite(x) & np.isfinite(y)
                if m.sum() < min_frames:
                    continue
                x, y = x[m] - x[m].mean(), y[m] - y[m].mean()
                den = np.sqrt((x * x).sum() * (y * y).sum())
                if den > 0:
                    tot += float((x * y).sum() / den) * int(m.sum())
                    n += int(m.sum())
    return -tot / n if n else float("nan")
