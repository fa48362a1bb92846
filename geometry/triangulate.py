"""Calibrated multi-view triangulation: the confidence-weighted linear DLT and its two-view
RANSAC, pure camera geometry (used by the evaluator's triangulation baselines,
``eval.triangulate``, and by the calibrated reference of ``flex.video --calib``,
``flex.people.calibrated``).

* :func:`triangulate_dlt` -- confidence-weighted linear DLT (no non-linear refinement),
  vectorised over frames and joints with one batched SVD;
* :func:`triangulate_ransac` -- the same made robust to a view's gross detection error
  (exhaustive two-view RANSAC, then DLT of the inliers): not the paper's baseline, the one a
  real detector's outliers call for;
* :func:`per_frame` -- per-camera or per-frame camera arrays broadcast to (C, T, ...).

Conventions are those of ``geometry.camera`` / ``docs/format.md``: OpenCV pinhole model,
``X_cam = R @ X_world + t``, world metres, OpenCV distortion ``(k1, k2, p1, p2, k3)``.
"""
from __future__ import annotations

import cv2
import numpy as np

from geometry.camera import project_points, world_to_cam
from geometry.detections import body_size_px

# Undistortion: iterate to convergence rather than OpenCV's default 5 iterations, which
# leaves errors of ~1e-4 (normalised units) for strong distortion at the image border.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


def per_frame(a, C, T, tail):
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
    K = per_frame(K, C, T, (3, 3))
    R = per_frame(R, C, T, (3, 3))
    t = per_frame(t, C, T, (3,))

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
    Kf, Rf, tf = per_frame(K, C, T, (3, 3)), per_frame(R, C, T, (3, 3)), per_frame(t, C, T, (3,))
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
