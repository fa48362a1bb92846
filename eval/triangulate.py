"""The FLEX paper's extrinsics-dependent baselines: calibrated triangulation with exact and
perturbed cameras.

FLEX compares against Iskakov et al.'s algebraic triangulation given the true camera
extrinsics and given extrinsics perturbed by 3% and 4%. This module provides

* :func:`perturb_extrinsics` -- the perturbation protocol;
* :func:`triangulation_baseline` -- the triangulation of ``geometry.triangulate`` (the plain
  DLT, or its two-view RANSAC) with those cameras, on arrays as read from ``cameras.npz``.

Conventions are those of ``geometry.camera`` / ``docs/format.md``: OpenCV pinhole model,
``X_cam = R @ X_world + t``, world metres, OpenCV distortion ``(k1, k2, p1, p2, k3)``.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from geometry.triangulate import triangulate_dlt, triangulate_ransac


def perturb_extrinsics(R, t, rel_sigma: float, rng):
    """Perturb camera extrinsics by a relative Gaussian, FLEX's protocol for Iskakov et al.

    "Each extrinsic parameter p is replaced by p~ ~ N(p, (rel_sigma * p)^2)": each camera's
    rotation is written as an OpenCV rotation vector (Rodrigues, ``R = exp([r]x)``) and its
    extrinsics as the six numbers ``(r_x, r_y, r_z, t_x, t_y, t_z)``; each is multiplied by
    ``1 + rel_sigma * z`` with ``z ~ N(0, 1)``.

    We perturb the translation ``t`` (world-to-camera, as stored in ``cameras.npz``),
    not the camera centre ``-R^T t``: the protocol perturbs the extrinsic *parameters*,
    and (R, t) -- equivalently (rvec, tvec) as in ``cv2.projectPoints`` -- is the
    parameterisation the datasets ship and the baseline consumes. Consequences (both
    properties of the protocol, which depends on the world frame):

    * ``t`` is the world origin in camera coordinates, so perturbing r at fixed t rotates
      the camera *about the world origin*, and scaling t moves it along its ray to the
      origin: the origin's image barely changes and the 3D error grows with the subject's
      distance from the world origin. With a camera aimed near the origin,
      ``t ~ (0, 0, distance)`` and the translation noise is mostly along the optical axis.
    * the rotation noise scales with the rotation angle |r| (~2.2 rad, i.e. ~2.8 deg of
      rotation error at 3%, for cameras around a Z-up studio).

    Measured (tests/test_triangulate.py rig: 4 cameras 4-6 m away, subject within 0.8 m
    of (0, 0, 1), exact 2D, 3%): mean 3D error ~41 mm perturbing t; ~97 mm with the world
    origin 3 m from the subject; ~250 mm if the same draws perturbed the camera centre
    instead (a ~2.8 deg rotation about the camera centre swings its ray ~25 cm at 5 m).

    One draw of the six standard normals per camera (a miscalibrated rig, not frame
    jitter). For moving cameras every frame's (r, t) of that camera is multiplied by the
    SAME factors, so a static camera stays static and a moving one keeps its trajectory
    shape.

    Args:
        R: (C, T, 3, 3) or (C, 3, 3); t: (C, T, 3) or (C, 3).
        rel_sigma: relative standard deviation (0.03 for the paper's 3%).
        rng: ``np.random.Generator`` (or a seed for ``np.random.default_rng``).

    Returns:
        perturbed R and t with the input shapes. ``rel_sigma == 0`` returns copies.
    """
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    if R.shape[-2:] != (3, 3) or t.shape != R.shape[:-1]:
        raise ValueError(f"perturb_extrinsics: R {R.shape} and t {t.shape} do not match")
    if rel_sigma == 0:
        return R.copy(), t.copy()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    C = R.shape[0]
    z = rng.standard_normal((C, 6))
    factor = 1.0 + rel_sigma * z                                       # (C, 6)
    factor = factor.reshape((C,) + (1,) * (R.ndim - 3) + (6,))         # broadcast over T
    rvec = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(t.shape)
    rvec_p = rvec * factor[..., :3]
    t_p = t * factor[..., 3:]
    R_p = Rotation.from_rotvec(rvec_p.reshape(-1, 3)).as_matrix().reshape(R.shape)
    return R_p, t_p


def triangulation_baseline(kp, cams: dict, rel_sigma: float = 0.0, rng=None, robust: bool = False):
    """Triangulate ``kp`` (C, T, J, 3) with the cameras of ``cams`` (K, R, t, dist as in
    ``cameras.npz``), perturbing the extrinsics first when ``rel_sigma > 0`` (seeded by
    ``rng``); ``robust``: :func:`geometry.triangulate.triangulate_ransac` instead of the plain
    DLT (:func:`geometry.triangulate.triangulate_dlt`). Returns
    (X (T, J, 3) world metres, valid (T, J))."""
    R, t = np.asarray(cams["R"], float), np.asarray(cams["t"], float)
    if rel_sigma > 0:
        R, t = perturb_extrinsics(R, t, rel_sigma, rng)
    solve = triangulate_ransac if robust else triangulate_dlt
    return solve(kp, cams["K"], R, t, dist=cams["dist"] if "dist" in cams else None)
