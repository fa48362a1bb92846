"""A user's own rigged character (glTF / FBX) in place of the built-in capsule body.

The character is driven so that the ground truth stays exact: for every frame, each
*mapped* bone (one per H36M joint, see :data:`synth.motion.bvh.JOINT_MAPS` or a JSON
map) gets an armature-space target matrix whose translation is our ground-truth joint,
whose rest "head -> mapped child head" direction points at our ground-truth child joint,
whose twist follows our rig's global frame, and which is scaled along the bone's own Y
so the character's segment length equals the subject's bone length (the mesh stretches).
Unmapped bones (fingers, toes, clavicles, extra spine bones...) keep their rest pose
relative to their parent. Pose-bone basis matrices are solved in numpy in hierarchy
order and keyed with constant interpolation, like the built-in character.

The armature is first scaled uniformly so that its trunk + leg length matches the
subject's; every bone is set to not inherit its parent's scale (``inherit_scale='NONE'``)
and not to be connected, so a basis with a scale along Y is exactly representable.

The parts of this module that check paths and maps do not need Blender; ``bpy`` is
imported only by the functions that build the scene.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from geometry.kinematics import rigid_matrix  # module level: used by solve_pose, which needs no bpy
from geometry.rotations import rotation_between, unit as _unit
from geometry.skeleton import H36M_JOINTS, N_RIG, RIG_INDEX, RIG_JOINTS, RIG_TO_H36M

from ..motion import bvh as _bvh

#: file extension -> importer
IMPORTERS = {".glb": "gltf", ".gltf": "gltf", ".fbx": "fbx"}
#: H36M joints a character may leave unmapped (rigs with fewer spine bones)
OPTIONAL_JOINTS = ("spine", "thorax")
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
#: the capsule segment (synth.body) a mapped bone's faces count as (for face_segment)
JOINT_SEGMENT = {
    "pelvis": "abdomen", "spine": "chest", "thorax": "neck", "neck": "head", "head": "head",
    "r_hip": "r_thigh", "r_knee": "r_shin", "r_ankle": "r_foot",
    "l_hip": "l_thigh", "l_knee": "l_shin", "l_ankle": "l_foot",
    "r_shoulder": "r_upper_arm", "r_elbow": "r_forearm", "r_wrist": "r_hand",
    "l_shoulder": "l_upper_arm", "l_elbow": "l_forearm", "l_wrist": "l_hand",
}
SCALE_RANGE = (1.0 / 3.0, 3.0)  # per-bone stretch along Y is clipped to this range


# ----------------------------------------------------------------------------------------
# the specification (no Blender needed)

@dataclass(frozen=True)
class CharacterSpec:
    """One character file for every subject, or one file per subject, plus a bone map.

    Attributes:
        paths: one path (every subject gets its own imported copy) or one per subject.
        map_name: "mixamo" (or another :data:`~synth.motion.bvh.JOINT_MAPS` key) or the
            JSON file's path.
        table: H36M joint name -> bone name ("|" separates alternatives; names match
            exactly, else case-insensitively ignoring any "namespace:" prefix).
    """

    paths: tuple
    map_name: str = "mixamo"
    table: dict = field(default_factory=dict)

    def path_for(self, k: int) -> Path:
        return Path(self.paths[min(k, len(self.paths) - 1)])


def load_bone_map(spec) -> tuple[str, dict]:
    """``spec``: None / a JOINT_MAPS key / a path to a JSON object {H36M joint: bone name}
    / a dict -> (name, table). Raises ValueError naming what is wrong."""
    if spec is None:
        spec = "mixamo"
    if isinstance(spec, dict):
        name, table = "custom", dict(spec)
    elif str(spec) in _bvh.JOINT_MAPS:
        return str(spec), dict(_bvh.JOINT_MAPS[str(spec)])
    else:
        p = Path(spec)
        if p.suffix.lower() != ".json":
            raise ValueError(f"unknown character bone map {str(spec)!r}; use one of: {', '.join(_bvh.JOINT_MAPS)}, "
                             "or a .json file mapping H36M joint names to bone names")
        if not p.is_file():
            raise ValueError(f"character bone map file not found: {p}")
        try:
            table = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"{p}: not a readable JSON bone map ({e})") from None
        name = str(p)
    if not isinstance(table, dict) or not all(isinstance(k, str) and isinstance(v, str) and v.strip()
                                              for k, v in table.items()):
        raise ValueError(f"{name}: a bone map must be a JSON object of H36M joint name -> bone name (strings)")
    unknown = sorted(set(table) - set(H36M_JOINTS))
    if unknown:
        raise ValueError(f"{name}: unknown joint names {', '.join(unknown)}; "
                         f"H36M joints are {', '.join(H36M_JOINTS)}")
    absent = [h for h in H36M_JOINTS if h not in table and h not in OPTIONAL_JOINTS]
    if absent:
        raise ValueError(f"{name}: no bone given for {', '.join(absent)} (only {' and '.join(OPTIONAL_JOINTS)} "
                         "may be left out)")
    return name, table


def character_spec(paths, bone_map=None) -> CharacterSpec:
    """Check character file(s) and the bone map; ValueError (one line) when anything is wrong."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = tuple(Path(p) for p in paths)
    if not 1 <= len(paths) <= 2:
        raise ValueError("--character takes one file (used for both subjects) or two (one per subject), "
                         f"got {len(paths)}")
    for p in paths:
        if p.suffix.lower() not in IMPORTERS:
            raise ValueError(f"{p}: unsupported character file type {p.suffix or '(none)'!r}; "
                             f"use {', '.join(IMPORTERS)}")
        if not p.is_file():
            raise ValueError(f"character file not found: {p}")
    name, table = load_bone_map(bone_map)
    return CharacterSpec(paths=paths, map_name=name, table=table)


def as_character_spec(character) -> CharacterSpec:
    """A CharacterSpec, or one path / a list of paths (default "mixamo" bone map)."""
    if isinstance(character, CharacterSpec):
        return character
    return character_spec(character)


def resolve_bones(bone_names, table: dict, where: str = "") -> dict:
    """H36M joint -> bone name for the bones of one armature. ValueError lists what is
    missing; spine / thorax may be missing (or share a bone with each other)."""
    found, missing = _bvh._resolve(SimpleNamespace(names=list(bone_names)), table)
    required = [m for m in missing if m.split("=")[0].split(" ")[0] not in OPTIONAL_JOINTS]
    if required:
        raise ValueError(f"{where}: bone map does not fit this armature: missing {', '.join(required)} "
                         f"({len(bone_names)} bones, e.g. {', '.join(list(bone_names)[:6])})")
    if "spine" in found and "thorax" in found and found["spine"] == found["thorax"]:
        del found["spine"]
    by_bone = {}
    for h, i in found.items():
        by_bone.setdefault(i, []).append(h)
    shared = [f"{'/'.join(hs)}={bone_names[i]}" for i, hs in by_bone.items() if len(hs) > 1]
    if shared:
        raise ValueError(f"{where}: bone map puts several joints on one bone: {', '.join(shared)}")
    return {h: bone_names[found[h]] for h in H36M_JOINTS if h in found}


# ----------------------------------------------------------------------------------------
# numpy posing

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
    T = J17.shape[0]
    B = len(bone_names)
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

    # hierarchy: Blender composes (inherit_scale NONE, not connected, local location)
    #   rotscale = orth(P_parent) @ offs, loc = P_parent @ offs, offs = ML_parent^-1 @ ML
    #   P[:3, :3] = rotscale[:3, :3] @ basis[:3, :3];  P[:3, 3] = loc @ basis_location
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
    return {"basis": basis, "pose": pose, "scale_y": scale_y}


def _basis_channels(basis):
    """(T, 4, 4) basis = T @ R @ S (S diagonal) -> location (T, 3), quaternion (T, 4), scale (T, 3)."""
    from geometry.rotations import matrix_to_quat, quat_continuous
    s = np.linalg.norm(basis[:, :3, :3], axis=-2)  # column norms
    R = basis[:, :3, :3] / s[:, None, :]
    return basis[:, :3, 3], quat_continuous(matrix_to_quat(R)), s


# ----------------------------------------------------------------------------------------
# Blender side

@dataclass
class BuiltCharacter:
    armature: object
    body: object                 # the joined skinned mesh (one object)
    face_segment: np.ndarray     # (F,) capsule segment index of each face
    rig_bones: list              # (R,) bone name standing for each rig joint (None: unmapped)
    mapped: dict                 # H36M joint -> bone name
    scale_y: dict                # H36M joint -> stretch along the bone's Y
    size_factor: float           # uniform scale applied to the armature
    path: Path = None


def _import(path: Path):
    import bpy

    from .studio import _quiet
    before = set(bpy.data.objects)
    kind = IMPORTERS[path.suffix.lower()]
    try:
        with _quiet():
            if kind == "gltf":
                bpy.ops.import_scene.gltf(filepath=str(path), disable_bone_shape=True)
            else:
                bpy.ops.import_scene.fbx(filepath=str(path))
    except Exception as e:  # importers raise RuntimeError (or others) on bad files
        msg = " ".join(str(e).split())[:200]
        raise ValueError(f"{path}: cannot import this {kind.upper()} file ({msg})") from None
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    return [o for o in bpy.data.objects if o not in before]


def _remove(objs):
    import bpy
    for o in objs:
        bpy.data.objects.remove(o, do_unlink=True)


def build_user_character(k: int, spec: CharacterSpec, body, clip, collection) -> BuiltCharacter:
    """Import subject k's character file, fit and key it to ``clip`` (see module doc)."""
    import bpy
    from mathutils import Matrix

    from geometry.kinematics import forward_kinematics, forward_kinematics_global
    from geometry.rotations import quat_identity

    from ..body import SEGMENT_NAMES
    from .studio import _key, _new_action

    path = spec.path_for(k)
    new = _import(path)
    arms = [o for o in new if o.type == "ARMATURE"]
    if not arms:
        kinds = sorted({o.type.lower() for o in new})
        raise ValueError(f"{path}: no armature in the file (found {len(new)} objects: "
                         f"{', '.join(kinds) or 'none'}); a rigged character is needed")
    errors, arm, mapped = [], None, None
    for a in arms:
        try:
            mapped = resolve_bones([b.name for b in a.data.bones], spec.table, f"{path} (map {spec.map_name})")
            arm = a
            break
        except ValueError as e:
            errors.append(str(e))
    if arm is None:
        raise ValueError(errors[0] if len(errors) == 1 else "; ".join(errors))

    # the character's meshes: skinned to this armature, or rigidly parented to one of its bones
    def _skinned(o):
        return o.type == "MESH" and any(m.type == "ARMATURE" and m.object == arm for m in o.modifiers)
    meshes = [o for o in new if _skinned(o) or (o.type == "MESH" and o.parent == arm and o.parent_type == "BONE"
                                                and o.parent_bone in arm.data.bones)]
    if not meshes:
        raise ValueError(f"{path}: armature {arm.name!r} deforms no mesh (no skinned mesh in the file)")
    # drop everything else of the file (other armatures, cameras, lights, props)
    keep = set(meshes) | {arm}
    bpy.context.view_layer.update()
    for o in list(keep):
        if o.parent is not None and o.parent not in keep:
            mw = o.matrix_world.copy()
            o.parent = None
            o.matrix_world = mw
    _remove([o for o in new if o not in keep])
    arm.animation_data_clear()  # the file's own animation, drivers, constraints and pose go
    for o in meshes:
        o.animation_data_clear()
    arm.data.pose_position = "POSE"  # rest pose, evaluated as a pose
    for pb in arm.pose.bones:
        for c in list(pb.constraints):
            pb.constraints.remove(c)
        pb.rotation_mode = "QUATERNION"
        pb.location = (0.0, 0.0, 0.0)
        pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)
    for o in [arm] + meshes:  # everything in the studio's collection, visible, renderable
        if o.name not in collection.objects:
            collection.objects.link(o)
        for coll in list(o.users_collection):
            if coll != collection:
                coll.objects.unlink(o)
        o.hide_viewport = o.hide_render = o.hide_select = False
        o.hide_set(False)

    # rigid bone-parented meshes become skinned (weight 1 to their bone), then all are joined
    bpy.context.view_layer.update()
    for o in meshes:
        mw = o.matrix_world.copy()
        if o.parent_type == "BONE":
            vg = o.vertex_groups.get(o.parent_bone) or o.vertex_groups.new(name=o.parent_bone)
            vg.add(list(range(len(o.data.vertices))), 1.0, "REPLACE")
        o.parent, o.parent_type = arm, "OBJECT"
        o.matrix_parent_inverse = arm.matrix_world.inverted()
        o.matrix_basis = mw  # world = parent @ parent_inverse @ basis = basis
        if not _skinned(o):
            o.modifiers.new("Armature", "ARMATURE").object = arm
    main = max(meshes, key=lambda o: len(o.data.vertices))
    if len(meshes) > 1:
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        for o in meshes:
            o.select_set(True)
        bpy.context.view_layer.objects.active = main
        bpy.ops.object.join()
    body_ob = main
    mods = [m for m in body_ob.modifiers if m.type == "ARMATURE"]
    for m in mods[1:]:
        body_ob.modifiers.remove(m)
    mods[0].object = arm
    body_ob.name = f"subject_{k}"
    arm.name = f"subject_{k}_rig"
    body_ob["subject_id"] = k
    for m in body_ob.data.materials:  # Workbench shows diffuse_color: take the Principled base colour
        if m is None or getattr(m, "node_tree", None) is None:
            continue
        bsdf = next((n for n in m.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
        if bsdf is not None and not bsdf.inputs["Base Color"].is_linked:
            m.diffuse_color = tuple(bsdf.inputs["Base Color"].default_value)

    # bones: unconnected, no scale inheritance, local location, no constraints, rest pose
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    for eb in arm.data.edit_bones:
        eb.use_connect = False
        eb.inherit_scale = "NONE"
        eb.use_inherit_rotation = True
        eb.use_local_location = True
    bpy.ops.object.mode_set(mode="OBJECT")

    # uniform size: the character's pelvis->neck + mean leg length = the subject's
    A = np.array(arm.matrix_world)
    sv = np.linalg.svd(A[:3, :3], compute_uv=False)
    if np.linalg.det(A[:3, :3]) <= 0 or sv.max() / sv.min() > 1.001:
        raise ValueError(f"{path}: armature {arm.name!r} has a non-uniform or mirroring object scale "
                         f"{tuple(np.round(sv, 4))}; apply the scale in Blender first")
    bones = list(arm.data.bones)
    depth = {b.name: len(b.parent_recursive) for b in bones}
    bones.sort(key=lambda b: depth[b.name])
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([index[b.parent.name] if b.parent else -1 for b in bones])
    ML = np.array([np.array(b.matrix_local) for b in bones])
    rest_rig = forward_kinematics(quat_identity((N_RIG,)), body.bone_lengths)  # (R, 3)
    R36 = rest_rig[RIG_TO_H36M]
    Hh = {h: i for i, h in enumerate(H36M_JOINTS)}

    def size(pts):
        legs = np.mean([np.linalg.norm(pts[f"{s}_hip"] - pts[f"{s}_knee"])
                        + np.linalg.norm(pts[f"{s}_knee"] - pts[f"{s}_ankle"]) for s in "rl"])
        return float(np.linalg.norm(pts["neck"] - pts["pelvis"]) + legs)
    hw = {h: A[:3, :3] @ ML[index[b], :3, 3] + A[:3, 3] for h, b in mapped.items()}
    u = size({h: R36[Hh[h]] for h in H36M_JOINTS}) / max(size(hw), 1e-9)
    A[:3, :3] *= u
    arm.matrix_world = Matrix(A.tolist())
    bpy.context.view_layer.update()
    A = np.array(arm.matrix_world)

    pos, G = forward_kinematics_global(clip.rotations, clip.bone_lengths, clip.root_pos)
    J17 = pos[:, RIG_TO_H36M]
    sol = solve_pose(names, parents, ML, A, mapped, J17, G, rest_rig)
    cb = _new_action(arm, f"subject_{k}_motion", "OBJECT")
    for h, bname in mapped.items():
        b = index[bname]
        loc, q, s = _basis_channels(sol["basis"][:, b])
        _key(cb, f'pose.bones["{bname}"].location', loc, group=bname)
        _key(cb, f'pose.bones["{bname}"].rotation_quaternion', q, group=bname)
        _key(cb, f'pose.bones["{bname}"].scale', s, group=bname)

    # face -> capsule segment, from each face's dominant bone (its nearest mapped ancestor)
    bone_to_joint = {v: h for h, v in mapped.items()}
    clavicle_of = {}  # unmapped bones above a mapped shoulder bone -> side
    for side in "rl":
        for a in arm.data.bones[mapped[f"{side}_shoulder"]].parent_recursive:
            clavicle_of.setdefault(a.name, side)
    seg_of_bone = {}
    for b in bones:
        a = b
        while a is not None and a.name not in bone_to_joint:
            a = a.parent
        seg = "pelvis" if a is None else JOINT_SEGMENT[bone_to_joint[a.name]]
        if a is not None and a is not b and bone_to_joint[a.name] == "thorax" and b.name in clavicle_of:
            seg = f"{clavicle_of[b.name]}_clavicle"
        seg_of_bone[b.name] = SEGMENT_NAMES.index(seg)
    me = body_ob.data
    group_seg = {g.index: seg_of_bone.get(g.name, 0) for g in body_ob.vertex_groups}
    vseg = np.zeros(len(me.vertices), np.int64)
    for v in me.vertices:
        best, w = None, 0.0
        for g in v.groups:
            if g.weight > w and g.group in group_seg:
                best, w = g.group, g.weight
        if best is not None:
            vseg[v.index] = group_seg[best]
    loop_start = np.zeros(len(me.polygons), np.int64)
    me.polygons.foreach_get("loop_start", loop_start)
    loop_vert = np.zeros(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", loop_vert)
    face_segment = vseg[loop_vert[loop_start]] if len(loop_start) else np.zeros(0, np.int64)

    rig_bones = []
    for j, n in enumerate(RIG_JOINTS):
        h = {"pelvis_spine": "pelvis", "thorax_l": "thorax", "thorax_r": "thorax"}.get(n, n)
        rig_bones.append(mapped.get(h))
    missing = [h for h in OPTIONAL_JOINTS if h not in mapped]
    if missing:
        print(f"note: {path.name}: no bone for {', '.join(missing)}; those joints are not pinned to a bone",
              file=sys.stderr)
    return BuiltCharacter(armature=arm, body=body_ob, face_segment=face_segment, rig_bones=rig_bones,
                          mapped=mapped, scale_y=sol["scale_y"], size_factor=u, path=path)
