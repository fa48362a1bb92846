"""Forward kinematics on the FLEX rig (see :mod:`geometry.skeleton`).

One implementation, generic over numpy arrays and torch tensors (differentiable), used
by the data generator, the FLEX network's FK layer and the evaluator.
"""
from __future__ import annotations

import numpy as np

from .rotations import quat_normalize, quat_to_matrix
from .skeleton import N_RIG, RIG_PARENTS, rig_rest_offsets


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def forward_kinematics_global(local_quats, bone_lengths, root_pos=None):
    """Local rig rotations -> global joint positions and global rotation matrices.

    Args:
        local_quats: (..., R, 4) unit quaternions wxyz, R = 20 rig joints; entry 0 is the
            root's global orientation, entry j rotates the offsets of j's children.
        bone_lengths: (10,) or (..., 10) metres, broadcast against the batch dims.
        root_pos: (..., 3) metres, root (pelvis) position; None = root at the origin.

    Returns:
        positions (..., R, 3) metres and global rotations (..., R, 3, 3).
    """
    if local_quats.shape[-2:] != (N_RIG, 4):
        raise ValueError(f"local_quats: expected (..., {N_RIG}, 4), got {tuple(local_quats.shape)}")
    return forward_kinematics_matrices(quat_to_matrix(quat_normalize(local_quats)), bone_lengths, root_pos)


def forward_kinematics_matrices(local_rot, bone_lengths, root_pos=None):
    """Forward kinematics from local rotation matrices (..., R, 3, 3) (otherwise as
    :func:`forward_kinematics_global`); lets a network predict rotations in any
    parameterisation (e.g. 6D) without converting to quaternions. Generic."""
    if local_rot.shape[-3:] != (N_RIG, 3, 3):
        raise ValueError(f"local_rot: expected (..., {N_RIG}, 3, 3), got {tuple(local_rot.shape)}")
    batch = local_rot.shape[:-3]
    rot = local_rot
    offsets = rig_rest_offsets(bone_lengths)  # (..., R, 3)
    torch_mode = _is_torch(local_rot)
    if torch_mode:
        import torch
        offsets = offsets.to(local_rot.dtype).expand(batch + (N_RIG, 3))
    else:
        offsets = np.broadcast_to(offsets, batch + (N_RIG, 3))
    g_rot = [None] * N_RIG
    g_pos = [None] * N_RIG
    for j in range(N_RIG):
        p = RIG_PARENTS[j]
        if p < 0:
            g_rot[j] = rot[..., j, :, :]
            if root_pos is None:
                g_pos[j] = offsets[..., j, :] * 0.0
            else:
                g_pos[j] = root_pos + offsets[..., j, :] * 0.0
        else:
            g_rot[j] = g_rot[p] @ rot[..., j, :, :]
            g_pos[j] = g_pos[p] + (g_rot[p] @ offsets[..., j, :, None])[..., 0]
    if torch_mode:
        return torch.stack(g_pos, dim=-2), torch.stack(g_rot, dim=-3)
    return np.stack(g_pos, axis=-2), np.stack(g_rot, axis=-3)


def forward_kinematics(local_quats, bone_lengths, root_pos=None):
    """Like :func:`forward_kinematics_global` but returns only positions (..., R, 3) m."""
    return forward_kinematics_global(local_quats, bone_lengths, root_pos)[0]


def rigid_matrix(R, p):
    """4x4 homogeneous transforms (..., 4, 4) from rotations (..., 3, 3) and translations (..., 3). numpy."""
    M = np.zeros(R.shape[:-2] + (4, 4))
    M[..., :3, :3] = R
    M[..., :3, 3] = p
    M[..., 3, 3] = 1.0
    return M
