"""Metrics on cases with a known answer."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geometry import metrics as M
from geometry.kinematics import forward_kinematics
from geometry.rotations import quat_identity
from geometry.skeleton import MEAN_BONES_1P75, N_RIG, rig_to_h36m


def _pose(T=10, seed=0):
    rng = np.random.default_rng(seed)
    q = quat_identity((T, N_RIG))
    q[:, :, 1:] += rng.normal(scale=0.2, size=(T, N_RIG, 3))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    j = rig_to_h36m(forward_kinematics(q, MEAN_BONES_1P75))
    return j - j[:, :1]


def test_identical_is_zero():
    g = _pose()
    for f in (M.mpjpe, M.mpjpe_metric, M.n_mpjpe, M.pa_mpjpe, M.bone_length_error):
        assert f(g, g) == pytest.approx(0.0, abs=1e-9)
    assert M.accel_error(g, g) == pytest.approx(0.0, abs=1e-9)
    assert M.pck3d(g, g) == 1.0 and M.auc(g, g) == pytest.approx(1.0)


def test_constant_offset_known_mpjpe():
    g = _pose()
    p = g + np.array([0.03, 0.0, 0.04])  # every joint 50 mm off; bone lengths unchanged
    assert M.mpjpe(p, g) == pytest.approx(50.0)
    assert M.mpjpe_metric(p, g) == pytest.approx(50.0)
    assert M.pa_mpjpe(p, g) == pytest.approx(0.0, abs=1e-6)  # translation removed


def test_scaled_pose_zero_after_bone_rescale_but_not_metric():
    g = _pose()
    p = 1.2 * g
    assert M.mpjpe(p, g) == pytest.approx(0.0, abs=1e-9)
    assert M.n_mpjpe(p, g) == pytest.approx(0.0, abs=1e-9)
    assert M.mpjpe_metric(p, g) > 20.0
    assert M.bone_length_error(p, g) == pytest.approx(1000 * 0.2 * M.bone_lengths(g).mean(), rel=1e-9)


def test_rotated_and_scaled_pose_pa_mpjpe_zero_mpjpe_positive():
    g = _pose()
    R = Rotation.from_euler("xyz", [20, -35, 60], degrees=True).as_matrix()
    p = 0.8 * g @ R.T
    assert M.pa_mpjpe(p, g) == pytest.approx(0.0, abs=1e-6)
    assert M.mpjpe(p, g) > 50.0


def test_reflection_is_not_undone_by_procrustes():
    g = _pose()
    p = g * np.array([-1.0, 1.0, 1.0])  # a mirror image is a different pose
    assert M.pa_mpjpe(p, g) > 10.0


def test_accel_error_units():
    T = 20
    g = np.zeros((T, 17, 3))
    p = g.copy()
    t = np.arange(T)
    p[..., 0] = (0.5 * 0.002 * t ** 2)[:, None]  # constant acceleration 2 mm/frame^2
    a, a_s = M.accel_error(p, g, fps=50.0)
    assert a == pytest.approx(2.0) and a_s == pytest.approx(2.0 * 2500)


def test_valid_mask_excludes_frames():
    g = _pose()
    p = g.copy()
    p[3] += 1.0  # a wildly wrong frame, masked out
    valid = np.ones(len(g), bool)
    valid[3] = False
    assert M.mpjpe_metric(p, g, valid) == pytest.approx(0.0, abs=1e-9)


def test_bone_std_zero_for_rigid_skeleton_and_pck_threshold():
    g = _pose()
    assert M.bone_length_std(g) == pytest.approx(0.0, abs=1e-9)
    p = g + np.array([0.1, 0, 0])
    assert M.pck3d(p, g, 150) == 1.0 and M.pck3d(p, g, 50) == 0.0


def test_excluded_frames_do_not_lean_the_rescale():
    """A prediction 10% too large on every frame it produced scores 0 mm after the paper's
    rescale; the 20% of frames it did not produce (here filled with the truth, as the
    pipeline does, or with anything else) must not pull the scale: before the fix the
    rescale was computed over all frames and the result was ~2% off scale, not 0."""
    g = _pose(T=50)
    p = 1.1 * g
    valid = np.ones(len(g), bool)
    valid[::5] = False
    for fill in (g, 3.0 * g, np.full_like(g, np.nan)):
        q = np.where(valid[:, None, None], p, fill)
        for f in (M.mpjpe, M.n_mpjpe):
            assert f(q, g, valid) == pytest.approx(0.0, abs=1e-9)
        assert M.pck3d(q, g, 1.0, valid) == 1.0
    # a joint mask (T, 17) counts a frame only when all its joints are valid
    assert M.mpjpe(np.where(valid[:, None, None], p, g), g, np.repeat(valid[:, None], 17, 1)) == pytest.approx(0.0, abs=1e-9)
    # the old behaviour for the record: the scale over all frames is off by the filled share
    k_all = M.bone_rescale_factor(np.where(valid[:, None, None], p, g), g)
    assert k_all == pytest.approx((1.0) / (0.8 * 1.1 + 0.2), rel=1e-9)


def test_training_validation_metric_matches_the_evaluator():
    """flex.train's validation MPJPE uses the evaluator's rescale (one factor per item over
    its valid (view, frame) pairs): the same number as geometry.metrics on the flattened item."""
    import torch

    from flex.step import mpjpe_scaled_mm
    g = np.stack([_pose(T=12, seed=s) for s in range(3)])[None]  # (1, K=3, T, 17, 3)
    p = 1.3 * g + 0.01 * np.random.default_rng(1).normal(size=g.shape)
    mask = np.ones(g.shape[:3], bool)
    mask[0, 1, :4] = False
    s, _ = mpjpe_scaled_mm(torch.tensor(p), torch.tensor(g), torch.tensor(mask))
    ref = M.mpjpe(p.reshape(1, -1, 17, 3), g.reshape(1, -1, 17, 3), mask.reshape(1, -1))
    assert s == pytest.approx(ref, rel=1e-9)
