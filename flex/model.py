"""FLEX: extrinsic-parameter-free multi-view motion reconstruction (Gordon, Raab et al.,
ECCV 2022), our own PyTorch implementation.

Shapes: B batch, K views, T frames, J = 17 input joints, W width (channels).
Input: normalised 2D joints with confidence (B, K, T, J, 3) and a per-frame log size
feature (B, K, T) (see :mod:`flex.normalize`); ``view_mask`` (B, K, T) says which views
exist in which frame. Nothing about cameras is ever given to the network.

* F_Q / F_S (:class:`MultiViewFusion`): per-view channel expansion, three parallel
  temporal convolutions (kernels 5, 3, 1), then multi-head attention over the views with
  a learned fusion-view token that queries all views of a frame. Every view is processed
  by the same weights and attention pools over an unordered set, so the fused features do
  not depend on view order (the release's circular padding over a fixed K=4 did).
  With ``FlexConfig.view_mixing`` the fusion is early, as the paper's: every temporal
  convolution of F_Q / F_S also convolves the mean over the present views, so a view's
  features depend on the others before the attention (the order-free form of the paper's
  multi-view convolution); ``fusion_blocks`` stacks such blocks. Without it (the weights up
  to run 7) views meet only in the attention pooling, which is late fusion.
* E_Q: shared local rotations (14 rotating rig joints), 2 foot-contact logits per frame;
  per view and frame, a root rotation and a scale-free log root depth.
* E_S: one symmetric skeleton (10 bone lengths) per sequence (adaptive max-pool over time).
* FK: :func:`geometry.kinematics.forward_kinematics` on the rig -> root-relative 3D joints
  in each view's subject-centred frame: the camera turned to look at the root
  (:func:`geometry.camera.subject_frame_rotation`). Root-centred 2D (weak perspective, no
  intrinsics) says how a body is turned relative to the ray that sees it, not relative to
  the optical axis, so that is the frame FLEX can recover; with intrinsics,
  :meth:`flex.api.FlexOutput.to_camera_frame` turns it into the camera frame.
* D: one least-squares discriminator per rotating joint on temporal rotation differences.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from geometry.kinematics import forward_kinematics_matrices
from geometry.rotations import matrix_to_rot6d, quat_normalize, quat_to_matrix, rot6d_to_matrix
from geometry.skeleton import MEAN_BONES_1P75, N_BONES, N_JOINTS, N_RIG, RIG_ROTATING, RIG_TO_H36M

#: rig joints whose local rotation is predicted (all rotating joints except the root)
PRED_JOINTS = tuple(j for j in RIG_ROTATING if j != 0)
N_PRED = len(PRED_JOINTS)  # 14


@dataclass
class FlexConfig:
    """Network hyper-parameters."""

    width: int = 128          #: channels W (paper: 1024); 128 trains at ~0.3 s/step on 2 CPU cores
    heads: int = 8            #: attention heads over views
    dropout: float = 0.25     #: dropout after each temporal convolution (paper: 0.25)
    disc_width: int = 16      #: channels per joint in each discriminator
    #: early fusion (the paper's multi-view convolution, made order-free): each temporal
    #: convolution of F_Q / F_S also sees the mean of all present views' features, so a
    #: view's features depend on the others before attention pools them. False = the
    #: weights up to run 7 (views meet only in the attention pooling, i.e. late fusion).
    view_mixing: bool = False
    fusion_blocks: int = 1    #: temporal blocks in F_Q / F_S before the attention over views

    def to_dict(self) -> dict:
        return asdict(self)


def _branch(c_in: int, c_out: int, k: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(c_in, c_out, k, padding=k // 2), nn.BatchNorm1d(c_out),
                         nn.LeakyReLU(0.2), nn.Dropout(dropout))


class TemporalBlock(nn.Module):
    """Three parallel temporal convolutions (5, 3, 1) summed, with a residual.

    With ``view_mixing`` the input is K views of B sequences, (B*K, C, T), and each
    branch adds a convolution of the mean over the present views (``view_mask`` (B, K, T))
    before its normalisation: the permutation-equivariant form of a convolution that spans
    views. The mixing convolutions start at zero, so a block starts as the block without it."""

    KERNELS = (5, 3, 1)

    def __init__(self, c: int, dropout: float, view_mixing: bool = False):
        super().__init__()
        self.branches = nn.ModuleList([_branch(c, c, k, dropout) for k in self.KERNELS])
        self.mix = None
        if view_mixing:
            self.mix = nn.ModuleList([nn.Conv1d(c, c, k, padding=k // 2, bias=False) for k in self.KERNELS])
            for conv in self.mix:
                nn.init.zeros_(conv.weight)

    def forward(self, x, view_mask=None):  # x (N, C, T); N = B*K with view mixing
        if self.mix is None:
            return x + sum(b(x) for b in self.branches)
        B, K, T = view_mask.shape
        m = view_mask.to(x.dtype)[:, :, None, :]  # (B, K, 1, T)
        xv = x.reshape(B, K, -1, T)
        mean = (xv * m).sum(1) / m.sum(1).clamp_min(1.0)  # (B, C, T) over present views
        out = x
        for branch, mix in zip(self.branches, self.mix):
            h = branch[0](x).reshape(B, K, -1, T) + mix(mean)[:, None]
            out = out + branch[1:](h.reshape(B * K, -1, T))
        return out


def is_grown_layer(name: str) -> bool:
    """Whether a parameter name belongs to a layer that starts as the identity (view mixing,
    extra fusion blocks): weights from a network without them may lack exactly these."""
    return ".mix." in name or ".extra." in name


def _identity_block(block: TemporalBlock) -> TemporalBlock:
    """Zero each branch's output (its normalisation's scale and shift): the block starts
    as the identity, so it can be added to trained weights without changing their output."""
    for branch in block.branches:
        nn.init.zeros_(branch[1].weight)
        nn.init.zeros_(branch[1].bias)
    return block


class MultiViewFusion(nn.Module):
    """F_Q / F_S: views (B, K, C_in, T) -> fused (B, W, T) and per-view (B, K, W, T)."""

    def __init__(self, c_in: int, width: int, heads: int, dropout: float, view_mixing: bool = False,
                 blocks: int = 1):
        super().__init__()
        self.expand = nn.Conv1d(c_in, width, 1)
        self.temporal = TemporalBlock(width, dropout, view_mixing)
        self.extra = nn.ModuleList([_identity_block(TemporalBlock(width, dropout, view_mixing))
                                    for _ in range(blocks - 1)])
        self.fusion_token = nn.Parameter(torch.randn(width) * 0.02)
        self.attn = nn.MultiheadAttention(width, heads, batch_first=True)
        self.norm = nn.LayerNorm(width)

    def forward(self, x, view_mask):
        B, K, C, T = x.shape
        h = self.temporal(self.expand(x.reshape(B * K, C, T)), view_mask)  # (B*K, W, T)
        for block in self.extra:
            h = block(h, view_mask)
        W = h.shape[1]
        per_view = h.reshape(B, K, W, T)
        tokens = per_view.permute(0, 3, 1, 2).reshape(B * T, K, W)
        q = self.fusion_token.expand(B * T, 1, W)
        keys = torch.cat([q, tokens], dim=1)
        absent = ~view_mask.permute(0, 2, 1).reshape(B * T, K)
        pad = torch.cat([torch.zeros(B * T, 1, dtype=torch.bool, device=x.device), absent], dim=1)
        fused, _ = self.attn(q, keys, keys, key_padding_mask=pad)
        fused = self.norm(fused[:, 0] + q[:, 0]).reshape(B, T, W).permute(0, 2, 1)
        return fused, per_view


class Head(nn.Module):
    """Temporal block then a 1x1 convolution to ``c_out`` channels: (N, C, T) -> (N, c_out, T)."""

    def __init__(self, c_in: int, width: int, c_out: int, dropout: float):
        super().__init__()
        self.inp = nn.Conv1d(c_in, width, 1)
        self.block = TemporalBlock(width, dropout)
        self.out = nn.Conv1d(width, c_out, 1)

    def forward(self, x):
        return self.out(self.block(self.inp(x)))


@dataclass
class FlexRaw:
    """Network outputs of a batch (torch tensors).

    local_quats (B, T, 20, 4) shared local rig rotations (root entry = identity);
    root_rot (B, K, T, 3, 3) root rotation matrix in each view's subject-centred frame;
    log_depth (B, K, T) scale-free log root depth (see flex.normalize);
    contact_logits (B, T, 2); bones (B, 10) metres; joints3d (B, K, T, 17, 3) metres,
    root-relative, subject-centred frame of each view.
    """

    local_quats: torch.Tensor
    root_rot: torch.Tensor
    log_depth: torch.Tensor
    contact_logits: torch.Tensor
    bones: torch.Tensor
    joints3d: torch.Tensor


class Flex(nn.Module):
    """The generator: F_Q, E_Q, F_S, E_S and the FK layer."""

    def __init__(self, cfg: FlexConfig = FlexConfig()):
        super().__init__()
        self.cfg = cfg
        W, c_in = cfg.width, N_JOINTS * 3 + 1
        self.F_Q = MultiViewFusion(c_in, W, cfg.heads, cfg.dropout, cfg.view_mixing, cfg.fusion_blocks)
        self.E_Q = Head(W, W, N_PRED * 4 + 2, cfg.dropout)
        self.E_root = Head(2 * W, W, 6 + 1, cfg.dropout)  # per view: root rotation (6D) + log depth
        self.F_S = MultiViewFusion(c_in, W, cfg.heads, cfg.dropout, cfg.view_mixing, cfg.fusion_blocks)
        self.E_S = nn.Sequential(TemporalBlock(W, cfg.dropout), TemporalBlock(W, cfg.dropout))
        self.E_S_out = nn.Linear(W, N_BONES)
        self.register_buffer("mean_bones", torch.tensor(MEAN_BONES_1P75, dtype=torch.float32))
        # body axes -> camera axes for an upright person facing the camera: X -> -x, Y -> -z, Z -> -y
        facing = torch.tensor([[-1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0]])
        self.register_buffer("root6d_bias", matrix_to_rot6d(facing))

    def forward(self, x, log_size, view_mask) -> FlexRaw:
        """x (B, K, T, 17, 3) normalised 2D + confidence; log_size (B, K, T); view_mask (B, K, T) bool."""
        B, K, T, J, _ = x.shape
        feats = torch.cat([x.reshape(B, K, T, J * 3), log_size[..., None]], dim=-1)
        feats = feats * view_mask[..., None]
        feats = feats.permute(0, 1, 3, 2)  # (B, K, C, T)
        fq, views = self.F_Q(feats, view_mask)
        eq = self.E_Q(fq).float()  # (B, 4*14 + 2, T); fp32 after a bf16 autocast (flex.train --bf16)
        root_in = torch.cat([views, fq[:, None].expand(B, K, -1, T)], dim=2).reshape(B * K, -1, T)
        r = self.E_root(root_in).float().reshape(B, K, 7, T).permute(0, 1, 3, 2)
        fs, _ = self.F_S(feats, view_mask)
        fs = self.E_S(fs).float()
        with torch.autocast(device_type=x.device.type, enabled=False):  # rotations and FK stay fp32
            return self._to_skeleton(view_mask, eq, r, fs)

    def _to_skeleton(self, view_mask, eq, r, fs) -> FlexRaw:
        """The heads' outputs (eq (B, 4*14 + 2, T), r (B, K, T, 7), fs (B, W, T)) to rotations,
        bones and joints (fp32)."""
        B, K, T = view_mask.shape
        q_shared = eq[:, : N_PRED * 4].reshape(B, N_PRED, 4, T).permute(0, 3, 1, 2)
        contact_logits = eq[:, N_PRED * 4:].permute(0, 2, 1)
        # root rotation in the continuous 6D representation (Zhou et al. 2019): typical
        # body-to-camera rotations are ~180 deg from identity, where a quaternion offset
        # from identity is badly conditioned; biased toward "upright, facing the camera"
        root_rot = rot6d_to_matrix(r[..., :6] + self.root6d_bias)  # (B, K, T, 3, 3)
        log_depth = r[..., 6]
        ident = torch.tensor([1.0, 0, 0, 0], device=eq.device, dtype=eq.dtype)
        frame_ok = view_mask.any(dim=1)[:, None, :]  # (B, 1, T)
        pooled = torch.where(frame_ok, fs, torch.full_like(fs, -1e4)).amax(dim=-1)
        bones = self.mean_bones * torch.exp(0.3 * torch.tanh(self.E_S_out(pooled)))  # +-35% of the mean adult
        local = torch.zeros(B, T, N_RIG, 4, device=eq.device, dtype=eq.dtype)
        local[..., 0] = 1.0
        local[:, :, list(PRED_JOINTS)] = quat_normalize(q_shared + ident)
        joints3d = self.fk(local, root_rot, bones)
        return FlexRaw(local, root_rot, log_depth, contact_logits, bones, joints3d)

    @staticmethod
    def fk(local_quats, root_rot, bones):
        """Root-relative H36M joints (B, K, T, 17, 3) in each view's frame (the root rotations'
        frame: for FLEX the subject-centred frame of each view), from the
        shared local quaternions (B, T, 20, 4), per-view root rotation matrices
        (B, K, T, 3, 3) and bone lengths (B, 10)."""
        return Flex.fk_matrices(quat_to_matrix(local_quats), root_rot, bones)

    @staticmethod
    def fk_matrices(local_rot, root_rot, bones):
        """As :meth:`fk` with local rotation matrices (B, T, 20, 3, 3)."""
        B, K, T = root_rot.shape[:3]
        Rl = local_rot[:, None].expand(B, K, T, N_RIG, 3, 3)
        Rl = torch.cat([root_rot[..., None, :, :], Rl[..., 1:, :, :]], dim=-3)
        pos, _ = forward_kinematics_matrices(Rl, bones[:, None, None, :].expand(B, K, T, N_BONES))
        return pos[..., list(RIG_TO_H36M), :]


class JointDiscriminators(nn.Module):
    """One small temporal discriminator per rotating joint (grouped convolutions), on the
    temporal differences of that joint's local quaternion: (B, T, 20, 4) -> (B, 14, T-1)."""

    def __init__(self, cfg: FlexConfig = FlexConfig()):
        super().__init__()
        g, w = N_PRED, cfg.disc_width
        self.net = nn.Sequential(
            nn.Conv1d(4 * g, w * g, 3, padding=1, groups=g), nn.LeakyReLU(0.2),
            nn.Conv1d(w * g, w * g, 3, padding=1, groups=g), nn.LeakyReLU(0.2),
            nn.Conv1d(w * g, g, 1, groups=g),
        )

    def forward(self, local_quats):
        q = local_quats[:, :, list(PRED_JOINTS)]  # (B, T, 14, 4)
        # q and -q are one rotation: align signs frame to frame before differencing
        dots = (q[:, 1:] * q[:, :-1]).sum(-1, keepdim=True)
        q1 = torch.where(dots < 0, -q[:, 1:], q[:, 1:])
        d = (q1 - q[:, :-1]).permute(0, 2, 3, 1).reshape(q.shape[0], 4 * N_PRED, -1)
        return self.net(d)
