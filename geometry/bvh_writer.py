"""Writing BVH files of the FLEX rig (shared: the motion library exports motions with it,
and the FLEX model exports its reconstructions with it). Reading lives in
synth/motion/bvh.py, retargeting and the joint-name tables in synth/motion/retarget.py."""
from __future__ import annotations

from .files import atomic_file

import numpy as np

from .rotations import matrix_to_quat, quat_conj, quat_mul, quat_normalize, quat_to_euler
from .skeleton import BONE_INDEX, N_RIG, RIG_INDEX, RIG_JOINTS, RIG_PARENTS, RIG_REST_DIR, leg_reach, rig_rest_offsets

#: (3, 3) rotation taking BVH (Y up) vectors to world (Z up): (x, y, z) -> (x, -z, y)
BVH_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_Q_B2W = matrix_to_quat(BVH_TO_WORLD)  # the same rotation as a quaternion (w = cos 45 deg)


_ROOT_CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
_JOINT_CHANNELS = ["Zrotation", "Xrotation", "Yrotation"]
_RIG_CHILDREN = [[c for c, p in enumerate(RIG_PARENTS) if p == j] for j in range(N_RIG)]


def _rig_end_sites(bl: np.ndarray) -> dict:
    """World-frame (Z up) End Site offsets (metres) of the rig's leaf joints, in the leaf's
    rest frame: ankles a toe point forward (~0.12 m for a 1.75 m body), wrists a hand along
    the forearm, the head a point above it."""
    s = leg_reach(bl) / 0.896  # 1 for the mean 1.75 m body
    out = {}
    for side in ("r", "l"):
        out[RIG_INDEX[f"{side}_ankle"]] = np.array([0.0, 0.12 * s, 0.0])
        out[RIG_INDEX[f"{side}_wrist"]] = RIG_REST_DIR[RIG_INDEX[f"{side}_wrist"]] * 0.35 * bl[BONE_INDEX["forearm"]]
    out[RIG_INDEX["head"]] = np.array([0.0, 0.0, 0.9 * bl[BONE_INDEX["neck_head"]]])
    return out


def _fmt(v, nd=10) -> str:
    s = f"{v:.{nd}f}"
    return "0" if float(s) == 0.0 else s


def write_rig_bvh(path, rotations, root_pos, bone_lengths, fps: float) -> None:
    """Write a motion (rotations (T, 20, 4) local wxyz, root_pos (T, 3) world metres Z up,
    bone_lengths (10,) metres) as a BVH of the 20-joint FLEX rig.

    Hierarchy: joints named :data:`geometry.skeleton.RIG_JOINTS`, offsets
    ``rig_rest_offsets(bone_lengths)``; leaf joints (ankles, wrists, head) get an End
    Site. Everything is converted to the BVH's Y-up frame (metres): offsets and root
    position by ``BVH_TO_WORLD.T``, rotations by conjugation ``C^T R C``. Root channels
    ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``, other joints
    ``Zrotation Xrotation Yrotation`` (degrees). ``Frame Time`` = 1 / fps. Quaternions are
    normalised first (zero or non-finite -> identity), so no NaN is written; a
    non-finite root position or bone length raises ValueError. The file is written to a
    temporary file in the same folder and renamed into place. The syntax follows the
    line layout Blender's importer expects.
    """
    bl = np.asarray(bone_lengths, float)
    root = np.asarray(root_pos, float)
    if not np.all(np.isfinite(bl)):
        raise ValueError(f"write_bvh({path}): non-finite bone lengths {bl}")
    if not np.all(np.isfinite(root)):
        bad = int(np.argwhere(~np.isfinite(root))[0, 0])
        raise ValueError(f"write_bvh({path}): non-finite root position at frame {bad}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"write_bvh({path}): fps must be > 0, got {fps}")
    C = BVH_TO_WORLD
    q = np.asarray(rotations, float)
    q = quat_normalize(np.where(np.isfinite(q), q, 0.0))
    q_file = quat_normalize(quat_mul(quat_mul(quat_conj(_Q_B2W), q), _Q_B2W))  # C^T R C
    T = q.shape[0]
    euler = quat_to_euler(q_file, "ZXY") if T else np.zeros((0, N_RIG, 3))  # (T, R, 3) Z, X, Y
    euler = np.where(np.abs(euler) < 5e-11, 0.0, euler)
    offsets = rig_rest_offsets(bl) @ C  # world -> file: C^T v (row vectors: v @ C)
    ends = {j: e @ C for j, e in _rig_end_sites(bl).items()}
    root_file = root @ C

    out = ["HIERARCHY"]

    def vec(v):
        return " ".join(_fmt(x, 12) for x in v)

    def emit(j, depth):
        ind = "\t" * depth
        kw = "ROOT" if RIG_PARENTS[j] < 0 else "JOINT"
        out.append(f"{ind}{kw} {RIG_JOINTS[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {vec(offsets[j])}")
        ch = _ROOT_CHANNELS if RIG_PARENTS[j] < 0 else _JOINT_CHANNELS
        out.append(f"{ind}\tCHANNELS {len(ch)} {' '.join(ch)}")
        for c in _RIG_CHILDREN[j]:
            emit(c, depth + 1)
        if not _RIG_CHILDREN[j]:
            out.append(f"{ind}\tEnd Site")
            out.append(f"{ind}\t{{")
            out.append(f"{ind}\t\tOFFSET {vec(ends[j])}")
            out.append(f"{ind}\t}}")
        out.append(f"{ind}}}")

    for j in range(N_RIG):
        if RIG_PARENTS[j] < 0:
            emit(j, 0)
    out.append("MOTION")
    out.append(f"Frames: {T}")
    out.append(f"Frame Time: {_fmt(1.0 / fps, 15)}")
    for t in range(T):
        vals = list(root_file[t]) + list(euler[t].reshape(-1))  # joint order = file order
        out.append(" ".join(_fmt(v, 10) for v in vals))
    text = "\n".join(out) + "\n"
    assert "nan" not in text.lower() and "inf" not in text.lower()

    with atomic_file(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)


