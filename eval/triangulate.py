"""Calibrated multi-view triangulation: the FLEX paper's extrinsics-dependent baselines.

FLEX compares against Iskakov et al.'s algebraic triangulation given the true camera
extrinsics and given extrinsics perturbed by 3% and 4%. This module provides

* :func:`triangulate_dlt` -- confidence-weighted linear DLT (no non-linear refinement),
  vectorised over frames and joints with one batched SVD;
* :func:`triangulate_ransac` -- the same made robust to a view's gross detection error
  (exhaustive two-view RANSAC, then DLT of the inliers): not the paper's baseline, the one a
  real detector's outliers call for;
* :func:`perturb_extrinsics` -- the perturbation protocol;
* :func:`triangulation_baseline` -- both together, on arrays as read from ``cameras.npz``.

Conventions are those of ``geometry.camera`` / ``docs/format.md``: OpenCV pinhole model,
``X_cam = R @ X_world + t``, world metres, OpenCV distortion ``(k1, k2, p1, p2, k3)``.
"""
from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from geometry.camera import project_points, world_to_cam
from synth.detector_sim import body_size_px

# Undistortion: iterate to convergence rather than OpenCV's default 5 iterations, which
# leaves errors of ~1e-4 (normalised units) for strong distortion at the image border.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


def _per_frame(a, C, T, tail):
    """Broadcast a per-camera array (C, *tail) or per-frame (C, T, *tail) to (C, T, *tail)."""
    a = np.asarray(a, dtype=float)
    if a.shape == (C,) + tail:
        a = a[:, None]
    return np.broadcast_to(a, (C, T) + tail)


def _normalised_coords(uv, K, dist):
    """Pixels (C, T, J, 2) -> undistorted normalised image coordinates (C, T, J, 2).

    K^-1 is applied per camera and frame (zoom changes K), then, where the camera's
    distortion is nonzero, ``cv2.undistortPointsIter`` with an identity camera matrix
    removes the distortion from the normalised coordinates of all its frames in one call.
    """
    Kinv = np.linalg.inv(K)                                    # (C, T, 3, 3)
    xy = (np.einsum("ctij,ctnj->ctni", Kinv[..., :2, :2], uv)
          + Kinv[..., None, :2, 2])                            # K's last row is (0, 0, 1)
    if dist is None:
        return xy
    dist = np.asarray(dist, dtype=float).reshape(len(uv), 5)
    out = xy.copy()
    for c in range(len(uv)):
        if not np.any(dist[c]):
            continue
        pts = xy[c].reshape(-1, 1, 2)
        finite = np.isfinite(pts).all(axis=-1)[:, 0]
        und = np.full_like(pts, np.nan)
        if finite.any():
            und[finite] = cv2.undistortPointsIter(
                np.ascontiguousarray(pts[finite]), np.eye(3), dist[c], None, None,
                _UNDISTORT_CRITERIA)
        out[c] = und.reshape(xy[c].shape)
    return out


def triangulate_dlt(kp, K, R, t, dist=None, min_views: int = 2, min_conf: float = 0.05):
    """Confidence-weighted linear (DLT) triangulation of every joint in every frame.

    Args:
        kp: (C, T, J, 3) pixel x, y and confidence per camera. A view is missing where any
            of the three is NaN or the confidence is <= ``min_conf``.
        K: (C, T, 3, 3) intrinsics (or (C, 3, 3) for fixed intrinsics).
        R, t: (C, T, 3, 3) and (C, T, 3) world-to-camera extrinsics (or (C, 3, 3), (C, 3)).
        dist: (C, 5) OpenCV distortion, or None; cameras with nonzero coefficients have
            their points undistorted first.
        min_views: fewest usable views for a joint to be triangulated (at least 2 are
            always required: one view does not determine a point).
        min_conf: confidence threshold (exclusive) for a view to count.

    Each usable view contributes the two DLT rows ``x * P3 - P1`` and ``y * P3 - P2`` of
    the normalised projection ``P = [R | t]`` (undistorted normalised coordinates, i.e.
    the pixel rows premultiplied by K^-1, which is better conditioned than raw pixels),
    each multiplied by the view's confidence; unusable views get weight 0. The
    homogeneous point is the right singular vector of the smallest singular value of the
    (2C, 4) system, computed for all (T, J) with one batched ``np.linalg.svd``.

    Returns:
        X (T, J, 3) world metres, NaN where fewer than ``min_views`` usable views, where
        the solution is at infinity or behind a camera whose view was used (cheirality);
        valid (T, J) bool.
    """
    kp = np.asarray(kp, dtype=float)
    if kp.ndim != 4 or kp.shape[-1] != 3:
        raise ValueError(f"triangulate_dlt: kp must be (C, T, J, 3), got {kp.shape}")
    C, T, J, _ = kp.shape
    K = _per_frame(K, C, T, (3, 3))
    R = _per_frame(R, C, T, (3, 3))
    t = _per_frame(t, C, T, (3,))

    conf = kp[..., 2]
    usable = np.isfinite(kp).all(axis=-1) & (conf > min_conf)          # (C, T, J)
    w = np.where(usable, conf, 0.0)
    uv = np.where(usable[..., None], kp[..., :2], 0.0)
    xy = _normalised_coords(uv, K, dist)
    usable &= np.isfinite(xy).all(axis=-1)
    w = np.where(usable, w, 0.0)
    xy = np.where(usable[..., None], xy, 0.0)

    P = np.concatenate([R, t[..., None]], axis=-1)                     # (C, T, 3, 4)
    P = P[:, :, None]                                                  # (C, T, 1, 3, 4)
    rx = xy[..., 0, None] * P[..., 2, :] - P[..., 0, :]               # (C, T, J, 4)
    ry = xy[..., 1, None] * P[..., 2, :] - P[..., 1, :]
    A = np.stack([rx, ry], axis=1) * w[:, None, ..., None]            # (C, 2, T, J, 4)
    A = A.reshape(2 * C, T, J, 4).transpose(1, 2, 0, 3)                # (T, J, 2C, 4)

    n_views = usable.sum(axis=0)                                       # (T, J)
    if A.shape[-2] < 4:  # a single camera: pad so the SVD still yields V (4, 4)
        A = np.concatenate([A, np.zeros(A.shape[:-2] + (4 - A.shape[-2], 4))], axis=-2)
    _, _, Vt = np.linalg.svd(A)
    Xh = Vt[..., -1, :]                                                # (T, J, 4)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = Xh[..., :3] / Xh[..., 3:]
    valid = (n_views >= max(int(min_views), 2)) & (np.abs(Xh[..., 3]) > 1e-12) \
        & np.isfinite(X).all(axis=-1)
    # cheirality: a point behind a camera that saw it is no solution (the DLT's algebraic
    # error does not know which side of a camera is in front; two nearly parallel rays
    # give such points kilometres away)
    depth = world_to_cam(np.nan_to_num(X)[None], R, t)[..., 2]  # (C, T, J) metres along each optical axis
    valid &= ~(usable & (depth <= 0)).any(axis=0)
    X[~valid] = np.nan
    return X, valid


#: a view is an inlier of a two-view hypothesis when the hypothesis reprojects within this
#: share of the detected person's 2D size (the diagonal of its joints' extent in that view).
#: Chosen on validation (BlazePose, true identities, the 8 sequences of
#: specs/detector_calibration.yaml and specs/tracking_validation.yaml, mean MPJPE): 0.05 /
#: 0.1 / 0.2 / 0.3 -> 52.4 / 51.1 / 54.1 / 55.8 mm; the plain DLT 95.6.
RANSAC_INLIER_FRAC = 0.1


def triangulate_ransac(kp, K, R, t, dist=None, inlier_frac: float = RANSAC_INLIER_FRAC, min_conf: float = 0.05):
    """Outlier-robust triangulation: every pair of usable views proposes a point (DLT of
    the two), the views whose detection it reprojects within ``inlier_frac`` of the
    person's 2D size in that view are its inliers, the pair with the most inliers wins (ties:
    the smaller summed reprojection error of its inliers), and the point is the
    confidence-weighted DLT (:func:`triangulate_dlt`) of the winner's inliers. All C (C - 1)
    / 2 pairs are tried (exhaustive RANSAC, deterministic). A detector's gross error in one
    view (a limb of the other person, a flipped leg) then costs that view, not the point.

    Args and returns as :func:`triangulate_dlt` (``kp`` (C, T, J, 3) px + confidence);
    the person's 2D size per view and frame comes from ``kp`` itself.
    """
    kp = np.asarray(kp, dtype=float)
    if kp.ndim != 4 or kp.shape[-1] != 3:
        raise ValueError(f"triangulate_ransac: kp must be (C, T, J, 3), got {kp.shape}")
    C, T, J, _ = kp.shape
    Kf, Rf, tf = _per_frame(K, C, T, (3, 3)), _per_frame(R, C, T, (3, 3)), _per_frame(t, C, T, (3,))
    usable = np.isfinite(kp).all(axis=-1) & (kp[..., 2] > min_conf)          # (C, T, J)
    size = body_size_px(np.where(usable[..., None], kp[..., :2], np.nan))    # (C, T)
    gate = inlier_frac * size[..., None]                                      # (C, T, 1)
    d = None if dist is None else np.asarray(dist, float)[:, None]
    best_n = np.zeros((T, J), int)
    best_err = np.full((T, J), np.inf)
    best_in = np.zeros((C, T, J), bool)
    for a in range(C):
        for b in range(a + 1, C):
            pair = kp.copy()
            pair[[c for c in range(C) if c not in (a, b)], ..., 2] = 0.0
            X, ok = triangulate_dlt(pair, Kf, Rf, tf, dist=dist, min_conf=min_conf)
            uv, _ = project_points(np.nan_to_num(X)[None], Kf, Rf, tf, d)    # (C, T, J, 2)
            err = np.linalg.norm(uv - kp[..., :2], axis=-1)
            inl = usable & ok[None] & (err <= gate)
            n = inl.sum(0)
            e = np.where(inl, err, 0.0).sum(0)
            better = (n > best_n) | ((n == best_n) & (n > 0) & (e < best_err))
            best_n = np.where(better, n, best_n)
            best_err = np.where(better, e, best_err)
            best_in = np.where(better[None], inl, best_in)
    final = kp.copy()
    final[..., 2] = np.where(best_in, kp[..., 2], 0.0)
    X, valid = triangulate_dlt(final, Kf, Rf, tf, dist=dist, min_conf=min_conf)
    valid &= best_n >= 2
    X[~valid] = np.nan
    return X, valid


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
    ``rng``); ``robust``: :func:`triangulate_ransac` instead of the plain DLT. Returns
    (X (T, J, 3) world metres, valid (T, J))."""
    R, t = np.asarray(cams["R"], float), np.asarray(cams["t"], float)
    if rel_sigma > 0:
        R, t = perturb_extrinsics(R, t, rel_sigma, rng)
    solve = triangulate_ransac if robust else triangulate_dlt
    return solve(kp, cams["K"], R, t, dist=cams["dist"] if "dist" in cams else None)
