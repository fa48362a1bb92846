"""The subject-centred frame and the multi-view 2D fit (flex.fit)."""
import numpy as np
import pytest
import torch

from flex.api import FlexOutput
from flex.fit import FitConfig, align_scale_offset, fit_to_views
from flex.model import Flex, FlexRaw
from flex.normalize import normalize_views
from geometry.camera import subject_frame_rotation
from geometry.rotations import axis_angle_to_quat, quat_mul, quat_to_matrix


def test_subject_frame_rotation_turns_the_ray_onto_the_axis_without_roll():
    # a root 45 deg to the right: the camera turns 45 deg about its y axis, nothing else
    R = subject_frame_rotation(np.array([2.0, 0.0, 2.0]))
    np.testing.assert_allclose(R @ np.array([1.0, 0, 1.0]) / np.sqrt(2), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ np.array([0, 1.0, 0]), [0, 1, 0], atol=1e-12)  # the turn axis stays
    np.testing.assert_allclose(R, [[np.sqrt(.5), 0, -np.sqrt(.5)], [0, 1, 0], [np.sqrt(.5), 0, np.sqrt(.5)]], atol=1e-12)
    # on the optical axis: identity; random roots: proper rotations taking the ray to +z
    np.testing.assert_allclose(subject_frame_rotation(np.array([0, 0, 4.0])), np.eye(3), atol=1e-12)
    roots = np.random.default_rng(0).normal(size=(50, 3)) + [0, 0, 6]
    Rs = subject_frame_rotation(roots)
    np.testing.assert_allclose(Rs @ np.swapaxes(Rs, -1, -2), np.broadcast_to(np.eye(3), Rs.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-12)
    d = np.einsum("nij,nj->ni", Rs, roots)
    np.testing.assert_allclose(d[:, :2], 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="in front of its camera"):
        subject_frame_rotation(np.array([0, 0, -1.0]))


def test_to_camera_frame_undoes_the_subject_frame_given_the_intrinsics():
    """Joints in the subject-centred frame + the root's pixel + K -> the camera frame."""
    rng = np.random.default_rng(3)
    K_int = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    root_cam = rng.normal(size=(2, 5, 3)) * [1.0, 0.5, 0.3] + [0, 0, 5]
    J_cam = rng.normal(size=(2, 5, 17, 3)) * 0.3
    R_subj = subject_frame_rotation(root_cam)
    uv = np.einsum("ij,ktj->kti", K_int, root_cam)
    out = FlexOutput(joints3d=np.einsum("ktij,ktnj->ktni", R_subj, J_cam), bones=np.zeros(10),
                     rotations=np.zeros((5, 20, 4)), root_rotations=np.zeros((2, 5, 4)),
                     root_depth_over_focal=np.zeros((2, 5)), contacts=np.zeros((5, 2)),
                     root_px=uv[..., :2] / uv[..., 2:])
    np.testing.assert_allclose(out.to_camera_frame(K_int), J_cam, atol=1e-12)
    np.testing.assert_allclose(out.to_camera_frame(np.stack([K_int, K_int])), J_cam, atol=1e-12)
    with pytest.raises(ValueError, match="K_intrinsics must be"):
        out.to_camera_frame(np.eye(4))


def test_align_scale_offset_known_values():
    P = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]])
    x = 2.5 * P + torch.tensor([3.0, -1.0])
    res, a = align_scale_offset(P, x, torch.ones(1, 3))
    assert a.item() == pytest.approx(2.5)
    assert res.abs().max().item() < 1e-6
    # a zero-weight outlier is ignored; an empty view-frame gives a = 0, residual 0
    x[0, 2] += 10.0
    res, a = align_scale_offset(P, x, torch.tensor([[1.0, 1.0, 0.0]]))
    assert a.item() == pytest.approx(2.5) and res[0, :2].abs().max().item() < 1e-6
    res, a = align_scale_offset(P, x, torch.zeros(1, 3))
    assert a.item() == 0.0 and res.abs().max().item() == 0.0


def _held_out(frames=48):
    from flex.data import generate, sample_window
    ps = generate("boxing", 20001, frames, 4)
    return sample_window(ps, np.random.default_rng(0), frames, 4, detector="gt", subject=0, start=0, views=[0, 1, 2, 3])


def _raw_from_truth(item, rot_noise_deg=0.0, seed=0):
    """A FlexRaw holding the true motion (optionally every local rotation turned by a
    random rotation of rot_noise_deg), as if the network had predicted it."""
    q = torch.tensor(item["rotations"], dtype=torch.float64)[None]  # (1, T, 20, 4)
    if rot_noise_deg:
        rng = np.random.default_rng(seed)
        axis = rng.normal(size=q.shape[1:3] + (3,))
        dq = axis_angle_to_quat(axis, np.full(axis.shape[:-1], np.radians(rot_noise_deg)))
        q = torch.tensor(quat_mul(q[0].numpy(), dq))[None]
    q[..., 0, :] = torch.tensor([1.0, 0, 0, 0], dtype=torch.float64)
    root = torch.tensor(quat_to_matrix(item["root_quat_subj"].astype(float)))[None]
    bones = torch.tensor(item["bones"], dtype=torch.float64)[None]
    j = Flex.fk(q, root, bones)
    K, T = root.shape[1:3]
    return FlexRaw(local_quats=q.float(), root_rot=root.float(), log_depth=torch.zeros(1, K, T),
                   contact_logits=torch.zeros(1, T, 2), bones=bones.float(), joints3d=j.float())


def _mpjpe_mm(pred, gt):
    return 1000 * float(np.linalg.norm(np.asarray(pred, float) - gt, axis=-1).mean())


def test_truth_is_a_fixed_point_of_the_fit():
    """Started at the true motion with exact 2D and no smoothness term, the fit stays there
    (< 5 mm; measured 2.7): its projection model (pinhole aimed at the root, fitted per-view
    focal length) explains perspective 2D; weak perspective misfits this 2D by 10-20 mm.
    (With the default smoothness, robust then quadratic, the truth drifts 6.3 mm, as with the
    quadratic term of before, 6.2: boxing punches are fast.)"""
    item = _held_out()
    gt = item["joints_subj"].astype(float)
    raw = _raw_from_truth(item)
    assert _mpjpe_mm(raw.joints3d[0], gt) < 1e-3 * 1000  # the FK of the truth is the truth (< 1 mm)
    nv = normalize_views(torch.from_numpy(item["kp"])[None])
    fitted = fit_to_views(raw, nv["x"], nv["log_scale"], FitConfig(iters=200, w_smooth=0.0, w_smooth_polish=0.0))
    assert _mpjpe_mm(fitted.joints3d[0], gt) < 5.0


@pytest.mark.slow  # > 15 s on the 2-core machine
def test_fit_repairs_perturbed_rotations_from_four_views():
    """Every local rotation turned by 10 deg about a random axis (~75 mm MPJPE): four exact
    views pull the fit back to under 20 mm; one view cannot resolve depth, but still helps."""
    item = _held_out()
    gt = item["joints_subj"].astype(float)
    raw = _raw_from_truth(item, rot_noise_deg=10.0)
    start = _mpjpe_mm(raw.joints3d[0], gt)
    assert 50.0 < start < 120.0, start
    nv = normalize_views(torch.from_numpy(item["kp"])[None])
    four = fit_to_views(raw, nv["x"], nv["log_scale"], FitConfig(iters=400))
    assert _mpjpe_mm(four.joints3d[0], gt) < 20.0
    nv1 = normalize_views(torch.from_numpy(item["kp"][:1])[None])
    raw1 = FlexRaw(raw.local_quats, raw.root_rot[:, :1], raw.log_depth[:, :1], raw.contact_logits, raw.bones,
                   raw.joints3d[:, :1])
    one = fit_to_views(raw1, nv1["x"], nv1["log_scale"], FitConfig(iters=400))
    assert _mpjpe_mm(one.joints3d[0], gt[:1]) < start


def test_fit_refuses_a_batch():
    item = _held_out(24)
    raw = _raw_from_truth(item)
    two = FlexRaw(*(torch.cat([t, t]) for t in (raw.local_quats, raw.root_rot, raw.log_depth, raw.contact_logits,
                                                  raw.bones, raw.joints3d)))
    nv = normalize_views(torch.from_numpy(item["kp"])[None])
    with pytest.raises(ValueError, match="one sequence at a time"):
        fit_to_views(two, nv["x"], nv["log_scale"])


def test_fit_with_keypoint_offsets_explains_offset_keypoints():
    """2D of keypoints that sit off the joints (hips 6 cm out and 8 cm up, shoulders 5 cm
    up, knees 4 cm forward in their bone frames; a BlazePose-like definition), pinhole
    views at 5 m (the fit's own projection model). Started at the truth, the fit told the
    offsets stays there (< 3 mm; measured 0.2); not told, it bends the skeleton toward the
    keypoints (> 25 mm off; measured 50: hips and shoulders are 5-10 cm from the joints)."""
    from geometry.keypoints import keypoint_frames, offset_keypoints
    from geometry.kinematics import forward_kinematics_matrices
    from geometry.skeleton import RIG_TO_H36M
    item = _held_out()
    gt = item["joints_subj"].astype(float)
    raw = _raw_from_truth(item)
    off = np.zeros((17, 3))
    off[[1, 4]] = [[0.06, 0, 0.08], [-0.06, 0, 0.08]]   # r_hip (+x is the body's right), l_hip
    off[[11, 14]] = [0, 0, 0.05]                         # shoulders
    off[[2, 5]] = [0, 0.04, 0]                           # knees, forward
    local = torch.tensor(quat_to_matrix(item["rotations"].astype(float)))
    local[:, 0] = torch.eye(3, dtype=local.dtype)
    pos, g_rot = forward_kinematics_matrices(local, torch.tensor(item["bones"], dtype=local.dtype))
    marks = offset_keypoints(pos[:, list(RIG_TO_H36M)], keypoint_frames(g_rot), torch.tensor(off))
    X = torch.einsum("ktij,tnj->ktni", torch.tensor(quat_to_matrix(item["root_quat_subj"].astype(float))), marks).numpy()
    uv = 1000.0 * X[..., :2] / (5.0 + X[..., 2:]) + 320.0
    kp = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1).astype(np.float32)
    nv = normalize_views(torch.from_numpy(kp)[None])
    told = fit_to_views(raw, nv["x"], nv["log_scale"], FitConfig(iters=200, w_smooth=0.0, w_smooth_polish=0.0, keypoint_offsets=off))
    blind = fit_to_views(raw, nv["x"], nv["log_scale"], FitConfig(iters=200, w_smooth=0.0, w_smooth_polish=0.0))
    assert _mpjpe_mm(told.joints3d[0], gt) < 3.0
    assert _mpjpe_mm(blind.joints3d[0], gt) > 25.0
    with pytest.raises(ValueError, match=r"keypoint_offsets: expected \(17, 3\)"):
        fit_to_views(raw, nv["x"], nv["log_scale"], FitConfig(iters=1, keypoint_offsets=np.zeros(3)))


@pytest.mark.slow  # ~12 s on the 2-core machine
def test_robust_smoothness_then_polishing_keeps_fast_motion_without_jitter():
    """With 2+ views the acceleration term is Charbonnier (fast true motion costs little),
    then quadratic polishing steps remove the jitter that leaves. Boxing window, every local
    rotation turned by 10 deg (76 mm, acceleration error 166 mm / frame^2), four exact views.
    Measured: default 6.8 mm / 3.4 mm / frame^2; without the polishing steps 8.6 / 9.4 (the
    robust term alone leaves jitter); the quadratic term of before 7.7 / 3.9."""
    from geometry import metrics as M
    item = _held_out()
    gt = item["joints_subj"].astype(float)
    raw = _raw_from_truth(item, rot_noise_deg=10, seed=1)
    nv = normalize_views(torch.from_numpy(item["kp"])[None])

    def run(cfg):
        j = fit_to_views(raw, nv["x"], nv["log_scale"], cfg).joints3d[0].numpy()
        return _mpjpe_mm(j, gt), M.accel_error(j, gt)
    default, unpolished, quadratic = run(FitConfig()), run(FitConfig(polish_iters=0)), \
        run(FitConfig(smooth_scale=None, w_smooth=0.1, polish_iters=0))
    assert default[0] < 7.5 and default[1] < 4.0
    assert unpolished[1] > 2 * default[1]               # polishing is what removes the jitter
    assert default[0] < quadratic[0] and default[1] < quadratic[1]  # better than the quadratic term on both


@pytest.mark.slow  # ~10 s on the 2-core machine
def test_graduated_robust_scale_recovers_a_bad_start():
    """Every local rotation turned by 60 deg about a random axis (~390 mm MPJPE), four exact
    views, the default fit: with the Geman-McClure scale annealed from 2 body sizes
    (``robust_scale_start``, the default) the fit ends under 18 mm (measured 15.0 / 15.3 /
    13.7 on seeds 1-3); started at its final scale, 2D far from the start counts as outliers
    and the fit stays above 20 (28.1 / 23.1 / 24.0): at least 5 mm worse on each seed."""
    item = _held_out()
    gt = item["joints_subj"].astype(float)
    nv = normalize_views(torch.from_numpy(item["kp"])[None])
    raw = _raw_from_truth(item, rot_noise_deg=60.0, seed=1)
    assert _mpjpe_mm(raw.joints3d[0], gt) > 300.0
    annealed = _mpjpe_mm(fit_to_views(raw, nv["x"], nv["log_scale"], FitConfig()).joints3d[0], gt)
    fixed = _mpjpe_mm(fit_to_views(raw, nv["x"], nv["log_scale"], FitConfig(robust_scale_start=None)).joints3d[0], gt)
    assert FitConfig().robust_scale_start == 2.0
    assert annealed < 18.0 and fixed > 20.0 and fixed - annealed > 5.0, (annealed, fixed)
