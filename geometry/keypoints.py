"""Detector keypoints as markers on the skeleton.

A 2D detector's keypoints are not the rig's joints: BlazePose (trained on human-annotated
images) puts a hip where an annotator sees it on the body's outline, higher and wider than
the hip joint's centre of rotation, and our mapping builds its spine, neck and head from
other landmarks. Such a definitional difference is a bias that every view shares, so
neither triangulation nor a multi-view fit can average it away; it has to be modelled.

The model (the virtual markers of marker-based motion capture): keypoint ``j`` sits at a
fixed offset ``o_j`` (metres) from rig joint ``j``, expressed in the frame of the bone that
ends at ``j`` (the global rotation of ``j``'s rig parent; the root's own rotation for the
pelvis), so it moves with that body part:

    keypoint_j = joint_j + R_frame(j) @ o_j

The offsets are measured per detector on the calibration renders
(``benchmarks/calibrate_detector.py``); :mod:`flex.fit` predicts keypoints this way, and
the simulated detector adds them before its noise. Generic over numpy arrays and torch
tensors.
"""
from __future__ import annotations

import numpy as np

from .skeleton import N_JOINTS, RIG_PARENTS, RIG_TO_H36M

#: (17,) rig joint whose global rotation carries each H36M keypoint's offset: the joint's
#: rig parent (the bone ending at the joint), the root itself for the pelvis
KEYPOINT_FRAME_JOINT: np.ndarray = np.array([max(RIG_PARENTS[r], 0) for r in RIG_TO_H36M])


def keypoint_frames(global_rot):
    """Global rig rotations (..., 20, 3, 3) -> the frame of each keypoint's offset (..., 17, 3, 3)."""
    if tuple(global_rot.shape[-2:]) != (3, 3) or global_rot.shape[-3] != len(RIG_PARENTS):
        raise ValueError(f"global_rot: expected (..., {len(RIG_PARENTS)}, 3, 3), got {tuple(global_rot.shape)}")
    return global_rot[..., KEYPOINT_FRAME_JOINT, :, :]


def offset_keypoints(joints3d, frames, offsets):
    """Where the detector's keypoints are: ``joints3d + frames @ offsets``.

    joints3d: (..., 17, 3) metres; frames: (..., 17, 3, 3) from :func:`keypoint_frames`
    (same frame of reference as joints3d); offsets: (17, 3) metres, in those frames.
    Returns (..., 17, 3) metres."""
    if tuple(offsets.shape) != (N_JOINTS, 3):
        raise ValueError(f"offsets: expected ({N_JOINTS}, 3) metres, got {tuple(offsets.shape)}")
    if tuple(joints3d.shape[-2:]) != (N_JOINTS, 3) or tuple(frames.shape[-3:]) != (N_JOINTS, 3, 3):
        raise ValueError(f"joints3d (..., {N_JOINTS}, 3) and frames (..., {N_JOINTS}, 3, 3) expected, "
                         f"got {tuple(joints3d.shape)} and {tuple(frames.shape)}")
    return joints3d + (frames @ offsets[..., None])[..., 0]


def _linearised_pinhole(points_world, K, R_cam_world, t_cam_world):
    """The pinhole linearised at each point, in metres at the point's depth.

    points_world (S, T, 17, 3); K, R_cam_world (C, T, 3, 3); t_cam_world (C, T, 3).
    Returns ``(uv, m_per_px, J)``: the projection (S, C, T, 17, 2) px, the metres per pixel
    at the point's depth ``z / fx`` (S, C, T, 17), and J (S, C, T, 17, 2, 3): d(u, v)/d(X_cam)
    times ``z / fx`` (pixels turned into metres at that depth)."""
    Xc = np.einsum("ctab,stjb->sctja", R_cam_world, points_world) + t_cam_world[None, :, :, None, :]
    z = Xc[..., 2]
    fx, fy = K[:, :, 0, 0][None, ..., None], K[:, :, 1, 1][None, ..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([fx * Xc[..., 0] / z + K[:, :, 0, 2][None, ..., None],
                       fy * Xc[..., 1] / z + K[:, :, 1, 2][None, ..., None]], -1)
        J = np.zeros(Xc.shape[:-1] + (2, 3))
        J[..., 0, 0] = 1.0
        J[..., 1, 1] = fy / fx
        J[..., 0, 2] = -Xc[..., 0] / z
        J[..., 1, 2] = -(fy / fx) * Xc[..., 1] / z
        m_per_px = np.where(z > 1e-3, z / fx, np.nan)
    return uv, m_per_px, J


def offset_observations(kp, joints3d_world, frames_world, K, R_cam_world, t_cam_world, use):
    """The linear equations that tie each keypoint's offset to one detection.

    Linearising the pinhole at the true joint, a detection ``u`` of keypoint j in a view
    gives ``A o_j = u - project(joint_j)`` with ``A`` (2, 3) = the projection's Jacobian x
    the keypoint's frame. Both sides are divided by the pixels per metre at the joint's
    depth (``f / z``), so residuals are in metres whatever the view's distance.

    kp: (S, C, T, 17, 2+) detections, pixels, with their true identities; joints3d_world
    (S, T, 17, 3) metres and frames_world (S, T, 17, 3, 3) the truth; K, R_cam_world
    (C, T, 3, 3) and t_cam_world (C, T, 3) the cameras (no lens distortion); use
    (S, C, T, 17) bool: the detections to learn from (e.g. visible joints only).
    Returns per keypoint ``(A (N_j, 2, 3), b (N_j, 2))``, metres."""
    kp = np.asarray(kp, dtype=float)
    uv, m_per_px, J = _linearised_pinhole(joints3d_world, K, R_cam_world, t_cam_world)
    RF = np.einsum("ctab,stjbd->sctjad", R_cam_world, frames_world)  # offset frame in camera axes
    A = J @ RF
    b = (kp[..., :2] - uv) * m_per_px[..., None]
    ok = use & np.isfinite(b).all(-1)
    return [(A[..., j, :, :][ok[..., j]], b[..., j, :][ok[..., j]]) for j in range(N_JOINTS)]


def shared_errors(kp, points_world, K, R_cam_world, t_cam_world, use, min_views: int = 3):
    """Split detections' 2D errors into the part every view shares and the rest.

    Linearising the pinhole at the true keypoint, the errors of one keypoint in the views
    of ``use`` (metres at its depth) are explained by one 3D displacement ``s`` (least
    squares: the error triangulated) plus a residual per view. Errors independent per view
    leave ``|s|`` about as large as one view's error (it is their average, through the
    views' geometry); errors the views agree on (a detector that infers the wrong pose)
    make ``|s|`` larger and the residuals smaller. Compare a detector with a simulation of
    independent errors on the same truth (benchmarks/calibrate_detector.py).

    kp: (S, C, T, 17, 2+) px with true identities; points_world (S, T, 17, 3) the true
    keypoints; cameras as :func:`offset_observations` (no lens distortion); use
    (S, C, T, 17) bool; min_views: views needed to solve for ``s``.
    Returns ``(s, err, resid)``: s (S, T, 17, 3) world metres (NaN where fewer views), the
    per-view error norm and residual norm (S, C, T, 17) metres (NaN outside ``use`` or
    where s is not solved)."""
    kp = np.asarray(kp, dtype=float)
    uv, m_per_px, J = _linearised_pinhole(points_world, K, R_cam_world, t_cam_world)
    Jw = J @ R_cam_world[None, :, :, None]                         # world metres -> metres at depth
    b = (kp[..., :2] - uv) * m_per_px[..., None]
    ok = use & np.isfinite(b).all(-1) & np.isfinite(Jw).all((-1, -2))
    w = ok[..., None, None].astype(float)
    Jw0, b0 = np.where(ok[..., None, None], Jw, 0.0), np.where(ok[..., None], b, 0.0)
    AtA = np.sum(w * np.swapaxes(Jw0, -1, -2) @ Jw0, axis=1)       # (S, T, 17, 3, 3)
    Atb = np.sum(np.swapaxes(Jw0, -1, -2) @ b0[..., None], axis=1)[..., 0]
    solved = (ok.sum(1) >= min_views) & (np.linalg.cond(AtA + 1e-12 * np.eye(3)) < 1e8)
    s = np.full(AtA.shape[:-1], np.nan)
    if solved.any():
        s[solved] = np.linalg.solve(AtA[solved], Atb[solved][..., None])[..., 0]
    err = np.where(ok, np.linalg.norm(b, axis=-1), np.nan)
    pred = (Jw @ np.nan_to_num(s)[:, None, ..., None])[..., 0]
    resid = np.where(ok & solved[:, None], np.linalg.norm(b - pred, axis=-1), np.nan)
    return s, np.where(solved[:, None], err, np.nan), resid


def robust_offsets(obs, scale_m: float = 0.05, gate_m: float = 0.5, iters: int = 10):
    """Each keypoint's offset from its equations (:func:`offset_observations`, pooled over
    sequences): Huber-weighted least squares (``scale_m``: where the weight starts to fall,
    metres; observations more than ``gate_m`` off, e.g. the other person's joint, are
    dropped), iterated ``iters`` times.

    Returns offsets (17, 3) metres and, per keypoint, the median residual norm before and
    after (17, 2) metres and the number of observations (17,)."""
    offsets = np.zeros((N_JOINTS, 3))
    resid = np.full((N_JOINTS, 2), np.nan)
    count = np.zeros(N_JOINTS, int)
    for j, (A, b) in enumerate(obs):
        keep = np.linalg.norm(b, axis=-1) < gate_m
        A, b = A[keep], b[keep]
        count[j] = len(b)
        if len(b) < 10:
            continue  # too few to say: no offset
        o = np.zeros(3)
        for _ in range(iters):
            r = np.linalg.norm(b - A @ o, axis=-1)
            w = np.minimum(1.0, scale_m / np.maximum(r, 1e-9))
            lhs = np.einsum("n,nai,naj->ij", w, A, A) + 1e-9 * np.eye(3)
            o = np.linalg.solve(lhs, np.einsum("n,nai,na->i", w, A, b))
        offsets[j] = o
        resid[j] = np.median(np.linalg.norm(b, axis=-1)), np.median(np.linalg.norm(b - A @ o, axis=-1))
    return offsets, resid, count
