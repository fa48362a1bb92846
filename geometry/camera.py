"""Pinhole camera model, OpenCV convention.

Camera frame: x right, y down, z forward. ``X_cam = R_cam_world @ X_world + t_cam_world``.
World frame: metres, Z up, floor at z = 0. Distortion coefficients are OpenCV's
(k1, k2, p1, p2, k3). All functions broadcast over leading batch dims, e.g. frames:
``points_world (T, J, 3)`` with ``K (T, 3, 3)``, ``R (T, 3, 3)``, ``t (T, 3)``.
"""
from __future__ import annotations

import numpy as np


def world_to_cam(points_world, R_cam_world, t_cam_world):
    """points (..., N, 3) world metres -> (..., N, 3) camera-frame metres."""
    P = np.asarray(points_world, dtype=float)
    R = np.asarray(R_cam_world, dtype=float)
    t = np.asarray(t_cam_world, dtype=float)
    if P.shape[-1] != 3 or R.shape[-2:] != (3, 3) or t.shape[-1] != 3:
        raise ValueError(f"world_to_cam: got points {P.shape}, R {R.shape}, t {t.shape}; "
                         "expected (..., N, 3), (..., 3, 3), (..., 3)")
    return np.einsum("...ij,...nj->...ni", R, P) + t[..., None, :]


def distort_normalized(xy, dist):
    """Apply OpenCV radial/tangential distortion to normalised coords (..., N, 2)."""
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=float)
    if d.shape[-1] != 5:
        raise ValueError(f"dist: expected (k1, k2, p1, p2, k3), got shape {d.shape}")
    if not np.any(d):
        return xy
    k1, k2, p1, p2, k3 = (d[..., i, None] for i in range(5))
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def project_points(points_world, K, R_cam_world, t_cam_world, dist=None):
    """Project world points to pixels.

    Args:
        points_world: (..., N, 3) metres.
        K: (..., 3, 3) intrinsics; R_cam_world (..., 3, 3); t_cam_world (..., 3).
        dist: (5,) or (..., 5) OpenCV coefficients, or None.

    Returns:
        pixels (..., N, 2) and depth (..., N) metres along the optical axis (z_cam).
        Points behind the camera (depth <= 0) get NaN pixels.
    """
    Xc = world_to_cam(points_world, R_cam_world, t_cam_world)
    z = Xc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = Xc[..., :2] / z[..., None]
    xy = distort_normalized(xy, dist)
    K = np.asarray(K, dtype=float)
    u = K[..., 0, 0, None] * xy[..., 0] + K[..., 0, 1, None] * xy[..., 1] + K[..., 0, 2, None]
    v = K[..., 1, 1, None] * xy[..., 1] + K[..., 1, 2, None]
    uv = np.stack([u, v], axis=-1)
    uv[z <= 1e-9] = np.nan
    return uv, z


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """Camera at ``eye`` looking at ``target`` (both (..., 3) world metres), image "up"
    toward world ``up``. Returns R_cam_world (..., 3, 3) and t_cam_world (..., 3)."""
    eye = np.asarray(eye, dtype=float)
    target = np.asarray(target, dtype=float)
    fwd = target - eye
    fwd = fwd / np.linalg.norm(fwd, axis=-1, keepdims=True)
    up = np.broadcast_to(np.asarray(up, dtype=float), fwd.shape)
    right = np.cross(fwd, up)
    n = np.linalg.norm(right, axis=-1, keepdims=True)
    # looking straight down/up: pick world +Y as the image up direction instead
    alt = np.cross(fwd, np.broadcast_to([0.0, 1.0, 0.0], fwd.shape))
    right = np.where(n < 1e-6, alt, right)
    right = right / np.linalg.norm(right, axis=-1, keepdims=True)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd], axis=-2)  # rows: camera axes in world coords
    t = -np.einsum("...ij,...j->...i", R, eye)
    return R, t


def camera_centre(R_cam_world, t_cam_world):
    """Camera centre in world coordinates (..., 3): C = -R^T t."""
    return -np.einsum("...ji,...j->...i", np.asarray(R_cam_world), np.asarray(t_cam_world))


def intrinsics(focal_px, width, height):
    """K (..., 3, 3) with square pixels, principal point at the image centre."""
    f = np.asarray(focal_px, dtype=float)
    K = np.zeros(f.shape + (3, 3))
    K[..., 0, 0] = f
    K[..., 1, 1] = f
    K[..., 0, 2] = width / 2.0
    K[..., 1, 2] = height / 2.0
    K[..., 2, 2] = 1.0
    return K


def subject_frame_rotation(root_cam):
    """The rotation from a camera's frame to its *subject-centred* frame: the same camera
    turned (with no roll) until its optical axis passes through the subject's root.

    A method that sees only root-centred 2D (weak perspective, no intrinsics; FLEX) can
    recover a body's orientation relative to the ray that views it, not relative to the
    optical axis: a person 10 deg off-axis looks (to first order) like a person on the axis
    turned by 10 deg. Expressing root-relative joints in this frame removes that part,
    which no intrinsic-free method can know; for a method that does know the cameras it is
    one rigid rotation applied to prediction and ground truth alike, so MPJPE is unchanged.

    root_cam: (..., 3) root position in the camera frame (z > 0).
    Returns R (..., 3, 3) with ``R @ root_cam`` along +z: the minimal rotation taking the
    ray direction d to z, ``I + [v]x + [v]x^2 / (1 + c)`` with v = d x z, c = d . z.
    """
    d = np.asarray(root_cam, dtype=float)
    if d.shape[-1] != 3:
        raise ValueError(f"subject_frame_rotation: root_cam must be (..., 3), got {d.shape}")
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(d[..., 2] <= 0):
        raise ValueError("subject_frame_rotation: a root is not in front of its camera (z <= 0)")
    v = np.stack([d[..., 1], -d[..., 0], np.zeros_like(d[..., 0])], axis=-1)  # d x (0, 0, 1)
    c = d[..., 2]
    vx = np.zeros(d.shape + (3,))
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    return np.eye(3) + vx + (vx @ vx) / (1.0 + c)[..., None, None]


def camera_to_subject(points_cam, R_subj):
    """Root-relative points (..., N, 3) in a camera frame -> the subject-centred frame,
    with R_subj (..., 3, 3) from :func:`subject_frame_rotation`."""
    return np.einsum("...ij,...nj->...ni", R_subj, points_cam)


def subject_to_camera(points_subj, R_subj):
    """Inverse of :func:`camera_to_subject`."""
    return np.einsum("...ji,...nj->...ni", R_subj, points_subj)


def world_to_camera_root_relative(X_world, R, t):
    """World joints (T, 17, 3) -> root-relative joints (C, T, 17, 3) in each camera frame."""
    Xc = world_to_cam(np.asarray(X_world, float)[None], R, t)
    return Xc - Xc[:, :, :1]


def subject_frames(root_world, R, t):
    """Camera -> subject-centred rotations (C, T, 3, 3) of every camera for a root path
    (T, 3) world metres (:func:`subject_frame_rotation`)."""
    return subject_frame_rotation(world_to_cam(root_world[:, None], R, t)[..., 0, :])


def subject_truth(X_world, R, t):
    """Joints as every method is scored: root-relative (C, T, 17, 3) in each view's
    subject-centred frame, and those frames (C, T, 3, 3) (:func:`subject_frames` of the
    joints' own root). X_world (T, 17, 3) metres; R, t the cameras' per-frame extrinsics.
    The evaluator passes the ground truth; ``flex.video --calib`` a calibrated reference."""
    R_subj = subject_frames(X_world[:, 0], R, t)
    return camera_to_subject(world_to_camera_root_relative(X_world, R, t), R_subj), R_subj
