"""Inverse kinematics on the FLEX rig.

Two pieces, both vectorised over frames:

* :func:`two_bone_ik` places the middle joint of a limb (knee, elbow) for a desired end
  point (ankle, wrist) with a pole direction, keeping bone lengths exact.
* :func:`rig_rotations_from_joints` turns 17 joint positions into local rig rotations:
  each bone's global frame is built from the positions (bone direction + a twist
  reference), and local rotations are ``G_parent^T @ G_child``. Knees and elbows are
  pure hinges about their frame's x axis by construction. When the positions were made
  with the rig's own bone lengths and a symmetric pelvis/shoulder girdle (as the motion
  library makes them), FK of the result reproduces them exactly; for foreign skeletons
  (BVH retargeting) it keeps every bone direction and imposes the rig's lengths.
"""
from __future__ import annotations

import numpy as np

from geometry.rotations import matrix_to_quat
from geometry.rotations import unit as _unit
from geometry.skeleton import H36M_JOINTS, N_RIG, RIG_INDEX, RIG_PARENTS, leg_reach  # noqa: F401 (re-exported)

H = {n: i for i, n in enumerate(H36M_JOINTS)}
_UP = np.array([0.0, 0.0, 1.0])


def _perp(v, axis):
    """Component of v (..., 3) orthogonal to unit ``axis`` (..., 3), normalised."""
    return _unit(v - np.sum(v * axis, axis=-1, keepdims=True) * axis)


def _frame_from_zx(z, x):
    """Right-handed frame (..., 3, 3) with columns (x, y, z), z given, x orthogonalised."""
    z = _unit(z)
    x = _perp(x, z)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def _frame_from_xz(x, z):
    """Right-handed frame with x given exactly, z orthogonalised."""
    x = _unit(x)
    z = _perp(z, x)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def two_bone_ik(root, target, l1: float, l2: float, pole):
    """Middle-joint position of a two-bone chain.

    Args:
        root: (..., 3) hip/shoulder position, metres. target: (..., 3) desired end point.
        l1, l2: upper and lower bone lengths, metres.
        pole: (..., 3) direction the middle joint should bend toward.

    Returns:
        mid (..., 3) and the reached end point (..., 3) (the target, pulled in if it was
        out of reach: distance clamped to [|l1-l2| + 1 mm, 0.9995 (l1 + l2)]).
    """
    root = np.asarray(root, float)
    target = np.asarray(target, float)
    d_vec = target - root
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-9)
    d = np.clip(d, abs(l1 - l2) + 1e-3, 0.9995 * (l1 + l2))
    end = root + d * u
    cos_a = np.clip((l1 * l1 + d * d - l2 * l2) / (2 * l1 * d), -1.0, 1.0)
    v = _perp(np.broadcast_to(pole, u.shape), u)
    mid = root + l1 * (cos_a * u + np.sqrt(1 - cos_a ** 2) * v)
    return mid, end


def _swing_hint(ref_frame, d, rest=(0.0, 0.0, -1.0), carried=(1.0, 0.0, 0.0)):
    """Twist reference for a limb: ``carried`` (a unit axis of ``ref_frame`` orthogonal
    to the limb's ``rest`` direction there) carried by the minimal rotation that takes
    ``rest`` onto the bone direction d. Singular only where d points opposite to
    ``rest``: legs rest hanging (-z), so only a leg pointing straight up is singular;
    arms rest along the T-pose line (lateral), so only an arm pointing into the chest is,
    not one raised overhead (a wave: a -z rest flipped its twist by ~90 deg per frame)."""
    v = np.einsum("...ji,...j->...i", ref_frame, d)  # d in ref coordinates
    a = np.broadcast_to(np.asarray(rest, float), v.shape)
    axis = np.cross(a, v)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    c = np.sum(a * v, axis=-1, keepdims=True)
    k = axis / np.maximum(s, 1e-12)
    x = np.broadcast_to(np.asarray(carried, float), v.shape)
    # Rodrigues: rotate x about k by the angle with cos c, sin s
    xr = x * c + np.cross(k, x) * s + k * np.sum(k * x, axis=-1, keepdims=True) * (1 - c)
    xr = np.where(s < 1e-9, x, xr)
    return np.einsum("...ij,...j->...i", ref_frame, xr)


#: (rest, carried) of the swing hint per limb, in the parent's frame: legs hang along -z
#: of the pelvis frame; arms rest along the T-pose line of the thorax_l / thorax_r frames
#: (their x axis points to the right, so the left arm's lateral is -x), with the carried
#: axis chosen so that a hanging arm gets the same hint as with a -z rest
SWING_REST = {"leg": ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0)),
              "l_arm": ((-1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
              "r_arm": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0))}


#: bend (sine) over which the hinge axis fades from the twist hint to the limb's own plane:
#: exact positions (our motion library) from 0 to ~3 deg; mocap with its own twist hint
#: from ~3 to ~10 deg (a 2 deg bend of a straight mocap arm is noise, its plane random)
FADE_SIN = {"positions": (0.0, 0.05), "source_hint": (0.05, 0.17)}


def _limb_frames(a, b, c, ref_frame, sign: float, allow_flip: bool, swing=SWING_REST["leg"], hint=None):
    """Global frames of the upper and lower bone of a hinge limb (..., 3, 3) each.

    ``hint``: (..., 3) world twist reference (the hinge axis the limb would have when
    straight), e.g. from a mocap source's own bone rotations, NaN where there is none;
    None = the swing hint everywhere. Where a given hint counts, the hinge axis also keeps
    its side (a slight hyper-extension, not a 180 deg twist)."""
    d1, d2 = _unit(b - a), _unit(c - b)
    hint_sw = _perp(_swing_hint(ref_frame, d1, *swing), d1)
    n = sign * np.cross(d1, d2)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    n = n / np.maximum(nn, 1e-12)
    flip = np.full(nn.shape, bool(allow_flip))
    lo, hi = FADE_SIN["positions"]
    if hint is None:
        ref = hint_sw
    else:
        # a given hint counts where it is finite; where it runs along the bone (its part
        # across < 0.3) it fades to the swing hint, turned to its side
        h = np.asarray(hint, float)
        given = np.all(np.isfinite(h), axis=-1, keepdims=True)
        h = np.nan_to_num(h)
        h = h - np.sum(h * d1, axis=-1, keepdims=True) * d1
        w_h = np.clip(np.linalg.norm(h, axis=-1, keepdims=True) / 0.3, 0.0, 1.0) * given
        sw = np.where(np.sum(h * hint_sw, axis=-1, keepdims=True) < 0, -hint_sw, hint_sw)
        ref = _perp(w_h * _unit(h) + (1 - w_h) * sw, d1)
        flip = flip | given
        lo = np.where(given, FADE_SIN["source_hint"][0], lo)
        hi = np.where(given, FADE_SIN["source_hint"][1], hi)
    n = np.where(flip & (np.sum(n * ref, axis=-1, keepdims=True) < 0), -n, n)
    w = np.clip((nn - lo) / (hi - lo), 0.0, 1.0)  # nearly straight: fade to the twist hint
    n = _unit(w * n + (1 - w) * ref)
    return _frame_from_zx(-d1, n), _frame_from_zx(-d2, n)


#: order of the limbs in a ``limb_hints`` array
HINT_LIMBS = ("r_leg", "l_leg", "r_arm", "l_arm")


def rig_global_frames(joints17, foot_forward=None, head_forward=None, limb_hints=None):
    """Global frame (T, R, 3, 3) of every rig joint from H36M positions (T, 17, 3).

    foot_forward: (T, 2, 3) [right, left] forward direction of each foot (ankle frames),
    head_forward: (T, 3) facing direction of the head; None = follow the parent bone.
    limb_hints: (T, 4, 3) world twist references per limb (:data:`HINT_LIMBS` order), the
    hinge axis each limb would have if straight; None = swing hints from the parent frame.
    """
    j = np.asarray(joints17, float)
    if j.ndim != 3 or j.shape[1:] != (17, 3):
        raise ValueError(f"joints17: expected (T, 17, 3), got {j.shape}")
    P = {n: j[:, i] for n, i in H.items()}
    G = np.zeros((j.shape[0], N_RIG, 3, 3))
    r = RIG_INDEX
    x_root = _unit(P["r_hip"] - P["l_hip"])
    G[:, r["pelvis"]] = _frame_from_xz(x_root, P["spine"] - P["pelvis"])
    s = _unit(P["r_shoulder"] - P["l_shoulder"])
    G[:, r["pelvis_spine"]] = _frame_from_zx(P["spine"] - P["pelvis"], 0.67 * x_root + 0.33 * s)
    G[:, r["spine"]] = _frame_from_zx(P["thorax"] - P["spine"], 0.33 * x_root + 0.67 * s)
    G[:, r["thorax"]] = g9 = _frame_from_zx(P["neck"] - P["thorax"], s)
    G[:, r["thorax_l"]] = _frame_from_xz(P["thorax"] - P["l_shoulder"], g9[..., 2])
    G[:, r["thorax_r"]] = _frame_from_xz(P["r_shoulder"] - P["thorax"], g9[..., 2])
    G[:, r["neck"]] = g10 = _frame_from_zx(P["head"] - P["neck"], g9[..., 0])
    if head_forward is None:
        G[:, r["head"]] = g10
    else:
        G[:, r["head"]] = _frame_from_zx(g10[..., 2], np.cross(head_forward, g10[..., 2]))
    for side, k in (("r", 0), ("l", 1)):
        hl = hl_arm = None
        if limb_hints is not None:
            hl = np.asarray(limb_hints, float)[:, HINT_LIMBS.index(f"{side}_leg")]
            hl_arm = np.asarray(limb_hints, float)[:, HINT_LIMBS.index(f"{side}_arm")]
        up, lo = _limb_frames(P[f"{side}_hip"], P[f"{side}_knee"], P[f"{side}_ankle"],
                              G[:, r["pelvis"]], sign=-1.0, allow_flip=True, hint=hl)
        G[:, r[f"{side}_hip"]], G[:, r[f"{side}_knee"]] = up, lo
        if foot_forward is None:
            G[:, r[f"{side}_ankle"]] = lo
        else:
            f = np.asarray(foot_forward, float)[:, k]
            G[:, r[f"{side}_ankle"]] = _frame_from_zx(np.broadcast_to(_UP, f.shape), np.cross(f, _UP))
        up, lo = _limb_frames(P[f"{side}_shoulder"], P[f"{side}_elbow"], P[f"{side}_wrist"],
                              G[:, r[f"thorax_{side}"]], sign=1.0, allow_flip=False,
                              swing=SWING_REST[f"{side}_arm"], hint=hl_arm)
        G[:, r[f"{side}_shoulder"]], G[:, r[f"{side}_elbow"]] = up, lo
        G[:, r[f"{side}_wrist"]] = lo
    return G


def rig_rotations_from_joints(joints17, foot_forward=None, head_forward=None, limb_hints=None):
    """H36M positions (T, 17, 3) world metres -> (local rig quaternions (T, R, 4) wxyz,
    root positions (T, 3)). See the module docstring for when FK reproduces the input;
    ``limb_hints`` as in :func:`rig_global_frames`."""
    G = rig_global_frames(joints17, foot_forward, head_forward, limb_hints)
    local = np.empty_like(G)
    for jn in range(N_RIG):
        p = RIG_PARENTS[jn]
        local[:, jn] = G[:, jn] if p < 0 else np.swapaxes(G[:, p], -1, -2) @ G[:, jn]
    return matrix_to_quat(local), np.asarray(joints17, float)[:, H["pelvis"]].copy()


def hinge_angle_deg(q_local) -> np.ndarray:
    """Signed rotation about the local x axis (degrees) of hinge-joint quaternions (..., 4):
    knee flexion is negative, elbow flexion positive (rest = 0)."""
    q = np.asarray(q_local, float)
    return np.degrees(2.0 * np.arctan2(q[..., 1], q[..., 0]))
