"""Reconstruction methods compared in the report, all on the same tracked detections.

* ``flex``: the bundled FLEX model on all views (no camera parameters).
* ``flex_fit``: the same, followed by the multi-view 2D fit of :mod:`flex.fit` (still no
  camera parameters).
* ``triangulation`` with exact cameras, and with extrinsics perturbed by 3% / 4% (the
  paper's protocol): confidence-weighted DLT (eval.triangulate), not extrinsic-free.
* ``averaged monocular``: FLEX on each view alone; the K runs' shared rotations and bone
  lengths averaged, each view keeping its own root rotation (the paper's weaker variant).

Every method returns root-relative joints (C, T, 17, 3) metres. Scoring happens in each
view's subject-centred frame (:func:`geometry.camera.subject_frame_rotation` of the true
root): FLEX predicts in it; methods that know the cameras predict in the camera frame and
are turned by the same rotation as the ground truth (which leaves their errors unchanged).
"""
from __future__ import annotations

import numpy as np
import torch

from geometry.camera import world_to_camera_root_relative
from geometry.kinematics import forward_kinematics_matrices
from geometry.rotations import quat_normalize, quat_to_matrix
from geometry.skeleton import rig_to_h36m

from .triangulate import triangulation_baseline


def per_view_fk(local_quats, root_rot, bones) -> np.ndarray:
    """Root-relative H36M joints (C, T, 17, 3) from shared local rig quaternions (T, 20, 4),
    per-view root rotation matrices (C, T, 3, 3) and bone lengths (10,): each view's body
    is the shared pose turned by its own root rotation. The same FK (and float32 torch
    arithmetic) as FLEX's output layer, :func:`geometry.kinematics.forward_kinematics_matrices`
    on the rig then the H36M joints; flex.api has no public FK, so this calls the geometry
    layer FLEX itself calls rather than the model's internal ``Flex.fk``."""
    with torch.no_grad():
        local = quat_to_matrix(torch.tensor(local_quats, dtype=torch.float32))  # (T, 20, 3, 3)
        roots = torch.tensor(root_rot, dtype=torch.float32)                     # (C, T, 3, 3)
        C, T = roots.shape[:2]
        rot = torch.cat([roots[..., None, :, :], local[None, :, 1:].expand(C, T, -1, 3, 3)], dim=-3)
        b = torch.tensor(bones, dtype=torch.float32).expand(C, T, -1)
        pos, _ = forward_kinematics_matrices(rot, b)
    return rig_to_h36m(pos).numpy().astype(float)


def averaged_monocular(model, kp):
    """K single-view FLEX runs fused late: sign-aligned mean of the shared local rotations,
    mean bone lengths, FK with each run's own root rotation -> (C, T, 17, 3). A view without
    any detection of the subject has no run: NaN there."""
    C = kp.shape[0]
    seen = [k for k in range(C) if (np.nan_to_num(kp[k, ..., 2]) > 0).any()]
    out = np.full(kp.shape[:2] + (17, 3), np.nan)
    if not seen:
        return out
    runs = [model.reconstruct(kp[k:k + 1]) for k in seen]
    q = np.stack([r.rotations for r in runs])  # (K, T, 20, 4)
    q = np.where(np.sum(q * q[:1], -1, keepdims=True) < 0, -q, q)
    q = quat_normalize(q.mean(0))
    bones = np.mean([r.bones for r in runs], axis=0)
    roots = quat_to_matrix(np.stack([r.root_rotations[0] for r in runs]))  # (K, T, 3, 3)
    out[seen] = per_view_fk(q, roots, bones)
    return out


def triangulated_joints(kp, cams, rel_sigma: float, rng, robust: bool = False):
    """DLT triangulation (``robust``: two-view RANSAC, then DLT of the inliers) with exact
    (rel_sigma = 0) or perturbed extrinsics, expressed in each (true) camera frame,
    root-relative. Returns (C, T, 17, 3) and valid (T, 17)."""
    X, valid = triangulation_baseline(kp, cams, rel_sigma=rel_sigma, rng=rng, robust=robust)
    return world_to_camera_root_relative(X, cams["R"], cams["t"]), valid
