"""Detector keypoints as markers on the skeleton (geometry.keypoints) and the simulated
detector's use of them (synth.detector_sim.detector_keypoints_2d)."""
import numpy as np
import pytest

from geometry.camera import look_at, project_points
from geometry.keypoints import (KEYPOINT_FRAME_JOINT, keypoint_frames, offset_keypoints, offset_observations,
                                robust_offsets, shared_errors)
from geometry.kinematics import forward_kinematics_global
from geometry.rotations import axis_angle_to_quat
from geometry.skeleton import H36M_JOINTS, MEAN_BONES_1P75, RIG_INDEX, RIG_TO_H36M
from synth.detector_sim import DetectorNoise, detector_keypoints_2d, shared_errors_3d, simulate_sequence


def _motion(T=40, S=1, seed=0):
    """Random poses (every rig joint turned up to ~35 deg, the root spun about z) and
    their FK: local quats (S, T, 20, 4), positions (S, T, 17, 3), global rotations."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(S, T, 20, 3))
    q = axis_angle_to_quat(axis, rng.uniform(0, 0.6, size=(S, T, 20)))
    q[..., 0, :] = axis_angle_to_quat(np.array([0, 0, 1.0]), rng.uniform(-np.pi, np.pi, size=(S, T)))
    root = np.stack([rng.uniform(-0.5, 0.5, size=(S, T)), rng.uniform(-0.5, 0.5, size=(S, T)), np.full((S, T), 1.0)], -1)
    pos, g_rot = forward_kinematics_global(q, MEAN_BONES_1P75, root)
    return q, root, pos[..., RIG_TO_H36M, :], g_rot


def _cameras(T, C=4):
    ang = np.linspace(0, 2 * np.pi, C, endpoint=False)
    eye = np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.full(C, 1.5)], -1)
    R, t = look_at(eye, np.array([0, 0, 1.0]))
    K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    return (np.broadcast_to(K, (C, T, 3, 3)).copy(), np.repeat(R[:, None], T, 1), np.repeat(t[:, None], T, 1))


def test_keypoint_frame_is_the_bone_ending_at_the_joint():
    """A knee keypoint moves with the thigh (r_hip's rotation), a wrist with the forearm,
    the pelvis with the root: an offset along the frame's x axis lands where that
    rotation sends x."""
    h = {n: i for i, n in enumerate(H36M_JOINTS)}
    assert KEYPOINT_FRAME_JOINT[h["pelvis"]] == RIG_INDEX["pelvis"]
    assert KEYPOINT_FRAME_JOINT[h["r_knee"]] == RIG_INDEX["r_hip"]
    assert KEYPOINT_FRAME_JOINT[h["l_wrist"]] == RIG_INDEX["l_elbow"]
    assert KEYPOINT_FRAME_JOINT[h["r_shoulder"]] == RIG_INDEX["thorax_r"]
    g_rot = np.broadcast_to(np.eye(3), (20, 3, 3)).copy()
    g_rot[RIG_INDEX["r_hip"]] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 deg about z: x -> y
    off = np.zeros((17, 3))
    off[h["r_knee"]] = off[h["pelvis"]] = [0.05, 0, 0]
    marks = offset_keypoints(np.zeros((17, 3)), keypoint_frames(g_rot), off)
    np.testing.assert_allclose(marks[h["r_knee"]], [0, 0.05, 0], atol=1e-12)
    np.testing.assert_allclose(marks[h["pelvis"]], [0.05, 0, 0], atol=1e-12)
    assert np.abs(np.delete(marks, [h["r_knee"], h["pelvis"]], 0)).max() == 0.0
    with pytest.raises(ValueError, match=r"offsets: expected \(17, 3\)"):
        offset_keypoints(np.zeros((17, 3)), keypoint_frames(g_rot), np.zeros((16, 3)))
    with pytest.raises(ValueError, match="global_rot: expected"):
        keypoint_frames(np.zeros((17, 3, 3)))


def test_offsets_are_recovered_from_noisy_detections_with_outliers():
    """Detections of offset keypoints (offsets up to 60 mm) from 4 views x 40 frames, 3 px
    of noise (~20 mm at 5 m) and 10% gross errors (+150 px): the Huber fit recovers every
    offset to within 6 mm (measured 4.1), and the median residual falls to the noise's own (3 px at 800 px
    / 5 m = 19 mm per coordinate, median norm 1.18 x that = 22 mm; measured 19-26)."""
    rng = np.random.default_rng(1)
    T = 40
    _, _, joints, g_rot = _motion(T)
    frames = keypoint_frames(g_rot)
    off_true = rng.uniform(-0.06, 0.06, size=(17, 3))
    K, R, t = _cameras(T)
    marks = offset_keypoints(joints, frames, off_true)  # (1, T, 17, 3)
    uv = np.stack([project_points(marks[0][None], K, R, t)[0]])  # (1, C, T, 17, 2)
    uv = uv + rng.normal(0, 3.0, uv.shape)
    gross = rng.random(uv.shape[:-1]) < 0.1
    uv[gross] += 150.0
    obs = offset_observations(uv, joints, frames, K, R, t, np.ones(uv.shape[:-1], bool))
    assert len(obs) == 17 and obs[0][0].shape == (4 * T, 2, 3)
    off, resid, count = robust_offsets(obs)
    assert np.abs(off - off_true).max() < 0.006, np.abs(off - off_true).max()
    # the gross errors (~0.9 m at 5 m) are gated out, the rest kept
    assert (count > 0.85 * 4 * T).all() and (count < 0.95 * 4 * T).all()
    assert (resid[:, 1] < resid[:, 0]).all() and (resid[:, 1] < 0.03).all()


def test_detector_keypoints_2d_projects_the_offset_markers():
    """Zero offsets give the truth's 2D; an offset moves each view's 2D to the projection of
    the offset keypoint, and joints missing in the truth stay missing."""
    T = 6
    q, root, joints, g_rot = _motion(T, S=2, seed=3)
    K, R, t = _cameras(T, C=3)
    j2d = np.stack([project_points(joints[s][None], K, R, t)[0] for s in range(2)])  # (2, 3, T, 17, 2)
    j2d[1, 2, 4, 5] = np.nan
    gt = {"rotations": q, "bone_lengths": np.stack([MEAN_BONES_1P75] * 2), "root_pos": root, "joints2d": j2d}
    cams = {"K": K, "R": R, "t": t, "dist": np.zeros((3, 5))}
    np.testing.assert_allclose(detector_keypoints_2d(gt, cams, np.zeros((17, 3))), j2d, atol=1e-9)
    assert detector_keypoints_2d(gt, cams, None) is not None
    off = np.zeros((17, 3))
    off[1] = [0.0, 0.0, 0.1]  # the right hip's keypoint 10 cm along the root's up axis
    uv = detector_keypoints_2d(gt, cams, off)
    expect = project_points((joints[0, :, 1] + g_rot[0, :, 0] @ off[1])[None, :, None], K, R, t)[0][..., 0, :]
    np.testing.assert_allclose(uv[0, :, :, 1], expect, atol=1e-9)
    np.testing.assert_allclose(np.delete(uv, 1, axis=3), np.delete(j2d, 1, axis=3), atol=1e-9)
    assert np.isnan(uv[1, 2, 4, 5]).all()


def test_shared_errors_split_what_the_views_agree_on():
    """A 3D displacement of every keypoint (std 40 mm per axis) projected into 4 views is
    recovered by the triangulated error (residual ~0: the linearisation's, median < 1 mm,
    max 2 mm), while independent per-view errors of the same size leave residuals as large
    as the errors (> 0.6 x) and a triangulated part well below the shared one (0.63 x)."""
    rng = np.random.default_rng(4)
    T = 30
    q, root, joints, _ = _motion(T)
    K, R, t = _cameras(T)
    disp = rng.normal(0, 0.04, joints.shape)
    uv = project_points((joints + disp)[0][None], K, R, t)[0][None]  # (1, C, T, 17, 2)
    use = np.ones(uv.shape[:-1], bool)
    use[0, 3, :5] = False                                           # one view missing: 3 left
    s, err, resid = shared_errors(uv, joints, K, R, t, use)
    np.testing.assert_allclose(s, disp, atol=2e-3)                  # linearisation: < 2 mm at 5 m
    assert np.nanmedian(resid) < 1e-3 and np.nanmax(resid) < 5e-3 and np.nanmedian(err) > 0.03
    assert np.isnan(resid[0, 3, :5]).all() and np.isfinite(s[0, :5]).all()
    # independent errors of ~the same per-view size: residuals carry most of it
    px = np.nanmedian(err) * 800 / 5.0 / 1.18                       # metres at 5 m -> px std
    uv_i = project_points(joints[0][None], K, R, t)[0][None] + rng.normal(0, px, uv.shape)
    s_i, err_i, resid_i = shared_errors(uv_i, joints, K, R, t, np.ones(uv.shape[:-1], bool))
    assert np.nanmedian(resid_i) > 0.6 * np.nanmedian(err_i)
    assert np.median(np.linalg.norm(s_i, axis=-1)) < 0.75 * np.median(np.linalg.norm(disp, axis=-1))  # measured 0.63
    # only 2 views: nothing solved
    two = np.zeros(uv.shape[:-1], bool)
    two[:, :2] = True
    assert np.isnan(shared_errors(uv, joints, K, R, t, two)[0]).all()


def test_simulated_shared_error_is_one_3d_displacement_for_all_views():
    """With every per-view error off, the sim's shared part (``shared_3d_m`` 50 mm) moves a
    keypoint by one 3D displacement that all views project (triangulated residual: median < 1 mm,
    the linearisation's),
    std 50 mm per axis (measured within 20% over 2 x 200 frames x 17), smooth over time
    (lag-1 autocorrelation > 0.8 with temporal_sigma_frames 2), and 0 leaves the truth."""
    T = 200
    q, root, joints, _ = _motion(T, S=2, seed=6)
    K, R, t = _cameras(T, C=4)
    j2d = np.stack([project_points(joints[s][None], K, R, t)[0] for s in range(2)])
    gt = {"rotations": q, "bone_lengths": np.stack([MEAN_BONES_1P75] * 2), "root_pos": root, "joints2d": j2d,
          "visibility": np.zeros(j2d.shape[:-1], np.int64)}
    cams = {"K": K, "R": R, "t": t, "dist": np.zeros((4, 5))}
    quiet = DetectorNoise(jitter_visible=0.0, p_swap_lr=0.0, p_swap_limb=0.0, p_drop=0.0, p_snap_other=0.0)
    np.testing.assert_allclose(simulate_sequence(gt, cams, 0, quiet)[..., :2], j2d, atol=1e-9)
    noisy = DetectorNoise(**{**quiet.__dict__, "shared_3d_m": 0.05})
    kp = simulate_sequence(gt, cams, 0, noisy)
    s, err, resid = shared_errors(kp, joints, K, R, t, np.ones(kp.shape[:-1], bool))
    assert np.nanmedian(resid) < 1e-3 and np.nanmax(resid) < 0.01  # linearisation only
    assert 0.04 < np.nanstd(s) < 0.06, np.nanstd(s)
    lag1 = np.corrcoef(s[:, :-1].ravel(), s[:, 1:].ravel())[0, 1]
    assert lag1 > 0.8, lag1
    # per keypoint: 17 stds, the field is scaled per keypoint
    e = shared_errors_3d(1, (2, T, 17), DetectorNoise(shared_3d_m=tuple([0.0] * 16 + [0.05])))
    assert np.abs(e[..., :16, :]).max() == 0 and 0.04 < e[..., 16, :].std() < 0.06
    with pytest.raises(ValueError, match="shared_3d_m"):
        DetectorNoise(shared_3d_m=(0.01, 0.02))


def test_the_evaluator_fits_each_2d_source_with_its_own_keypoints():
    """Exact 2D and the ideal sim aim at the joints (no offsets); mediapipe and the
    calibrated sim at BlazePose's keypoints, the offsets stored with the calibrated profile."""
    from eval.pipeline import detector_offsets
    from synth.detector_sim import keypoint_offsets
    assert detector_offsets("gt") is None and detector_offsets("sim", "ideal") is None
    cal = keypoint_offsets("calibrated")
    np.testing.assert_array_equal(detector_offsets("mediapipe"), cal)
    np.testing.assert_array_equal(detector_offsets("sim", "calibrated"), cal)
