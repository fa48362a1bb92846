"""The skeleton: Human3.6M's 17 joints and FLEX's kinematic rig.

The rig is FLEX's kinematic tree: the 17 H36M joints plus three zero-offset duplicates
(one at the pelvis so the spine chain rotates independently of the hips, two at the
thorax so each arm chain rotates independently of the neck; paper appendix "Skeleton").
Bones are described by 10 *symmetric* lengths per subject (left and right share one).

Rest pose ("totem"): body frame Z up, the subject faces +Y, its right is +X.
Legs hang straight down from the hips, the spine and head go straight up, the arms
hang straight down from the shoulders. A rig joint's local rotation rotates the offsets
of its children; the root's local rotation is the body's global orientation.
"""
from __future__ import annotations

import numpy as np

# --- Human3.6M 17-joint set, in the standard order -------------------------------------
H36M_JOINTS: tuple[str, ...] = (
    "pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle",
    "spine", "thorax", "neck", "head",
    "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
)
H36M_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15)
N_JOINTS = 17
PELVIS = H36M_JOINTS.index("pelvis")  #: the root joint's index (0)

# --- The 10 symmetric bone lengths (metres) ---------------------------------------------
BONE_NAMES: tuple[str, ...] = (
    "pelvis_hip",        # half the hip width: pelvis -> r_hip / l_hip
    "thigh",             # hip -> knee
    "shin",              # knee -> ankle
    "pelvis_spine",      # pelvis -> spine
    "spine_thorax",      # spine -> thorax
    "thorax_neck",       # thorax -> neck
    "neck_head",         # neck -> head
    "thorax_shoulder",   # thorax -> shoulder
    "upper_arm",         # shoulder -> elbow
    "forearm",           # elbow -> wrist
)
N_BONES = 10
BONE_INDEX = {n: i for i, n in enumerate(BONE_NAMES)}

# --- The rig: (name, parent, bone name or None for zero offset, rest direction) ---------
_X, _Z = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
_NX, _NZ = (-1.0, 0.0, 0.0), (0.0, 0.0, -1.0)
_O = (0.0, 0.0, 0.0)
_RIG = (
    ("pelvis", -1, None, _O),
    ("r_hip", 0, "pelvis_hip", _X),
    ("r_knee", 1, "thigh", _NZ),
    ("r_ankle", 2, "shin", _NZ),
    ("l_hip", 0, "pelvis_hip", _NX),
    ("l_knee", 4, "thigh", _NZ),
    ("l_ankle", 5, "shin", _NZ),
    ("pelvis_spine", 0, None, _O),        # duplicate of the pelvis: the spine chain's root
    ("spine", 7, "pelvis_spine", _Z),
    ("thorax", 8, "spine_thorax", _Z),
    ("neck", 9, "thorax_neck", _Z),
    ("head", 10, "neck_head", _Z),
    ("thorax_l", 9, None, _O),            # duplicate of the thorax: left arm chain root
    ("l_shoulder", 12, "thorax_shoulder", _NX),
    ("l_elbow", 13, "upper_arm", _NZ),
    ("l_wrist", 14, "forearm", _NZ),
    ("thorax_r", 9, None, _O),            # duplicate of the thorax: right arm chain root
    ("r_shoulder", 16, "thorax_shoulder", _X),
    ("r_elbow", 17, "upper_arm", _NZ),
    ("r_wrist", 18, "forearm", _NZ),
)
RIG_JOINTS: tuple[str, ...] = tuple(r[0] for r in _RIG)
RIG_PARENTS: tuple[int, ...] = tuple(r[1] for r in _RIG)
N_RIG = len(_RIG)  # 20
RIG_INDEX = {n: i for i, n in enumerate(RIG_JOINTS)}
#: (R,) index into the bone-length vector, -1 for zero-offset joints (root, duplicates)
RIG_BONE: np.ndarray = np.array([BONE_INDEX[r[2]] if r[2] else -1 for r in _RIG])
#: (R, 3) unit rest direction of each joint's offset from its parent (zero for duplicates)
RIG_REST_DIR: np.ndarray = np.array([r[3] for r in _RIG], dtype=float)
#: (17,) rig index of each H36M joint
RIG_TO_H36M: np.ndarray = np.array([RIG_INDEX[n] for n in H36M_JOINTS])
#: rig joints whose rotation moves something (not end effectors); FLEX predicts these
RIG_ROTATING: tuple[int, ...] = tuple(sorted({p for p in RIG_PARENTS if p >= 0}))

# Left/right pairs in the H36M order (for flips and swap-corruption)
H36M_FLIP: np.ndarray = np.array([0, 4, 5, 6, 1, 2, 3, 7, 8, 9, 10, 14, 15, 16, 11, 12, 13])

# Typical adult proportions (metres), close to Human3.6M subject averages.
MEAN_BONES_1P75: np.ndarray = np.array([0.132, 0.442, 0.454, 0.233, 0.257, 0.121, 0.115, 0.151, 0.278, 0.251])


def rig_rest_offsets(bone_lengths):
    """Bone lengths (..., 10) metres -> rest offsets of every rig joint from its parent
    (..., R, 3) metres. Generic over numpy arrays and torch tensors."""
    if bone_lengths.shape[-1] != N_BONES:
        raise ValueError(f"bone_lengths: expected (..., {N_BONES}), got {tuple(bone_lengths.shape)}")
    idx = np.where(RIG_BONE < 0, N_BONES, RIG_BONE)
    if type(bone_lengths).__module__.startswith("torch"):
        import torch
        padded = torch.cat([bone_lengths, torch.zeros_like(bone_lengths[..., :1])], dim=-1)
        lengths = padded[..., torch.as_tensor(idx)]
        return lengths[..., None] * torch.as_tensor(RIG_REST_DIR, dtype=bone_lengths.dtype)
    bl = np.asarray(bone_lengths, dtype=float)
    padded = np.concatenate([bl, np.zeros(bl.shape[:-1] + (1,))], axis=-1)
    return padded[..., idx][..., None] * RIG_REST_DIR


def leg_reach(bone_lengths) -> float:
    """Maximum hip-to-ankle distance (metres) of a subject: thigh + shin."""
    return float(bone_lengths[BONE_INDEX["thigh"]] + bone_lengths[BONE_INDEX["shin"]])


def rig_to_h36m(rig_joints):
    """Rig joint array (..., R, D) -> the 17 H36M joints (..., 17, D). Generic."""
    if rig_joints.shape[-2] != N_RIG:
        raise ValueError(f"rig_to_h36m: expected (..., {N_RIG}, D), got {tuple(rig_joints.shape)}")
    return rig_joints[..., RIG_TO_H36M, :]


def bone_lengths_from_joints(joints3d) -> np.ndarray:
    """Measured H36M joints (..., 17, 3) metres -> the 10 symmetric bone lengths (..., 10),
    left/right averaged. Used to check FK outputs and by metrics."""
    j = np.asarray(joints3d, dtype=float)
    if j.shape[-2:] != (N_JOINTS, 3):
        raise ValueError(f"bone_lengths_from_joints: expected (..., 17, 3), got {j.shape}")
    H = {n: i for i, n in enumerate(H36M_JOINTS)}

    def d(a, b):
        return np.linalg.norm(j[..., H[a], :] - j[..., H[b], :], axis=-1)

    pairs = [
        (("pelvis", "r_hip"), ("pelvis", "l_hip")),
        (("r_hip", "r_knee"), ("l_hip", "l_knee")),
        (("r_knee", "r_ankle"), ("l_knee", "l_ankle")),
        (("pelvis", "spine"),), (("spine", "thorax"),), (("thorax", "neck"),), (("neck", "head"),),
        (("thorax", "r_shoulder"), ("thorax", "l_shoulder")),
        (("r_shoulder", "r_elbow"), ("l_shoulder", "l_elbow")),
        (("r_elbow", "r_wrist"), ("l_elbow", "l_wrist")),
    ]
    return np.stack([np.mean([d(*p) for p in group], axis=0) for group in pairs], axis=-1)


def bone_vectors(joints3d):
    """The 16 H36M bones (..., 16, 3), child minus parent, of joints (..., 17, 3)."""
    child = [j for j, p in enumerate(H36M_PARENTS) if p >= 0]
    return joints3d[..., child, :] - joints3d[..., [H36M_PARENTS[j] for j in child], :]


def frame_mask(valid, pred_shape) -> np.ndarray | None:
    """A frame mask (..., T) from a frame or joint mask (..., T) / (..., T, J) (a frame counts
    when every joint of it does), broadcast to the prediction's leading axes; None = all."""
    if valid is None:
        return None
    v = np.asarray(valid, dtype=bool)
    if v.ndim == len(pred_shape) - 1:  # (..., T, J)
        v = v.all(-1)
    return np.broadcast_to(v, tuple(pred_shape[:-2]))


def bone_rescale_factor(pred, gt, valid=None) -> np.ndarray:
    """The paper's evaluation rescale, one factor per sequence (...,): the ground truth's mean
    bone length over the prediction's, both over the ``valid`` frames only (so frames a method
    did not produce cannot lean the scale towards the truth). pred/gt (..., T, 17, 3) metres,
    valid (..., T) or (..., T, 17) or None. A sequence with no valid frame gets factor 1."""
    p, g = np.asarray(pred, dtype=float), np.asarray(gt, dtype=float)
    lp = np.linalg.norm(bone_vectors(p), axis=-1).mean(-1)  # (..., T)
    lg = np.linalg.norm(bone_vectors(g), axis=-1).mean(-1)
    v = frame_mask(valid, p.shape)
    w = np.ones(lp.shape) if v is None else v.astype(float)
    lp, lg = np.where(w > 0, lp, 0.0), np.where(w > 0, lg, 0.0)  # excluded frames may hold NaN
    n = w.sum(-1)
    mean_p, mean_g = (lp * w).sum(-1) / np.maximum(n, 1), (lg * w).sum(-1) / np.maximum(n, 1)
    return np.where(n > 0, mean_g / np.maximum(mean_p, 1e-9), 1.0)
