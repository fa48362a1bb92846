"""3D pose metrics, one implementation for the evaluator, the benchmarks and the calibrated
check of ``flex.video --calib`` (``flex.people.calibrated``).

All inputs are root-relative joints ``(..., T, J, 3)`` in metres (one sequence per leading
index); results are in millimetres unless stated. ``valid`` masks (..., T) (or (..., T, J))
select frames/joints that count; missing predictions are the caller's coverage figure,
never filled here.
"""
from __future__ import annotations

import numpy as np

from geometry.skeleton import bone_rescale_factor, bone_vectors, frame_mask  # noqa: F401 (bone_rescale_factor re-exported)

def _mask(err, valid):
    if valid is None:
        return float(np.mean(err))
    v = np.broadcast_to(valid if valid.ndim == err.ndim else valid[..., None], err.shape)
    if not v.any():
        return float("nan")
    return float(err[v].mean())


def per_joint_error(pred, gt):
    """Euclidean error (..., T, J) metres."""
    return np.linalg.norm(np.asarray(pred, float) - np.asarray(gt, float), axis=-1)


def scale_to_gt_bones(pred, gt, valid=None):
    """Rescale each sequence once so its mean bone length over the ``valid`` frames equals the
    ground truth's (the paper's evaluation: absolute size is unobservable without intrinsics)."""
    return np.asarray(pred, float) * bone_rescale_factor(pred, gt, valid)[..., None, None, None]


def mpjpe(pred, gt, valid=None) -> float:
    """Protocol #1 MPJPE (mm), as the paper evaluated it (one rescale per sequence to the
    ground truth's mean bone length)."""
    return 1000.0 * _mask(per_joint_error(scale_to_gt_bones(pred, gt, valid), gt), valid)


def mpjpe_metric(pred, gt, valid=None) -> float:
    """MPJPE (mm) of the method's own metric output, no rescaling."""
    return 1000.0 * _mask(per_joint_error(pred, gt), valid)


def n_mpjpe(pred, gt, valid=None) -> float:
    """N-MPJPE (mm): least-squares optimal scale per sequence, fitted on the valid frames."""
    p, g = np.asarray(pred, float), np.asarray(gt, float)
    v = frame_mask(valid, p.shape)
    w = np.ones(p.shape[:-2]) if v is None else v.astype(float)
    pw, gw = np.where(w[..., None, None] > 0, p, 0.0), np.where(w[..., None, None] > 0, g, 0.0)
    k = (pw * gw).sum(axis=(-1, -2, -3)) / np.maximum((pw * pw).sum(axis=(-1, -2, -3)), 1e-12)
    return 1000.0 * _mask(per_joint_error(p * k[..., None, None, None], g), valid)


def procrustes_align(pred, gt):
    """Per-frame similarity Procrustes (rotation without reflection, scale, translation)
    of pred (..., J, 3) onto gt; returns the aligned prediction."""
    p, g = np.asarray(pred, float), np.asarray(gt, float)
    mp, mg = p.mean(-2, keepdims=True), g.mean(-2, keepdims=True)
    p0, g0 = p - mp, g - mg
    H = np.swapaxes(p0, -1, -2) @ g0
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1
    D[..., 1, 1] = 1
    D[..., 2, 2] = d
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)  # reflection-corrected
    diag = np.stack([np.ones_like(d), np.ones_like(d), d], axis=-1)
    scale = (S * diag).sum(-1) / np.maximum((p0 ** 2).sum(axis=(-1, -2)), 1e-12)
    return scale[..., None, None] * (p0 @ np.swapaxes(R, -1, -2)) + mg


def pa_mpjpe(pred, gt, valid=None) -> float:
    """PA-MPJPE (mm): per-frame similarity Procrustes, reflection-corrected."""
    return 1000.0 * _mask(per_joint_error(procrustes_align(pred, gt), gt), valid)


def accel_error(pred, gt, fps: float | None = None, valid=None):
    """Acceleration error: mean |second difference| of pred minus gt over joints.
    Returns mm/frame^2, or (mm/frame^2, mm/s^2) when ``fps`` is given. ``valid`` (..., T)
    frames; a second difference counts only if its three frames are valid."""
    p, g = np.asarray(pred, float), np.asarray(gt, float)
    a = np.linalg.norm((p[..., 2:, :, :] - 2 * p[..., 1:-1, :, :] + p[..., :-2, :, :])
                       - (g[..., 2:, :, :] - 2 * g[..., 1:-1, :, :] + g[..., :-2, :, :]), axis=-1)
    v = None if valid is None else (valid[..., 2:] & valid[..., 1:-1] & valid[..., :-2])
    per_frame2 = 1000.0 * _mask(a, v)
    return per_frame2 if fps is None else (per_frame2, per_frame2 * fps * fps)


def bone_lengths(j):
    """Per-frame lengths (..., T, 16) metres of the 16 H36M bones."""
    return np.linalg.norm(bone_vectors(np.asarray(j, float)), axis=-1)


def bone_length_error(pred, gt, valid=None) -> float:
    """Mean absolute bone-length error (mm) per bone and frame (metric output)."""
    return 1000.0 * _mask(np.abs(bone_lengths(pred) - bone_lengths(gt)), valid)


def bone_length_std(pred, valid=None) -> float:
    """Mean over bones of the std over time of each bone's length (mm); 0 for a rig."""
    b = bone_lengths(pred)
    if valid is not None:
        b = np.where(valid[..., None], b, np.nan)
    return 1000.0 * float(np.nanmean(np.nanstd(b, axis=-2)))


def pck3d(pred, gt, threshold_mm: float = 150.0, valid=None) -> float:
    """Share of joints within ``threshold_mm`` (after the paper's bone rescale)."""
    e = 1000.0 * per_joint_error(scale_to_gt_bones(pred, gt, valid), gt)
    return _mask((e <= threshold_mm).astype(float), valid)


def auc(pred, gt, max_mm: float = 150.0, steps: int = 31, valid=None) -> float:
    """Area under the PCK3D curve over thresholds 0..max_mm (normalised to [0, 1])."""
    ts = np.linspace(0.0, max_mm, steps)
    return float(np.mean([pck3d(pred, gt, t, valid) for t in ts]))
