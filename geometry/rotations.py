"""Rotation utilities shared by synth, flex and eval.

Conventions (used everywhere in this project):
  * quaternions are (w, x, y, z), Hamilton product, *active* rotations
    (``quat_rotate(q, v)`` rotates the vector v, it does not change frames);
  * rotation matrices act on column vectors: ``v' = R @ v``;
  * composition ``quat_mul(a, b)`` means "first b, then a" (same as ``Ra @ Rb``).

Functions marked *generic* accept numpy arrays or torch tensors and return the same
type, so the FK layer of the network and the data generator share one implementation.
Conversions that are only needed on the data side (Euler angles, matrix -> quaternion)
delegate to ``scipy.spatial.transform.Rotation`` instead of being rewritten here.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "quat_identity", "quat_mul", "quat_conj", "quat_normalize", "quat_rotate",
    "quat_to_matrix", "matrix_to_quat", "axis_angle_to_quat", "quat_to_axis_angle",
    "euler_to_quat", "quat_to_euler", "rot6d_to_matrix", "matrix_to_rot6d",
    "quat_slerp", "quat_canonical", "quat_continuous", "quat_angle", "rotation_between", "unit",
]


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def _stack(xs, axis: int = -1):
    if _is_torch(xs[0]):
        import torch
        return torch.stack(xs, dim=axis)
    return np.stack(xs, axis=axis)


def _check_last(x, n: int, name: str):
    if x.shape[-1] != n:
        raise ValueError(f"{name}: expected last dimension {n}, got shape {tuple(x.shape)}")


def quat_identity(shape=()) -> np.ndarray:
    """Identity quaternions of the given batch shape: (*shape, 4)."""
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def quat_mul(a, b):
    """Hamilton product a * b, (..., 4) x (..., 4) -> (..., 4). Generic."""
    _check_last(a, 4, "quat_mul(a)")
    _check_last(b, 4, "quat_mul(b)")
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return _stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conj(q):
    """Conjugate (= inverse for unit quaternions), (..., 4). Generic."""
    _check_last(q, 4, "quat_conj")
    return _stack([q[..., 0], -q[..., 1], -q[..., 2], -q[..., 3]])


def quat_normalize(q, eps: float = 1e-8):
    """Unit-normalise (..., 4); a zero quaternion becomes the identity, never NaN. Generic."""
    _check_last(q, 4, "quat_normalize")
    if _is_torch(q):
        import torch
        n = torch.linalg.norm(q, dim=-1, keepdim=True)
        ident = torch.zeros_like(q)
        ident[..., 0] = 1.0
        return torch.where(n > eps, q / n.clamp_min(eps), ident)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    ident = np.zeros_like(q)
    ident[..., 0] = 1.0
    return np.where(n > eps, q / np.maximum(n, eps), ident)


def quat_to_matrix(q):
    """Unit quaternion (..., 4) wxyz -> rotation matrix (..., 3, 3). Generic."""
    _check_last(q, 4, "quat_to_matrix")
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        _stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        _stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        _stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ]
    return _stack(rows, axis=-2)


def quat_rotate(q, v):
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4). Generic."""
    _check_last(v, 3, "quat_rotate(v)")
    R = quat_to_matrix(q)
    return (R @ v[..., None])[..., 0]


def quat_canonical(q):
    """Sign-canonical quaternion (w >= 0); q and -q are the same rotation. numpy."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0, -q, q)


def unit(v, eps: float = 1e-12) -> np.ndarray:
    """Vectors (..., n) scaled to length 1 (a zero vector stays ~0: divided by ``eps``). numpy."""
    v = np.asarray(v, dtype=float)
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def quat_continuous(q, axis: int = 0) -> np.ndarray:
    """Quaternions (..., 4) with signs chosen so that consecutive entries along ``axis``
    (time) have a non-negative dot product: the same rotations, no sign jumps, so
    interpolating keys never takes the long way round. Cumulative: each sign is relative to
    the previous *corrected* entry (``[a, -a, -a, -a]`` becomes ``[a, a, a, a]``). numpy."""
    q = np.moveaxis(np.asarray(q, dtype=float), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    flip = np.sum(q[1:] * q[:-1], axis=-1, keepdims=True) < 0
    sign = np.concatenate([np.ones_like(flip[:1], dtype=float),
                           np.cumprod(np.where(flip, -1.0, 1.0), axis=0)], axis=0)
    return np.moveaxis(q * sign, 0, axis)


def matrix_to_quat(R) -> np.ndarray:
    """Rotation matrix (..., 3, 3) -> unit quaternion (..., 4) wxyz with w >= 0. numpy."""
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"matrix_to_quat: expected (..., 3, 3), got {R.shape}")
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    return quat_canonical(xyzw[:, [3, 0, 1, 2]].reshape(R.shape[:-2] + (4,)))


def axis_angle_to_quat(axis, angle) -> np.ndarray:
    """Axis (..., 3) (need not be unit) and angle (...) radians -> quaternion (..., 4). numpy."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("axis_angle_to_quat: zero-length axis")
    u = axis / n
    h = angle[..., None] / 2.0
    return np.concatenate([np.cos(h), np.sin(h) * u], axis=-1)


def quat_to_axis_angle(q) -> np.ndarray:
    """Quaternion (..., 4) -> rotation vector (..., 3) (axis * angle, radians). numpy."""
    q = quat_canonical(q)
    return Rotation.from_quat(q.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_rotvec().reshape(q.shape[:-1] + (3,))


def quat_angle(q) -> np.ndarray:
    """Rotation angle in radians [0, pi] of quaternions (..., 4). numpy."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arccos(np.clip(np.abs(q[..., 0]), 0.0, 1.0))


def euler_to_quat(angles_deg, order: str) -> np.ndarray:
    """Intrinsic Euler angles (..., 3) in degrees, applied in ``order`` (e.g. "ZXY", as a
    BVH CHANNELS line lists them: R = R_Z @ R_X @ R_Y) -> quaternion (..., 4). numpy."""
    a = np.asarray(angles_deg, dtype=float)
    _check_last(a, 3, "euler_to_quat")
    if sorted(order.upper()) != ["X", "Y", "Z"]:
        raise ValueError(f"euler_to_quat: order must be a permutation of XYZ, got {order!r}")
    xyzw = Rotation.from_euler(order.upper(), a.reshape(-1, 3), degrees=True).as_quat()
    return xyzw[:, [3, 0, 1, 2]].reshape(a.shape[:-1] + (4,))


def quat_to_euler(q, order: str) -> np.ndarray:
    """Inverse of :func:`euler_to_quat`: quaternion (..., 4) -> intrinsic angles (..., 3) deg."""
    q = np.asarray(q, dtype=float)
    _check_last(q, 4, "quat_to_euler")
    if sorted(order.upper()) != ["X", "Y", "Z"]:
        raise ValueError(f"quat_to_euler: order must be a permutation of XYZ, got {order!r}")
    import warnings
    with warnings.catch_warnings():  # gimbal-lock warnings: angles are still a valid decomposition
        warnings.simplefilter("ignore")
        e = Rotation.from_quat(q.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_euler(order.upper(), degrees=True)
    return e.reshape(q.shape[:-1] + (3,))


def quat_slerp(q0, q1, s) -> np.ndarray:
    """Spherical interpolation between unit quaternions (..., 4) at fraction s (...) in [0, 1]."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    s = np.asarray(s, dtype=float)[..., None]
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-6
    w0 = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / np.where(small, 1.0, sin_t))
    w1 = np.where(small, s, np.sin(s * theta) / np.where(small, 1.0, sin_t))
    return quat_normalize(w0 * q0 + w1 * q1)


def rot6d_to_matrix(d6):
    """Continuous 6D representation (Zhou et al. 2019; the first two matrix columns)
    (..., 6) -> rotation matrix (..., 3, 3) by Gram-Schmidt. Generic."""
    _check_last(d6, 6, "rot6d_to_matrix")
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    if _is_torch(d6):
        import torch
        b1 = torch.nn.functional.normalize(a1, dim=-1)
        b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
        b3 = torch.cross(b1, b2, dim=-1)
        return torch.stack([b1, b2, b3], dim=-1)
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    a2p = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2p / np.linalg.norm(a2p, axis=-1, keepdims=True)
    return np.stack([b1, b2, np.cross(b1, b2)], axis=-1)


def matrix_to_rot6d(R):
    """Rotation matrix (..., 3, 3) -> 6D (first two columns, concatenated). Generic."""
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"matrix_to_rot6d: expected (..., 3, 3), got {tuple(R.shape)}")
    cols = [R[..., :, 0], R[..., :, 1]]
    if _is_torch(R):
        import torch
        return torch.cat(cols, dim=-1)
    return np.concatenate(cols, axis=-1)


def rotation_between(a, b) -> np.ndarray:
    """Smallest rotation matrices (..., 3, 3) turning directions a (..., 3) onto b (..., 3)
    (any non-zero lengths). Antiparallel pairs turn by pi about an axis perpendicular to a.
    numpy."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    _check_last(a, 3, "rotation_between a")
    _check_last(b, 3, "rotation_between b")
    na, nb = np.linalg.norm(a, axis=-1, keepdims=True), np.linalg.norm(b, axis=-1, keepdims=True)
    if np.any(na < 1e-12) or np.any(nb < 1e-12):
        raise ValueError("rotation_between: zero-length direction")
    a, b = np.broadcast_arrays(a / na, b / nb)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    # antiparallel: any axis perpendicular to a
    helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    perp = np.cross(a, helper)
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    axis = np.where((s < 1e-12)[..., None], perp, axis / np.maximum(s, 1e-300)[..., None])
    angle = np.arctan2(s, c)
    return quat_to_matrix(axis_angle_to_quat(axis, angle))
