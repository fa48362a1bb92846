"""Retargeting a BVH figure from any source onto the FLEX rig.

Plain numpy. Three pieces:

* :data:`JOINT_MAPS`, :func:`detect_joint_map`, :func:`resolve_joint_map`,
  :func:`load_bvh_map`: which BVH joint is each of the 17 H36M joints (a preset, names
  and structure via :mod:`synth.motion.joint_names`, or a user's map).
* :func:`bvh_to_h36m` maps a :class:`~synth.motion.bvh.BvhData` onto the 17 H36M joints,
  converts it to our world frame (metres, Z up; the axes are described in
  :mod:`synth.motion.bvh`) and resamples it in time (:class:`SourceJoints`).
* :func:`retarget` solves rig rotations from those with
  :func:`synth.motion.ik.rig_rotations_from_joints`, producing a
  :class:`~synth.motion.clip.MotionClip` for a target body's bone lengths, its foot
  contact from :func:`synth.motion.contacts.detect_foot_contact`.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from geometry.kinematics import forward_kinematics
from geometry.rotations import unit as _unit
from geometry.bvh_writer import BVH_TO_WORLD
from geometry.skeleton import H36M_JOINTS, N_BONES
from synth.motion.bvh import BvhData, BvhError, bvh_global, read_bvh
from synth.motion.clip import MotionClip
from synth.motion.contacts import detect_foot_contact, rig_ankles
from synth.motion.ik import HINT_LIMBS, leg_reach, rig_rotations_from_joints
from synth.motion.joint_names import JointMapError, auto_joint_map

__all__ = [
    "JOINT_MAPS", "detect_joint_map", "resolve_joint_map", "load_bvh_map", "MAP_OPTIONS", "SourceJoints",
    "bvh_to_h36m", "retarget",
]


#: a foot's heading is its own while within 60 deg of the hips' heading, fades to the
#: hips' heading by 100 deg (cosines)
FOOT_HEADING_COS = (float(np.cos(np.radians(60.0))), float(np.cos(np.radians(100.0))))

_H = {n: i for i, n in enumerate(H36M_JOINTS)}


# --------------------------------------------------------------------------------------
# Joint maps
# --------------------------------------------------------------------------------------
#: H36M joint name -> BVH joint name, per source convention. A value may list
#: alternatives separated by "|" (the first one present wins). Names match exactly, else
#: case-insensitively ignoring any "namespace:" prefix (so "Hips" matches "mixamorig:Hips").
JOINT_MAPS: dict[str, dict[str, str]] = {
    # CMU mocap in the "Daz-friendly" BVH conversion (see shared/mocap/README.md)
    "cmu": {
        "pelvis": "hip", "r_hip": "rThigh", "r_knee": "rShin", "r_ankle": "rFoot",
        "l_hip": "lThigh", "l_knee": "lShin", "l_ankle": "lFoot",
        "spine": "abdomen", "thorax": "chest", "neck": "neck", "head": "head",
        "l_shoulder": "lShldr", "l_elbow": "lForeArm", "l_wrist": "lHand",
        "r_shoulder": "rShldr", "r_elbow": "rForeArm", "r_wrist": "rHand",
    },
    # Mixamo rigs (with or without the "mixamorig:" prefix)
    "mixamo": {
        "pelvis": "mixamorig:Hips", "r_hip": "mixamorig:RightUpLeg", "r_knee": "mixamorig:RightLeg",
        "r_ankle": "mixamorig:RightFoot", "l_hip": "mixamorig:LeftUpLeg", "l_knee": "mixamorig:LeftLeg",
        "l_ankle": "mixamorig:LeftFoot", "spine": "mixamorig:Spine",
        "thorax": "mixamorig:Spine2|mixamorig:Spine1", "neck": "mixamorig:Neck", "head": "mixamorig:Head",
        "l_shoulder": "mixamorig:LeftArm", "l_elbow": "mixamorig:LeftForeArm", "l_wrist": "mixamorig:LeftHand",
        "r_shoulder": "mixamorig:RightArm", "r_elbow": "mixamorig:RightForeArm",
        "r_wrist": "mixamorig:RightHand",
    },
}


def _loose(name: str) -> str:
    return name.rsplit(":", 1)[-1].strip().lower()


def _resolve(bvh: BvhData, table: dict):
    """(H36M name -> joint index for every resolvable joint, list of missing entries)."""
    exact = {n: i for i, n in enumerate(bvh.names)}
    loose = {}
    for i, n in enumerate(bvh.names):
        loose.setdefault(_loose(n), i)
    found, missing = {}, []
    for h in H36M_JOINTS:
        spec = table.get(h)
        if not spec:
            missing.append(f"{h} (not in map)")
            continue
        for alt in str(spec).split("|"):
            alt = alt.strip()
            if alt in exact:
                found[h] = exact[alt]
                break
            if _loose(alt) in loose:
                found[h] = loose[_loose(alt)]
                break
        else:
            missing.append(f"{h}={spec}")
    return found, missing


def detect_joint_map(bvh: BvhData) -> str:
    """Name of the first :data:`JOINT_MAPS` preset whose 17 joints all exist in ``bvh``,
    else ``"auto"`` when :func:`synth.motion.joint_names.auto_joint_map` places all 17
    from names and structure.

    Raises:
        BvhError: neither; says, per preset, what it could not find and why the automatic
            map failed (one line).
    """
    report = []
    for name, table in JOINT_MAPS.items():
        _, missing = _resolve(bvh, table)
        if not missing:
            return name
        report.append(f"{name}: missing {', '.join(missing)}")
    try:
        auto_joint_map(bvh.names, bvh.parents)
        return "auto"
    except JointMapError as e:
        report.append(f"auto: {e}")
    raise BvhError(f"{bvh.path or '<BvhData>'}: no joint map fits this skeleton "
                   f"({len(bvh.names)} joints, e.g. {bvh.names[:6]}); " + "; ".join(report)
                   + "; give one with --bvh-map MAP.json {H36M joint: BVH joint}")


#: keys of a joint map dict / --bvh-map file that are options, not joints
MAP_OPTIONS = {"units": ("m", "cm", "mm", "inch"), "up": ("y", "z")}
UNITS_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}


def load_bvh_map(path) -> dict:
    """A ``--bvh-map`` JSON file: ``{H36M joint: BVH joint name, ...}`` (any subset: the
    rest is found automatically) plus optional ``"units"`` (m, cm, mm, inch) and ``"up"``
    (y, z). Raises BvhError (one line) on a missing file, bad JSON or unknown keys."""
    import json
    p = Path(path)
    try:
        table = json.loads(p.read_text())
    except FileNotFoundError:
        raise BvhError(f"--bvh-map file not found: {p}") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise BvhError(f"{p}: not a JSON joint map ({str(e).splitlines()[0]})") from None
    if not isinstance(table, dict):
        raise BvhError(f"{p}: a joint map is a JSON object {{H36M joint: BVH joint name}}, got "
                       f"{type(table).__name__}")
    check_map_dict(table, str(p))
    return table


def check_map_dict(table: dict, where: str = "joint map") -> None:
    """BvhError unless ``table`` has only H36M joint names (string values) and MAP_OPTIONS."""
    for k, v in table.items():
        if k in MAP_OPTIONS:
            if v not in MAP_OPTIONS[k]:
                raise BvhError(f"{where}: {k!r} must be one of {', '.join(MAP_OPTIONS[k])}, got {v!r}")
        elif k not in _H:
            raise BvhError(f"{where}: unknown key {k!r}; keys are the H36M joints "
                           f"({', '.join(H36M_JOINTS)}) and {', '.join(MAP_OPTIONS)}")
        elif not isinstance(v, str) or not v.strip():
            raise BvhError(f"{where}: {k!r} must name a BVH joint, got {v!r}")


def resolve_joint_map(bvh: BvhData, joint_map=None):
    """Joint map spec -> (name used, (17,) BVH joint index of each H36M joint in H36M order).

    ``joint_map``: None = :func:`detect_joint_map`; a :data:`JOINT_MAPS` key; "auto"; or a
    dict H36M name -> BVH name (values may list alternatives separated by "|"), any subset
    of the 17: joints it does not name are placed automatically ("units" / "up" keys are
    options for :func:`bvh_to_h36m` and ignored here)."""
    where = bvh.path or "<BvhData>"
    if joint_map is None:
        joint_map = detect_joint_map(bvh)
    if isinstance(joint_map, str):
        if joint_map == "auto":
            try:
                found = auto_joint_map(bvh.names, bvh.parents)
            except JointMapError as e:
                raise BvhError(f"{where}: automatic joint map failed: {e}") from None
            return "auto", np.array([found[h] for h in H36M_JOINTS])
        if joint_map not in JOINT_MAPS:
            raise BvhError(f"{where}: unknown joint map {joint_map!r}; known: {sorted(JOINT_MAPS) + ['auto']}")
        name, table = joint_map, JOINT_MAPS[joint_map]
        found, missing = _resolve(bvh, table)
    else:
        table = {k: v for k, v in dict(joint_map).items() if k not in MAP_OPTIONS}
        check_map_dict(table, where)
        name = "custom"
        found, missing = _resolve(bvh, table)
        missing = [m for m in missing if not m.endswith("(not in map)")]
        if not missing and len(found) < len(H36M_JOINTS):
            try:
                auto = auto_joint_map(bvh.names, bvh.parents)
            except JointMapError as e:
                raise BvhError(f"{where}: the map names {len(found)} of 17 joints and the rest cannot be "
                               f"placed automatically: {e}") from None
            found = {**auto, **found}
            name = "custom+auto"
    if missing:
        raise BvhError(f"{where}: joint map {name!r} does not fit: missing " + ", ".join(missing))
    return name, np.array([found[h] for h in H36M_JOINTS])


# --------------------------------------------------------------------------------------
# Retargeting
# --------------------------------------------------------------------------------------
@dataclass
class SourceJoints:
    """A BVH clip mapped to H36M joints in world metres (Z up), resampled to ``fps``.

    Attributes:
        joints17: (T, 17, 3) metres, world (Z up), source proportions and position.
        foot_forward: (T, 2, 3) unit horizontal [right, left] foot forward directions.
        head_forward: (T, 3) unit facing direction of the head.
        fps: output frame rate.
        info: source path, source fps, frames used, joint map, units, leg length...
        limb_hints: (T, 4, 3) unit world twist reference per limb
            (:data:`synth.motion.ik.HINT_LIMBS` order), from the source's bone rotations.
    """

    joints17: np.ndarray
    foot_forward: np.ndarray
    head_forward: np.ndarray
    fps: float
    info: dict
    limb_hints: np.ndarray | None = None


def _limb_dir(j17, a, b):
    return _unit(j17[..., _H[b], :] - j17[..., _H[a], :])


def _is_calibration_pose(j17: np.ndarray) -> bool:
    """Frame (17, 3) world Z-up is a T-pose or an A-pose: both arms straight (elbow bent
    < 25 deg), both upper arms between 20 deg above and 55 deg below horizontal and
    within 20 deg of each other's elevation, both legs straight (knee bent < 20 deg).
    CMU adds a T-pose as frame 0; other sources an A-pose. A standing or walking frame
    has its arms ~70-90 deg below horizontal."""
    elev = []
    for s in ("l", "r"):
        up, lo = _limb_dir(j17, f"{s}_shoulder", f"{s}_elbow"), _limb_dir(j17, f"{s}_elbow", f"{s}_wrist")
        if float(up @ lo) < np.cos(np.radians(25.0)):
            return False
        th, sh = _limb_dir(j17, f"{s}_hip", f"{s}_knee"), _limb_dir(j17, f"{s}_knee", f"{s}_ankle")
        if float(th @ sh) < np.cos(np.radians(20.0)):
            return False
        elev.append(np.degrees(np.arcsin(np.clip(up[2], -1.0, 1.0))))
    return all(-55.0 <= e <= 20.0 for e in elev) and abs(elev[0] - elev[1]) <= 20.0


def units_to_m(leg_units: float) -> tuple[str, float]:
    """Unit of a file from its standing leg length (hip to ankle, file units): the unit
    among m, inch, cm, mm that makes it closest (log scale) to an adult's 0.85 m, i.e.
    < 5.3 m, < 53 inch, < 269 cm, else mm. An ambiguous file (a 40 cm child's leg reads as
    40 inches) is fixed with ``"units"`` in the joint map."""
    name = min(UNITS_TO_M, key=lambda u: abs(np.log(max(leg_units, 1e-12) * UNITS_TO_M[u] / 0.85)))
    return name, UNITS_TO_M[name]


def file_to_world(up: str) -> np.ndarray:
    """(3, 3) rotation taking file vectors to our world (Z up): ``"y"``: BVH's usual Y up
    (:data:`BVH_TO_WORLD`), ``"z"``: already Z up (identity)."""
    return BVH_TO_WORLD if up == "y" else np.eye(3)


def _detect_up(pos: np.ndarray, idx) -> str | None:
    """"y" or "z": the file axis along which the head is above the ankles (median over
    frames, the axis holding > 70% of that vector); None when it is neither +Y nor +Z."""
    j = pos[:, idx]
    v = np.median(j[:, _H["head"]] - 0.5 * (j[:, _H["l_ankle"]] + j[:, _H["r_ankle"]]), axis=0)
    k = int(np.argmax(np.abs(v)))
    if np.abs(v[k]) < 0.7 * np.linalg.norm(v) or v[k] <= 0 or k == 0:
        return None
    return "yz"[k - 1]


def _local_axis(R: np.ndarray, world_dir: np.ndarray, frames=None) -> np.ndarray:
    """A direction fixed in a joint's frame, from world directions it should point along:
    the normalised mean of ``R^T world_dir`` over frames (or the boolean ``frames``).
    R (n, 3, 3), world_dir (n, 3)."""
    v = np.einsum("fba,fb->fa", R, _unit(world_dir))
    if frames is not None and np.any(frames):
        v = v[frames]
    return _unit(v.mean(axis=0))


def _blend_in_frames(bvh: BvhData, idx, M: np.ndarray, scale: float) -> int:
    """Number of frames right after a leading calibration pose (frame 0) that blend from
    it into the motion. CMU's Daz-friendly conversion does this over frames 1-3 (120 fps):
    the fastest joint then moves at 15-30 m/s, against 1-6 m/s in the motion. A frame k
    >= 1 is skipped while its fastest joint's speed to frame k + 1 exceeds
    max(8 m/s, 2 x the median fastest-joint speed of the first 2 s); at most 0.1 s."""
    fps = bvh.fps
    n = min(bvh.n_frames, int(round(2 * fps)) + 1)
    if n < 3:
        return 0
    pos, _ = bvh_global(replace(bvh, motion=bvh.motion[:n]))
    j = pos[:, idx] @ M.T
    sp = np.linalg.norm(np.diff(j, axis=0), axis=-1).max(axis=1) * fps * scale  # (n-1,) m/s
    thr = max(8.0, 2.0 * float(np.median(sp[1:])))
    limit = min(len(sp), 1 + int(round(0.1 * fps)))
    k = 1
    while k < limit and sp[k] > thr:
        k += 1
    return k - 1


def _check_geometry(P17: np.ndarray, toes: np.ndarray | None, where: str, map_name: str) -> None:
    """The map against the motion (world axes, file units): left/right limb lengths agree
    within 25%, and the toes point forward (``up x (r_hip - l_hip)``), not backward (a
    mirrored map). P17 (n, 17, 3); toes (n, 2, 3) [right, left] ankle-to-toe vectors or None."""
    for a, b in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "wrist")):
        ln = [float(np.median(np.linalg.norm(P17[:, _H[f"{s}_{b}"]] - P17[:, _H[f"{s}_{a}"]], axis=-1)))
              for s in ("l", "r")]
        if min(ln) <= 0 or max(ln) / min(ln) > 1.25:
            raise BvhError(f"{where}: joint map {map_name!r}: left and right {a}-{b} lengths differ "
                           f"({ln[0]:.3g} vs {ln[1]:.3g} file units); give the map with --bvh-map")
    if toes is None:
        return
    right = P17[:, _H["r_hip"]] - P17[:, _H["l_hip"]]
    fwd = np.cross(np.array([0.0, 0.0, 1.0]), right)
    fwd[:, 2] = 0.0
    th = toes.copy()
    th[..., 2] = 0.0
    ok = (np.linalg.norm(fwd, axis=-1) > 1e-9)[:, None] & (np.linalg.norm(th, axis=-1) > 1e-9)
    cos = np.sum(_unit(th) * _unit(fwd)[:, None], axis=-1)
    med = [float(np.median(cos[ok[:, k], k])) if ok[:, k].any() else 0.0 for k in range(2)]
    if max(med) < -0.3:
        raise BvhError(f"{where}: joint map {map_name!r}: both feet point backward relative to "
                       f"the hips (median cosine {med[0]:.2f}, {med[1]:.2f}): left and right are "
                       f"swapped; give the map with --bvh-map")


def bvh_to_h36m(path_or_bvh, fps: float, joint_map=None, skip_frames: int | None = None,
                max_frames: int | None = None) -> SourceJoints:
    """Source joints of a BVH clip, ready for IK (see :func:`retarget`).

    Steps:

    * map joints (:func:`resolve_joint_map`: a preset, names and structure, or the given
      map) and check the map against the motion (left/right limb lengths, toes forward);
    * find the file's up axis (head above ankles: +Y or +Z; ``"up"`` in a dict map
      overrides) and its units (:func:`units_to_m` on the leg length; ``"units"``
      overrides), and convert to world axes (Z up) and metres;
    * skip leading frames (``skip_frames``; None = skip frame 0 iff it is a T-pose or an
      A-pose, :func:`_is_calibration_pose`, together with the blend-in frames that follow
      it, :func:`_blend_in_frames`);
    * resample from the file's frame rate to ``fps`` by linear interpolation of joint
      positions over time (and of the foot/head direction vectors, renormalised; no
      rotation is interpolated). Output frame k is at time k / fps after the first used
      frame; ``max_frames`` caps the output length (only the source frames it needs are
      evaluated).

    Positions come from forward kinematics of the motion, so per-joint position channels
    (Bandai-Namco writes its offsets there), any rotation order and any rest pose work.
    Facing directions do not use the rest pose either: the head's forward axis is the
    mean of the body's forward (up x hip line) in the head's frame over the clip, the
    foot's lateral axis likewise from the hip line.
    """
    bvh = path_or_bvh if isinstance(path_or_bvh, BvhData) else read_bvh(path_or_bvh)
    where = bvh.path or "<BvhData>"
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be > 0, got {fps}")
    map_name, idx = resolve_joint_map(bvh, joint_map)
    if bvh.n_frames < 1:
        raise BvhError(f"{where}: no frames in MOTION block")
    opts = dict(joint_map) if isinstance(joint_map, dict) else {}

    # a sample of frames (at most ~200, over the whole clip) for axes, units and checks
    sample = np.unique(np.linspace(0, bvh.n_frames - 1, min(bvh.n_frames, 200)).round().astype(int))
    pos_s, rot_s = bvh_global(replace(bvh, motion=bvh.motion[sample]))
    up = opts.get("up") or _detect_up(pos_s, idx)
    if up is None:
        raise BvhError(f"{where}: cannot tell the up axis (the head is not above the ankles along +Y "
                       f"or +Z); give \"up\": \"y\" or \"z\" in --bvh-map")
    M = file_to_world(up)
    P_s = pos_s @ M.T
    j17_s = P_s[:, idx]
    leg_s = 0.5 * sum(np.linalg.norm(j17_s[:, _H[a]] - j17_s[:, _H[b]], axis=-1)
                      for a, b in (("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("l_hip", "l_knee"),
                                   ("l_knee", "l_ankle")))
    leg_units = float(np.median(leg_s))
    if not leg_units > 0:
        raise BvhError(f"{where}: degenerate legs (hip-knee-ankle length {leg_units})")
    unit_name, scale = ((opts["units"], UNITS_TO_M[opts["units"]]) if opts.get("units")
                        else units_to_m(leg_units))

    def toe_vectors(P, Rw):
        """(n, 2, 3) [right, left] ankle-to-toe vectors, world axes, or None."""
        out = []
        for side in ("r", "l"):
            fj = int(idx[_H[f"{side}_ankle"]])
            kids = bvh.children(fj)
            if kids:
                out.append(P[:, kids].mean(axis=1) - P[:, fj])
            elif fj in bvh.end_sites and np.linalg.norm(bvh.end_sites[fj]) > 0:
                out.append(np.einsum("fab,b->fa", Rw[:, fj], M @ bvh.end_sites[fj]))
            else:
                return None
        return np.stack(out, axis=1)

    Rw_s = M @ rot_s @ M.T
    _check_geometry(j17_s, toe_vectors(P_s, Rw_s), where, map_name)

    tpose, blend = False, 0
    if skip_frames is None:
        tpose = _is_calibration_pose(j17_s[0])
        skip = 1 if tpose and bvh.n_frames > 1 else 0
        if skip:
            blend = _blend_in_frames(bvh, idx, M, scale)
            skip += blend
    else:
        skip = int(skip_frames)
        if skip < 0:
            raise ValueError(f"skip_frames must be >= 0, got {skip_frames}")
    n_avail = bvh.n_frames - skip
    if n_avail < 1:
        raise BvhError(f"{where}: skipping {skip} frames leaves none of {bvh.n_frames}")

    src_fps = bvh.fps
    n_out = int(np.floor((n_avail - 1) * fps / src_fps + 1e-6)) + 1
    if max_frames is not None:
        if max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {max_frames}")
        n_out = min(n_out, int(max_frames))
    x = np.arange(n_out) * (src_fps / fps)  # fractional source frame of each output frame
    n_src = min(n_avail, int(np.ceil(x[-1] - 1e-9)) + 1)  # source frames needed
    sub = replace(bvh, motion=bvh.motion[skip:skip + n_src])
    pos, rot = bvh_global(sub)

    # world axes (still file units)
    P = pos @ M.T                                               # (n, J, 3)
    Rw = M @ rot @ M.T                                          # (n, J, 3, 3)
    j17 = P[:, idx]                                             # (n, 17, 3)
    up_w = np.array([0.0, 0.0, 1.0])

    # body forward per frame = up x (r_hip - l_hip), horizontal
    pelvis_right = j17[:, _H["r_hip"]] - j17[:, _H["l_hip"]]
    pelvis_right[:, 2] = 0.0
    pelvis_right = np.where(np.linalg.norm(pelvis_right, axis=-1, keepdims=True) < 1e-9,
                            np.array([1.0, 0.0, 0.0]), pelvis_right)
    pelvis_right = _unit(pelvis_right)
    body_fwd = np.cross(up_w, pelvis_right)

    # foot forward: the heading of the foot, up x (the foot's lateral axis), so a foot
    # pitched toe-down in swing (its toe behind the ankle) keeps its heading. The lateral
    # axis is fixed in the foot's frame: toe axis x up axis there, the toe axis from the
    # child joint or End Site (else the body's forward), the up axis the mean of world up
    # seen from the foot over its stance frames (ankle within 3 cm of its 10th-percentile
    # height: the foot is flat-ish then; over all frames a run's toe-down swing dominates)
    toes = toe_vectors(P, Rw)
    foot_fwd = np.zeros((len(j17), 2, 3))
    for k, side in enumerate(("r", "l")):
        fj = int(idx[_H[f"{side}_ankle"]])
        toe_l = _local_axis(Rw[:, fj], toes[:, k] if toes is not None else body_fwd)
        z_m = P[:, fj, 2] * scale
        stance = z_m <= np.quantile(z_m, 0.1) + 0.03
        up_l = _local_axis(Rw[:, fj], np.broadcast_to(up_w, body_fwd.shape), stance)
        lateral_l = np.cross(toe_l, up_l)
        if np.linalg.norm(lateral_l) < 1e-6:  # toe axis along up: fall back to the hip line
            lateral_l = _local_axis(Rw[:, fj], pelvis_right)
        f = np.cross(up_w, np.einsum("fab,b->fa", Rw[:, fj], _unit(lateral_l)))
        f[:, 2] = 0.0
        f = _unit(np.where(np.linalg.norm(f, axis=-1, keepdims=True) < 1e-6, body_fwd, f))
        # the heading is ill-conditioned when the toe points near vertically (a foot kicked
        # up behind in a run: rolling the foot about its long axis then turns the lateral
        # axis about vertical; measured swinging 130 deg in one frame at 30 fps): it fades
        # to the hips' heading as the toe's horizontal share drops below 0.5 (30 deg from
        # vertical), and so does a heading more than 60 deg from the hips' (fully at 100)
        toe_w = np.einsum("fab,b->fa", Rw[:, fj], toe_l)
        w_toe = np.clip(np.linalg.norm(toe_w[:, :2], axis=-1, keepdims=True) / 0.5, 0.0, 1.0)
        f = _unit(w_toe * f + (1 - w_toe) * body_fwd)
        cos = np.sum(f * body_fwd, axis=-1, keepdims=True)
        w = np.clip((cos - FOOT_HEADING_COS[1]) / (FOOT_HEADING_COS[0] - FOOT_HEADING_COS[1]), 0.0, 1.0)
        foot_fwd[:, k] = _unit(w * f + (1 - w) * body_fwd)
    hj = int(idx[_H["head"]])
    head_fwd = _unit(np.einsum("fab,b->fa", Rw[:, hj], _local_axis(Rw[:, hj], body_fwd)))

    # twist of each limb from the source's own upper-bone rotation: the hinge axis
    # (sign x upper x lower bone, as the IK defines it) over frames bent > 20 deg, fixed in
    # the thigh's / upper arm's frame; a straight limb then keeps the source's twist
    # (from positions alone it is unknown there: a wave's straight arm flipped ~90 deg)
    hints = np.zeros((len(j17), len(HINT_LIMBS), 3))
    for k, limb in enumerate(HINT_LIMBS):
        side, kind = limb.split("_")
        a, b, c = ((f"{side}_hip", f"{side}_knee", f"{side}_ankle") if kind == "leg"
                   else (f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"))
        sign = -1.0 if kind == "leg" else 1.0
        n = sign * np.cross(_unit(j17[:, _H[b]] - j17[:, _H[a]]), _unit(j17[:, _H[c]] - j17[:, _H[b]]))
        bent = np.linalg.norm(n, axis=-1) > np.sin(np.radians(20.0))
        ju = int(idx[_H[a]])
        if bent.sum() < 5:  # never bent: no source twist to keep, the IK's own hint (NaN)
            hints[:, k] = np.nan
            continue
        hints[:, k] = np.einsum("fab,b->fa", Rw[:, ju], _local_axis(Rw[:, ju], n, bent))

    # resample (linear in time; directions renormalised)
    i0 = np.clip(np.floor(x + 1e-9).astype(int), 0, n_src - 1)
    i1 = np.minimum(i0 + 1, n_src - 1)
    w = np.clip(x - i0, 0.0, 1.0)

    def lerp(a):
        ww = w.reshape((-1,) + (1,) * (a.ndim - 1))
        return (1 - ww) * a[i0] + ww * a[i1]

    info = {
        "source": where, "source_fps": src_fps, "frames_used": (skip, skip + n_src),
        "n_source_frames": n_src, "source_total_frames": bvh.n_frames, "skipped_frames": skip,
        "tpose_skipped": bool(tpose and skip_frames is None and skip >= 1),
        "blend_in_skipped": blend, "joint_map": map_name,
        "joints": {h: bvh.names[int(i)] for h, i in zip(H36M_JOINTS, idx)},
        "up_axis": up, "units": unit_name, "units_to_m": scale, "leg_length_m": leg_units * scale,
    }
    return SourceJoints(joints17=lerp(j17) * scale, foot_forward=_unit(lerp(foot_fwd)),
                        head_forward=_unit(lerp(head_fwd)), fps=float(fps), info=info,
                        limb_hints=_unit(lerp(hints)))  # NaN stays NaN


def retarget(path_or_bvh, bone_lengths: np.ndarray, fps: float, joint_map=None,
             ankle_height: float = 0.08, skip_frames: int | None = None, name: str = "",
             max_frames: int | None = None) -> MotionClip:
    """Retarget a BVH clip onto a FLEX-rig body.

    Args:
        path_or_bvh: BVH file path, :class:`BvhData`, or the :class:`SourceJoints` of one
            (:func:`bvh_to_h36m` at ``fps``; the map / skip arguments are then unused).
        bone_lengths: (10,) target body's bone lengths, metres.
        fps: output frame rate (the clip is resampled from the file's rate).
        joint_map: None = :func:`detect_joint_map`, a :data:`JOINT_MAPS` key or a dict
            H36M joint name -> BVH joint name.
        ankle_height: metres; the lowest ankle height over the clip is put here.
        skip_frames: leading source frames to drop; None = drop frame 0 iff it is a
            T-pose (arms within ~20 deg of horizontal), as CMU clips start with one,
            plus the few frames that blend from it into the motion (CMU: frames 1-3 at
            120 fps, joints moving at 15-30 m/s; see ``_blend_in_frames``). Meta
            ``skipped_frames`` says how many were dropped.
        name: clip name (default: the file's stem).
        max_frames: keep at most this many output frames (None = all).

    Method: :func:`bvh_to_h36m` (axes, units, resampling), then
    :func:`~synth.motion.ik.rig_rotations_from_joints` with foot and head forward
    directions (keeps every bone direction, imposes the target bone lengths). The root
    trajectory is scaled about the world origin by (target leg length / source leg
    length, hip to ankle) so strides fit the new body, then shifted vertically so the
    lowest ankle over the clip (FK with the new bones) is at ``ankle_height``; if some
    other joint centre would then be below the floor (z < 0) the body is raised so that
    it is not (meta ``floor_raise_m``). ``foot_contact`` is :func:`detect_foot_contact`
    on the retargeted ankles: ankle within 3 cm of its local floor height (lowest within
    +-0.5 s) and slow (runs below 0.5 m/s that come to rest below 0.25 m/s).

    Returns:
        MotionClip with meta: source (path), source_fps, frames_used (first, stop)
        source frame indices, skipped_frames, tpose_skipped, blend_in_skipped, joint_map
        (name, or "custom"), units_to_m, leg_length_m (source), stride_scale,
        ankle_height_m, floor_raise_m.
    """
    bl = np.asarray(bone_lengths, float)
    if bl.shape != (N_BONES,) or not np.all(np.isfinite(bl)) or np.any(bl <= 0):
        raise ValueError(f"bone_lengths: expected ({N_BONES},) positive metres, got {bl!r}")
    if isinstance(path_or_bvh, SourceJoints):  # already mapped and resampled (e.g. cached)
        if abs(path_or_bvh.fps - fps) > 1e-9:
            raise ValueError(f"SourceJoints at {path_or_bvh.fps} fps, retarget asked for {fps}")
        src = path_or_bvh
        if max_frames is not None:
            src = replace(src, joints17=src.joints17[:max_frames], foot_forward=src.foot_forward[:max_frames],
                          head_forward=src.head_forward[:max_frames],
                          limb_hints=None if src.limb_hints is None else src.limb_hints[:max_frames])
    else:
        src = bvh_to_h36m(path_or_bvh, fps, joint_map=joint_map, skip_frames=skip_frames,
                          max_frames=max_frames)
    rot, root_src = rig_rotations_from_joints(src.joints17, src.foot_forward, src.head_forward,
                                              src.limb_hints)
    k = leg_reach(bl) / src.info["leg_length_m"]
    root = root_src * k
    J = forward_kinematics(rot, bl, root)
    shift = float(ankle_height) - float(rig_ankles(J)[..., 2].min())
    lowest = float(J[..., 2].min()) + shift
    raise_by = max(0.0, -lowest)
    root[:, 2] += shift + raise_by
    J[..., 2] += shift + raise_by
    contact = detect_foot_contact(rig_ankles(J), fps)
    meta = dict(src.info)
    meta.update(stride_scale=k, floor_raise_m=raise_by, ankle_height_m=float(ankle_height))
    src_name = Path(src.info["source"]).stem if src.info["source"] != "<BvhData>" else "bvh"
    return MotionClip(rotations=rot, root_pos=root, bone_lengths=bl.copy(), foot_contact=contact,
                      fps=float(fps), name=name or src_name, meta=meta)
