"""Multi-view 2D fit: refine a FLEX reconstruction against the 2D it was given.

FLEX (the network) lifts 2D to motion in one pass; it never checks that its answer
re-projects onto the input. This optional second stage does, still without any camera
parameter: it optimises the network's own output (shared local rotations, one skeleton,
each view's root rotation) so that, in every view, the skeleton projects onto that view's
2D joints, while staying smooth in time. With two or more views the views' depth
ambiguities cancel and the fit removes most of the network's error (4 held-out views, the
bundled weights: 48.7 -> 9.2 mm with exact 2D, 58.5 -> 28.7 mm with the ``ideal`` simulated
detector; ``benchmarks/flex_quality.py``, the model card); with one view it only sharpens
the 2D alignment (57.0 -> 41.5, 76.0 -> 66.4 mm).

Projection model, per view and frame, in the view's subject-centred frame (the frame FLEX
predicts in; see :func:`geometry.camera.subject_frame_rotation`): a pinhole looking at the
root, ``p = a * X_xy / (1 + X_z / d) + o``. The scale ``a`` and offset ``o`` are solved in
closed form (confidence-weighted least squares) at every step, so neither the focal length
nor the position of the person in the image is needed. The root distance ``d`` is
``f_k / (a * s_k)`` with one unknown focal length ``f_k`` per view (s_k the view's pixel
scale), initialised from a guessed subject distance (``depth_guess_m``) and fitted:
perspective is a small correction (about 10 mm of 2D misfit at 5 m for weak perspective
on this generator's data, 1-3 mm with the distance known) and a rough ``f_k`` captures most
of it.

Loss: confidence-weighted Geman-McClure on the 2D residual (robust to detector outliers:
swaps, snaps to the other person), in units of the view's 2D body size; joint acceleration
(with 2+ views robust, Charbonnier, so that fast true motion is not smoothed away, then a
few quadratic polishing steps that remove the jitter it leaves; one view: quadratic); small
pulls toward the network's rotations, bone lengths and the focal guess.
Adam on the 6D rotation representation.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from geometry.keypoints import keypoint_frames, offset_keypoints
from geometry.kinematics import forward_kinematics_matrices
from geometry.rotations import matrix_to_quat, matrix_to_rot6d, quat_to_matrix, rot6d_to_matrix
from geometry.skeleton import N_JOINTS, RIG_TO_H36M

from .model import PRED_JOINTS, FlexRaw


@dataclass
class FitConfig:
    """Settings of the fit (defaults chosen among 7 tried on the benchmark's held-out seeds
    20000-20003 and confirmed on 30000-30001; see the model card). The smoothness with 2+
    views (``w_smooth``, ``smooth_scale``, ``polish_iters``, ``w_smooth_polish``) was chosen
    again on 2026-12-18 on the real path's validation sequences (BlazePose, true
    identities, 8 sequences of seeds 21000-22001; docs/real_detector.md): a quadratic
    acceleration term only trades jitter for lag (weight 0.03 / 0.1 / 0.3 / 1: 61.8 / 61.8 /
    66.2 / 73.4 mm; dances want less, boxing more); a robust one alone fits fast motion
    (60.0 mm) but leaves jitter (acceleration error 4.7 -> 7.7 mm / frame^2); robust, then
    quadratic polishing steps: 60.3 mm and 4.4 mm / frame^2 (exact 2D 14.8 -> 11.0 mm,
    3.2 -> 2.8; the quadratic term alone with the same 400 steps: 60.8 mm, 4.8)."""

    iters: int = 300             #: Adam steps (+ polish_iters with 2+ views; 600 quadratic: ~2 mm better with exact 2D, no better with sim)
    lr: float = 0.02             #: Adam learning rate (6D rotations, log bones, log focal)
    robust_scale: float = 0.2    #: Geman-McClure scale, in units of the view's RMS 2D body size
    #: graduated non-convexity: the Geman-McClure scale starts at this many body sizes and
    #: shrinks geometrically to ``robust_scale`` over the first ``anneal_iters`` steps, so
    #: 2D that is far from the network's guess (a limb it put on the wrong side) first pulls
    #: the pose, and only then are the residuals still large treated as outliers; None: the
    #: scale is ``robust_scale`` from the start (before 2026-12-19). Chosen on validation
    #: (start 0.6 / 1 / 2 / 4, and 2 over 250 steps; docs/real_detector.md): FLEX + fit,
    #: true identities, the 6 calibration sequences, BlazePose 62.2 -> 61.6 mm, exact 2D
    #: 11.4 -> 11.0; held-out real mocap (validation clips), exact 2D 28.7 -> 28.1, sim 44.6 -> 43.7
    robust_scale_start: float | None = 2.0
    anneal_iters: int = 150
    #: joint acceleration term, 2+ views (per view, x 1e4, (m / frame^2)^2 for small accelerations):
    #: Charbonnier, ``2 c^2 (sqrt(1 + a^2 / c^2) - 1)`` with ``c = smooth_scale`` m / frame^2, so
    #: quadratic for jitter and linear for a punch or a spin (true accelerations reach
    #: 0.03-0.06 m / frame^2 at 25 fps, p99 of the validation scenes): fast motion is not
    #: smoothed away with the jitter; None: quadratic
    w_smooth: float = 0.3
    smooth_scale: float | None = 0.005
    #: then, 2+ views, this many more steps with a quadratic acceleration term of weight
    #: w_smooth_polish: the robust term leaves jitter in the slow parts; these remove it
    polish_iters: int = 100
    w_smooth_polish: float = 0.1
    w_smooth_one_view: float = 0.3  #: a single view's quadratic term (all ``iters``), where nothing else constrains depth
    w_prior: float = 0.01        #: squared 6D distance from the network's local rotations
    w_bones: float = 0.1         #: squared log change of each bone length (proportions; the size is the network's)
    w_focal: float = 0.01        #: squared log change of each view's focal length from its guess
    depth_guess_m: float = 5.0   #: subject distance that initialises each view's focal length
    #: (17, 3) metres or None: where the detector puts each keypoint relative to the rig's
    #: joint, in the frame of the bone ending at it (:mod:`geometry.keypoints`; measured per
    #: detector by ``benchmarks/calibrate_detector.py``). The fit then matches the 2D with
    #: those markers and returns the joints; None: the keypoints are the joints
    keypoint_offsets: object = None


def align_scale_offset(P, x, w):
    """Closed-form 2D similarity without rotation: the scale a and offset o minimising
    sum_j w_j |a P_j + o - x_j|^2 over the joints of each view-frame.

    P, x: (..., J, 2); w: (..., J) >= 0. Returns the residual a P + o - x (..., J, 2) and
    a (...,). View-frames with no weight get a = 0 and a zero residual."""
    ws = w.sum(-1, keepdim=True).clamp_min(1e-6)
    Pc = P - (w[..., None] * P).sum(-2, keepdim=True) / ws[..., None]
    xc = x - (w[..., None] * x).sum(-2, keepdim=True) / ws[..., None]
    a = (w * (Pc * xc).sum(-1)).sum(-1) / (w * (Pc ** 2).sum(-1)).sum(-1).clamp_min(1e-6)
    seen = (w.sum(-1) > 0)[..., None, None]
    return torch.where(seen, a[..., None, None] * Pc - xc, torch.zeros_like(xc)), a


def fit_to_views(raw: FlexRaw, x, log_scale, cfg: FitConfig = FitConfig()) -> FlexRaw:
    """Refine one network output (batch size 1) against its normalised 2D.

    raw: the network's output for (1, K, T); x: (1, K, T, 17, 3) normalised 2D + confidence
    and log_scale (1, K) from :func:`flex.normalize.normalize_views`.
    Returns a FlexRaw with fitted local_quats, root_rot, bones and joints3d (log_depth and
    contact_logits are the network's).

    Runs on one intra-op thread (restored afterwards): its tensors are small, a second
    thread does not make it faster, and two processes each spinning two threads on a
    2-core machine were measured ~10x slower."""
    n_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _fit(raw, x, log_scale, cfg)
    finally:
        torch.set_num_threads(n_threads)


def _fit(raw: FlexRaw, x, log_scale, cfg: FitConfig) -> FlexRaw:
    """The fit itself (:func:`fit_to_views`)."""
    if raw.joints3d.shape[0] != 1:
        raise ValueError(f"fit_to_views refines one sequence at a time; got a batch of {raw.joints3d.shape[0]}")
    xy, w = x[0, ..., :2].detach(), x[0, ..., 2].detach()  # (K, T, 17, 2), (K, T, 17)
    K, T = xy.shape[:2]
    s = torch.exp(log_scale[0]).detach()[:, None]  # (K, 1) pixels per normalised unit
    seen = w.sum(-1) > 0  # (K, T)
    idx = list(PRED_JOINTS)
    with torch.no_grad():
        local0 = matrix_to_rot6d(quat_to_matrix(raw.local_quats[0, :, idx]))  # (T, 14, 6)
        root0 = matrix_to_rot6d(raw.root_rot[0])  # (K, T, 6)
        bones0 = raw.bones[0]
    local6 = local0.clone().requires_grad_(True)
    root6 = root0.clone().requires_grad_(True)
    log_bones = torch.zeros_like(bones0, requires_grad=True)
    log_focal = torch.zeros(K, 1, requires_grad=True)
    opt = torch.optim.Adam([local6, root6, log_bones, log_focal], lr=cfg.lr)
    eye = torch.eye(3).expand(T, 20, 3, 3)

    offsets = None
    if cfg.keypoint_offsets is not None:
        offsets = torch.as_tensor(cfg.keypoint_offsets, dtype=bones0.dtype)
        if tuple(offsets.shape) != (N_JOINTS, 3) or not bool(torch.isfinite(offsets).all()):
            raise ValueError(f"FitConfig.keypoint_offsets: expected ({N_JOINTS}, 3) finite metres, got {tuple(offsets.shape)}")

    def pose():
        local = eye.clone()
        local[:, idx] = rot6d_to_matrix(local6)
        # 2D fixes proportions, not size (the closed-form scale absorbs it): the fit keeps
        # the network's overall size (mean log change 0) and changes proportions only
        bones = bones0 * torch.exp(log_bones - log_bones.mean())
        # FK once in the body frame (root rotation = identity: the root is not predicted,
        # local[:, 0] stays I), then each view's root rotation: K times cheaper than FK per view
        pos, g_rot = forward_kinematics_matrices(local, bones)  # (T, 20, 3), (T, 20, 3, 3)
        body = pos[:, list(RIG_TO_H36M)]  # (T, 17, 3) joints
        marks = body if offsets is None else offset_keypoints(body, keypoint_frames(g_rot), offsets)
        R_root = rot6d_to_matrix(root6)
        X = torch.einsum("ktij,tnj->ktni", R_root, body)
        X_kp = X if offsets is None else torch.einsum("ktij,tnj->ktni", R_root, marks)
        return X, X_kp, local, bones

    focal0 = None
    w_smooth = cfg.w_smooth if K > 1 else cfg.w_smooth_one_view
    n_polish = cfg.polish_iters if K > 1 else 0
    robust_c2 = float(cfg.smooth_scale) ** 2 if K > 1 and cfg.smooth_scale is not None else None
    for it in range(cfg.iters + n_polish):
        polishing = it >= cfg.iters
        X, X_kp, _, _ = pose()  # (K, T, 17, 3) metres, subject-centred frames: joints, keypoints
        _, a = align_scale_offset(X_kp[..., :2], xy, w)  # weak perspective first: a (K, T) units / metre
        a = a.detach().clamp_min(1e-3)
        if focal0 is None:  # focal length (px) that puts the subject at depth_guess_m
            a_seen = torch.where(seen, a * s, torch.full_like(a, float("nan")))
            focal0 = (cfg.depth_guess_m * torch.nanmedian(a_seen, dim=1).values)[:, None]
            focal0 = torch.where(torch.isfinite(focal0), focal0, torch.ones_like(focal0))
        depth = (focal0 * torch.exp(log_focal) / (a * s)).clamp(0.5, 100.0)  # (K, T) metres
        persp = (1.0 + X_kp[..., 2] / depth[..., None]).clamp_min(0.2)
        res, _ = align_scale_offset(X_kp[..., :2] / persp[..., None], xy, w)
        r2 = (res ** 2).sum(-1)
        if cfg.robust_scale_start is not None and it < cfg.anneal_iters:
            frac = it / cfg.anneal_iters
            sig2 = (cfg.robust_scale_start ** (1.0 - frac) * cfg.robust_scale ** frac) ** 2
        else:
            sig2 = cfg.robust_scale ** 2
        loss_2d = 100.0 * (w * sig2 * r2 / (r2 + sig2)).sum() / w.sum().clamp_min(1e-6)
        acc = X[:, 2:] - 2 * X[:, 1:-1] + X[:, :-2]
        a2 = (acc ** 2).sum(-1)  # (K, T - 2, 17) squared joint acceleration, (m / frame^2)^2
        if robust_c2 is not None and not polishing:
            a2 = 2 * robust_c2 * (torch.sqrt(1 + a2 / robust_c2) - 1)  # Charbonnier: ~a^2 below the scale, ~2 c |a| above
        loss = (loss_2d + (cfg.w_smooth_polish if polishing else w_smooth) * 1e4 * a2.mean()
                + cfg.w_prior * ((local6 - local0) ** 2).sum(-1).mean()
                + cfg.w_bones * ((log_bones - log_bones.mean()) ** 2).sum() + cfg.w_focal * (log_focal ** 2).sum())
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        X, _, local, bones = pose()
        q = torch.from_numpy(matrix_to_quat(local.double().numpy())).to(raw.local_quats.dtype)
    return FlexRaw(local_quats=q[None], root_rot=rot6d_to_matrix(root6.detach())[None], log_depth=raw.log_depth,
                   contact_logits=raw.contact_logits, bones=bones[None], joints3d=X[None])
