"""FLEX losses (paper, "Losses"): L = L_P + 0.1 L_S + 1.0 L_GAN + 1.3 L_R + 0.5 L_F + 0.5 L_FC,
plus our L_Q (weight 1.0, set it to 0 for the paper's exact objective).

Positions enter L_P and L_FC in decimetres so that the paper's relative weights balance
against the least-squares GAN term (whose scale is ~0.25) at our error levels.

L_Q is not in the paper: our generator has exact rotation ground truth, and without it the
network settled, within the first thousand steps, into a degenerate split where the shared
hip/spine rotations absorb the body's orientation and the per-view root rotations stay
wrong (measured: 78 deg median root error at step 750, MPJPE flat at ~140 mm). L_Q supervises
the shared local rotations (quaternion distance 1 - |<q, q_gt>|) and each view's root
rotation (squared Frobenius distance of the matrices).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F

from geometry.rotations import quat_to_matrix

from .model import PRED_JOINTS, FlexRaw

R_ANKLE, L_ANKLE = 3, 6
DM = 10.0  # metres -> decimetres


@dataclass
class LossWeights:
    """Weights of the loss terms (defaults: the paper's)."""

    P: float = 1.0     #: 3D joints per view (camera frame, root-relative)
    S: float = 0.1     #: bone lengths
    GAN: float = 1.0   #: least-squares adversarial term on rotation differences
    R: float = 1.3     #: root depth
    F: float = 0.5     #: foot-contact labels
    FC: float = 0.5    #: foot velocity on contact frames
    Q: float = 1.0     #: rotation supervision (ours, not the paper's; 0 = the paper's objective)

    def to_dict(self):
        return asdict(self)


def generator_losses(out: FlexRaw, batch: dict, view_mask, log_scale, disc, w: LossWeights) -> dict:
    """All generator terms (tensors) and their weighted sum under key "total".

    batch: joints_subj (B, K, T, 17, 3) root-relative, in each view's subject-centred frame
    (the frame FLEX predicts in, see geometry.camera.subject_frame_rotation), bones (B, 10),
    log_zf (B, K, T), contact (B, T, 2), root_quat_subj (B, K, T, 4), rotations (B, T, 20, 4);
    for the foot-velocity term root_cam (B, K, T, 3) (metres, camera frame) and R_subj
    (B, K, T, 3, 3) camera -> subject-centred frame (that frame turns with the subject, so
    velocities are taken in the camera frame)."""
    m = view_mask.float()
    err = torch.linalg.norm(out.joints3d - batch["joints_subj"], dim=-1).mean(-1)  # (B, K, T) metres
    L_P = DM * (err * m).sum() / m.sum().clamp_min(1)
    L_S = F.mse_loss(DM * out.bones, DM * batch["bones"])
    target_depth = batch["log_zf"] + log_scale[..., None]  # scale-free log depth
    L_R = (((out.log_depth - target_depth) ** 2) * m).sum() / m.sum().clamp_min(1)
    L_F = F.binary_cross_entropy_with_logits(out.contact_logits, batch["contact"])
    # predicted feet in camera frame: ground-truth root path + predicted root-relative feet
    feet_subj = out.joints3d[..., [R_ANKLE, L_ANKLE], :]
    feet = torch.einsum("bktji,bktnj->bktni", batch["R_subj"], feet_subj) + batch["root_cam"][..., None, :]
    vel = torch.linalg.norm(feet[:, :, 1:] - feet[:, :, :-1], dim=-1)  # (B, K, T-1, 2)
    c = (batch["contact"][:, 1:] * batch["contact"][:, :-1])[:, None] * (m[:, :, 1:] * m[:, :, :-1])[..., None]
    L_FC = DM * (vel * c).sum() / c.sum().clamp_min(1)
    L_GAN = ((disc(out.local_quats) - 1.0) ** 2).mean()  # not detached: it trains the generator
    L_Q = out.local_quats.new_zeros(())
    if w.Q > 0 and "rotations" in batch and "root_quat_subj" in batch:
        idx = list(PRED_JOINTS)
        dot = (out.local_quats[:, :, idx] * batch["rotations"][:, :, idx]).sum(-1).abs()
        root_gt = quat_to_matrix(batch["root_quat_subj"])
        root_err = ((out.root_rot - root_gt) ** 2).sum((-1, -2))  # (B, K, T)
        L_Q = (1.0 - dot).mean() + (root_err * m).sum() / m.sum().clamp_min(1)
    total = w.P * L_P + w.S * L_S + w.GAN * L_GAN + w.R * L_R + w.F * L_F + w.FC * L_FC + w.Q * L_Q
    return {"total": total, "P": L_P, "S": L_S, "GAN": L_GAN, "R": L_R, "F": L_F, "FC": L_FC, "Q": L_Q}


def discriminator_loss(disc, real_quats, fake_quats) -> torch.Tensor:
    """Least squares: real -> 1, generated (detached here, for D's own update) -> 0."""
    return ((disc(real_quats) - 1.0) ** 2).mean() + (disc(fake_quats.detach()) ** 2).mean()
