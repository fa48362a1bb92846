"""Who is who in every view and frame: cross-view association over time, with and without cameras.

The per-view trackers (:mod:`flex.people.tracking`) give each view its tracks; without appearance
(labels-only sequences) a tracker hands a person's track to the other person when they
overlap, so one view-to-view assignment for the whole sequence cannot be right on both
sides of such a swap. This module decides the assignment **per frame**: for two people
each view's tracks are either kept or exchanged, a state of C bits (``2**C`` states); a
frame's cost of a state is how badly the 2D of every view disagrees under it (the
*evidence*, below), a change of a view's bit between frames costs a switch cost (the
tracker swapped there: cheap just after one of the view's tracks came back from a gap,
where trackers swap, or where its tracks came close to exchanging, dear elsewhere;
:func:`switch_costs`), and the cheapest path over the
sequence (Viterbi) is the association. Flipping every bit relabels the people and costs nothing in evidence, so the
path starts with view 0's bit 0 and a swap of view 0's tracker is a change of its own bit.

Two kinds of evidence, one per kind of method:

* camera-free (FLEX and its fit, :func:`flex_evidence`): under each hypothesis FLEX is run
  on the hypothesised people and each view's 2D is compared with that view's 3D output
  under a fitted weak-perspective camera (per frame, relative to the 2D body size). FLEX's
  temporal receptive field is 13 frames, so a hypothesis wrong in one part of the sequence
  still explains the other parts.
* calibrated (the triangulation baselines, :func:`epipolar_evidence`): the symmetric
  distance of each joint to its epipolar line in the other view under the cameras the
  method is given (exact or perturbed), relative to the body size, truncated so that a
  detector's gross error costs a bounded amount.

Each decision comes with its margin (:func:`path_margins`): how much more the evidence
would cost with one view's identities flipped over a stretch between switches; the
smallest, relative to the evidence's own spread, is the sequence's association confidence.
For other numbers of people than two the whole-sequence assignment of
:func:`flex.people.tracking.associate_views` is used (one hypothesis per view permutation),
scored by :func:`association_cues`. Nothing here reads ground truth (scoring an association
against the true identities is ``eval.identity``).

Arrays: ``tracks_per_view`` C arrays (n, T, 17, 3) px + confidence; an assignment over time
``assign`` (T, C, n) int, ``assign[t, c, k]`` the track of view ``c`` that is person ``k`` at
frame ``t``.
"""
from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from scipy.ndimage import uniform_filter1d

from flex.fit import align_scale_offset
from geometry.detections import body_size_px, weighted_rms_radius_px
from geometry.triangulate import per_frame

from .appearance import distance as app_distance
from .tracking import appearance_disagreement, motion_disagreement

#: joints below this confidence are no evidence
MIN_CONF = 0.05


@dataclass(frozen=True)
class OverTime:
    """Settings of :func:`associate_over_time`, chosen on the validation namespace
    (specs/association_validation.yaml, labels only, calibrated sim detector)."""

    #: cost of one view's tracks changing hands between two frames, in standardised
    #: evidence units (:func:`standardise`: ~1 per frame). Validation (30 sequences, 250
    #: frames), one cost everywhere: 30 / 100 / 300 left 13 / 9 / 12 sequences with a view
    #: under 95% right. With ``reacquire_switch_cost`` this is the cost where both tracks
    #: of the view went on without a gap
    switch_cost: float = 100.0
    #: the cost of a change within ``reacquire_frames`` frames after one of the view's tracks
    #: came back from a gap (None: ``switch_cost`` everywhere). The trackers hand a track to
    #: the other person when it comes back: on validation 53 of 65 swaps were at the frame a
    #: track reappeared, 62 within 3 frames of it, and such frames are 1.7% of all
    reacquire_switch_cost: float | None = None
    reacquire_frames: int = 3
    #: with ``reacquire_switch_cost``, that cost also where a view's two tracks moved, from
    #: one frame to the next, to within this many body sizes of what exchanging them would
    #: have (:func:`handover_frames`: the tracker's nearest-pose choice was close, or it
    #: jumped a track to the other person; 0.4% of validation frames). None: only at a return.
    #: Validation (78 sequences, with the self-calibrated cue's stretch choice): None / 0 /
    #: 0.1 / 0.2 / 0.3 left 9 / 8 / 8 / 8 / 9 wrong (12 / 11 / 11 / 10 / 11 views), 0.2's
    #: sequences all warned (None's: one not)
    jump_margin: float | None = None
    #: a view-stretch whose flip margin (:func:`path_margins`) is below this is a
    #: low-confidence decision
    warn_margin: float = 250.0


#: the camera-free association (FLEX and its fit). Validation (30 sequences): one switch
#: cost of 100 everywhere left 13 wrong, 2 of them without the warning; 30 at a track's
#: return and 1000 elsewhere 10 wrong, with SELFCAL_TRUNCATE 0.03 8, with the carried
#: self-calibration and FLEX's weight 0.25 (CAMERA_FREE_WEIGHTS) 4, all of them warned (margins
#: -18 to 37; a warning margin of 250 flags 13 of 30)
CAMERA_FREE = OverTime(switch_cost=1000.0, reacquire_switch_cost=30.0, jump_margin=0.2)
#: the calibrated association (triangulation baselines): its evidence is sharper, a swap
#: cheaper (validation: switch cost 30 / 100 / 300 left 0 / 2 / 10 sequences with a view
#: under 95% right; the margin is informational, no sequence was wrong to calibrate it on)
CALIBRATED = OverTime(switch_cost=30.0, warn_margin=30.0)


def handover_frames(tracks_per_view, jump_margin: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where a view's tracker may have handed a track to the other person: ``back`` (T, C),
    the frames where one of the view's tracks reappears after a gap (a frame without any of
    its joints), and ``close`` (T, C), the frames where the view's two tracks moved from the
    previous frame to within ``jump_margin`` body sizes of what exchanging them would have
    (mean displacement of the joints both frames hold, summed over the two tracks; all False
    without ``jump_margin`` or with other than two tracks)."""
    back, close = [], []
    for tr in tracks_per_view:
        tr = np.asarray(tr, float)
        seen = np.isfinite(tr[..., :2]).all(-1).any(-1)                        # (n, T) the track has a joint
        b = np.zeros(tr.shape[1], bool)
        b[1:] = (~seen[:, :-1] & seen[:, 1:]).any(0)
        back.append(b)
        c = np.zeros(tr.shape[1], bool)
        if jump_margin is not None and tr.shape[0] == 2:
            xy = np.where(_usable(tr)[..., None], tr[..., :2], np.nan)          # (2, T, J, 2)

            def step(k: int, m: int) -> np.ndarray:                            # (T - 1,) track m at t-1 -> k at t
                d = np.linalg.norm(xy[k, 1:] - xy[m, :-1], axis=-1)
                n = np.isfinite(d).sum(-1)
                return np.where(n >= 3, np.nansum(d, -1) / np.maximum(n, 1), np.nan)

            keep, swap = step(0, 0) + step(1, 1), step(0, 1) + step(1, 0)
            size = body_size_px(xy).mean(0)[1:]                                 # (T - 1,) px
            c[1:] = np.nan_to_num((swap - keep) / size, nan=np.inf) < jump_margin
        close.append(c)
    return np.stack(back, 1), np.stack(close, 1)


def switch_costs(tracks_per_view, T: int, C: int, cfg: OverTime) -> np.ndarray:
    """(T, C) cost of view c's tracks changing hands between frames t - 1 and t
    (:class:`OverTime`): ``cfg.reacquire_switch_cost`` in the ``cfg.reacquire_frames``
    frames from one where a track of the view reappears after a gap and, with
    ``cfg.jump_margin``, at the frames where its tracks came close to exchanging
    (:func:`handover_frames`); ``cfg.switch_cost`` elsewhere. Without tracks (None) or a
    reacquisition cost: ``switch_cost`` everywhere."""
    sc = np.full((T, C), float(cfg.switch_cost))
    if tracks_per_view is None or cfg.reacquire_switch_cost is None:
        return sc
    back, close = handover_frames(tracks_per_view, cfg.jump_margin)
    for t, c in zip(*np.nonzero(back)):
        sc[t:t + cfg.reacquire_frames + 1, c] = cfg.reacquire_switch_cost
    sc[close] = np.minimum(sc[close], cfg.reacquire_switch_cost)
    return sc


def _states(C: int) -> np.ndarray:
    """(2**C, C) bits, state index = sum(bit_c << c): view 0's bit is the lowest, so the
    first half of the states keep view 0's tracks."""
    idx = np.arange(2 ** C)
    return (idx[:, None] >> np.arange(C)[None]) & 1


def state_assignment(bits: np.ndarray) -> np.ndarray:
    """(..., C) bits -> (..., C, 2) assignment: person k of view c is track k xor bit_c."""
    bits = np.asarray(bits)
    return np.stack([bits, 1 - bits], axis=-1)


def hypotheses(C: int) -> np.ndarray:
    """The 2**(C-1) relative hypotheses of two people, (H, C, 2) assignments with view 0
    kept, in :func:`flex.people.tracking.associate_views`'s order (view 1 varies slowest)."""
    out = [np.array([(0, 1)] + [p for p in perms]) for perms in itertools.product(((0, 1), (1, 0)), repeat=C - 1)]
    return np.stack(out)


def _hyp_of_state(C: int) -> np.ndarray:
    """(2**C,) index into :func:`hypotheses` of each full state (a state and its
    complement are the same hypothesis)."""
    st = _states(C)
    rel = st ^ st[:, :1]  # relative to view 0
    H = hypotheses(C)
    hb = H[:, :, 0]  # bit of each view in each hypothesis
    return np.array([int(np.flatnonzero((hb == r).all(1))[0]) for r in rel])


def viterbi(evidence: np.ndarray, switch_cost) -> tuple[np.ndarray, float]:
    """Cheapest path through the states of C views' keep/exchange bits.

    evidence: (H, T) cost of each relative hypothesis (:func:`hypotheses`) at each frame
    (NaN: no evidence, cost 0 for every state); switch_cost: a float, or (T, C) the cost of
    view c's bit changing between frames t - 1 and t (:func:`switch_costs`). Returns
    ``(bits (T, C), total cost)``; the path starts with view 0 kept."""
    H, T = evidence.shape
    C = int(round(np.log2(H))) + 1
    if 2 ** (C - 1) != H:
        raise ValueError(f"viterbi: expected 2**(C-1) hypotheses, got {H}")
    sc = np.broadcast_to(np.asarray(switch_cost, float), (T, C))
    st = _states(C)
    e = np.nan_to_num(evidence, nan=0.0)[_hyp_of_state(C)]  # (2**C, T)
    changes = (st[:, None, :] != st[None, :, :]).astype(float)  # (from, to, C) the views whose bit changes
    cost = np.where(st[:, 0] == 0, e[:, 0], np.inf)
    back = np.zeros((T, len(st)), np.int64)
    for t in range(1, T):
        tot = cost[:, None] + changes @ sc[t]
        back[t] = np.argmin(tot, axis=0)
        cost = tot[back[t], np.arange(len(st))] + e[:, t]
    s = int(np.argmin(cost))
    total = float(cost[s])
    path = np.empty(T, np.int64)
    for t in range(T - 1, -1, -1):
        path[t] = s
        s = back[t, s]
    return st[path], total


def path_margins(evidence: np.ndarray, bits: np.ndarray) -> np.ndarray:
    """How clearly the evidence backs each view's identities on the chosen path: for view c
    and each stretch of frames between two changes of the path, the evidence cost of the
    same stretch with view c's bit flipped minus the path's own, divided by the evidence's
    per-frame spread (its median absolute deviation over hypotheses and frames). Returns
    (C,) the smallest over each view's stretches (view 0 included: flipping it is flipping
    the rest); NaN for a view without evidence."""
    H, T = evidence.shape
    C = bits.shape[1]
    hos = _hyp_of_state(C)
    idx = (bits << np.arange(C)).sum(1)
    e = np.nan_to_num(evidence, nan=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames without evidence are all-NaN columns
        spread = np.nanmedian(np.abs(evidence - np.nanmedian(evidence, axis=0, keepdims=True)))
    spread = spread if np.isfinite(spread) and spread > 0 else 1.0
    own = e[hos[idx], np.arange(T)]
    change = np.flatnonzero(np.any(bits[1:] != bits[:-1], axis=1)) + 1
    bounds = np.concatenate([[0], change, [T]])
    out = np.full(C, np.nan)
    for c in range(C):
        flipped = e[hos[idx ^ (1 << c)], np.arange(T)]
        d = flipped - own
        seg = [d[a:b].sum() for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        if np.any(d != 0):
            out[c] = min(seg) / spread
    return out


def associate_over_time(tracks_per_view, evidence: np.ndarray, cfg: OverTime = OverTime()) -> dict:
    """The per-frame association of two people's tracks from ``evidence`` (H, T)
    (:func:`flex_evidence` or :func:`epipolar_evidence`). Returns a dict: ``assign`` (T, C, 2),
    ``bits`` (T, C), ``switches`` (C,) how often each view's tracks change hands,
    ``margins`` (C,) (:func:`path_margins`), ``confidence`` the smallest margin (0 for a view
    without evidence), and
    ``low_confidence`` (bool: below ``cfg.warn_margin``)."""
    H, T = evidence.shape
    bits, _ = viterbi(evidence, switch_costs(tracks_per_view, T, int(round(np.log2(H))) + 1, cfg))
    margins = path_margins(evidence, bits)
    # a view no evidence decides (its margin NaN) is decided by nothing: confidence 0
    conf = float(np.min(np.nan_to_num(margins, nan=0.0)))
    return {"assign": state_assignment(bits), "bits": bits,
            "switches": np.sum(bits[1:] != bits[:-1], axis=0), "margins": margins, "confidence": conf,
            "low_confidence": bool(not np.isfinite(conf) or conf < cfg.warn_margin)}


def stack_over_time(tracks_per_view, assign: np.ndarray) -> list[np.ndarray]:
    """Per person k the (C, T, ...) stack of track ``assign[t, c, k]`` of each view at each
    frame (tracks (n, T, ...) per view)."""
    views = [np.asarray(v) for v in tracks_per_view]
    T, C, n = assign.shape
    t = np.arange(T)
    return [np.stack([views[c][assign[:, c, k], t] for c in range(C)]) for k in range(n)]


# --- evidence ------------------------------------------------------------------------------
def _hyp_subjects(tracks_per_view, A) -> list[np.ndarray]:
    """The people of a whole-sequence assignment A (C, n): :func:`stack_over_time` with A at every frame."""
    T = np.shape(tracks_per_view[0])[1]
    return stack_over_time(tracks_per_view, np.broadcast_to(A[None], (T,) + A.shape))


def standardise(evidence: np.ndarray) -> np.ndarray:
    """Evidence (H, T) on a common scale: each frame's median over the hypotheses
    subtracted, divided by the median absolute value over everything, so that cues of
    different units add with equal weight and ``OverTime.switch_cost`` is in these units."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames without evidence are all-NaN columns
        e = evidence - np.nanmedian(evidence, axis=0, keepdims=True)
        spread = np.nanmedian(np.abs(e))
    return e / (spread if np.isfinite(spread) and spread > 0 else 1.0)


def _pairs_to_hypotheses(D: np.ndarray) -> np.ndarray:
    """Pairwise evidence D (C, C, 2, T) -- for views a < b, the cost with b's tracks kept
    (x = 0) or exchanged (x = 1) relative to a's -- to the hypotheses' (H, T) mean over pairs."""
    C = D.shape[0]
    H = hypotheses(C)
    ev = np.zeros((len(H), D.shape[-1]))
    for h, A in enumerate(H):
        bits = A[:, 0]
        for a in range(C):
            for b in range(a + 1, C):
                ev[h] += D[a, b, bits[a] ^ bits[b]]
    return ev / (C * (C - 1) / 2)


def flex_frame_residual(model, kp: np.ndarray) -> np.ndarray:
    """How well one FLEX reconstruction explains each view-frame it was built from, (C, T):
    each view's 3D output under a weak-perspective camera fitted to that view's 2D (scale
    and offset, least squares), the confidence-weighted summed joint residual over the 2D
    body size (0 where the view-frame has no detection)."""
    xy, w = np.nan_to_num(kp[..., :2]), np.nan_to_num(kp[..., 2])
    if not (w > 0).any():
        return np.zeros(kp.shape[:2])
    out = model.reconstruct(kp)
    res, _ = align_scale_offset(torch.from_numpy(out.joints3d[..., :2]), torch.from_numpy(xy.astype(float)),
                                torch.from_numpy(w.astype(float)))
    r = np.linalg.norm(res.numpy(), axis=-1)  # (C, T, 17)
    size = weighted_rms_radius_px(xy, w)  # (C, T) 2D body size
    return (w * r).sum(-1) / np.maximum(size, 1e-6)


def flex_evidence(model, tracks_per_view) -> np.ndarray:
    """Camera-free evidence (H, T): per relative hypothesis (:func:`hypotheses`), FLEX's
    per-frame residual (:func:`flex_frame_residual`) summed over the hypothesised people and
    views, divided by the frame's total confidence (the same under every hypothesis). A
    hypothesised person seen by one view only in a frame is explained by FLEX from that view
    alone, whoever it is: such view-frames count the median residual of the view-frames
    with company instead (otherwise a hypothesis that scatters one person's views over
    two people would look consistent)."""
    C = len(tracks_per_view)
    H = hypotheses(C)
    parts = []  # per hypothesis and person: (residual (C, T), confidence (C, T), views seen (T,))
    for A in H:
        for s in _hyp_subjects(tracks_per_view, A):
            w = np.nan_to_num(s[..., 2]).sum(-1)
            parts.append((flex_frame_residual(model, s), w, (w > 0).sum(0)))
    q = np.concatenate([(r / np.maximum(w, 1e-9))[(w > 0) & (nv >= 2)[None]] for r, w, nv in parts])
    neutral = float(np.median(q)) if q.size else 0.0
    n = len(parts) // len(H)
    out, den = [], None
    for h in range(len(H)):
        tot = 0.0
        for r, w, nv in parts[h * n:(h + 1) * n]:
            tot = tot + np.where((nv >= 2)[None], r, neutral * w).sum(0)
        out.append(tot)
        if den is None:
            den = sum(w.sum(0) for _, w, _ in parts[:n])
    ev = np.stack(out) / np.maximum(den, 1e-9)[None]
    ev[:, den <= 0] = np.nan
    return ev


def _points(tracks_per_view, min_conf: float = MIN_CONF):
    """Keypoints (n, C, T, J, 3) of every view's tracks and which are usable (n, C, T, J)."""
    kp = np.stack([np.asarray(v, float) for v in tracks_per_view], axis=1)
    return kp, _usable(kp, min_conf)


def _usable(kp: np.ndarray, min_conf: float = MIN_CONF) -> np.ndarray:
    """(...,) which keypoints (..., 3) px + confidence are evidence: finite and confident."""
    return np.isfinite(kp[..., :2]).all(-1) & (np.nan_to_num(kp[..., 2]) > min_conf)


def _sampson(F: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distance of correspondences x1 <-> x2 (..., 2) under F (x2^T F x1 = 0); F
    (3, 3) or (..., 3, 3) broadcasting over the points' leading axes."""
    h1 = np.concatenate([x1, np.ones(x1.shape[:-1] + (1,))], -1)
    h2 = np.concatenate([x2, np.ones(x2.shape[:-1] + (1,))], -1)
    Fx1 = np.einsum("...ij,...j->...i", F, h1)
    Ftx2 = np.einsum("...ji,...j->...i", F, h2)
    num = (h2 * Fx1).sum(-1) ** 2
    den = Fx1[..., 0] ** 2 + Fx1[..., 1] ** 2 + Ftx2[..., 0] ** 2 + Ftx2[..., 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-300))


def _pair_cost(kp, ok, size, a: int, b: int, x: int, F_of_frame, truncate: float) -> np.ndarray:
    """(T,) cost of view b's two tracks kept (x = 0) / exchanged (x = 1) against view a's:
    per person the mean truncated Sampson distance of the shared joints over the pair's mean
    body size (``truncate`` / 2 where a person shares fewer than 3 joints), averaged over the
    people. ``F_of_frame`` (T, 3, 3) fundamental matrices (x_b^T F x_a = 0), NaN where unknown."""
    T = kp.shape[2]
    Fb = np.broadcast_to(F_of_frame[:, None], (T, kp.shape[3], 3, 3))
    per = []
    for k in range(2):
        both = ok[k, a] & ok[k ^ x, b]                                   # (T, J)
        d = _sampson(Fb, np.nan_to_num(kp[k, a, ..., :2]), np.nan_to_num(kp[k ^ x, b, ..., :2]))
        sz = 0.5 * (size[k, a] + size[k ^ x, b])[:, None]
        d = np.minimum(np.nan_to_num(d / sz, nan=truncate), truncate)
        cnt = both.sum(-1)
        m = np.where(both, d, 0.0).sum(-1) / np.maximum(cnt, 1)
        per.append(np.where((cnt >= 3) & np.isfinite(F_of_frame).all((1, 2)), m, truncate / 2))
    return np.mean(per, axis=0)


#: epipolar evidence: a joint's Sampson distance counts up to this many body sizes (0.1,
#: chosen on validation over 0.25: a detector's errors on hidden joints reach 0.15 body sizes)
EPIPOLAR_TRUNCATE = 0.1
#: the self-calibrated cue's truncation (:func:`selfcal_evidence`): visible joints are
#: detected to ~0.005 body sizes, so a joint further than 0.03 from its line is an outlier
#: either way. Validation (30 sequences, camera-free association with the switch costs of
#: CAMERA_FREE): truncation 0.1 / 0.05 / 0.03 left 10 / 10 / 8 wrong
SELFCAL_TRUNCATE = 0.03
#: self-calibration fits its fundamental matrices to joints at least this confident (the
#: hidden ones, less confident and far less accurate, bias the fit; all usable joints are scored)
SELFCAL_FIT_CONF = 0.9


def epipolar_evidence(tracks_per_view, cams: dict, truncate: float = EPIPOLAR_TRUNCATE) -> np.ndarray:
    """Calibrated evidence (H, T): per relative hypothesis (:func:`hypotheses`), the mean
    over view pairs and people of the joints' Sampson (first-order epipolar) distance over
    the body size, truncated at ``truncate``, under the fundamental matrices of the cameras
    ``cams`` (K, R, t per frame, as cameras.npz; lens distortion is ignored: it moves a
    point by far less than the truncation)."""
    kp, ok = _points(tracks_per_view)
    C, T = kp.shape[1], kp.shape[2]
    K = per_frame(cams["K"], C, T, (3, 3))
    R = per_frame(cams["R"], C, T, (3, 3))
    tt = per_frame(cams["t"], C, T, (3,))
    Kinv = np.linalg.inv(K)
    size = body_size_px(np.where(ok[..., None], kp[..., :2], np.nan))  # (n, C, T) px
    D = np.zeros((C, C, 2, T))
    for a in range(C):
        for b in range(a + 1, C):
            Rab = R[b] @ np.swapaxes(R[a], -1, -2)                        # X_b = Rab X_a + tab
            tab = tt[b] - np.einsum("tij,tj->ti", Rab, tt[a])
            tx = np.zeros((T, 3, 3))
            tx[:, 0, 1], tx[:, 0, 2], tx[:, 1, 2] = -tab[:, 2], tab[:, 1], -tab[:, 0]
            tx[:, 1, 0], tx[:, 2, 0], tx[:, 2, 1] = tab[:, 2], -tab[:, 1], tab[:, 0]
            F = np.swapaxes(Kinv[b], -1, -2) @ tx @ Rab @ Kinv[a]
            for x in (0, 1):
                D[a, b, x] = _pair_cost(kp, ok, size, a, b, x, F, truncate)
    return _pairs_to_hypotheses(D)


#: self-calibration: a fundamental matrix is fitted to the frames within this many of each
#: fit centre, every SELFCAL_STRIDE frames. The cameras move and zoom, so the geometry is
#: short-lived: on 8 validation sequences the share of pair-frames where the fitted
#: geometry costs the true pairing less than the exchanged one was 0.59-0.89 with +-12
#: frames, 0.68-0.94 with +-3 (0.99-1.0 with the true cameras); the association over the 78
#: validation sequences (three sets) went from 15 to 11 wrong (with MAGSAC, below)
SELFCAL_HALF_WINDOW = 3
SELFCAL_STRIDE = 2
#: a fit's inlier threshold (MAGSAC++, ``cv2.USAC_MAGSAC``) in body sizes: visible joints
#: are detected to ~0.005 body sizes
SELFCAL_INLIER = 0.01
#: a self-calibration window pins the geometry down only where both people are seen in both
#: views of the pair: at least this many of its frames with SELFCAL_CARRY_JOINTS fit joints
#: of each person in each view (two boxers in guard are near half-turn images of each other,
#: so one person's joints are explained about as well by the half-turned geometry)
SELFCAL_CARRY_FRAMES = 3
SELFCAL_CARRY_JOINTS = 5
#: a pair's stretches (between frames where a view's tracks may have changed hands) are
#: linked across the break between them where the geometry goes on: the two matrices of the
#: window centred this many frames before the break, scored on the window centred as many
#: frames after it, tell whether the pairing's labels went on there or were exchanged, when
#: one way costs SELFCAL_LINK_MARGIN (relative) more than the other. The camera does not jump
#: where a tracker does, so a stretch whose frames cannot tell the two geometries apart (boxers
#: in guard) takes the choice of the stretches it is linked to. Validation (78 sequences):
#: 8 wrong without the links, 5 with them
SELFCAL_LINK_FRAMES = 2
SELFCAL_LINK_MARGIN = 0.2


def fit_fundamental(p1: np.ndarray, p2: np.ndarray, inlier_px: float) -> np.ndarray | None:
    """The fundamental matrix (3, 3) with ``p2^T F p1 = 0`` fitted robustly (MAGSAC++,
    ``cv2.findFundamentalMat``, inlier threshold ``inlier_px``) to correspondences p1 <-> p2
    (N, 2) px, or None where there is no fit. OpenCV 4.10's MAGSAC fails an internal assertion
    (``!model.empty()``) on some near-degenerate point sets (one person's joints over a few
    frames: tests/data/magsac_degenerate.npz); such a window has no fit, as where too few
    points are left, instead of the exception leaving the sequence unscored."""
    try:
        F, _ = cv2.findFundamentalMat(p1, p2, cv2.USAC_MAGSAC, inlier_px, 0.999, 2000)
    except cv2.error:
        return None
    return F[:3] if F is not None and F.shape[0] >= 3 else None


def selfcal_evidence(tracks_per_view, truncate: float = SELFCAL_TRUNCATE, half_window: int = SELFCAL_HALF_WINDOW,
                     stride: int = SELFCAL_STRIDE, min_conf: float = MIN_CONF, fit_conf: float = SELFCAL_FIT_CONF,
                     inlier: float = SELFCAL_INLIER, carry: bool = True, breaks: np.ndarray | None = None) -> np.ndarray:
    """Camera-free epipolar evidence (H, T): the cameras are not known, but two views of
    the same people obey one epipolar geometry. For each view pair and each way of pairing
    its tracks (kept / exchanged), a fundamental matrix is fitted robustly (MAGSAC++,
    ``cv2.findFundamentalMat``, inlier threshold ``inlier`` body sizes) to both people's
    joints over a short window of frames, and each frame is scored by the Sampson distance
    of its joints as in :func:`epipolar_evidence`. The wrong pairing has no single geometry
    that explains both people unless their poses are mirror images of each other.

    With ``carry``, windows where one of the views does not see both people
    (:data:`SELFCAL_CARRY_FRAMES`) are scored under the geometry of the nearest window that
    does: there, of its two fitted matrices, the one whose pairing explains better the
    frames seeing both people in the window's stretch (between ``breaks``, (T, C) frames
    where a view's tracks may have changed hands, by default :func:`handover_frames` with
    the camera-free jump margin), and in the stretches linked to it across their breaks
    (:func:`_stretch_choice`). Two boxers in guard are near half-turn images of each other,
    so one window's 7 frames often cannot tell the true geometry from the half-turned one (on
    3 validation sequences dug into, the window's own choice was the wrong one at most of the
    windows the lone stretches were scored from), while the stretch's frames together can,
    or those of the stretches it is linked to (78 validation sequences: 11 wrong with the
    window's own choice, 8 with the stretch's, with the jump margin of CAMERA_FREE, 5 with
    the links). The cameras move smoothly, so that
    geometry still tells which person a view's lone track is, where a matrix fitted to the
    lone person explains either pairing (validation, 30 sequences, camera-free association:
    8 wrong without it, 6 with it at the same weights; 78 validation sequences with the
    short windows: 18 wrong without it, 11 with it)."""
    kp, ok = _points(tracks_per_view, min_conf)
    fit_ok = ok & (np.nan_to_num(kp[..., 2]) > fit_conf)
    C, T = kp.shape[1], kp.shape[2]
    if breaks is None:
        breaks = np.logical_or(*handover_frames(tracks_per_view, CAMERA_FREE.jump_margin))
    size = body_size_px(np.where(ok[..., None], kp[..., :2], np.nan))
    centres = np.arange(0, T, stride)
    nearest = np.minimum(np.rint(np.arange(T) / stride).astype(int), len(centres) - 1)
    D = np.zeros((C, C, 2, T))
    for a in range(C):
        for b in range(a + 1, C):
            # (T,) frames where both views see both people well enough to fit
            both = (fit_ok[:, [a, b]].sum(-1) >= SELFCAL_CARRY_JOINTS).all((0, 1))
            Fc = np.full((2, len(centres), 3, 3), np.nan)
            pinned = np.zeros(len(centres), bool)
            for i, tc in enumerate(centres):
                lo, hi = max(0, tc - half_window), min(T, tc + half_window + 1)
                pinned[i] = both[lo:hi].sum() >= SELFCAL_CARRY_FRAMES
                sz = size[:, [a, b], lo:hi]
                thr_px = inlier * (float(np.nanmedian(sz)) if np.isfinite(sz).any() else 0.0)
                for x in (0, 1):
                    m = [fit_ok[k, a, lo:hi] & fit_ok[k ^ x, b, lo:hi] for k in range(2)]
                    p1 = np.concatenate([kp[k, a, lo:hi][m[k]][:, :2] for k in range(2)])
                    p2 = np.concatenate([kp[k ^ x, b, lo:hi][m[k]][:, :2] for k in range(2)])
                    if len(p1) < 15 or not thr_px > 0:
                        continue
                    F = fit_fundamental(p1, p2, thr_px)
                    if F is not None:
                        Fc[x, i] = F
            own = np.stack([_pair_cost(kp, ok, size, a, b, x, Fc[x][nearest], truncate) for x in (0, 1)])  # (2, T)
            pinned &= np.isfinite(Fc).all((2, 3)).all(0)
            if not carry or not pinned.any():
                D[a, b] = own
                continue
            # the geometry of each pinned window: the matrix of the pairing that explains better
            # the frames seeing both people in its stretch (where neither view's tracks may
            # have changed hands, so the pairing is one) and in the stretches linked to it
            stretch = np.cumsum(breaks[:, a] | breaks[:, b])                     # (T,) stretch id
            gap = np.bincount(stretch, np.where(both, own[0] - own[1], 0.0), stretch[-1] + 1)
            links = np.full(len(gap), -1)
            for tb in np.flatnonzero(np.diff(stretch)) + 1:                     # first frame of a stretch
                links[stretch[tb]] = _break_parity(kp, ok, size, a, b, Fc[:, nearest[max(0, tb - SELFCAL_LINK_FRAMES)]],
                                                   min(T - 1, tb + SELFCAL_LINK_FRAMES), half_window, truncate)
            choice = _stretch_choice(gap, links)                                 # (stretches,) 0 / 1
            geometry = np.where((choice[stretch[centres]] == 0)[:, None, None], Fc[0], Fc[1])
            idx = np.flatnonzero(pinned)
            src = idx[np.abs(np.arange(len(centres))[:, None] - idx[None]).argmin(1)]  # nearest pinned window
            carried = np.stack([_pair_cost(kp, ok, size, a, b, x, geometry[src][nearest], truncate) for x in (0, 1)])
            D[a, b] = np.where(pinned[nearest][None], own, carried)
    return _pairs_to_hypotheses(D)


def _break_parity(kp, ok, size, a: int, b: int, F_before: np.ndarray, after: int, half_window: int,
                  truncate: float) -> int:
    """Whether the pairing of views a < b went on (0) or was exchanged (1) across a break, from
    the geometry's continuity: the two matrices ``F_before`` (2, 3, 3) fitted before the break
    (kept, exchanged) scored on the window of frames centred at ``after`` under each
    pairing; -1 where a matrix is missing or the two ways cost within
    :data:`SELFCAL_LINK_MARGIN` of each other."""
    if not np.isfinite(F_before).all():
        return -1
    lo, hi = max(0, after - half_window), min(kp.shape[2], after + half_window + 1)
    w = (kp[:, :, lo:hi], ok[:, :, lo:hi], size[:, :, lo:hi])
    M = np.array([[_pair_cost(*w, a, b, y, np.broadcast_to(F_before[x], (hi - lo, 3, 3)), truncate).mean()
                   for y in (0, 1)] for x in (0, 1)])  # (matrix, pairing after)
    went_on, exchanged = M[0, 0] + M[1, 1], M[0, 1] + M[1, 0]
    if abs(went_on - exchanged) < SELFCAL_LINK_MARGIN * min(went_on, exchanged):
        return -1
    return int(exchanged < went_on)


def _stretch_choice(gap: np.ndarray, links: np.ndarray) -> np.ndarray:
    """Which fitted matrix (0 kept, 1 exchanged) is each stretch's geometry, (S,): ``gap``
    (S,) the kept pairing's cost minus the exchanged one's over a stretch's frames seeing
    both people, ``links`` (S,) how stretch s's labels follow from stretch s - 1's (0 went on,
    1 exchanged, -1 not linked). Linked stretches form a group whose gaps add, each in the
    labels of the group's first stretch; the group's choice is the cheaper pairing."""
    group = np.concatenate([[0], np.cumsum(links[1:] < 0)])  # (S,) a new group where a link is missing
    parity = np.zeros(len(gap), int)
    for s in range(1, len(gap)):
        parity[s] = parity[s - 1] ^ links[s] if links[s] >= 0 else 0
    total = np.bincount(group, np.where(parity == 1, -gap, gap))
    return (total[group] > 0).astype(int) ^ parity


#: appearance evidence: a pair's per-frame descriptor distance is smoothed over this many
#: frames either side (one frame's clothing colours are noisy)
APPEARANCE_HALF_WINDOW = 12


def appearance_evidence(feats_per_view) -> np.ndarray:
    """Camera-free appearance evidence (H, T), where the detector read the pixels
    (:mod:`flex.people.appearance` descriptors per track, C arrays (2, T, F)): per view pair and
    pairing, the Hellinger distance of the paired tracks' descriptors in each frame,
    averaged over the people and over a short window (clothes look alike from every side).
    Frames without a descriptor count the sequence's median distance (no evidence)."""
    f = np.stack([np.asarray(v, float) for v in feats_per_view], axis=1)  # (2, C, T, F)
    C, T = f.shape[1], f.shape[2]
    D = np.zeros((C, C, 2, T))
    for a in range(C):
        for b in range(a + 1, C):
            for x in (0, 1):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # frames neither person has a descriptor in
                    D[a, b, x] = np.nanmean([app_distance(f[k, a], f[k ^ x, b]) for k in range(2)], axis=0) \
                        if np.isfinite(f[:, a]).any() and np.isfinite(f[:, b]).any() else np.nan
    med = np.nanmedian(D) if np.isfinite(D).any() else 0.5
    D = np.where(np.isfinite(D), D, med)
    D = uniform_filter1d(D, 2 * APPEARANCE_HALF_WINDOW + 1, axis=-1, mode="nearest")
    return _pairs_to_hypotheses(D)


#: weights of the standardised camera-free cues (appearance only where the detector read the
#: rendered views). Chosen on validation, labels only, default sim detector, with the carried
#: self-calibration: FLEX's weight 0 / 0.25 / 0.5 / 1 left 6 / 4 / 4 / 6 of the 30 sequences of
#: specs/association_validation.yaml and 4 / 5 / 5 / 5 of the 18 of
#: specs/occlusion_stress_validation.yaml wrong, wrong without the warning 2 / 0 / 0 / 1 (FLEX
#: is sure of itself where two boxers are half-turn images of each other); 0.25 has the wrong
#: ones' margins furthest below the warning (at most 57 against 229 for 0.5). Confirmed on a
#: second validation set chosen on nothing (specs/association_validation_b.yaml, 30
#: sequences): 6 wrong (weight 0.25, carried) against 9 for weight 1 without the carry, the
#: settings before; all three sets, 78 sequences: 15 against 22 wrong, 1 against 2 unwarned.
#: With the short self-calibration windows (SELFCAL_HALF_WINDOW 3), all 78: weight 0 / 0.25 /
#: 0.5 left 12 / 11 / 13 wrong, 0 / 0 / 1 of them unwarned
CAMERA_FREE_WEIGHTS = {"flex": 0.25, "selfcal": 1.0, "appearance": 1.0}


def camera_free_evidence(model, tracks_per_view, feats_per_view=None, weights: dict = CAMERA_FREE_WEIGHTS) -> np.ndarray:
    """The camera-free evidence FLEX's association uses: the standardised, weighted sum of
    FLEX's consistency (:func:`flex_evidence`), the self-calibrated epipolar cue
    (:func:`selfcal_evidence`) and, with ``feats_per_view`` (the tracks' appearance,
    :func:`flex.people.tracking.track_features`), :func:`appearance_evidence`."""
    ev = 0.0
    if weights.get("flex"):
        ev = ev + weights["flex"] * standardise(flex_evidence(model, tracks_per_view))
    if weights.get("selfcal"):
        ev = ev + weights["selfcal"] * standardise(selfcal_evidence(tracks_per_view))
    if weights.get("appearance") and feats_per_view is not None:
        ev = ev + weights["appearance"] * standardise(appearance_evidence(feats_per_view))
    return ev


# --- the cues of the whole-sequence association (other numbers of people than two) -------
def consistency_score(model, kp):
    """How well one FLEX reconstruction explains every view it was built from: each view's
    3D output projected with a weak-perspective camera fitted to that view's 2D (scale and
    offset, least squares), the confidence-weighted residual relative to the 2D size
    (:func:`flex_frame_residual`, summed over the view-frames) over the total confidence.
    Lower is better; a wrong cross-view association cannot explain all
    views at once."""
    w = np.nan_to_num(kp[..., 2])
    if not (w > 0).any():
        return 0.0  # a hypothesised subject nobody detected: nothing to explain
    return float(flex_frame_residual(model, kp).sum()) / max(float(w.sum()), 1e-9)


def association_cues(model, subjects, subject_feats=None) -> tuple:
    """The two cues the whole-sequence cross-view association weighs
    (:func:`flex.people.tracking.associate_views` standardises each over the hypotheses):
    FLEX's multi-view consistency (:func:`consistency_score`) and the model-free motion
    agreement (:func:`flex.people.tracking.motion_disagreement`), summed over the
    hypothesised subjects. On the 18-sequence occlusion dataset (specs/occlusion_stress.yaml)
    with the simulated detector the association accuracy was 0.89 with consistency alone,
    0.79 with motion alone and 0.89 combined (exact 2D: 0.88 / 0.90 / 0.96); consistency
    fails on boxers, motion on walkers. With ``subject_feats`` (rendered views, a detector
    that reads pixels) a third cue, :func:`flex.people.tracking.appearance_disagreement`
    (clothes look alike from every view)."""
    cons = sum(consistency_score(model, h) for h in subjects)
    mot = [motion_disagreement(h) for h in subjects]
    cues = (cons, (float(np.sum(mot)) if np.all(np.isfinite(mot)) else 0.0))
    if subject_feats is not None:
        app = [appearance_disagreement(f) for f in subject_feats]
        cues += (float(np.sum(app)) if np.all(np.isfinite(app)) else 0.0,)
    return cues
