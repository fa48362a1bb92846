"""Skeleton tables, forward kinematics (numpy and torch) and the positions->rotations IK."""
import numpy as np
import pytest
import torch

from geometry.kinematics import forward_kinematics
from geometry.rotations import axis_angle_to_quat, quat_identity, quat_normalize
from geometry.skeleton import (H36M_JOINTS, H36M_PARENTS, MEAN_BONES_1P75, N_RIG, RIG_INDEX, RIG_JOINTS,
                               RIG_PARENTS, RIG_TO_H36M, bone_lengths_from_joints, rig_to_h36m)
from synth.motion.ik import hinge_angle_deg, rig_rotations_from_joints, two_bone_ik


def test_h36m_order_and_rig_contains_duplicates():
    assert H36M_JOINTS == ("pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine",
                           "thorax", "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder",
                           "r_elbow", "r_wrist")
    assert N_RIG == 20  # 17 + pelvis duplicate + two thorax duplicates (FLEX release)
    assert RIG_PARENTS[RIG_INDEX["spine"]] == RIG_INDEX["pelvis_spine"]
    assert RIG_PARENTS[RIG_INDEX["l_shoulder"]] == RIG_INDEX["thorax_l"]
    assert RIG_PARENTS[RIG_INDEX["r_shoulder"]] == RIG_INDEX["thorax_r"]
    # the H36M parent of every joint is its rig ancestor after skipping duplicates
    for j, p in enumerate(H36M_PARENTS):
        if p < 0:
            continue
        a = RIG_PARENTS[RIG_TO_H36M[j]]
        while RIG_JOINTS[a] not in H36M_JOINTS:
            a = RIG_PARENTS[a]
        assert RIG_JOINTS[a] == H36M_JOINTS[p]


def test_rest_pose_known_positions():
    b = MEAN_BONES_1P75
    j = rig_to_h36m(forward_kinematics(quat_identity((N_RIG,)), b))
    H = {n: i for i, n in enumerate(H36M_JOINTS)}
    np.testing.assert_allclose(j[H["r_hip"]], [0.132, 0, 0], atol=1e-12)          # right = +X
    np.testing.assert_allclose(j[H["l_ankle"]], [-0.132, 0, -0.896], atol=1e-12)   # thigh 0.442 + shin 0.454 down
    np.testing.assert_allclose(j[H["head"]], [0, 0, 0.233 + 0.257 + 0.121 + 0.115], atol=1e-12)
    np.testing.assert_allclose(j[H["r_wrist"]], [0.151, 0, 0.490 - 0.278 - 0.251], atol=1e-12)  # arms hang down
    np.testing.assert_allclose(bone_lengths_from_joints(j), b, atol=1e-12)


def test_elbow_90_degrees_points_forearm_forward():
    q = quat_identity((N_RIG,))
    q[RIG_INDEX["r_elbow"]] = axis_angle_to_quat([1.0, 0, 0], np.pi / 2)  # +x hinge: forearm to +Y (front)
    j = rig_to_h36m(forward_kinematics(q, MEAN_BONES_1P75))
    H = {n: i for i, n in enumerate(H36M_JOINTS)}
    np.testing.assert_allclose(j[H["r_wrist"]] - j[H["r_elbow"]], [0, 0.251, 0], atol=1e-12)
    assert hinge_angle_deg(q[RIG_INDEX["r_elbow"]]) == pytest.approx(90.0)


def test_root_rotation_turns_whole_body_and_root_pos_translates():
    q = quat_identity((N_RIG,))
    q[0] = axis_angle_to_quat([0, 0, 1.0], np.pi / 2)  # yaw 90: right (+X) becomes +Y
    j = forward_kinematics(q, MEAN_BONES_1P75, np.array([1.0, 2.0, 0.9]))
    np.testing.assert_allclose(j[RIG_INDEX["r_hip"]], [1.0, 2.132, 0.9], atol=1e-12)


def test_torch_fk_matches_numpy_and_is_differentiable():
    rng = np.random.default_rng(0)
    q = quat_normalize(np.concatenate([np.full((8, N_RIG, 1), 2.0), rng.normal(size=(8, N_RIG, 3))], -1))
    b = MEAN_BONES_1P75 * 1.1
    ref = forward_kinematics(q, b, np.ones((8, 3)))
    qt = torch.tensor(q, requires_grad=True)
    bt = torch.tensor(b, requires_grad=True)
    out = forward_kinematics(qt, bt, torch.ones(8, 3, dtype=torch.float64))
    np.testing.assert_allclose(out.detach().numpy(), ref, atol=1e-12)
    out.square().sum().backward()
    assert torch.isfinite(qt.grad).all() and bt.grad.abs().sum() > 0


def test_fk_rejects_wrong_shapes():
    with pytest.raises(ValueError, match=r"expected \(\.\.\., 20, 4\)"):
        forward_kinematics(np.zeros((5, 17, 4)), MEAN_BONES_1P75)
    with pytest.raises(ValueError, match="bone_lengths"):
        forward_kinematics(quat_identity((N_RIG,)), np.ones(9))


def test_ik_rotations_reproduce_any_fk_pose_exactly():
    """positions -> rotations -> FK gives the same positions (to float precision, < 1e-9 m)
    for arbitrary poses, and knees/elbows come out as pure hinges about local x."""
    rng = np.random.default_rng(1)
    T = 300
    q = quat_normalize(np.concatenate([np.full((T, N_RIG, 1), 2.0), rng.normal(size=(T, N_RIG, 3)) * 0.6], -1))
    root = rng.normal(size=(T, 3))
    b = MEAN_BONES_1P75 * rng.uniform(0.9, 1.1, size=10)
    j = rig_to_h36m(forward_kinematics(q, b, root))
    q2, root2 = rig_rotations_from_joints(j)
    j2 = rig_to_h36m(forward_kinematics(q2, b, root2))
    assert np.abs(j2 - j).max() < 1e-9
    for name in ("r_knee", "l_knee", "r_elbow", "l_elbow"):
        qh = q2[:, RIG_INDEX[name]]
        bent = np.abs(hinge_angle_deg(qh)) > 3.5  # below ~3 deg the twist hint takes over
        assert bent.mean() > 0.8
        assert np.abs(qh[bent, 2:]).max() < 1e-9, name  # pure rotation about local x
        assert np.abs(qh[:, 2:]).max() < 0.01, name      # and < ~1 deg off-hinge when nearly straight


def test_two_bone_ik_keeps_lengths_and_bends_toward_pole():
    root = np.zeros((4, 3))
    target = np.array([[0, 0.2, -0.7], [0, 0.0, -0.5], [0.3, 0.3, -0.3], [0, 0, -5.0]])
    mid, end = two_bone_ik(root, target, 0.45, 0.45, np.array([0, 1.0, 0]))
    np.testing.assert_allclose(np.linalg.norm(mid - root, axis=-1), 0.45, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(end - mid, axis=-1), 0.45, atol=1e-12)
    np.testing.assert_allclose(end[:3], target[:3], atol=1e-12)  # reachable targets are met
    assert np.linalg.norm(end[3]) == pytest.approx(0.9995 * 0.9)   # unreachable: pulled in
    assert mid[1, 1] > 0  # the knee goes toward the pole (+Y)
