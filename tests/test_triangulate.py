"""Calibrated triangulation baselines (eval.triangulate) on cases with a known answer."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eval.triangulate import perturb_extrinsics, triangulation_baseline
from geometry.triangulate import triangulate_dlt
from geometry.camera import intrinsics, look_at, project_points


def _rig(C, T=1, seed=0, dist_range=(4.0, 6.0)):
    """C static cameras 4-6 m from the origin at 0.5-2.5 m height, aimed near the
    subject's centre (0, 0, 1) with a small random offset. Returns K, R, t per frame."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(0, 2 * np.pi, C)
    d = rng.uniform(*dist_range, C)
    eye = np.stack([d * np.cos(az), d * np.sin(az), rng.uniform(0.5, 2.5, C)], axis=-1)
    target = np.array([0.0, 0.0, 1.0]) + rng.normal(scale=0.2, size=(C, 3))
    R, t = look_at(eye, target)
    K = intrinsics(rng.uniform(900, 1500, C), 1920, 1080)
    tile = lambda a: np.repeat(a[:, None], T, axis=1)  # noqa: E731
    return tile(K), tile(R), tile(t)


def _points(T, J, seed=1):
    rng = np.random.default_rng(seed)
    return np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.8, 0.8, size=(T, J, 3))


def _observe(X, K, R, t, dist=None, conf=1.0):
    """kp (C, T, J, 3): exact (optionally distorted) projections with confidence."""
    C = K.shape[0]
    uv = np.stack([project_points(X, K[c], R[c], t[c], None if dist is None else dist[c])[0]
                   for c in range(C)])
    return np.concatenate([uv, np.full(uv.shape[:-1] + (1,), conf)], axis=-1)


@pytest.mark.parametrize("C", [2, 3, 4, 6])
def test_exact_cameras_exact_2d(C):
    # noiseless projections with the true cameras: DLT is exact up to float round-off
    # (measured ~5e-15 m); 1e-6 m leaves room for poorly conditioned 2-view baselines.
    K, R, t = _rig(C, T=5, seed=C)
    X = _points(5, 17, seed=C)
    kp = _observe(X, K, R, t)
    kp[..., 2] = np.random.default_rng(C).uniform(0.3, 1.0, kp.shape[:-1])  # weights: no effect
    Xh, valid = triangulate_dlt(kp, K, R, t)
    assert valid.all() and Xh.shape == X.shape
    assert np.abs(Xh - X).max() < 1e-6


def test_distorted_2d_undistorted():
    # distorted pixels with nonzero dist: after undistortion the DLT is exact to the
    # iterative undistortion's tolerance (measured ~4e-14 m); ignoring the distortion the
    # same data is off by ~2.5 mm on average (points within ~0.3 normalised radius), so
    # the dist path is really exercised.
    C = 4
    K, R, t = _rig(C, T=3, seed=7)
    dist = np.array([[-0.25, 0.08, 0.001, -0.0015, -0.01],
                     [0.10, -0.02, 0.0, 0.0, 0.0],
                     [0.0, 0.0, 0.0, 0.0, 0.0],          # one camera without distortion
                     [-0.15, 0.03, -0.002, 0.001, 0.0]])
    X = _points(3, 17, seed=7)
    kp = _observe(X, K, R, t, dist)
    Xh, valid = triangulate_dlt(kp, K, R, t, dist=dist)
    assert valid.all()
    assert np.abs(Xh - X).max() < 1e-5
    Xn, _ = triangulate_dlt(kp, K, R, t, dist=None)
    assert np.linalg.norm(Xn - X, axis=-1).mean() > 1e-3


def test_zero_confidence_view_ignored():
    # camera 1's 2D is corrupted by hundreds of pixels, but with confidence 0 (and, in a
    # second case, NaN pixels) the other three views give the same exact answer.
    K, R, t = _rig(4, T=4, seed=3)
    X = _points(4, 17, seed=3)
    kp = _observe(X, K, R, t)
    ref, _ = triangulate_dlt(kp, K, R, t)
    bad = kp.copy()
    bad[1, ..., :2] += np.random.default_rng(0).normal(scale=500.0, size=bad[1, ..., :2].shape)
    bad[1, ..., 2] = 0.0
    Xh, valid = triangulate_dlt(bad, K, R, t)
    assert valid.all() and np.abs(Xh - X).max() < 1e-6 and np.abs(Xh - ref).max() < 1e-6
    bad[1, ..., 2] = 0.04                 # <= min_conf (0.05) is missing too
    assert np.abs(triangulate_dlt(bad, K, R, t)[0] - X).max() < 1e-6
    bad[1, ..., :2] = np.nan
    bad[1, ..., 2] = 1.0
    assert np.abs(triangulate_dlt(bad, K, R, t)[0] - X).max() < 1e-6
    # sanity: the same corruption with full confidence does move the result
    bad = kp.copy()
    bad[1, ..., :2] += 50.0
    assert np.abs(triangulate_dlt(bad, K, R, t)[0] - X).max() > 1e-3


def test_fewer_than_min_views_is_nan():
    K, R, t = _rig(3, T=2, seed=4)
    X = _points(2, 17, seed=4)
    kp = _observe(X, K, R, t)
    kp[1:, 0, 5, 2] = 0.0        # frame 0, joint 5: one usable view -> invalid
    kp[2, 1, 7, :] = np.nan      # frame 1, joint 7: two usable views -> fine at min_views=2
    Xh, valid = triangulate_dlt(kp, K, R, t)
    assert not valid[0, 5] and np.isnan(Xh[0, 5]).all()
    assert valid.sum() == valid.size - 1
    assert np.abs(Xh[1, 7] - X[1, 7]).max() < 1e-6
    Xh3, valid3 = triangulate_dlt(kp, K, R, t, min_views=3)
    assert not valid3[1, 7] and np.isnan(Xh3[1, 7]).all() and not valid3[0, 5]
    assert valid3.sum() == valid3.size - 2
    kp[:, 1, 3, 2] = 0.0         # no view at all
    Xh, valid = triangulate_dlt(kp, K, R, t)
    assert not valid[1, 3] and np.isnan(Xh[1, 3]).all()


def test_perturb_zero_is_identity():
    K, R, t = _rig(4, T=3, seed=5)
    Rp, tp = perturb_extrinsics(R, t, 0.0, np.random.default_rng(0))
    assert np.array_equal(Rp, R) and np.array_equal(tp, t)


def test_perturb_relative_std_deterministic_static():
    # 400 cameras with rotation-vector components of magnitude 0.3-1 rad (|r| < pi, so
    # the rotation vector round-trips) and |t| components 0.5-5 m: the empirical std of
    # (p~ - p) / p is rel_sigma = 0.03 (standard error ~1.5% for 2400 samples; 20% slack).
    rng = np.random.default_rng(11)
    C, T = 400, 3
    rv = rng.uniform(0.3, 1.0, (C, 3)) * rng.choice([-1, 1], (C, 3))
    R = np.repeat(Rotation.from_rotvec(rv).as_matrix()[:, None], T, axis=1)
    t = np.repeat((rng.uniform(0.5, 5.0, (C, 3)) * rng.choice([-1, 1], (C, 3)))[:, None], T, 1)
    Rp, tp = perturb_extrinsics(R, t, 0.03, np.random.default_rng(42))
    rvp = Rotation.from_matrix(Rp.reshape(-1, 3, 3)).as_rotvec().reshape(C, T, 3)
    rel = np.concatenate([(rvp - rv[:, None]) / rv[:, None], (tp - t) / t], axis=-1)
    s_rot, s_t = rel[:, 0, :3].std(), rel[:, 0, 3:].std()
    assert s_rot == pytest.approx(0.03, rel=0.2) and s_t == pytest.approx(0.03, rel=0.2)
    assert abs(rel[:, 0].mean()) < 0.005                   # unbiased
    # one draw per camera: every frame of a static camera gets the same perturbation
    assert np.allclose(Rp, Rp[:, :1], atol=1e-12) and np.array_equal(tp, np.repeat(tp[:, :1], T, 1))
    # deterministic for a seed, different for another seed
    Rp2, tp2 = perturb_extrinsics(R, t, 0.03, np.random.default_rng(42))
    assert np.array_equal(Rp2, Rp) and np.array_equal(tp2, tp)
    Rp3, _ = perturb_extrinsics(R, t, 0.03, np.random.default_rng(43))
    assert not np.allclose(Rp3, Rp)
    # still rotations
    assert np.allclose(Rp @ np.swapaxes(Rp, -1, -2), np.eye(3), atol=1e-12)


def test_perturb_moving_camera_same_draw_every_frame():
    # a moving camera: each frame's (r, t) is scaled by the same per-camera factors
    T = 6
    rv = np.stack([np.linspace(0.4, 0.9, T), np.linspace(-0.5, -0.2, T), np.full(T, 0.7)], -1)
    R = Rotation.from_rotvec(rv).as_matrix()[None]
    t = np.stack([np.linspace(1.0, 2.0, T), np.full(T, -0.5), np.linspace(4.0, 5.0, T)], -1)[None]
    Rp, tp = perturb_extrinsics(R, t, 0.04, np.random.default_rng(3))
    rvp = Rotation.from_matrix(Rp[0]).as_rotvec()
    f_rot, f_t = rvp / rv, tp[0] / t[0]
    assert np.allclose(f_rot, f_rot[:1], atol=1e-9) and np.allclose(f_t, f_t[:1], atol=1e-12)
    assert not np.allclose(f_rot, 1.0)


def test_perturbed_cameras_error_clearly_larger():
    # 4 cameras 4-6 m away, exact 2D: exact extrinsics -> ~1e-15 m; 3% perturbed
    # extrinsics (r and t) -> tens of mm (measured on these 10 rigs: mean 41 mm absolute,
    # 32 mm relative to point 0). The rotation noise is ~2.8 deg, but at fixed t it turns
    # each camera about the world origin, near which the points lie, hence only tens of mm
    # (see perturb_extrinsics' docstring).
    C, T = 4, 10
    abs_err, rel_err = [], []
    for seed in range(10):
        K, R, t = _rig(C, T=T, seed=100 + seed)
        X = _points(T, 17, seed=seed)
        kp = _observe(X, K, R, t)
        cams = dict(K=K, R=R, t=t, dist=np.zeros((C, 5)))
        X0, v0 = triangulation_baseline(kp, cams)
        assert v0.all() and np.abs(X0 - X).max() < 1e-6
        Xp, vp = triangulation_baseline(kp, cams, rel_sigma=0.03, rng=np.random.default_rng(seed))
        assert vp.all()
        abs_err.append(np.linalg.norm(Xp - X, axis=-1).mean())
        rel_err.append(np.linalg.norm((Xp - Xp[:, :1]) - (X - X[:, :1]), axis=-1).mean())
    abs_err, rel_err = np.mean(abs_err), np.mean(rel_err)
    print(f"\n3% perturbed extrinsics: mean abs error {1000 * abs_err:.1f} mm, "
          f"root-relative {1000 * rel_err:.1f} mm")
    assert abs_err > 0.02 and rel_err > 0.005
    # 4% is worse than 3% on the same draws (the same standard normals, scaled)
    K, R, t = _rig(C, T=T, seed=100)
    X = _points(T, 17, seed=0)
    kp = _observe(X, K, R, t)
    cams = dict(K=K, R=R, t=t, dist=np.zeros((C, 5)))
    e = [np.linalg.norm(triangulation_baseline(kp, cams, s, np.random.default_rng(0))[0] - X,
                        axis=-1).mean() for s in (0.01, 0.03, 0.04)]
    assert e[0] < e[1] < e[2]


def test_batched_mixed_distortion_exact():
    # 4 cameras x 250 frames x 17 joints in one batched call, one camera distorted: every
    # point is recovered to < 1e-5 m (speed is measured by benchmarks/eval_speed.py, not here)
    C, T, J = 4, 250, 17
    K, R, t = _rig(C, T=T, seed=9)
    X = _points(T, J, seed=9)
    kp = _observe(X, K, R, t)
    dist = np.zeros((C, 5))
    dist[0] = (-0.1, 0.01, 0, 0, 0)
    kp[0] = _observe(X, K[:1], R[:1], t[:1], dist[:1])[0]
    Xh, valid = triangulate_dlt(kp, K, R, t, dist)
    assert valid.all() and np.abs(Xh - X).max() < 1e-5


def test_ransac_rejects_one_views_gross_error():
    # 4 cameras, 17 points spread like a body (~1.6 m extent, ~300-500 px on these images);
    # view 2's detection of every joint is 150 px off (a limb of the other person): the
    # confidence-weighted DLT is pulled centimetres away, RANSAC drops that view and is exact
    from geometry.triangulate import triangulate_ransac
    K, R, t = _rig(4, T=3, seed=7)
    X = _points(3, 17, seed=7)
    kp = _observe(X, K, R, t)
    exact, ok = triangulate_ransac(kp, K, R, t)
    assert ok.all() and np.abs(exact - X).max() < 1e-6  # no outlier: the DLT of all views
    bad = kp.copy()
    bad[2, :, :, 0] += 150.0
    dlt, _ = triangulate_dlt(bad, K, R, t)
    robust, ok = triangulate_ransac(bad, K, R, t)
    assert np.linalg.norm(dlt - X, axis=-1).min() > 0.01
    assert ok.all() and np.abs(robust - X).max() < 1e-6
    # two views left: no pair has a third view to agree with; the pair is used as it is
    two = kp[:2].copy()
    X2, ok2 = triangulate_ransac(two, K[:2], R[:2], t[:2])
    assert ok2.all() and np.abs(X2 - X).max() < 1e-6
    with pytest.raises(ValueError, match="triangulate_ransac"):
        triangulate_ransac(kp[..., :2], K, R, t)


def test_point_behind_cameras_is_invalid():
    # two cameras 1 m apart, both looking along +z; view 0 sees the point on its optical
    # axis, view 1 at normalised x = -0.1 (rays meet 10 m in front) or +0.1 (the same rays
    # mirrored: they meet 10 m *behind* both cameras). The DLT's algebraic error is the same
    # for both; only the point in front is a solution (cheirality, as on the rendered
    # dance_s30000 test sequence where one 2-view joint landed 2.3 km behind a camera).
    K = np.array([[[1000.0, 0, 320], [0, 1000.0, 240], [0, 0, 1]]] * 2)[:, None]   # (2, 1, 3, 3)
    R = np.repeat(np.eye(3)[None, None], 2, axis=0)
    t = np.array([[[0.0, 0, 0]], [[-1.0, 0, 0]]])                                    # camera 1 at x = 1 m
    for x1, z, ok in ((-0.1, 10.0, True), (0.1, -10.0, False)):
        kp = np.array([[[[320.0, 240.0, 1.0]]], [[[320.0 + 1000.0 * x1, 240.0, 1.0]]]])  # (2, 1, 1, 3)
        Xh, valid = triangulate_dlt(kp, K, R, t)
        assert bool(valid[0, 0]) is ok
        if ok:
            assert np.abs(Xh[0, 0] - [0.0, 0.0, z]).max() < 1e-9
        else:
            assert np.isnan(Xh[0, 0]).all()
