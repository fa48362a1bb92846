"""Tests of synth.detector_sim: the simulated 2D pose detector (corruption model).

Inputs come from a real boxing sequence (2 subjects, 4 cameras, 120 frames; it has
visible, self-occluded and other-occluded joints) and from constructed cases where the
expected behaviour can be computed exactly.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from geometry.skeleton import H36M_FLIP, H36M_JOINTS
from geometry.detections import body_size_px
from synth.detector_sim import (LIMB_SWAP_GROUPS, DetectorNoise, oracle_detections,
                                simulate_detections)
from synth.motion.library import make_scene
from synth.sequence import build_sequence

W, H = 640, 480
CLEAN = replace(DetectorNoise(), p_snap_other=0.0, p_swap_lr=0.0, p_swap_limb=0.0, p_drop=0.0)


@pytest.fixture(scope="module")
def seq():
    return build_sequence(make_scene("boxing", 0, 120, 25.0), 4)


def _static(pose, S, C, T, offsets=None):
    """(S, C, T, 17, 2): one (17, 2) pose held still, subject s shifted by offsets[s]."""
    off = np.zeros((S, 2)) if offsets is None else np.asarray(offsets, float)
    j = np.broadcast_to(pose, (S, C, T, 17, 2)) + off[:, None, None, None, :]
    return np.ascontiguousarray(j)


def test_zero_noise_is_exact(seq):
    """scaled(0): every joint with code 0/1/2 comes back bit-exact with confidence 1; code 3
    (and a NaN joint, i.e. behind the camera) gives confidence 0 and NaN. Same as the oracle."""
    j, v = seq.joints2d.copy(), seq.visibility.copy()
    v[0, 1, 10:20, :5] = 3
    v[1, 2, 50, :] = 3
    j[1, 2, 50, :] = np.nan
    assert np.bincount(v.ravel(), minlength=4).min() > 0  # all four codes present
    noise = DetectorNoise().scaled(0)
    assert noise.jitter_visible == 0 and noise.p_drop == 0 and noise.conf_other == (1.0, 1.0)
    kp = simulate_detections(j, v, np.random.default_rng(3), noise, image_size=(W, H))
    assert kp.shape == v.shape + (3,)
    ok = v != 3
    np.testing.assert_array_equal(kp[..., :2][ok], j[ok])
    assert np.all(kp[..., 2][ok] == 1.0)
    assert np.all(kp[..., 2][~ok] == 0.0) and np.isnan(kp[..., :2][~ok]).all()
    np.testing.assert_array_equal(kp, oracle_detections(j, v))


def test_error_scale_and_occlusion(seq):
    """Default noise on the real sequence. Jitter is a per-coordinate std of 0.012 body sizes,
    so the median 2D error of visible joints is 1.18 * 0.012 = 0.014 body sizes (accept a
    factor 1.5). Self-occluded (std 0.035) and other-occluded joints (0.06, plus snaps) must
    err > 2x more; mean confidence: visible ~0.875 (U(0.75, 1)), occluded ~0.55 or less."""
    j, v = seq.joints2d, seq.visibility
    n = DetectorNoise()
    kp = simulate_detections(j, v, np.random.default_rng(0), n)
    size = body_size_px(j)[..., None]
    err = np.linalg.norm(kp[..., :2] - j, axis=-1) / size
    det = np.isfinite(kp[..., 0])
    med = {c: np.median(err[(v == c) & det]) for c in (0, 1, 2)}
    conf = {c: kp[..., 2][(v == c) & det].mean() for c in (0, 1, 2)}
    ratio = med[0] / n.jitter_visible
    assert 1 / 1.5 < ratio < 1.5, med
    assert med[1] > 2 * med[0] and med[2] > 2 * med[0], med
    assert 0.82 < conf[0] < 0.93, conf
    assert conf[1] < conf[0] - 0.2 and conf[2] < conf[0] - 0.2, conf
    # misses: ~p_drop (3 %) of the joints, all with confidence 0
    assert 0.02 < np.mean(~det) < 0.04
    assert np.all(kp[..., 2][~det] == 0) and np.all((kp[..., 2] >= 0) & (kp[..., 2] <= 1))


def test_errors_are_temporally_correlated(seq):
    """A still pose, all visible, jitter only. Gaussian-smoothed noise with sigma = 2 frames
    has lag-1 autocorrelation exp(-1 / (4 sigma^2)) = 0.94 (must be > 0.5), and keeps the
    configured per-coordinate std (0.012 body sizes, within 10 %). White noise
    (sigma = 0) has lag-1 autocorrelation ~0."""
    j = _static(seq.joints2d[0, 0, 0], 2, 4, 300)
    v = np.zeros(j.shape[:-1], np.uint8)
    size = body_size_px(j)[..., None, None]
    for sigma, expect in ((2.0, np.exp(-1 / 16)), (0.0, 0.0)):
        kp = simulate_detections(j, v, np.random.default_rng(1), replace(CLEAN, temporal_sigma_frames=sigma))
        e = (kp[..., :2] - j) / size
        r1 = np.sum(e[:, :, 1:] * e[:, :, :-1]) / np.sum(e[:, :, :-1] ** 2)
        assert abs(r1 - expect) < 0.05, (sigma, r1)
        assert abs(e.std() / CLEAN.jitter_visible - 1) < 0.1, e.std()
    assert np.exp(-1 / 16) > 0.5


def test_per_series_bias_is_constant_over_time_and_differs_per_view(seq):
    """``jitter_bias`` alone (0.02 body sizes, no jitter): each (subject, view, joint)'s error
    is one constant over all 300 frames (std over time 0), its std across series is 0.02
    (within 15% over 2 x 4 x 17 x 2 draws), and two views of the same joint are
    uncorrelated (|r| < 0.3); 0 leaves the random stream of earlier profiles unchanged."""
    j = _static(seq.joints2d[0, 0, 0], 2, 4, 300)
    v = np.zeros(j.shape[:-1], np.uint8)
    size = body_size_px(j)[..., None, None]
    quiet = replace(CLEAN, jitter_visible=0.0)
    kp = simulate_detections(j, v, np.random.default_rng(2), replace(quiet, jitter_bias=0.02))
    e = (kp[..., :2] - j) / size
    assert e.std(axis=2).max() < 1e-12
    assert abs(e[:, :, 0].std() / 0.02 - 1) < 0.15, e[:, :, 0].std()
    r = np.corrcoef(e[:, 0, 0].ravel(), e[:, 1, 0].ravel())[0, 1]
    assert abs(r) < 0.3, r
    a = simulate_detections(j, v, np.random.default_rng(5), CLEAN)
    b = simulate_detections(j, v, np.random.default_rng(5), replace(CLEAN, jitter_bias=0.0))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="jitter_bias"):
        DetectorNoise(jitter_bias=-0.01)


def test_bias_spread_varies_the_bias_per_person_view(seq):
    """``bias_spread`` 1.0 on ``jitter_bias`` 0.02 (no jitter): every (subject, view) gets
    one factor, so the log of a person-view's median bias over its 17 joints spreads with
    std ~1.0 over 2 x 60 person-views (measured 1.07; without the spread 0.18, the sampling
    of 17 joints alone: the bounds 0.8-1.25 and < 0.35 tell them apart), all joints of a
    person-view share the factor (the spread of their biases relative to the person-view's
    median is the spread-free sim's, to rounding), the errors stay constant in time, and 0
    keeps the random stream."""
    j = _static(seq.joints2d[0, 0, 0], 2, 60, 2)
    v = np.zeros(j.shape[:-1], np.uint8)
    size = body_size_px(j)[..., None, None]
    quiet = replace(CLEAN, jitter_visible=0.0, jitter_bias=0.02)
    spreads = {}
    for sp in (1.0, 0.0):
        kp = simulate_detections(j, v, np.random.default_rng(7), replace(quiet, bias_spread=sp))
        e = (kp[..., :2] - j) / size                      # (2, 60, 2, 17, 2)
        assert e.std(axis=2).max() < 1e-12
        pv = np.median(np.linalg.norm(e[:, :, 0], axis=-1), axis=-1)   # (2, 60)
        spreads[sp] = (np.log(pv).std(), (np.linalg.norm(e[:, :, 0], axis=-1).std(-1) / pv).mean())
    assert 0.8 < spreads[1.0][0] < 1.25 and spreads[0.0][0] < 0.35, spreads
    assert abs(spreads[1.0][1] - spreads[0.0][1]) < 1e-9, spreads
    a = simulate_detections(j, v, np.random.default_rng(5), quiet)
    b = simulate_detections(j, v, np.random.default_rng(5), replace(quiet, bias_spread=0.0))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="bias_spread"):
        DetectorNoise(bias_spread=-1.0)


def test_joint_errors_are_coherent_along_the_skeleton(seq):
    """``joint_corr`` 0.5: the jitter of a joint and its parent correlates 0.5, of joints two
    bones apart 0.25 (rho ** hops; within 0.06 over 2 x 4 x 300 frames), and each joint keeps
    its std (0.012 body sizes, within 10%); 0 gives independent joints (|r| < 0.06)."""
    from geometry.skeleton import H36M_PARENTS
    j = _static(seq.joints2d[0, 0, 0], 2, 4, 300)
    v = np.zeros(j.shape[:-1], np.uint8)
    size = body_size_px(j)[..., None, None]
    wrist, elbow, shoulder = (H36M_JOINTS.index(n) for n in ("l_wrist", "l_elbow", "l_shoulder"))
    assert H36M_PARENTS[wrist] == elbow and H36M_PARENTS[elbow] == shoulder
    for rho in (0.5, 0.0):
        kp = simulate_detections(j, v, np.random.default_rng(4), replace(CLEAN, temporal_sigma_frames=0.0, joint_corr=rho))
        e = ((kp[..., :2] - j) / size).reshape(-1, 17, 2)
        r1 = np.mean([np.corrcoef(e[:, wrist, i], e[:, elbow, i])[0, 1] for i in range(2)])
        r2 = np.mean([np.corrcoef(e[:, wrist, i], e[:, shoulder, i])[0, 1] for i in range(2)])
        assert abs(r1 - rho) < 0.06 and abs(r2 - rho ** 2) < 0.06, (rho, r1, r2)
        assert abs(e.std(axis=0).mean() / CLEAN.jitter_visible - 1) < 0.1
    with pytest.raises(ValueError, match="joint_corr"):
        DetectorNoise(joint_corr=1.0)


def test_snapping_rate(seq):
    """Two people, subject 1 a copy of subject 0 shifted 1.5 body sizes to the right (so the
    nearest joint of the other person is well separated from the true joint). Subject 0's
    joints are other-occluded in runs of 15 frames (~10 runs per joint and view: ~530 runs).
    Each run snaps with p = 0.25 (binomial std 0.019 over ~530 runs; accept +-0.07), the whole
    run at once, onto the nearest joint of subject 1, with confidence in conf_snap."""
    pose = seq.joints2d[0, 0, 0]
    size0 = body_size_px(pose[None, None, None])[0, 0, 0]
    S, C, T = 2, 3, 300
    j = _static(pose, S, C, T, offsets=[[0, 0], [1.5 * size0, 0]])
    t = np.arange(T)
    occ = ((t[None, :] + 7 * np.arange(17)[:, None]) // 15) % 2 == 0  # (17, T)
    v = np.zeros((S, C, T, 17), np.uint8)
    v[0] = np.where(occ.T, 2, 0)[None]
    n = replace(DetectorNoise(), p_swap_lr=0.0, p_swap_limb=0.0, p_drop=0.0)
    kp = simulate_detections(j, v, np.random.default_rng(5), n)
    target = j[1, 0, 0][np.argmin(np.linalg.norm(pose[:, None] - j[1, 0, 0][None], axis=-1), axis=1)]
    d_true = np.linalg.norm(kp[0, ..., :2] - pose, axis=-1)  # (C, T, 17)
    d_tgt = np.linalg.norm(kp[0, ..., :2] - target, axis=-1)
    snapped = d_tgt < d_true
    assert not snapped[v[0] == 0].any()  # only other-occluded frames snap
    assert np.all(d_tgt[snapped] < 0.1 * size0)  # close to the occluder's joint (jitter 0.02)
    conf = kp[0, ..., 2]
    lo, hi = n.conf_snap
    assert np.all((conf[snapped] >= lo) & (conf[snapped] <= hi))
    runs, pure = [], 0
    for c in range(C):
        for jj in range(17):
            m = v[0, c, :, jj] == 2
            starts = np.flatnonzero(m & ~np.r_[False, m[:-1]])
            ends = np.flatnonzero(m & ~np.r_[m[1:], False]) + 1
            for a, b in zip(starts, ends):
                s = snapped[c, a:b, jj]
                pure += s.all() or not s.any()
                runs.append(s.mean() > 0.5)
    assert len(runs) > 480 and pure >= 0.99 * len(runs)
    assert abs(np.mean(runs) - 0.25) < 0.07, np.mean(runs)
    kp_off = simulate_detections(j, v, np.random.default_rng(5), replace(n, p_snap_other=0.0))
    assert not (np.linalg.norm(kp_off[0, ..., :2] - target, axis=-1) < np.linalg.norm(kp_off[0, ..., :2] - pose, axis=-1)).any()


def _swap_setup(seq, T=1000):
    pose = seq.joints2d[0, 0, 0]
    assert np.all(np.linalg.norm(pose - pose[H36M_FLIP], axis=-1)[H36M_FLIP != np.arange(17)] > 1)
    j = _static(pose, 2, 6, T)
    v = np.zeros(j.shape[:-1], np.uint8)
    left = np.array([n.startswith("l_") for n in H36M_JOINTS])
    v[..., left] = 1  # left side self-occluded: lower confidence, so a swap shows in conf too
    base = replace(DetectorNoise().scaled(0), conf_visible=(0.9, 1.0), conf_self=(0.3, 0.5))
    return j, v, left, base


def _runs(mask):
    """Lengths of the runs of True in a 1D mask that touch neither end."""
    m = np.r_[False, mask, False].astype(int)
    d = np.diff(m)
    s, e = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [b - a for a, b in zip(s, e) if a > 0 and b < len(mask)]


def test_left_right_swaps(seq):
    """Whole-body swaps only (p_swap_lr = 0.05, no jitter). Every frame is either exact or
    exactly mirrored with H36M_FLIP (coordinates and confidences together); 5 % of the
    12000 (subject, view, frame) detections are mirrored (std ~0.007; accept 0.03-0.07);
    runs last 3-15 frames (longer only where two runs merge)."""
    j, v, left, base = _swap_setup(seq)
    kp = simulate_detections(j, v, np.random.default_rng(7), replace(base, p_swap_lr=0.05))
    same = np.all(kp[..., :2] == j, axis=(-1, -2))
    flipped = np.all(kp[..., :2] == j[..., H36M_FLIP, :], axis=(-1, -2))
    assert np.all(same ^ flipped)
    assert 0.03 < flipped.mean() < 0.07, flipped.mean()
    conf = kp[..., 2]
    right = ~left & (H36M_FLIP != np.arange(17))
    assert np.all(conf[flipped][:, left] >= 0.9) and np.all(conf[flipped][:, right] <= 0.5)
    assert np.all(conf[same][:, left] <= 0.5) and np.all(conf[same][:, right] >= 0.9)
    lengths = [n for s in range(2) for c in range(6) for n in _runs(flipped[s, c])]
    assert len(lengths) > 20 and min(lengths) >= 3
    assert np.mean([3 <= n <= 15 for n in lengths]) > 0.85
    kp0 = simulate_detections(j, v, np.random.default_rng(7), base)
    assert np.all(kp0[..., :2] == j)


def test_limb_swaps(seq):
    """Limb swaps only (p_swap_limb = 0.08, no jitter): torso and head never move; a frame is
    either exact or one limb group of LIMB_SWAP_GROUPS swapped (two only where runs overlap);
    ~8 % of detections have a limb swap (accept 0.05-0.11)."""
    j, v, _, base = _swap_setup(seq)
    kp = simulate_detections(j, v, np.random.default_rng(8), replace(base, p_swap_limb=0.08))
    perms = list(LIMB_SWAP_GROUPS.values())
    eq = np.stack([np.all(kp[..., :2] == j[..., p, :], axis=(-1, -2)) for p in perms])
    same = np.all(kp[..., :2] == j, axis=(-1, -2))
    torso = np.array([H36M_JOINTS.index(n) for n in ("pelvis", "spine", "thorax", "neck", "head",
                                                     "l_hip", "r_hip", "l_shoulder", "r_shoulder")])
    np.testing.assert_array_equal(kp[..., torso, :2], j[..., torso, :])
    swapped = ~same
    assert np.mean(eq.any(0)[swapped]) > 0.9  # nearly all are a single group's swap
    assert 0.05 < swapped.mean() < 0.11, swapped.mean()


def test_out_of_frame_and_image_bounds(seq):
    """Code 3 and NaN input -> confidence 0 and NaN under default noise. With image_size,
    nothing detected lies outside [0, w) x [0, h): a body placed so that its rightmost joint
    sits 0.5 px inside the right edge loses that joint about half of the time (the jitter
    is symmetric; accept 0.3-0.7), and nothing without image_size."""
    j, v = seq.joints2d.copy(), seq.visibility.copy()
    v[:, 0, 30:60] = 3
    j[1, 1, 5, 3] = np.nan
    kp = simulate_detections(j, v, np.random.default_rng(2), image_size=(W, H))
    for m in (v == 3, ~np.isfinite(j).all(-1)):
        assert np.all(kp[..., 2][m] == 0) and np.isnan(kp[..., :2][m]).all()
    det = kp[..., 2] > 0
    x, y = kp[..., 0][det], kp[..., 1][det]
    assert np.all((x >= 0) & (x < W) & (y >= 0) & (y < H))
    assert np.isnan(kp[..., :2][~det]).all()

    pose = seq.joints2d[0, 0, 0].copy()
    k = np.argmax(pose[:, 0])
    pose[:, 0] += (W - 0.5) - pose[k, 0]
    js = _static(pose, 2, 4, 200)
    vs = np.zeros(js.shape[:-1], np.uint8)
    kp = simulate_detections(js, vs, np.random.default_rng(4), CLEAN, image_size=(W, H))
    lost = np.isnan(kp[..., k, 0]).mean()
    assert 0.3 < lost < 0.7, lost
    assert np.all(kp[..., k, 2][np.isnan(kp[..., k, 0])] == 0)
    assert not np.isnan(simulate_detections(js, vs, np.random.default_rng(4), CLEAN)).any()


def test_deterministic(seq):
    """Same seed -> identical output (NaNs in the same places); another seed differs."""
    j, v = seq.joints2d, seq.visibility
    a = simulate_detections(j, v, np.random.default_rng(11))
    b = simulate_detections(j, v, np.random.default_rng(11))
    np.testing.assert_array_equal(a, b)
    c = simulate_detections(j, v, np.random.default_rng(12))
    assert not np.array_equal(a, c, equal_nan=True)


def test_bad_inputs(seq):
    j, v = seq.joints2d, seq.visibility
    rng = np.random.default_rng(0)
    bad = [
        (j[0], v[0]),                      # missing the S axis
        (j[..., :1], v),                   # 1 coordinate
        (j[..., :16, :], v[..., :16]),     # 16 joints
        (j, v[:, :, :-1]),                 # T mismatch
        (j, v.astype(float)),              # float codes
        (j, np.full_like(v, 4)),           # code out of range
    ]
    for jj, vv in bad:
        with pytest.raises(ValueError):
            simulate_detections(jj, vv, rng)
        with pytest.raises(ValueError):
            oracle_detections(jj, vv)
    with pytest.raises(ValueError):
        simulate_detections(j, v, rng, image_size=(640,))
    with pytest.raises(ValueError):
        simulate_detections(j, v, rng, noise="loud")
    for kw in ({"p_drop": 1.5}, {"jitter_self": -0.1}, {"conf_visible": (0.9, 0.8)}, {"swap_frames": (0, 3)}):
        with pytest.raises(ValueError):
            DetectorNoise(**kw)
    with pytest.raises(ValueError):
        DetectorNoise().scaled(-1)


def test_scaled():
    """scaled(k): jitters and probabilities times k (probabilities clipped to 1), confidence
    ranges pulled towards 1; scaled(1) is the identity."""
    n = DetectorNoise()
    assert n.scaled(1) == n
    d = n.scaled(2)
    assert d.jitter_other == pytest.approx(0.12) and d.p_snap_other == pytest.approx(0.5)
    assert d.conf_visible == pytest.approx((0.5, 1.0)) and d.temporal_sigma_frames == 2.0
    assert n.scaled(10).p_snap_other == 1.0 and n.scaled(10).conf_other == (0.0, 0.0)


def test_same_seed_same_detections(seq):
    """The simulated detector is a pure function of its generator: the same seed gives the
    same detections bit for bit, another seed differs (speed: benchmarks/eval_speed.py)."""
    j, v = seq.joints2d, seq.visibility
    a = simulate_detections(j, v, np.random.default_rng(5), image_size=(W, H))
    b = simulate_detections(j, v, np.random.default_rng(5), image_size=(W, H))
    c = simulate_detections(j, v, np.random.default_rng(6), image_size=(W, H))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))


def test_gross_errors_fatten_the_tail_not_the_median(seq):
    """p_outlier = 0.1 at outlier_scale 6 on visible joints: the median error barely moves
    (90% of joints unchanged: the mixture median is ~1.06 x), the 99th percentile grows
    several-fold (a Rayleigh of 6 x the std dominates the top percent)."""
    j, v = seq.joints2d, seq.visibility
    size = body_size_px(j)[..., None]
    base = simulate_detections(j, v, np.random.default_rng(1), CLEAN)
    gross = simulate_detections(j, v, np.random.default_rng(1), replace(CLEAN, p_outlier=(0.1, 0.0, 0.0), outlier_scale=(6.0, 1.0, 1.0)))
    vis = v == 0

    def rel(kp):
        return (np.linalg.norm(kp[..., :2] - j, axis=-1) / size)[vis]
    e0, e1 = rel(base), rel(gross)
    assert np.median(e1) / np.median(e0) == pytest.approx(1.06, abs=0.06)
    assert np.percentile(e1, 99) / np.percentile(e0, 99) > 3.0


def test_whole_person_misses_follow_the_occluded_share(seq):
    """miss_person = (0, 1): a person is missed with probability = the share of its joints
    hidden by the other person, all its joints at once; with no hidden joint never."""
    j, v = seq.joints2d, seq.visibility
    in_frame = v != 3
    share = ((v == 2) & in_frame).sum(-1) / np.maximum(in_frame.sum(-1), 1)
    hidden = share > 0
    rates = []
    for seed in range(12):  # misses come in runs (a smooth field): average over draws
        kp = simulate_detections(j, v, np.random.default_rng(seed), replace(CLEAN, miss_person=(0.0, 1.0)))
        det = np.nan_to_num(kp[..., 2]) > 0
        missed = ~det.any(-1) & (in_frame.sum(-1) > 0)
        assert not missed[share == 0].any()
        # every detected person keeps all its in-frame joints (no per-joint drops here)
        assert (det == in_frame)[~missed].all()
        rates.append(missed[hidden].mean())
    assert np.mean(rates) == pytest.approx(share[hidden].mean(), abs=0.05)


def test_profiles():
    """ideal is the dataclass default (FLEX's training noise); calibrated is read from
    detector_profiles.json and is harsher than ideal where BlazePose is (other-person
    joints); an unknown name is one clear error."""
    from synth.detector_sim import detector_profile
    assert detector_profile("ideal") == DetectorNoise()
    cal = detector_profile("calibrated")
    assert isinstance(cal, DetectorNoise) and cal != DetectorNoise()
    with pytest.raises(ValueError, match="unknown detector profile 'best'; choose one of: calibrated, ideal"):
        detector_profile("best")


def test_calibrated_profile_carries_blazepose_keypoint_offsets():
    """The calibrated profile stores where BlazePose puts its keypoints (17 x 3 m, bone
    frames; benchmarks/calibrate_detector.py): its neck and head come from face landmarks,
    so they sit in front of the rig's joints (+y is forward; measured ~6 cm), and no offset
    is larger than a body part is thick (< 10 cm). ideal aims at the joints."""
    from geometry.skeleton import H36M_JOINTS
    from synth.detector_sim import keypoint_offsets
    assert keypoint_offsets("ideal") is None
    off = keypoint_offsets("calibrated")
    assert off.shape == (17, 3) and np.isfinite(off).all()
    assert np.linalg.norm(off, axis=-1).max() < 0.10
    for name in ("neck", "head"):
        assert off[H36M_JOINTS.index(name), 1] > 0.03, off[H36M_JOINTS.index(name)]
    with pytest.raises(ValueError, match="unknown detector profile 'best'"):
        keypoint_offsets("best")
