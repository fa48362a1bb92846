"""Known-value and cross-check tests of geometry.rotations (wxyz, Hamilton, active)."""
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from geometry import rotations as rot

S2 = np.sqrt(0.5)


def test_90_deg_about_x_known_quaternion_and_matrix():
    # 90 deg about +x: q = (cos 45, sin 45, 0, 0); it maps +y to +z (right-hand rule)
    q = rot.axis_angle_to_quat([1.0, 0, 0], np.pi / 2)
    np.testing.assert_allclose(q, [S2, S2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rot.quat_rotate(q, np.array([0.0, 1, 0])), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_matrix(q), [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)


def test_composition_order_first_b_then_a():
    a = rot.axis_angle_to_quat([0, 0, 1.0], np.pi / 2)  # z 90
    b = rot.axis_angle_to_quat([1.0, 0, 0], np.pi / 2)  # x 90
    # b takes +y to +z; a leaves +z alone -> +z. (The other order would give -x.)
    np.testing.assert_allclose(rot.quat_rotate(rot.quat_mul(a, b), np.array([0, 1.0, 0])), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_matrix(rot.quat_mul(a, b)), rot.quat_to_matrix(a) @ rot.quat_to_matrix(b), atol=1e-12)


def test_matches_scipy_on_random_rotations():
    rng = np.random.default_rng(0)
    R = Rotation.random(200, random_state=1)
    q = R.as_quat()[:, [3, 0, 1, 2]]
    np.testing.assert_allclose(rot.quat_to_matrix(q), R.as_matrix(), atol=1e-12)
    back = rot.matrix_to_quat(R.as_matrix())
    np.testing.assert_allclose(back, rot.quat_canonical(q), atol=1e-10)
    v = rng.normal(size=(200, 3))
    np.testing.assert_allclose(rot.quat_rotate(q, v), R.apply(v), atol=1e-12)


def test_euler_intrinsic_order_as_bvh_lists_it():
    # BVH "Zrotation Xrotation Yrotation" = R_Z @ R_X @ R_Y (intrinsic)
    ang = np.array([30.0, -20.0, 75.0])
    q = rot.euler_to_quat(ang, "ZXY")
    Rz = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    Rx = Rotation.from_euler("x", -20, degrees=True).as_matrix()
    Ry = Rotation.from_euler("y", 75, degrees=True).as_matrix()
    np.testing.assert_allclose(rot.quat_to_matrix(q), Rz @ Rx @ Ry, atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_euler(q, "ZXY"), ang, atol=1e-9)
    with pytest.raises(ValueError, match="permutation of XYZ"):
        rot.euler_to_quat(ang, "ZZY")


def test_slerp_halfway_is_half_angle():
    q0 = rot.quat_identity()
    q1 = rot.axis_angle_to_quat([0, 1.0, 0], np.radians(120))
    mid = rot.quat_slerp(q0, q1, 0.5)
    np.testing.assert_allclose(rot.quat_angle(mid), np.radians(60), atol=1e-12)


def test_rot6d_round_trip_numpy_and_torch_agree():
    R = Rotation.random(50, random_state=2).as_matrix()
    d6 = rot.matrix_to_rot6d(R)
    np.testing.assert_allclose(rot.rot6d_to_matrix(d6), R, atol=1e-12)
    Rt = rot.rot6d_to_matrix(torch.tensor(d6))
    np.testing.assert_allclose(Rt.numpy(), R, atol=1e-12)


def test_generic_functions_give_same_answer_in_torch():
    q = rot.quat_normalize(np.random.default_rng(3).normal(size=(10, 4)))
    p = rot.quat_normalize(np.random.default_rng(4).normal(size=(10, 4)))
    for f in (rot.quat_to_matrix, rot.quat_conj):
        np.testing.assert_allclose(f(torch.tensor(q)).numpy(), f(q), atol=1e-12)
    np.testing.assert_allclose(rot.quat_mul(torch.tensor(q), torch.tensor(p)).numpy(), rot.quat_mul(q, p), atol=1e-12)


def test_zero_quaternion_normalises_to_identity_not_nan():
    out = rot.quat_normalize(np.zeros((3, 4)))
    np.testing.assert_array_equal(out, rot.quat_identity((3,)))
    out_t = rot.quat_normalize(torch.zeros(3, 4))
    assert torch.isfinite(out_t).all() and torch.equal(out_t[:, 0], torch.ones(3))


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match="expected last dimension 4"):
        rot.quat_to_matrix(np.zeros((2, 3)))


def test_axis_angle_round_trip():
    rv = np.array([[0.3, -0.2, 0.9], [1.5, 0.0, 0.0]])
    q = rot.axis_angle_to_quat(rv, np.linalg.norm(rv, axis=-1))
    np.testing.assert_allclose(rot.quat_to_axis_angle(q), rv, atol=1e-12)


def test_quat_continuous_is_cumulative():
    """[a, -a, -a, -a] is one rotation held: all four become a (a pairwise-only fix gives
    [a, a, -a, -a]); a smooth path with random sign flips gets a positive dot product
    between every pair of neighbours and the same rotations back; axis= picks the time axis."""
    from geometry.rotations import quat_continuous
    a = np.array([0.5, 0.5, -0.5, 0.5])
    np.testing.assert_allclose(quat_continuous(np.stack([a, -a, -a, -a])), np.stack([a] * 4))
    rng = np.random.default_rng(0)
    smooth = rot.quat_normalize(np.cumsum(rng.normal(0, 0.05, size=(60, 4)), axis=0) + [1, 0, 0, 0])
    flipped = smooth * np.where(rng.random((60, 1)) < 0.5, -1.0, 1.0)
    out = quat_continuous(flipped)
    assert np.all(np.sum(out[1:] * out[:-1], -1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(out * smooth, -1)), 1.0, atol=1e-12)   # same rotations
    np.testing.assert_allclose(quat_continuous(flipped[None], axis=1)[0], out)


def test_atomic_file(tmp_path):
    """geometry.files.atomic_file: the target appears only when the block ends; an error
    inside leaves the old file as it was and no temporary file; the mode is the usual one
    (0666 minus the umask), not mkstemp's 0600."""
    import os

    from geometry.files import atomic_file
    p = tmp_path / "sub" / "x.txt"
    with atomic_file(p, "w") as f:
        f.write("one")
        assert not p.exists()
    assert p.read_text() == "one"
    with pytest.raises(RuntimeError):
        with atomic_file(p, "w") as f:
            f.write("two")
            raise RuntimeError("boom")
    assert p.read_text() == "one" and [q.name for q in p.parent.iterdir()] == ["x.txt"]
    umask = os.umask(0)
    os.umask(umask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask
