"""A user's own rigged character (glTF / FBX) in place of the built-in capsule body.

The character is driven so that the ground truth stays exact: for every frame, each
*mapped* bone (one per H36M joint, see :data:`synth.motion.retarget.JOINT_MAPS` or a JSON
map) gets an armature-space target matrix whose translation is our ground-truth joint,
whose rest "head -> mapped child head" direction points at our ground-truth child joint,
whose twist follows our rig's global frame, and which is scaled along the bone's own Y
so the character's segment length equals the subject's bone length (the mesh stretches).
Unmapped bones (fingers, toes, clavicles, extra spine bones...) keep their rest pose
relative to their parent. Pose-bone basis matrices are solved in numpy in hierarchy
order (:mod:`synth.blender.character_pose`) and keyed with constant interpolation, like
the built-in character.

The armature is first scaled uniformly so that its trunk + leg length matches the
subject's; every bone is set to not inherit its parent's scale (``inherit_scale='NONE'``)
and not to be connected, so a basis with a scale along Y is exactly representable.

The checks of paths and maps (no Blender needed) are :mod:`synth.blender.character_checks`;
this module builds the scene.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import bpy  # this package is the only place that imports bpy
from mathutils import Matrix

from geometry.kinematics import forward_kinematics, forward_kinematics_global
from geometry.rotations import quat_identity
from geometry.skeleton import H36M_JOINTS, N_RIG, RIG_JOINTS, RIG_TO_H36M

from ..body import SEGMENT_NAMES
from .bpy_util import key_values, new_action, quiet, remove_objects
from .character_checks import IMPORTERS, OPTIONAL_JOINTS, CharacterSpec, resolve_bones
from .character_pose import basis_channels, solve_pose

#: the capsule segment (synth.body) a mapped bone's faces count as (for face_segment)
JOINT_SEGMENT = {
    "pelvis": "abdomen", "spine": "chest", "thorax": "neck", "neck": "head", "head": "head",
    "r_hip": "r_thigh", "r_knee": "r_shin", "r_ankle": "r_foot",
    "l_hip": "l_thigh", "l_knee": "l_shin", "l_ankle": "l_foot",
    "r_shoulder": "r_upper_arm", "r_elbow": "r_forearm", "r_wrist": "r_hand",
    "l_shoulder": "l_upper_arm", "l_elbow": "l_forearm", "l_wrist": "l_hand",
}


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


def build_user_character(k: int, spec: CharacterSpec, body, clip, collection) -> BuiltCharacter:
    """Import subject k's character file, fit and key it to ``clip`` (see module doc)."""
    path = spec.path_for(k)
    new = _import(path)
    arm, mapped = _find_armature(path, new, spec)
    meshes = _keep_character(path, new, arm, collection)
    body_ob = _join_meshes(k, arm, meshes)
    _free_bones(arm)
    bones, names, index, parents, ML = _bone_table(arm)
    rest_rig = forward_kinematics(quat_identity((N_RIG,)), body.bone_lengths)  # (R, 3)
    u, A = _fit_size(path, arm, mapped, index, ML, rest_rig)
    pos, G = forward_kinematics_global(clip.rotations, clip.bone_lengths, clip.root_pos)
    sol = solve_pose(names, parents, ML, A, mapped, pos[:, RIG_TO_H36M], G, rest_rig)
    _key_pose(k, arm, mapped, index, sol["basis"])
    face_segment = _face_segments(body_ob, _bone_segments(arm, bones, mapped))
    rig_bones = [mapped.get({"pelvis_spine": "pelvis", "thorax_l": "thorax", "thorax_r": "thorax"}.get(n, n))
                 for n in RIG_JOINTS]
    missing = [h for h in OPTIONAL_JOINTS if h not in mapped]
    if missing:
        print(f"note: {path.name}: no bone for {', '.join(missing)}; those joints are not pinned to a bone",
              file=sys.stderr)
    return BuiltCharacter(armature=arm, body=body_ob, face_segment=face_segment, rig_bones=rig_bones,
                          mapped=mapped, scale_y=sol["scale_y"], size_factor=u, path=path)


# ----------------------------------------------------------------------------------------
# import and clean up

def _import(path: Path):
    """Import one character file; returns the objects it added. ValueError on a bad file."""
    before = set(bpy.data.objects)
    kind = IMPORTERS[path.suffix.lower()]
    try:
        with quiet():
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


def _find_armature(path: Path, new: list, spec: CharacterSpec):
    """The first imported armature the bone map fits, and its H36M joint -> bone name."""
    arms = [o for o in new if o.type == "ARMATURE"]
    if not arms:
        kinds = sorted({o.type.lower() for o in new})
        raise ValueError(f"{path}: no armature in the file (found {len(new)} objects: "
                         f"{', '.join(kinds) or 'none'}); a rigged character is needed")
    errors = []
    for a in arms:
        try:
            return a, resolve_bones([b.name for b in a.data.bones], spec.table, f"{path} (map {spec.map_name})")
        except ValueError as e:
            errors.append(str(e))
    raise ValueError(errors[0] if len(errors) == 1 else "; ".join(errors))


def _skinned(o, arm) -> bool:
    return o.type == "MESH" and any(m.type == "ARMATURE" and m.object == arm for m in o.modifiers)


def _keep_character(path: Path, new: list, arm, collection) -> list:
    """Keep the armature and its meshes (skinned to it, or rigidly parented to one of its
    bones), in rest pose, in ``collection``; drop everything else of the file."""
    meshes = [o for o in new if _skinned(o, arm) or (o.type == "MESH" and o.parent == arm and o.parent_type == "BONE"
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
    remove_objects([o for o in new if o not in keep])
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
    return meshes


def _join_meshes(k: int, arm, meshes: list):
    """Rigid bone-parented meshes become skinned (weight 1 to their bone), then all are
    joined into one object ``subject_<k>`` deformed by one Armature modifier."""
    bpy.context.view_layer.update()
    for o in meshes:
        mw = o.matrix_world.copy()
        if o.parent_type == "BONE":
            vg = o.vertex_groups.get(o.parent_bone) or o.vertex_groups.new(name=o.parent_bone)
            vg.add(list(range(len(o.data.vertices))), 1.0, "REPLACE")
        o.parent, o.parent_type = arm, "OBJECT"
        o.matrix_parent_inverse = arm.matrix_world.inverted()
        o.matrix_basis = mw  # world = parent @ parent_inverse @ basis = basis
        if not _skinned(o, arm):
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
    return body_ob


def _free_bones(arm):
    """Bones: unconnected, no scale inheritance, local location (see the module doc)."""
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    for eb in arm.data.edit_bones:
        eb.use_connect = False
        eb.inherit_scale = "NONE"
        eb.use_inherit_rotation = True
        eb.use_local_location = True
    bpy.ops.object.mode_set(mode="OBJECT")


# ----------------------------------------------------------------------------------------
# fit and pose

def _bone_table(arm):
    """The armature's bones in hierarchy order (parents first): bones, names, name -> index,
    parent indices (-1: root), rest matrices (B, 4, 4) in armature space."""
    bones = list(arm.data.bones)
    depth = {b.name: len(b.parent_recursive) for b in bones}
    bones.sort(key=lambda b: depth[b.name])
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([index[b.parent.name] if b.parent else -1 for b in bones])
    ML = np.array([np.array(b.matrix_local) for b in bones])
    return bones, names, index, parents, ML


def _trunk_leg_size(pts) -> float:
    legs = np.mean([np.linalg.norm(pts[f"{s}_hip"] - pts[f"{s}_knee"])
                    + np.linalg.norm(pts[f"{s}_knee"] - pts[f"{s}_ankle"]) for s in "rl"])
    return float(np.linalg.norm(pts["neck"] - pts["pelvis"]) + legs)


def _fit_size(path: Path, arm, mapped: dict, index: dict, ML, rest_rig):
    """Scale the armature uniformly so its pelvis->neck + mean leg length is the subject's;
    returns the factor and the new armature world matrix (4, 4)."""
    A = np.array(arm.matrix_world)
    sv = np.linalg.svd(A[:3, :3], compute_uv=False)
    if np.linalg.det(A[:3, :3]) <= 0 or sv.max() / sv.min() > 1.001:
        raise ValueError(f"{path}: armature {arm.name!r} has a non-uniform or mirroring object scale "
                         f"{tuple(np.round(sv, 4))}; apply the scale in Blender first")
    R36 = rest_rig[RIG_TO_H36M]
    hw = {h: A[:3, :3] @ ML[index[b], :3, 3] + A[:3, 3] for h, b in mapped.items()}
    u = _trunk_leg_size({h: R36[i] for i, h in enumerate(H36M_JOINTS)}) / max(_trunk_leg_size(hw), 1e-9)
    A[:3, :3] *= u
    arm.matrix_world = Matrix(A.tolist())
    bpy.context.view_layer.update()
    return u, np.array(arm.matrix_world)


def _key_pose(k: int, arm, mapped: dict, index: dict, basis):
    """Key the mapped pose bones' location, rotation and scale from the solved basis (T, B, 4, 4)."""
    cb = new_action(arm, f"subject_{k}_motion", "OBJECT")
    for bname in mapped.values():
        loc, q, s = basis_channels(basis[:, index[bname]])
        key_values(cb, f'pose.bones["{bname}"].location', loc, group=bname)
        key_values(cb, f'pose.bones["{bname}"].rotation_quaternion', q, group=bname)
        key_values(cb, f'pose.bones["{bname}"].scale', s, group=bname)


# ----------------------------------------------------------------------------------------
# face -> capsule segment

def _bone_segments(arm, bones: list, mapped: dict) -> dict:
    """Bone name -> capsule segment index: the segment of its nearest mapped ancestor (the
    unmapped bones between the thorax and a shoulder are that side's clavicle)."""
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
    return seg_of_bone


def _face_segments(body_ob, seg_of_bone: dict) -> np.ndarray:
    """(F,) capsule segment of each face of ``body_ob``, from its first vertex's dominant bone."""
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
    return vseg[loop_vert[loop_start]] if len(loop_start) else np.zeros(0, np.int64)
