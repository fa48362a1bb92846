"""Calibrate the simulated 2D detector to MediaPipe BlazePose.

    python benchmarks/calibrate_detector.py [--data datasets/detector_calibration] [--no-render] [--write]

1. Renders the calibration set ``specs/detector_calibration.yaml`` (3 scenes x 2 seeds of the
   validation namespace, synth.seeds.CALIBRATION; resumable, ~15 min on 2 cores) unless
   ``--no-render``.
2. Runs mediapipe with tracked boxes (the real path; detections cached beside each sequence).
3. Measures where BlazePose puts each keypoint relative to the rig's joint: an offset per
   keypoint in the frame of the bone ending at it (:mod:`geometry.keypoints`), fitted to its
   detections of visible joints (Huber least squares, :func:`fit_offsets`). The statistics
   below are measured from those keypoints, not the joints, so the sim's noise is what is
   left after BlazePose's definition; the sim then aims at the same keypoints.
4. Measures BlazePose per ground-truth visibility class (visible / self-occluded /
   other-person-occluded): detection rate, error relative to the body size (median, 90th and
   99th percentile), the confidence's quartiles, snaps onto the other person, left/right and
   limb swaps, and whole-person misses against the share of the person hidden by the other.
5. Fits ``synth.detector_sim.DetectorNoise`` to those numbers (closed forms and 1-D searches,
   then ROUNDS rounds of simulate-compare-correct, :func:`refine`, then the share of gross
   errors by what they cost 3D, :func:`fit_gross_share`) and, with ``--write``, stores the profile ``calibrated`` in
   ``synth/detector_profiles.json`` with the offsets (the evaluator's default; ``ideal`` is
   the old one).
6. Prints mediapipe, calibrated sim and ideal sim side by side (the sims run on the same
   ground truth, 3 seeds each) and writes ``--json``.

Statistics, on the detections with their true identities (mediapipe rows are labelled by the
instance mask, for scoring only):

* detected: confidence > 0 and finite; error: distance to the true 2D joint / body size
  (``synth.detector_sim.body_size_px``).
* snapped: an other-occluded joint detected within 0.1 body sizes of a visible or
  self-occluded joint of the other person and farther than 0.15 from its own.
* left/right swap: a person-frame (>= 10 joints detected) whose mean error is at most half as
  large with the left and right joints exchanged; limb swap: the same for one limb pair
  (synth.detector_sim.LIMB_SWAP_GROUPS), only the pair's joints counted.
* person miss: a person-frame with >= 4 joints in the image and nothing detected; the rate
  is fitted as ``a + b x share`` (share of its in-frame joints occluded by the other person),
  least squares over person-frames.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from geometry.skeleton import H36M_FLIP, H36M_JOINTS, H36M_PARENTS  # noqa: E402
from geometry.keypoints import shared_errors  # noqa: E402
from geometry.detections import body_size_px  # noqa: E402
from synth.detector_sim import (LIMB_SWAP_GROUPS, PROFILES_FILE, DetectorNoise,  # noqa: E402
                                detector_keypoints_2d, detector_keypoints_3d, simulate_sequence)
from synth.visibility import OTHER_OCCLUDED, OUT_OF_FRAME, SELF_OCCLUDED, VISIBLE  # noqa: E402

SPEC = ROOT / "specs" / "detector_calibration.yaml"
CLASSES = {VISIBLE: "visible", SELF_OCCLUDED: "self", OTHER_OCCLUDED: "other"}
SIM_SEEDS = 3
#: confidence quantiles stored per class: the calibrated profile's piecewise-linear CDF knots
CONF_PCT = (0.5, 10, 20, 30, 40, 50, 60, 70, 80, 90, 99.5)
#: refinement rounds: simulate with the profile, compare, correct each parameter
ROUNDS = 4
#: lags (frames) of the error autocorrelation the temporal model is fitted to
LAGS = (1, 2, 4, 8)
#: rounds of fitting the error all views share (:func:`fit_shared`), each followed by
#: REFINE_AFTER_SHARED rounds of :func:`refine` (the per-view jitters shrink as it grows)
SHARED_ROUNDS = 3
REFINE_AFTER_SHARED = 2
#: errors larger than this (body sizes) are gross ones, left out of the statistics of how
#: errors hang together (autocorrelation, per-series bias, joint coherence, shared error;
#: the gross-error model accounts for them)
INLIER_GATE = 0.1
#: frames of visible inlier detections a (person, view, keypoint) series needs for its mean
#: error (the per-series bias) to be measured
BIAS_MIN_FRAMES = 30
#: largest neighbour correlation of the jitter refine may reach (the sim's own measured
#: value stays below it: the bias and the shared part are independent per joint)
JOINT_CORR_MAX = 0.9
#: largest class jitter refine may reach, body sizes: beyond it most errors leave the image,
#: the median of the detections left stops growing and refine ran away (a 2-sequence trial
#: reached 7 body sizes for other-occluded joints after 10 rounds); BlazePose's is ~0.12
JITTER_MAX = 0.3
#: median norm of a 3D standard normal vector (the shared error's std -> its median norm)
MEDIAN_NORM_3D = 1.5382


@dataclass
class CalSeq:
    """One calibration sequence as the fits use it: the data, BlazePose's keypoints in 2D
    (S, C, T, 17, 2) px and 3D (S, T, 17, 3) world metres, and the offsets that made them."""
    d: object
    j2: np.ndarray
    points3d: np.ndarray
    offsets: np.ndarray

    @property
    def vis(self):
        return self.d.gt["visibility"]

    @property
    def image_size(self):
        return tuple(self.d.meta["image_size"])

    def simulate(self, noise: DetectorNoise, seed) -> np.ndarray:
        return simulate_sequence(self.d.gt, self.d.cameras, np.random.default_rng(seed), noise, self.offsets,
                                 image_size=self.image_size)


def measure(kp, j2d, vis) -> dict:
    """Every statistic of one detector's output ``kp`` (S, C, T, 17, 3) against the truth."""
    S = kp.shape[0]
    size = body_size_px(j2d)  # (S, C, T)
    det = (np.nan_to_num(kp[..., 2]) > 0) & np.isfinite(kp[..., :2]).all(-1)
    err = np.linalg.norm(kp[..., :2] - j2d, axis=-1) / size[..., None]
    fin = np.isfinite(j2d).all(-1)
    out = {"classes": {}}
    # snapped: near a joint the other person shows, far from its own
    near_other = np.full(det.shape, np.inf)
    for s in range(S):
        for o in range(S):
            if o == s:
                continue
            shows = ((vis[o] == VISIBLE) | (vis[o] == SELF_OCCLUDED)) & fin[o]
            d = np.linalg.norm(kp[s, ..., None, :2] - j2d[o, ..., None, :, :], axis=-1)  # (C, T, 17, 17)
            d = np.where(shows[..., None, :], d, np.inf).min(-1) / size[s][..., None]
            near_other[s] = np.minimum(near_other[s], d)
    snapped = det & (near_other < 0.10) & (err > 0.15)
    for code, name in CLASSES.items():
        sel = (vis == code) & fin
        ok = sel & det
        e = err[ok]
        c = kp[..., 2][ok]
        rho = float(np.corrcoef(np.argsort(np.argsort(-c)), np.argsort(np.argsort(e)))[0, 1]) if e.size > 10 else float("nan")
        out["classes"][name] = {
            "n": int(sel.sum()), "detection_rate": float(ok.sum() / max(sel.sum(), 1)),
            "err_median": float(np.median(e)) if e.size else float("nan"),
            "err_p90": float(np.percentile(e, 90)) if e.size else float("nan"),
            "err_p99": float(np.percentile(e, 99)) if e.size else float("nan"),
            "conf_q": [float(v) for v in np.percentile(c, CONF_PCT)] if c.size else [float("nan")] * len(CONF_PCT),
            "conf_error_rank_corr": rho,
        }
    # temporal autocorrelation of the visible joints' errors (per series, mean removed;
    # gross errors over 0.1 body sizes left out)
    ev0 = np.where((((vis == VISIBLE) & det & fin))[..., None], (kp[..., :2] - j2d) / size[..., None, None], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # series without a visible detection
        ev = ev0 - np.nanmean(ev0, axis=2, keepdims=True)
    out["autocorr"] = {}
    for lag in LAGS:
        a, b = ev[:, :, :-lag], ev[:, :, lag:]
        m = np.isfinite(a) & np.isfinite(b) & (np.abs(a) < INLIER_GATE) & (np.abs(b) < INLIER_GATE)
        den = np.sqrt(np.sum(a[m] ** 2) * np.sum(b[m] ** 2))
        out["autocorr"][lag] = float(np.sum(a[m] * b[m]) / den) if den > 0 else float("nan")
    # the per-series bias: each (person, view, keypoint)'s mean visible inlier error over the
    # sequence (>= BIAS_MIN_FRAMES frames), its median norm
    inlier = (np.abs(ev0) < INLIER_GATE).all(-1, keepdims=True)
    ev_in = np.where(inlier, ev0, np.nan)
    n_in = np.isfinite(ev_in[..., 0]).sum(2)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        series_mean = np.linalg.norm(np.nanmean(ev_in, axis=2), axis=-1)
    sm = series_mean[n_in >= BIAS_MIN_FRAMES]
    out["bias_median"] = float(np.median(sm)) if sm.size else float("nan")
    # how unequal the bias is over person-views: per (person, view), the median over its
    # keypoints of those series means; the 90th percentile over person-views over their median
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a person-view without enough frames
        pv = np.nanmedian(np.where(n_in >= BIAS_MIN_FRAMES, series_mean, np.nan), axis=-1).ravel()
    pv = pv[np.isfinite(pv)]
    out["bias_spread_ratio"] = float(np.percentile(pv, 90) / np.median(pv)) if pv.size >= 5 else float("nan")
    # coherence: correlation of the (series-mean-removed) errors of neighbouring joints in one
    # detection, per coordinate, averaged over the skeleton's bones
    evc = np.where(inlier, ev, np.nan)
    corr = []
    for j, par in enumerate(H36M_PARENTS):
        if par < 0:
            continue
        a, b = evc[..., j, :].reshape(-1, 2), evc[..., par, :].reshape(-1, 2)
        m = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
        if m.sum() > 20:
            corr.append(np.mean([np.corrcoef(a[m, i], b[m, i])[0, 1] for i in range(2)]))
    out["joint_corr"] = float(np.mean(corr)) if corr else float("nan")
    other = (vis == OTHER_OCCLUDED) & fin & det
    out["snap_rate"] = float(snapped[other].mean()) if other.any() else 0.0
    if snapped.any():
        out["snap_conf_q"] = [float(v) for v in np.percentile(kp[..., 2][snapped], CONF_PCT)]
        out["snap_err"] = float(np.median(near_other[snapped]))
    # swaps, per person-frame
    enough = det.sum(-1) >= 10
    e0 = np.where(det, err, np.nan)
    with np.errstate(invalid="ignore"):
        direct = np.nanmean(e0, -1)
        flipped_kp = kp[..., H36M_FLIP, :]
        ef = np.linalg.norm(flipped_kp[..., :2] - j2d, axis=-1) / size[..., None]
        flip = np.nanmean(np.where(det[..., H36M_FLIP], ef, np.nan), -1)
    out["lr_swap_rate"] = float(((flip <= 0.5 * direct) & enough).sum() / max(enough.sum(), 1))
    limb = np.zeros(enough.shape, bool)
    for perm in LIMB_SWAP_GROUPS.values():
        js = np.flatnonzero(perm != np.arange(17))
        ep = np.linalg.norm(kp[..., perm, :2][..., js, :] - j2d[..., js, :], axis=-1) / size[..., None]
        with np.errstate(invalid="ignore"):
            a = np.nanmean(np.where(det[..., js], err[..., js], np.nan), -1)
            b = np.nanmean(np.where(det[..., perm][..., js], ep, np.nan), -1)
        limb |= (b <= 0.5 * a) & (a > 0.1)
    out["limb_swap_rate"] = float((limb & enough & ~(flip <= 0.5 * direct)).sum() / max(enough.sum(), 1))
    # whole-person misses against the occluded share
    in_frame = (vis != OUT_OF_FRAME) & fin
    n_in = in_frame.sum(-1)
    pf = n_in >= 4
    share = ((vis == OTHER_OCCLUDED) & in_frame).sum(-1) / np.maximum(n_in, 1)
    missed = ~det.any(-1)
    # the occluded share seen by an average visible / other-occluded joint and person-frame
    for code, name in ((VISIBLE, "visible"), (OTHER_OCCLUDED, "other")):
        sel = (vis == code) & fin
        out["classes"][name]["mean_share"] = float(np.broadcast_to(share[..., None], sel.shape)[sel].mean()) if sel.any() else 0.0
    out["person_mean_share"] = float(share[pf].mean()) if pf.any() else 0.0
    x, y = share[pf], missed[pf].astype(float)
    A = np.stack([np.ones_like(x), x], 1)
    a, b = np.linalg.lstsq(A, y, rcond=None)[0] if len(x) > 2 else (0.0, 0.0)
    out["person_miss_rate"] = float(y.mean()) if len(y) else 0.0
    out["person_miss_fit"] = [float(a), float(b)]
    out["person_miss_by_share"] = {f"{lo:.1f}-{hi:.1f}": float(y[(x >= lo) & (x < hi)].mean()) if ((x >= lo) & (x < hi)).any() else None
                                   for lo, hi in ((0, 0.1), (0.1, 0.3), (0.3, 0.6), (0.6, 1.01))}
    return out


def shared_stats(pairs) -> dict:
    """How much of a detector's error the views share, per keypoint: for visible, detected
    inlier joints (error < INLIER_GATE body sizes) seen so by >= 3 views, the error
    triangulated (:func:`geometry.keypoints.shared_errors`). ``pairs``: (kp, CalSeq) per
    sequence, pooled. Returns per keypoint (17 lists, mm): ``shared`` median |s|,
    ``per_view`` median error of one view, ``residual`` median per-view residual, and the
    same three over all keypoints (``*_all``)."""
    sh, ev, rv = [[] for _ in range(17)], [[] for _ in range(17)], [[] for _ in range(17)]
    for kp, cs in pairs:
        cam = cs.d.cameras
        rel = np.linalg.norm(kp[..., :2] - cs.j2, axis=-1) / body_size_px(cs.j2)[..., None]
        use = (cs.vis == VISIBLE) & (np.nan_to_num(kp[..., 2]) > 0) & (rel < INLIER_GATE)
        s, e, r = shared_errors(kp, cs.points3d, cam["K"], cam["R"], cam["t"], use)
        n = np.linalg.norm(s, axis=-1)
        for j in range(17):
            sh[j].append(n[..., j][np.isfinite(n[..., j])])
            ev[j].append(e[..., j][np.isfinite(e[..., j])])
            rv[j].append(r[..., j][np.isfinite(r[..., j])])
    out = {}
    for name, v in (("shared", sh), ("per_view", ev), ("residual", rv)):
        per = [np.concatenate(x) for x in v]
        out[name] = [float(1000 * np.median(x)) if x.size else float("nan") for x in per]
        out[name + "_all"] = float(1000 * np.median(np.concatenate(per)))
    return out


def pool(stats: list[dict], weights: list[int]) -> dict:
    """Weighted mean of per-sequence statistics (weights: person-frames)."""
    w = np.asarray(weights, float)

    def avg(vals):
        v = np.asarray(vals, float)
        ok = np.isfinite(v) if v.ndim == 1 else np.isfinite(v).all(-1)
        ww = w[ok] if v.ndim == 1 else w[ok]
        return (v[ok] * (ww if v.ndim == 1 else ww[:, None])).sum(0) / max(ww.sum(), 1e-9)

    out = {"classes": {}}
    for name in CLASSES.values():
        cs = [s["classes"][name] for s in stats]
        cw = np.array([c["n"] for c in cs], float)
        out["classes"][name] = {k: (float(np.average([c[k] for c in cs], weights=np.maximum(cw, 1e-9)))
                                    if k not in ("conf_q",) else np.average(np.array([c[k] for c in cs]), axis=0, weights=np.maximum(cw, 1e-9)).tolist())
                                for k in cs[0] if k != "n"}
        out["classes"][name]["n"] = int(cw.sum())
    for k in ("snap_rate", "lr_swap_rate", "limb_swap_rate", "person_miss_rate", "person_mean_share", "bias_median",
              "bias_spread_ratio", "joint_corr"):
        out[k] = float(avg([s[k] for s in stats]))
    out["person_miss_fit"] = [float(v) for v in avg([s["person_miss_fit"] for s in stats])]
    out["autocorr"] = {lag: float(avg([s["autocorr"][lag] for s in stats])) for lag in LAGS}
    if any("snap_err" in s for s in stats):
        out["snap_err"] = float(np.median([s["snap_err"] for s in stats if "snap_err" in s]))
        out["snap_conf_q"] = np.median([s["snap_conf_q"] for s in stats if "snap_conf_q" in s], axis=0).tolist()
    return out


# --- fitting -------------------------------------------------------------------------------------
def _mixture_quantiles(sigma, p, k, qs=(0.5, 0.9, 0.99)):
    """Quantiles of |error| for a 2D Gaussian error (std sigma per coordinate) that is, with
    probability p, k times wider (a Rayleigh mixture)."""
    x = np.geomspace(1e-5, 30.0, 6000)
    F = (1 - p) * (1 - np.exp(-x ** 2 / (2 * sigma ** 2))) + p * (1 - np.exp(-x ** 2 / (2 * (k * sigma) ** 2)))
    return np.interp(qs, F, x)


def fit_errors(target: dict, scale: float | None = None) -> tuple[float, float, float]:
    """(sigma, p_outlier, outlier_scale) matching (median, p90, p99) of one class; with
    ``scale`` given, only sigma and p are searched (one scale shared by the classes)."""
    m, q90, q99 = target["err_median"], target["err_p90"], target["err_p99"]
    best = (np.inf, m / 1.177, 0.0, 1.0)
    for k in ([scale] if scale else np.geomspace(1.5, 40, 40)):
        for p in np.concatenate([[0.0], np.geomspace(0.002, 0.5, 60)]):
            # sigma from the median (bisection on the monotone median)
            lo, hi = 1e-4, 1.0
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if _mixture_quantiles(mid, p, k, (0.5,))[0] < m else (lo, mid)
            sig = 0.5 * (lo + hi)
            qq = _mixture_quantiles(sig, p, k)
            loss = np.log(qq[1] / q90) ** 2 + 0.25 * np.log(qq[2] / q99) ** 2  # the 99th: gross failures, weighed less
            if loss < best[0]:
                best = (loss, sig, p, k)
    return best[1], best[2], best[3]


def _miss_model(mp: dict):
    """(a, b, p_drop): person misses ``a + b x share`` and joint drops that reproduce the
    visible and other-occluded detection rates and the person-miss rate together:
    det_c = (1 - p_drop)(1 - a - b share_c), miss = a + b share_person (share_c: the mean
    occluded share an average joint of class c sees), solved over a grid of b."""
    cls = mp["classes"]
    dv, do = cls["visible"]["detection_rate"], cls["other"]["detection_rate"]
    sv, so, sp, pm = cls["visible"]["mean_share"], cls["other"]["mean_share"], mp["person_mean_share"], mp["person_miss_rate"]
    best = (np.inf, 0.0, 0.0, 0.0)
    for b in np.linspace(0, 4, 401):
        a = float(np.clip(pm - b * sp, 0, 1))
        d = float(np.clip(1 - dv / max(1 - a - b * sv, 1e-6), 0, 0.5))
        loss = (do - (1 - d) * (1 - a - b * so)) ** 2 + (dv - (1 - d) * (1 - a - b * sv)) ** 2 + (pm - a - b * sp) ** 2
        if loss < best[0]:
            best = (loss, a, float(b), d)
    return best[1:]


def fit_temporal(ac: dict) -> tuple[float, float, float]:
    """(fast sigma, slow share, slow sigma) in frames whose autocorrelation
    ``(1 - w) exp(-k^2 / 4 sf^2) + w exp(-k^2 / 4 ss^2)`` best matches ``ac`` {lag: rho}."""
    lags = np.array(list(ac), float)
    rho = np.array([ac[k] for k in ac])
    best = (np.inf, 2.0, 0.0, 10.0)
    for sf in np.linspace(0.3, 3.0, 28):
        for ss in np.linspace(3.0, 30.0, 28):
            for w in np.linspace(0.0, 1.0, 41):
                model = (1 - w) * np.exp(-lags ** 2 / (4 * sf ** 2)) + w * np.exp(-lags ** 2 / (4 * ss ** 2))
                loss = float(np.sum((model - rho) ** 2))
                if loss < best[0]:
                    best = (loss, float(sf), float(w), float(ss))
    return best[1:]


def fit_profile(mp: dict) -> DetectorNoise:
    """A first DetectorNoise from the pooled mediapipe statistics ``mp`` (closed forms and
    1-D searches; :func:`refine` then corrects it by simulation)."""
    cls = mp["classes"]
    fits = {n: fit_errors(cls[n]) for n in CLASSES.values()}
    conf = {n: tuple(float(v) for v in np.maximum.accumulate(cls[n]["conf_q"])) for n in CLASSES.values()}
    a, b, p_drop = _miss_model(mp)
    snap_conf = tuple(float(v) for v in np.maximum.accumulate(mp.get("snap_conf_q", conf["other"])))
    sf, w, ss = fit_temporal(mp["autocorr"])
    # the per-series bias: a first guess from its median norm (1.18 std for a 2D Gaussian),
    # refine corrects it against what the rest of the noise leaves in the series means
    return DetectorNoise(temporal_sigma_frames=sf, slow_share=w, slow_sigma_frames=ss,
        jitter_bias=float(mp["bias_median"]) / 1.177 * 0.7,
        joint_corr=float(np.clip(mp["joint_corr"], 0.0, JOINT_CORR_MAX)),
        jitter_visible=fits["visible"][0], jitter_self=fits["self"][0], jitter_other=fits["other"][0],
        jitter_snap=float(mp.get("snap_err", 0.05)) / 1.177,
        p_snap_other=float(np.clip(mp["snap_rate"], 0, 1)),
        p_swap_lr=float(np.clip(mp["lr_swap_rate"], 0, 1)), p_swap_limb=float(np.clip(mp["limb_swap_rate"], 0, 1)),
        p_drop=p_drop, conf_visible=conf["visible"], conf_self=conf["self"], conf_other=conf["other"], conf_snap=snap_conf,
        conf_error_corr=float(np.clip(np.nanmean([cls[n]["conf_error_rank_corr"] for n in CLASSES.values()]), 0, 1)),
        p_outlier=tuple(float(fits[n][1]) for n in CLASSES.values()),
        outlier_scale=tuple(float(fits[n][2]) for n in CLASSES.values()),
        miss_person=(a, b),
    )


def simulate_stats(noise: DetectorNoise, seqs: list[CalSeq], weights, seeds: int) -> dict:
    """Pooled statistics of the simulated detector on the calibration set's ground truth,
    with the shared-error statistics (:func:`shared_stats`) under ``"shared"``."""
    st, ww, pairs = [], [], []
    for i, cs in enumerate(seqs):
        for k in range(seeds):
            kp = cs.simulate(noise, [i, k, 7])
            st.append(measure(kp, cs.j2, cs.vis))
            ww.append(weights[i])
            pairs.append((kp, cs))
    return {**pool(st, ww), "shared": shared_stats(pairs)}


def fit_shared(prof: DetectorNoise, mp: dict, target: dict, seqs: list[CalSeq], weights) -> DetectorNoise:
    """The std of the error all views share, per keypoint (``shared_3d_m``), so that the
    simulated detector's triangulated error (:func:`shared_stats`) matches BlazePose's:
    per round, simulate and move each keypoint's variance by the difference of the squared
    medians (the shared part adds ``(MEDIAN_NORM_3D x std)^2`` to the squared median of
    what independent errors alone leave), then :func:`refine` the per-view jitters to
    ``mp``'s statistics (the shared part has made each view's error larger). ``target``:
    BlazePose's :func:`shared_stats`."""
    from dataclasses import replace
    tgt = np.asarray(target["shared"], float)
    var = np.asarray(np.broadcast_to(np.asarray(prof.shared_3d_m, float), (17,)), float) ** 2
    for r in range(SHARED_ROUNDS):
        got = np.asarray(simulate_stats(prof, seqs, weights, 1)["shared"]["shared"], float)
        step = np.where(np.isfinite(tgt) & np.isfinite(got), (tgt ** 2 - got ** 2) / (1000 * MEDIAN_NORM_3D) ** 2, 0.0)
        var = np.maximum(var + step, 0.0)
        prof = replace(prof, shared_3d_m=tuple(float(v) for v in np.round(np.sqrt(var), 4)))
        print(f"shared round {r + 1}/{SHARED_ROUNDS}: triangulated error median {np.median(got):.1f} mm "
              f"(target {np.median(tgt):.1f}), worst keypoint off by {np.max(np.abs(got - tgt)):.1f} mm", flush=True)
        prof = refine(prof, mp, seqs, weights, rounds=REFINE_AFTER_SHARED)
    return prof


def refine(prof: DetectorNoise, mp: dict, seqs: list[CalSeq], weights, rounds: int = ROUNDS) -> DetectorNoise:
    """Correct the first fit by simulation: each round simulates the calibration set with the
    profile and scales each parameter by how far its statistic is from mediapipe's (the
    class jitters by the median errors, swap probabilities by their rates, the drop and
    the person-miss slope by the visible and other-occluded miss rates). The snap
    probability stays at the measured rate: the sim snaps to the occluder's nearest joint,
    mostly within 0.15 body sizes of the true one, so its measured snap rate (which needs
    more) cannot be matched by raising it. Needed
    because the sim's stages interact (jitter is smoothed across class changes, snaps need
    a joint of the other person, misses remove detections of every class)."""
    from dataclasses import replace

    def ratio(target, got, lo=0.5, hi=2.0):
        return float(np.clip(target / got, lo, hi)) if got > 1e-9 else hi

    cls_t = mp["classes"]
    for r in range(rounds):
        sim = simulate_stats(prof, seqs, weights, 1)
        cs = sim["classes"]
        miss_v = ratio(1 - cls_t["visible"]["detection_rate"], 1 - cs["visible"]["detection_rate"])
        miss_o = ratio(1 - cls_t["other"]["detection_rate"], 1 - cs["other"]["detection_rate"])
        prof = replace(
            prof,
            jitter_visible=min(JITTER_MAX, prof.jitter_visible * ratio(cls_t["visible"]["err_median"], cs["visible"]["err_median"])),
            jitter_self=min(JITTER_MAX, prof.jitter_self * ratio(cls_t["self"]["err_median"], cs["self"]["err_median"])),
            jitter_other=min(JITTER_MAX, prof.jitter_other * ratio(cls_t["other"]["err_median"], cs["other"]["err_median"])),
            jitter_bias=min(JITTER_MAX, prof.jitter_bias * ratio(mp["bias_median"], sim["bias_median"])),
            joint_corr=min(JOINT_CORR_MAX, prof.joint_corr * ratio(mp["joint_corr"], sim["joint_corr"])),
            p_swap_lr=min(1.0, prof.p_swap_lr * ratio(mp["lr_swap_rate"], sim["lr_swap_rate"])),
            p_swap_limb=min(1.0, prof.p_swap_limb * ratio(mp["limb_swap_rate"], sim["limb_swap_rate"])),
            p_drop=min(0.5, prof.p_drop * miss_v),
            miss_person=(prof.miss_person[0], min(4.0, prof.miss_person[1] * miss_o)),
        )
        print(f"refine round {r + 1}/{rounds}: median error visible {cs['visible']['err_median']:.3f} "
              f"(target {cls_t['visible']['err_median']:.3f}), per-series bias {sim['bias_median']:.4f} "
              f"(target {mp['bias_median']:.4f}), joint correlation {sim['joint_corr']:.2f} (target {mp['joint_corr']:.2f}), "
              f"other detection {cs['other']['detection_rate']:.3f} "
              f"(target {cls_t['other']['detection_rate']:.3f}), snaps {sim['snap_rate']:.3f} (target {mp['snap_rate']:.3f})",
              flush=True)
    return prof


def triangulation_mpjpe(kp, d) -> float:
    """Exact-camera DLT MPJPE (mm, root-relative, camera frames) of detections with their
    true identities: how much a detector's errors cost 3D, without tracking in the way."""
    from geometry import metrics as M
    from eval.baselines import triangulated_joints
    from geometry.camera import world_to_camera_root_relative
    out = []
    for s in range(kp.shape[0]):
        X = triangulated_joints(kp[s], d.cameras, 0.0, np.random.default_rng(0))[0]
        g = world_to_camera_root_relative(d.gt["joints3d_world"][s], d.cameras["R"], d.cameras["t"])
        ok = ((np.nan_to_num(kp[s, ..., 2]) > 0).sum(-1) >= 4) & np.isfinite(X).all(axis=(-1, -2))
        out.append(M.mpjpe(np.where(ok[..., None, None], X, g), g, ok))
    return float(np.nanmean(out))


def fit_gross_share(prof: DetectorNoise, target_mm: float, seqs: list[CalSeq]) -> tuple[DetectorNoise, float]:
    """Scale the gross-error probabilities of the visible and self-occluded joints so that
    the simulated detections cost 3D what
    BlazePose's do: exact-camera triangulation with the true identities (mediapipe:
    ``target_mm``) on the calibration set, bisection on log(scale) in [0.01, 1]. The
    quantile fit alone makes gross errors too common: BlazePose's worst joints come in few
    person-frames and with lower confidence, so they cost triangulation far less (on this
    set: 207 mm simulated vs 73 mm real at scale 1).

    Tried and rejected on the validation criterion (2026-12-18; per-sequence agreement of
    FLEX and FLEX + fit with BlazePose on this set, median |sim / mediapipe - 1|, shipped
    profile 0.12 / 0.26): matching the *median* sequence instead of the mean (the mean is
    dominated by BlazePose's worst sequence, crossing_s21001 272 mm, the others 60-99 mm):
    scale 0.27, 0.18 / 0.37, fewer gross errors made the sim kinder still; refitting the
    temporal model inside :func:`refine` to the measured autocorrelation: unstable (ran to
    the grid's edges, other-occluded detection rate 26.6% off), 0.14 / 0.26."""
    from dataclasses import replace

    def cost(k):
        po = prof.p_outlier  # visible and self-occluded only: the hidden joints' errors are the class itself
        p = replace(prof, p_outlier=(min(1.0, k * po[0]), min(1.0, k * po[1]), po[2]))
        return p, float(np.mean([triangulation_mpjpe(cs.simulate(p, 1), cs.d) for cs in seqs]))
    lo, hi = np.log(0.01), 0.0
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cost(float(np.exp(mid)))[1] < target_mm else (lo, mid)
    k = float(np.exp(0.5 * (lo + hi)))
    p, mm = cost(k)
    print(f"gross-error scale {k:.3f}: simulated triangulation {mm:.1f} mm vs mediapipe {target_mm:.1f} mm", flush=True)
    return p, k


def fit_offsets(seqs, dets) -> tuple[np.ndarray, np.ndarray]:
    """BlazePose's keypoint offsets (17, 3) metres in bone frames (geometry.keypoints), from
    its detections of visible joints (true identities) on every calibration sequence, and
    the median residual per keypoint before / after (17, 2) metres."""
    from geometry.keypoints import keypoint_frames, offset_observations, robust_offsets
    from geometry.kinematics import forward_kinematics_global
    per_seq = []
    for d, kp in zip(seqs, dets):
        g, cam = d.gt, d.cameras
        if np.any(cam.get("dist", 0)):
            raise SystemExit(f"error: {d.path.name} has lens distortion; the calibration set is rendered without")
        _, g_rot = forward_kinematics_global(g["rotations"], g["bone_lengths"][:, None], g["root_pos"])
        use = (g["visibility"] == VISIBLE) & (np.nan_to_num(kp[..., 2]) > 0)
        per_seq.append(offset_observations(kp, g["joints3d_world"], keypoint_frames(g_rot), cam["K"], cam["R"], cam["t"], use))
    pooled = [(np.concatenate([o[j][0] for o in per_seq]), np.concatenate([o[j][1] for o in per_seq])) for j in range(17)]
    offsets, resid, _ = robust_offsets(pooled)
    return offsets, resid


def keypoint_table(offsets, resid) -> str:
    """Markdown: each keypoint's offset (mm, bone frame) and the median residual it removes."""
    lines = ["| keypoint | offset x / y / z (mm, bone frame) | |offset| mm | median residual before -> after (mm) |",
             "|---|---|---|---|"]
    for j, n in enumerate(H36M_JOINTS):
        o = 1000 * offsets[j]
        lines.append(f"| {n} | {o[0]:.0f} / {o[1]:.0f} / {o[2]:.0f} | {np.linalg.norm(o):.0f} | "
                     f"{1000 * resid[j, 0]:.0f} -> {1000 * resid[j, 1]:.0f} |")
    return "\n".join(lines)


def plot_offsets(offsets, path: Path):
    """Front and side view of the rest pose: the rig's joints and BlazePose's keypoints
    (offsets drawn 3x longer, so a 2 cm offset shows)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from geometry.kinematics import forward_kinematics
    from geometry.rotations import quat_identity
    from geometry.skeleton import H36M_PARENTS, MEAN_BONES_1P75, RIG_TO_H36M
    joints = forward_kinematics(quat_identity((20,)), MEAN_BONES_1P75)[RIG_TO_H36M]  # rest: bone frames = body frame
    marks = joints + 3.0 * offsets
    fig, axes = plt.subplots(1, 2, figsize=(8, 6))
    for ax, (i, name) in zip(axes, ((0, "front (x: the body's right)"), (1, "side (y: forward)"))):
        for j, p in enumerate(H36M_PARENTS):
            if p >= 0:
                ax.plot(joints[[p, j], i], joints[[p, j], 2], color="0.6", lw=2)
        ax.scatter(joints[:, i], joints[:, 2], s=18, color="k", label="rig joint", zorder=3)
        for j in range(len(joints)):
            ax.annotate("", xy=(marks[j, i], marks[j, 2]), xytext=(joints[j, i], joints[j, 2]),
                        arrowprops=dict(arrowstyle="->", color="tab:red", lw=1.2))
        ax.scatter(marks[:, i], marks[:, 2], s=18, color="tab:red", marker="x", label="BlazePose keypoint (offset x 3)",
                   zorder=4)
        ax.set_xlim(-0.4, 0.4)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_title(name)
        ax.set_xlabel("m")
    axes[1].legend(loc="lower right", fontsize=8)
    fig.suptitle("Where BlazePose puts its keypoints (calibration renders, visible joints)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- driver -----------------------------------------------------------------------------------------
def render(data: Path):
    cmd = [sys.executable, "-m", "synth.dataset", str(SPEC), "--out", str(data), "--workers", "1"]
    print("rendering the calibration set:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)


def table(rows: dict) -> str:
    """Markdown: one row per statistic, one column per detector."""
    names = list(rows)
    keys = []
    for cname in CLASSES.values():
        for k in ("detection_rate", "err_median", "err_p90", "err_p99"):
            keys.append((f"{cname}: {k}", lambda s, c=cname, k=k: s["classes"][c][k]))
        keys.append((f"{cname}: confidence median", lambda s, c=cname: s["classes"][c]["conf_q"][5]))
        keys.append((f"{cname}: confidence 10th pct", lambda s, c=cname: s["classes"][c]["conf_q"][1]))
    for k in ("snap_rate", "lr_swap_rate", "limb_swap_rate", "person_miss_rate"):
        keys.append((k, lambda s, k=k: s[k]))
    keys.append(("visible: per-series bias, median |mean error|", lambda s: s["bias_median"]))
    keys.append(("visible: per-series bias, person-view p90 / median", lambda s: s["bias_spread_ratio"]))
    keys.append(("visible: error correlation of neighbouring joints", lambda s: s["joint_corr"]))
    for lag in LAGS:
        keys.append((f"visible error autocorrelation, lag {lag}", lambda s, lag=lag: s["autocorr"][lag]))
    lines = ["| statistic | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    for label, get in keys:
        lines.append(f"| {label} | " + " | ".join(f"{get(rows[n]):.3f}" for n in names) + " |")
    return "\n".join(lines)


def shared_table(rows: dict) -> str:
    """Markdown: per keypoint, the error all views share (triangulated, :func:`shared_stats`)
    and one view's error, mm, per detector."""
    names = list(rows)
    lines = ["| keypoint | " + " | ".join(f"{n}: shared / one view (mm)" for n in names) + " |",
             "|" + "---|" * (len(names) + 1)]
    for j, jn in enumerate(list(H36M_JOINTS) + ["all"]):
        cells = []
        for n in names:
            sh = rows[n]["shared"]
            a, b = (sh["shared_all"], sh["per_view_all"]) if jn == "all" else (sh["shared"][j], sh["per_view"][j])
            cells.append(f"{a:.0f} / {b:.0f}")
        lines.append(f"| {jn} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", default=str(ROOT / "datasets" / "detector_calibration"), help="calibration set folder")
    p.add_argument("--no-render", action="store_true", help="use the sequences already in --data")
    p.add_argument("--write", action="store_true", help=f"store the fitted profile in {PROFILES_FILE.name}")
    p.add_argument("--json", default=None, help="write every statistic here")
    p.add_argument("--plot", default=None, help="draw the keypoint offsets on the rest pose into this PNG")
    a = p.parse_args()
    data = Path(a.data)
    if not a.no_render:
        render(data)
    from eval.mediapipe_detector import detect_sequence
    from synth.io import read_sequence
    seqs = sorted(q for q in data.iterdir() if (q / "meta.json").is_file()) if data.is_dir() else []
    if not seqs:
        sys.exit(f"error: no sequences in {data}; run without --no-render")
    from tqdm import tqdm
    t0 = time.perf_counter()
    loaded, dets = [], []
    for q in tqdm(seqs, desc="mediapipe on the calibration set", unit="sequence"):
        d = read_sequence(q)
        S, C, T = d.gt["visibility"].shape[:3]
        loaded.append(d)
        dets.append(detect_sequence(q, S, C, T, boxes="tracks")[0])
    offsets, offset_resid = fit_offsets(loaded, dets)
    print(keypoint_table(offsets, offset_resid), flush=True)
    if a.plot:
        plot_offsets(offsets, Path(a.plot))
        print(f"wrote {a.plot}", flush=True)
    mp_stats, cal, w, tri_mp = [], [], [], []
    for d, kp in zip(loaded, dets):
        vis = d.gt["visibility"]
        S, C, T = vis.shape[:3]
        # BlazePose's errors measured from where it aims (its keypoints), not from the joints
        cs = CalSeq(d, detector_keypoints_2d(d.gt, d.cameras, offsets), detector_keypoints_3d(d.gt, offsets), offsets)
        mp_stats.append(measure(kp, cs.j2, vis))
        cal.append(cs)
        tri_mp.append(triangulation_mpjpe(kp, d))
        w.append(S * C * T)
    mp = {**pool(mp_stats, w), "shared": shared_stats(list(zip(dets, cal)))}
    print(shared_table({"mediapipe": mp}), flush=True)
    prof = refine(fit_profile(mp), mp, cal, w)
    prof = fit_shared(prof, mp, mp["shared"], cal, w)
    prof, gross_scale = fit_gross_share(prof, float(np.mean(tri_mp)), cal)
    rows = {"mediapipe": mp}
    for name, noise in (("calibrated sim", prof), ("ideal sim", DetectorNoise())):
        rows[name] = simulate_stats(noise, cal, w, SIM_SEEDS)
    print(f"\n{len(seqs)} sequences ({', '.join(q.name for q in seqs)}), {time.perf_counter() - t0:.0f} s\n")
    print(table(rows))
    print("\n" + shared_table(rows))
    worst = []
    for cname in CLASSES.values():
        for k in ("detection_rate", "err_median"):
            m, s = rows["mediapipe"]["classes"][cname][k], rows["calibrated sim"]["classes"][cname][k]
            worst.append((abs(s - m) / max(abs(m), 1e-9), f"{cname} {k}"))
    rel, what = max(worst)
    print(f"\nlargest relative difference calibrated sim vs mediapipe (median error, detection rate per class): "
          f"{100 * rel:.1f}% ({what}); goal <= 25%")
    params = {f.name: getattr(prof, f.name) for f in prof.__dataclass_fields__.values()}
    print("\nfitted profile:", json.dumps(params))
    if a.json:
        Path(a.json).write_text(json.dumps({"stats": rows, "profile": params, "keypoint_offsets_m": offsets.tolist(),
                                            "keypoint_offset_residual_median_m": offset_resid.tolist(),
                                            "sequences": [q.name for q in seqs]}, indent=1))
    if a.write:
        cur = json.loads(PROFILES_FILE.read_text()) if PROFILES_FILE.is_file() else {}
        cur["calibrated"] = {"params": params, "keypoint_offsets_m": np.round(offsets, 4).tolist(), "source": {
            "command": "python benchmarks/calibrate_detector.py --write", "spec": SPEC.name,
            "sequences": [q.name for q in seqs], "detector": "mediapipe BlazePose full, tracked boxes",
            "largest_relative_difference": {"value": rel, "what": what}, "gross_scale": gross_scale,
            "triangulation_true_ids_mm": {"mediapipe": float(np.mean(tri_mp))},
            "keypoint_offset_residual_median_m": np.round(offset_resid, 4).tolist()}}
        PROFILES_FILE.write_text(json.dumps(cur, indent=1) + "\n")
        print(f"wrote profile 'calibrated' to {PROFILES_FILE}")


if __name__ == "__main__":
    main()
