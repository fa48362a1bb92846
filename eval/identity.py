"""Identities against the ground truth: hiding them from the trackers, scoring the trackers
and the cross-view association, and the oracle association (the ground-truth ablation).

The simulated detector (:func:`synth.detector_sim.simulate_detections`) keeps identities
(``kp[s]`` is subject ``s``), and the evaluator's BlazePose detections are labelled by
pose (``eval.mediapipe_detector``); a real detector does neither. :func:`shuffle_people`
removes them before the ground-truth-free trackers and association of :mod:`flex.people`
see the detections; :func:`identity_metrics` / :func:`switch_frames` score a view's
tracking against the hidden true ids, :func:`association_accuracy` a whole-sequence
association and :func:`track_truth` / :func:`score_over_time` a per-frame one;
:func:`oracle_association` / :func:`oracle_over_time` associate by the true ids.

Layout as in :mod:`flex.people.tracking`, plus ``true_id[c][t]``: (N,) int array, the hidden
subject index of each row of ``dets[c][t]`` (-1: a detection that is nobody).
"""
from __future__ import annotations

import itertools
import warnings
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from flex.people.tracking import check_views, stack_views
from geometry.detections import MIN_JOINTS, usable_joints
from geometry.skeleton import N_JOINTS


# --- 1. detections without identities ------------------------------------------------------
def shuffle_people(kp, rng, min_joints: int = MIN_JOINTS, features=None, unmatched=None) -> tuple:
    """Drop the identities of the detector's output.

    Args:
        kp: (S, C, T, 17, 3) detections with identities (``simulate_detections``).
        rng: ``np.random.Generator`` (or a seed).
        min_joints: a person is dropped from a frame of a view when fewer than this many
            of its joints have confidence > 0 there (default 4).
        features: optional (S, C, T, F) per-detection appearance (``flex.people.appearance``),
            shuffled with the detections.
        unmatched: optional (S, C, T) bool, detections that are nobody although the
            detector labelled them ``s`` (``eval.detection_error.matches_person`` False):
            they stay in ``dets`` (the tracker sees them) with true id -1, which
            :func:`identity_metrics` scores as false positives, not as subject ``s``.

    Returns:
        ``(dets, true_id)``: lists of lists indexed ``[c][t]``; ``dets[c][t]`` is a
        (N, 17, 3) float array of the detected people in random order, ``true_id[c][t]``
        the (N,) int array of their hidden subject indices (``dets[c][t][i]`` is
        ``kp[true_id[c][t][i], c, t]``, true id -1 where ``unmatched``); with ``features``,
        ``(dets, true_id, feats)``, ``feats[c][t]`` (N, F) in the rows' order.
    """
    kp = np.asarray(kp, dtype=float)
    if kp.ndim != 5 or kp.shape[-2:] != (N_JOINTS, 3):
        raise ValueError(f"kp: expected (S, C, T, {N_JOINTS}, 3), got {kp.shape}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    S, C, T = kp.shape[:3]
    keep = usable_joints(kp).sum(-1) >= min_joints  # (S, C, T)
    if features is not None:
        features = np.asarray(features, dtype=float)
        if features.shape[:3] != (S, C, T) or features.ndim != 4:
            raise ValueError(f"features: expected ({S}, {C}, {T}, F) like kp, got {features.shape}")
    if unmatched is not None:
        unmatched = np.asarray(unmatched, dtype=bool)
        if unmatched.shape != (S, C, T):
            raise ValueError(f"unmatched: expected ({S}, {C}, {T}) like kp, got {unmatched.shape}")
    dets, ids, feats = [], [], []
    for c in range(C):
        dc, ic, fc = [], [], []
        for t in range(T):
            s = np.flatnonzero(keep[:, c, t])
            s = s[rng.permutation(len(s))]
            dc.append(kp[s, c, t].copy())
            ic.append(s.astype(np.int64) if unmatched is None else np.where(unmatched[s, c, t], -1, s).astype(np.int64))
            if features is not None:
                fc.append(features[s, c, t].copy())
        dets.append(dc)
        ids.append(ic)
        feats.append(fc)
    return (dets, ids) if features is None else (dets, ids, feats)


# --- 2. identity metrics of a view's tracking -----------------------------------------------
#: motmetrics metric name -> key of :func:`identity_metrics`'s dict
_MM_METRICS = {
    "num_switches": "id_switches",
    "idf1": "idf1",
    "idp": "idp",
    "idr": "idr",
    "idtp": "idtp",
    "idfp": "idfp",
    "idfn": "idfn",
    "mota": "mota",
    "num_objects": "num_objects",
    "num_predictions": "num_predictions",
    "num_matches": "num_matches",
    "num_misses": "num_misses",
    "num_false_positives": "num_false_positives",
    "num_fragmentations": "num_fragmentations",
}


def _accumulate(assigned, true_id):
    """motmetrics accumulator of one view's tracking (:func:`identity_metrics`)."""
    # lazy: motmetrics pulls in pandas, ~1 s on top of eval.run's imports (-X importtime), which
    # `eval.run --help` and its input errors do not need
    import motmetrics as mm

    assigned = np.asarray(assigned)
    if assigned.ndim != 2:
        raise ValueError(f"assigned: expected (n_tracks, T), got {assigned.shape}")
    n_tracks, T = assigned.shape
    if len(true_id) != T:
        raise ValueError(f"true_id: expected {T} frames (assigned's T), got {len(true_id)}")
    acc = mm.MOTAccumulator(auto_id=True)
    for t in range(T):
        ids = np.asarray(true_id[t], dtype=np.int64).reshape(-1)
        hyps = np.flatnonzero(assigned[:, t] >= 0)
        if np.any(assigned[hyps, t] >= len(ids)):
            raise ValueError(f"assigned[:, {t}] refers to a detection beyond the {len(ids)} of true_id[{t}]")
        gts = np.unique(ids[ids >= 0])
        dist = np.full((len(gts), len(hyps)), np.nan)
        for h, k in enumerate(hyps):
            if ids[assigned[k, t]] >= 0:
                dist[np.searchsorted(gts, ids[assigned[k, t]]), h] = 0.0
        acc.update(gts.tolist(), hyps.tolist(), dist)
    return acc


def switch_frames(assigned, true_id) -> list[int]:
    """The frames of the ID switches :func:`identity_metrics` counts (one entry per switch,
    motmetrics' SWITCH events), to look them up in the overlay videos."""
    ev = _accumulate(assigned, true_id).mot_events
    return [int(f) for f in ev[ev["Type"] == "SWITCH"].index.get_level_values("FrameId")]


def identity_metrics(assigned, true_id) -> dict:
    """Identity metrics of one view's tracking against the hidden true ids (``motmetrics``).

    The ground-truth objects of frame t are the detected people ``true_id[t]`` (a person
    :func:`shuffle_people` dropped is not an object: this measures the association of the
    detections, not detection recall); the hypotheses are the tracks with a detection at
    t, and a track matches exactly the true identity of the detection it took. A detection
    of true id -1 (a false detection, :func:`shuffle_people`'s ``unmatched``) is no object:
    the track that took it scores a false positive, no identity's switch.

    Args:
        assigned: (n_tracks, T) int from :func:`flex.people.tracking.track_view` (-1: none).
        true_id: length-T sequence of (N_t,) int arrays (``true_id[c]`` of :func:`shuffle_people`).

    Returns:
        dict of floats/ints: ``id_switches`` (CLEAR-MOT: a true identity's matched track
        differs from the one it was last matched to), ``idf1`` (Ristani et al. 2016:
        optimal one-to-one track <-> identity matching over the whole sequence,
        2 IDTP / (2 IDTP + IDFP + IDFN)), ``idp``, ``idr``, ``idtp``, ``idfp``, ``idfn``,
        ``mota`` (1 - (misses + false positives + switches) / objects),
        ``num_objects`` (true detections), ``num_predictions`` (track detections),
        ``num_matches`` (all matched identity-track pairs, switches included:
        ``num_objects - num_misses``), ``num_misses``, ``num_false_positives``,
        ``num_fragmentations``.
    """
    import motmetrics as mm  # lazy, as in _accumulate

    acc = _accumulate(assigned, true_id)
    mh = mm.metrics.create()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pandas deprecation chatter
        summary = mh.compute(acc, metrics=list(_MM_METRICS), name="view")
    out = {}
    for name, key in _MM_METRICS.items():
        v = summary[name].iloc[0]
        out[key] = float(v) if name in ("idf1", "idp", "idr", "mota") else int(round(float(v)))
    # motmetrics counts a matched pair whose track changed as a SWITCH, not a MATCH
    out["num_matches"] += out["id_switches"]
    return out


# --- 3. the cross-view association: the oracle and its scores ----------------------------
def oracle_association(tracks_per_view: list[np.ndarray], assigned_per_view: Sequence,
                       true_id_per_view: Sequence, n_subjects: int | None = None,
                       return_assignment: bool = False):
    """Ground-truth association, for ablation: each view's tracks are matched one-to-one
    to the true subjects maximising the number of frames in which the track's detection
    has that subject's true id (Hungarian on the track x subject count matrix: the
    per-track majority of assigned true ids whenever that is one-to-one).

    Args:
        tracks_per_view: C arrays (n, T, 17, 3).
        assigned_per_view: C arrays (n, T) int (:func:`flex.people.tracking.track_view`).
        true_id_per_view: C sequences of T (N_t,) int arrays (``true_id`` of
            :func:`shuffle_people`).
        n_subjects: number of subjects (default n, the tracks per view); true ids are
            0..n_subjects-1.
        return_assignment: also return the (C, n_subjects) assignment (-1: no track).

    Returns:
        list of n_subjects arrays (C, T, 17, 3), subject k = true subject k (missing
        where a view has no track for it); with ``return_assignment``,
        ``(subjects, assignment)``.
    """
    views, n = check_views(tracks_per_view)
    C = len(views)
    S = n if n_subjects is None else int(n_subjects)
    if len(assigned_per_view) != C or len(true_id_per_view) != C:
        raise ValueError(f"oracle_association: expected {C} views of assigned and true ids")
    assignment = np.full((C, S), -1, dtype=np.int64)
    for c in range(C):
        a = np.asarray(assigned_per_view[c])
        counts = np.zeros((n, S), dtype=np.int64)
        for k, t in zip(*np.nonzero(a >= 0)):
            s = int(np.asarray(true_id_per_view[c][t]).reshape(-1)[a[k, t]])
            if 0 <= s < S:
                counts[k, s] += 1
        r, s = linear_sum_assignment(-counts)
        assignment[c, s] = r
    subjects = stack_views(views, assignment)
    return (subjects, assignment) if return_assignment else subjects


def association_accuracy(chosen, oracle) -> float:
    """Share of views whose track-to-subject assignment equals the oracle's.

    ``chosen`` and ``oracle`` are (C, n) assignments (``return_assignment=True`` of
    :func:`flex.people.tracking.associate_views` / :func:`oracle_association`). The subject labels of
    ``chosen`` are arbitrary (view 0's track k is subject k), so the global relabelling
    of its subjects that agrees best with the oracle is used; a view counts when all its
    n entries agree. (View 0 then agrees by construction whenever the oracle's view 0 is
    a permutation, so with 2 views the result is 1 or 0.5.)
    """
    a, b = np.asarray(chosen), np.asarray(oracle)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"association_accuracy: expected two (C, n) assignments, got {a.shape} and {b.shape}")
    C, n = a.shape
    if C == 0:
        return float("nan")
    best = 0
    for p in itertools.permutations(range(n)):
        best = max(best, int(np.all(a[:, list(p)] == b, axis=1).sum()))
    return best / C


def track_truth(assigned_per_view, true_id_per_view, n_tracks: int) -> np.ndarray:
    """(C, n, T) the true person of the detection each track holds (-1: none or a false
    detection), from the trackers' ``assigned`` and :func:`shuffle_people`'s true ids."""
    C = len(assigned_per_view)
    T = np.asarray(assigned_per_view[0]).shape[1]
    out = np.full((C, n_tracks, T), -1, np.int64)
    for c in range(C):
        a = np.asarray(assigned_per_view[c])
        for k, t in zip(*np.nonzero(a >= 0)):
            out[c, k, t] = int(np.asarray(true_id_per_view[c][t]).reshape(-1)[a[k, t]])
    return out


def oracle_over_time(truth: np.ndarray, n_subjects: int) -> np.ndarray:
    """The true association over time, (T, C, n): at each frame each view's tracks matched
    to the true people they hold (a track holding nobody takes a person no track holds)."""
    C, n, T = truth.shape
    out = np.zeros((T, C, n_subjects), np.int64)
    for t in range(T):
        for c in range(C):
            taken = {}
            for k in range(n):
                s = truth[c, k, t]
                if 0 <= s < n_subjects and s not in taken:
                    taken[s] = k
            free_tracks = [k for k in range(n) if k not in taken.values()]
            free_people = [s for s in range(n_subjects) if s not in taken]
            taken.update(zip(free_people, free_tracks))
            for s in range(n_subjects):
                out[t, c, s] = taken.get(s, -1)
    return out


def score_over_time(assign: np.ndarray, truth: np.ndarray) -> dict:
    """How right a per-frame association ``assign`` (T, C, n) is against the trackers' true
    ids ``truth`` (C, n, T) (:func:`track_truth`). Its people are labelled arbitrarily, so
    the labelling that agrees best over the sequence is used. Returns
    ``frame_accuracy`` (share of the detected person-view-frames given to the right
    person), ``view_accuracy`` (C,) the same per view, ``cross_view_accuracy`` (share of
    views with at least ``VIEW_RIGHT`` of their person-view-frames right), ``labels`` (the
    true person of each associated person) and ``truth_of_person`` (T, C, n)."""
    T, C, n = assign.shape
    t = np.arange(T)
    got = np.stack([truth[c][assign[:, c], t[:, None]] for c in range(C)], axis=1)  # (T, C, n)
    best, best_p = -1, None
    for p in itertools.permutations(range(n)):
        hit = int((got == np.array(p)[None, None]).sum())
        if hit > best:
            best, best_p = hit, p
    valid = got >= 0
    right = (got == np.array(best_p)[None, None]) & valid
    per_view = right.sum((0, 2)) / np.maximum(valid.sum((0, 2)), 1)
    return {"frame_accuracy": float(right.sum() / max(valid.sum(), 1)), "view_accuracy": per_view,
            "cross_view_accuracy": float(np.mean(per_view >= VIEW_RIGHT)), "labels": list(best_p),
            "truth_of_person": got}


#: a view's association counts as right when this share of its person-view-frames is
VIEW_RIGHT = 0.95
