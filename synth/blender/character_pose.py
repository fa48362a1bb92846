"""A user's own rigged character: the pose solver (numpy only, no Blender).

For every frame, each *mapped* bone (one per H36M joint) gets an armature-space target
matrix whose translation is our ground-truth joint, whose rest "head -> mapped child
head" direction points at our ground-truth child joint, whose twist follows our rig's
global frame, and which is scaled along the bone's own Y so the character's segment
length equals the subject's bone length. :func:`solve_pose` turns those targets into
pose-bone basis matrices in hierarchy order (see ``synth.blender.character``).
"""
from __future__ import annotations

import numpy as np

from geometry.kinematics import rigid_matrix
from geometry.rotations import matrix_to_quat, quat_continuous, rotation_between, unit as _unit
from geometry.skeleton import H36M_JOINTS, RIG_INDEX, RIG_TO_H36M

#: for each H36M joint, the mapped joints (first one present wins) its bone should point at
CHILD_CHAIN = {
    "pelvis": ("spine", "thorax", "neck"), "spine": ("thorax", "neck"), "thorax": ("neck",),
    "neck": ("head",), "head": (),
    "r_hip": ("r_knee",), "r_knee": ("r_ankle",), "r_ankle": (),
    "l_hip": ("l_knee",), "l_knee": ("l_ankle",), "l_ankle": (),
    "r_shoulder": ("r_elbow",), "r_elbow": ("r_wrist",), "r_wrist": (),
    "l_shoulder": ("l_elbow",), "l_elbow": ("l_wrist",), "l_wrist": (),
}
#: end joints: whose rest alignment (swing) they reuse; None = none (feet: absolute frame)
END_SWING_FROM = {"head": "neck", "r_wrist": "r_elbow", "l_wrist": "l_elbow", "r_ankle": None, "l_ankle": None}
SCALE_RANGE = (1.0 / 3.0, 3.0)  # per-bone stretch along Y is clipped to this range


def solve_pose(bone_names, parents, ML, A, mapped: dict, J17, G, rest_rig):
    """Targets and pose-bone basis for one character over T frames.

    Args:
        bone_names (B,), parents (B,) parent index or -1, in hierarchy order (parents first);
        ML (B, 4, 4) rest bone matrices (armature space); A (4, 4) armature world matrix
        (uniform scale); mapped: H36M joint -> bone name; J17 (T, 17, 3) ground-truth
        joints (world); G (T, R, 3, 3) our rig's global frames; rest_rig (R, 3) our rig's
        rest joint positions (body frame).

    Returns:
        dict with basis (T, B, 4, 4) (identity for unmapped bones), pose (T, B, 4, 4) the
        armature-space pose matrices Blender will evaluate, scale_y {joint: k}.
    """
    targets, scale_y = _targets(bone_names, ML, A, mapped, J17, G, rest_rig)
    basis, pose = _compose(parents, ML, targets, J17.shape[0])
    return {"basis": basis, "pose": pose, "scale_y": scale_y}


def _targets(bone_names, ML, A, mapped: dict, J17, G, rest_rig):
    """Armature-space target matrices (T, 4, 4) of the mapped bones (by bone index) and
    each mapped joint's stretch along its bone's Y (see the module doc)."""
    H = {h: i for i, h in enumerate(H36M_JOINTS)}
    bidx = {n: i for i, n in enumerate(bone_names)}
    Ainv = np.linalg.inv(A)
    sigma = np.cbrt(np.linalg.det(A[:3, :3]))
    R_A = A[:3, :3] / sigma
    heads_w = ML[:, :3, 3] @ A[:3, :3].T + A[:3, 3]  # (B, 3) rest heads, world
    hw = {h: heads_w[bidx[b]] for h, b in mapped.items()}
    rest17 = rest_rig[RIG_TO_H36M]

    # character rest body frame -> our rig's rest body frame (right +X, forward +Y, up +Z)
    right = _unit(hw["r_hip"] - hw["l_hip"])
    up = _unit((hw["neck"] - hw["pelvis"]) - np.dot(hw["neck"] - hw["pelvis"], right) * right)
    C = np.stack([right, np.cross(up, right), up])

    targets, scale_y, swing = {}, {}, {}
    order = [h for h in H36M_JOINTS if h in mapped and CHILD_CHAIN[h]] + \
            [h for h in H36M_JOINTS if h in mapped and not CHILD_CHAIN[h]]
    for h in order:
        b = bidx[mapped[h]]
        Rn = R_A @ ML[b, :3, :3]  # bone's rest rotation (world)
        g = RIG_INDEX["pelvis"] if h == "pelvis" else RIG_INDEX[h]
        child = next((c for c in CHILD_CHAIN[h] if c in mapped), None)
        if child is not None:
            seg = hw[child] - hw[h]
            d_c = _unit(seg)
            Q = rotation_between(C @ d_c, _unit(rest17[H[child]] - rest17[H[h]]))
            R0 = G[:, g] @ (Q @ C @ Rn)
            gt = J17[:, H[child]] - J17[:, H[h]]
            R = rotation_between(np.einsum("tij,j->ti", G[:, g] @ Q @ C, d_c), gt) @ R0
            y_dot = abs(float(np.dot(Rn[:, 1], d_c)))
            k = float(np.median(np.linalg.norm(gt, axis=-1))) / float(np.linalg.norm(seg))
            k = float(np.clip(k, *SCALE_RANGE)) if (y_dot > 0.9 and h != "pelvis") else 1.0
            swing[h] = Q
        else:
            src = END_SWING_FROM[h]
            Q = swing.get(src, np.eye(3)) if src is not None else np.eye(3)
            R = G[:, g] @ (Q @ C @ Rn)
            k = 1.0
        scale_y[h] = k
        W = rigid_matrix(sigma * R @ np.diag([1.0, k, 1.0]), J17[:, H[h]])  # world target
        targets[b] = Ainv @ W                                          # armature space
    return targets, scale_y


def _compose(parents, ML, targets: dict, T: int):
    """Pose-bone basis (T, B, 4, 4) (identity for bones without a target) that makes each
    targeted bone's armature-space pose its target, and the poses (T, B, 4, 4).

    Blender composes (inherit_scale NONE, not connected, local location)
    rotscale = orth(P_parent) @ offs, loc = P_parent @ offs, offs = ML_parent^-1 @ ML,
    P[:3, :3] = rotscale[:3, :3] @ basis[:3, :3];  P[:3, 3] = loc @ basis_location."""
    B = len(parents)
    inv = np.linalg.inv
    pose = np.empty((T, B, 4, 4))
    basis = np.broadcast_to(np.eye(4), (T, B, 4, 4)).copy()
    for b in range(B):
        p = parents[b]
        if p < 0:
            rotscale = loc = np.broadcast_to(ML[b], (T, 4, 4))
        else:
            offs = inv(ML[p]) @ ML[b]
            Pp = pose[:, p]
            orth = Pp.copy()
            orth[:, :3, :3] = Pp[:, :3, :3] / np.linalg.norm(Pp[:, :3, :3], axis=-2, keepdims=True)
            rotscale, loc = orth @ offs, Pp @ offs
        if b in targets:
            M = targets[b]
            basis[:, b, :3, :3] = inv(rotscale[:, :3, :3]) @ M[:, :3, :3]
            basis[:, b, :3, 3] = (inv(loc) @ M[:, :, 3:])[:, :3, 0]
            pose[:, b] = M
        else:
            pose[:, b] = rotscale
            pose[:, b, :3, 3] = loc[:, :3, 3]
    return basis, pose


def basis_channels(basis):
    """(T, 4, 4) basis = T @ R @ S (S diagonal) -> location (T, 3), quaternion (T, 4), scale (T, 3)."""
    s = np.linalg.norm(basis[:, :3, :3], axis=-2)  # column norms
    R = basis[:, :3, :3] / s[:, None, :]
    return basis[:, :3, 3], quat_continuous(matrix_to_quat(R)), s
