"""The Blender studio: builds a scene from a :class:`synth.sequence.Sequence` and renders
every camera's view, plus per-view instance masks from the same scene.

Nothing here invents ground truth: armatures are keyed from the sequence's rotations and
root trajectory, bodies are the sequence's capsule model bound rigidly to the bones that
carry each capsule (or a user's rigged character fitted to the same joints, see
:mod:`synth.blender.character`), and Blender cameras are keyed from ``cameras.npz``'s K, R, t.
"""
from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bpy  # noqa: E402  (this package is the only place that imports bpy)

from geometry.kinematics import forward_kinematics, forward_kinematics_global, rigid_matrix
from geometry.progress import progress_bar
from geometry.rotations import matrix_to_quat, quat_continuous, quat_identity
from geometry.skeleton import N_RIG, RIG_JOINTS, RIG_PARENTS

from ..body import SEGMENT_GARMENT, SEGMENT_NAMES, SEGMENT_RIG_BONE, body_capsules
from ..outfit import face_garments, paint_texture
from .bpy_util import key_values, new_action, quiet
from .character import build_user_character
from .character_checks import as_character_spec
from .set_dressing import DEFAULT_CYCLES_SAMPLES, add_lights, build_set, configure_cycles_quality, textured_material

ENGINES = {"workbench": "BLENDER_WORKBENCH", "cycles": "CYCLES"}
MASK_COLOURS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # subject 0, 1, 2 in mask renders
SENSOR_WIDTH_MM = 36.0
_CV_TO_BLENDER_CAM = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes -> Blender camera axes


@dataclass
class RenderStats:
    """Timing of a render run (seconds)."""

    n_view_frames: int = 0
    render_s: float = 0.0   # inside bpy.ops.render.render (colour + mask renders)
    colour_s: float = 0.0   # ... of which the colour renders
    mask_s: float = 0.0     # ... of which the instance-mask renders
    total_s: float = 0.0    # the whole render loop (posing, file I/O, video encoding, masks)
    build_s: float = 0.0    # building the Blender scene
    extra: dict = field(default_factory=dict)

    @property
    def overhead_share(self) -> float:
        return 1.0 - self.render_s / self.total_s if self.total_s > 0 else 0.0


# ----------------------------------------------------------------------------------------
# scene construction

def _material(name: str, rgb, roughness: float = 0.6):
    m = bpy.data.materials.new(name)
    m.diffuse_color = (*rgb, 1.0)  # what Workbench shows
    m.roughness = roughness
    nt = m.node_tree if getattr(m, "node_tree", None) is not None else None
    if nt is None and hasattr(m, "use_nodes"):
        m.use_nodes = True
        nt = m.node_tree
    if nt is not None:  # what Cycles shows
        bsdf = nt.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
            bsdf.inputs["Roughness"].default_value = roughness
    return m


def _capsule_mesh(a, b, r):
    """Vertices (V, 3) and faces (F, 3) of a capsule from a to b with radius r."""
    import trimesh
    L = float(np.linalg.norm(b - a))
    m = trimesh.creation.capsule(height=max(L, 1e-4), radius=float(r), count=[12, 16])
    v = np.asarray(m.vertices)
    z = (b - a) / L if L > 1e-6 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    v = v @ np.stack([x, y, z]) + 0.5 * (a + b)
    return v, np.asarray(m.faces)


def _build_armature(k: int, bone_lengths, clip, collection, bind_transforms=None):
    """Armature of subject k keyed over the whole clip. Its rest pose is our rig's rest
    pose, or the bind pose ``bind_transforms`` (R, 4, 4) M_j(bind) of a realistic body, so
    that each bone deforms its vertices by M_j(t) M_j(bind)^-1 (as synth.human skins them)."""
    if bind_transforms is None:
        bind_transforms = rigid_matrix(np.tile(np.eye(3), (N_RIG, 1, 1)),
                                       forward_kinematics(quat_identity((N_RIG,)), bone_lengths))
    head_pos = bind_transforms[:, :3, 3]
    arm_data = bpy.data.armatures.new(f"rig_{k}")
    arm = bpy.data.objects.new(f"subject_{k}_rig", arm_data)
    collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    ebones = []
    for j, name in enumerate(RIG_JOINTS):
        eb = arm_data.edit_bones.new(name)
        eb.head = head_pos[j]
        eb.tail = head_pos[j] + np.array([0.0, 0.0, 0.08])
        eb.roll = 0.0
        ebones.append(eb)
    for j, p in enumerate(RIG_PARENTS):
        if p >= 0:
            ebones[j].parent = ebones[p]
            ebones[j].use_connect = False
    bpy.ops.object.mode_set(mode="OBJECT")
    ML = np.array([np.array(arm_data.bones[n].matrix_local) for n in RIG_JOINTS])  # (R, 4, 4)

    # pose: a bone's deform matrix is P_j ML_j^-1 (P_j its armature-space pose matrix); we
    # want M_j(t) M_j(bind)^-1, so P_j = M_j(t) M_j(bind)^-1 ML_j. Blender composes
    # P_j = P_parent @ (ML_parent^-1 @ ML_j) @ basis_j, so solve for basis_j
    pos, G = forward_kinematics_global(clip.rotations, clip.bone_lengths, clip.root_pos)
    inv = np.linalg.inv
    M = rigid_matrix(G, pos) @ (inv(bind_transforms) @ ML)[None]  # (T, R, 4, 4)
    basis = np.empty_like(M)
    for j, p in enumerate(RIG_PARENTS):
        if p < 0:
            basis[:, j] = inv(ML[j]) @ M[:, j]
        else:
            basis[:, j] = inv(ML[j]) @ ML[p] @ inv(M[:, p]) @ M[:, j]
    cb = new_action(arm, f"subject_{k}_motion", "OBJECT")
    for j, name in enumerate(RIG_JOINTS):
        pb = arm.pose.bones[name]
        pb.rotation_mode = "QUATERNION"
        q = quat_continuous(matrix_to_quat(basis[:, j, :3, :3]))  # no sign flips
        key_values(cb, f'pose.bones["{name}"].location', basis[:, j, :3, 3], group=name)
        key_values(cb, f'pose.bones["{name}"].rotation_quaternion', q, group=name)
    return arm


def _build_character(k: int, body, clip, collection):
    """Armature + capsule body of subject k, keyed over the whole clip. Returns
    (armature object, mesh object, face -> segment index array)."""
    arm = _build_armature(k, body.bone_lengths, clip, collection)
    rest_pos = forward_kinematics(quat_identity((N_RIG,)), body.bone_lengths)  # (R, 3)

    # body: the capsule model in rest pose, each capsule bound to the bone that carries it
    rest17 = rest_pos[[RIG_JOINTS.index(n) for n in (
        "pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine", "thorax", "neck",
        "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist")]]
    a, b, r = body_capsules(rest17[None], np.array([[[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]]), body)
    verts, faces, face_seg, groups = [], [], [], []
    garments = {"skin": body.skin_rgb, "shirt": body.shirt_rgb, "trousers": body.trousers_rgb,
                "shoes": (0.06, 0.06, 0.07)}
    mats = {g: _material(f"subject_{k}_{g}", rgb) for g, rgb in garments.items()}
    mat_index = {g: i for i, g in enumerate(mats)}
    face_mat = []
    nv = 0
    for s, seg in enumerate(SEGMENT_NAMES):
        v, f = _capsule_mesh(a[0, s], b[0, s], r[s])
        verts.append(v)
        faces.append(f + nv)
        face_seg.append(np.full(len(f), s))
        face_mat.append(np.full(len(f), mat_index[SEGMENT_GARMENT[seg]]))
        groups.append((SEGMENT_RIG_BONE[seg], np.arange(nv, nv + len(v))))
        nv += len(v)
    mesh = bpy.data.meshes.new(f"subject_{k}_body")
    mesh.from_pydata(np.concatenate(verts).tolist(), [], np.concatenate(faces).tolist())
    mesh.update()
    for m in mats.values():
        mesh.materials.append(m)
    mesh.polygons.foreach_set("material_index", np.concatenate(face_mat).astype(np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), dtype=bool))
    obj = bpy.data.objects.new(f"subject_{k}", mesh)
    collection.objects.link(obj)
    for bone, idx in groups:
        vg = obj.vertex_groups.get(bone) or obj.vertex_groups.new(name=bone)
        vg.add(idx.tolist(), 1.0, "REPLACE")
    mod = obj.modifiers.new("rig", "ARMATURE")
    mod.object = arm
    obj.parent = arm
    obj["subject_id"] = k
    return arm, obj, np.concatenate(face_seg)


def _build_human(k: int, body, clip, collection, tex_dir: str):
    """Armature (rest = the body's bind pose) + the realistic mesh of subject k, skinned
    with the body's weights on our rig joints and textured with its outfit. Returns
    (armature object, mesh object, face -> garment label)."""
    mesh = body.mesh
    arm = _build_armature(k, mesh.bone_lengths, clip, collection, bind_transforms=mesh.bind_transforms())
    me = bpy.data.meshes.new(f"subject_{k}_body")
    me.from_pydata(mesh.vertices_bind.tolist(), [], mesh.faces.tolist())
    me.update()
    uv_layer = me.uv_layers.new(name="UVMap")
    uv_layer.data.foreach_set("uv", mesh.uv.reshape(-1).astype(np.float32))
    me.polygons.foreach_set("use_smooth", np.ones(len(me.polygons), dtype=bool))
    # paint_texture's row 0 is the top of the image (v = 1); textured_material's is v = 0
    me.materials.append(textured_material(f"subject_{k}_skin", paint_texture(mesh, body.look)[::-1] / 255.0,
                                          tex_dir, roughness=0.7))
    obj = bpy.data.objects.new(f"subject_{k}", me)
    collection.objects.link(obj)
    W = mesh.weights
    for j, name in enumerate(RIG_JOINTS):
        idx = np.nonzero(W[:, j] > 0)[0]
        if len(idx) == 0:
            continue
        vg = obj.vertex_groups.new(name=name)
        for w in np.unique(W[idx, j]):   # one call per distinct weight (few thousand, not 13k)
            vg.add(idx[W[idx, j] == w].tolist(), float(w), "REPLACE")
    mod = obj.modifiers.new("rig", "ARMATURE")
    mod.object = arm
    obj.parent = arm
    obj["subject_id"] = k
    return arm, obj, face_garments(mesh, body.look)


def _build_cameras(rig, collection):
    """One Blender camera per rig camera, keyed per frame from K, R, t."""
    W, H = rig.image_size
    cams = []
    for c in range(rig.n_cams):
        data = bpy.data.cameras.new(f"cam{c}")
        data.sensor_fit = "HORIZONTAL"
        data.sensor_width = SENSOR_WIDTH_MM
        data.clip_start = 0.05
        data.clip_end = 100.0
        ob = bpy.data.objects.new(f"cam{c}", data)
        collection.objects.link(ob)
        ob.rotation_mode = "QUATERNION"
        R_world_cam = np.swapaxes(rig.R[c], -1, -2) @ _CV_TO_BLENDER_CAM  # (T, 3, 3)
        centre = rig.centres()[c]
        q = quat_continuous(matrix_to_quat(R_world_cam))
        cb = new_action(ob, f"cam{c}_motion", "OBJECT")
        key_values(cb, "location", centre)
        key_values(cb, "rotation_quaternion", q)
        K = rig.K[c]
        cbd = new_action(data, f"cam{c}_lens", "CAMERA")
        key_values(cbd, "lens", K[:, 0, 0] * SENSOR_WIDTH_MM / W)
        # Blender puts the optical axis at the frame centre, which in OpenCV pixel-centre
        # coordinates is ((W - 1) / 2, (H - 1) / 2); shifts move it to (cx, cy)
        big = float(max(W, H))
        key_values(cbd, "shift_x", ((W - 1) / 2.0 - K[:, 0, 2]) / big)
        key_values(cbd, "shift_y", (K[:, 1, 2] - (H - 1) / 2.0) / big)
        cams.append(ob)
    return cams


class Studio:
    """A built Blender scene for one sequence."""

    def __init__(self, seq, engine: str = "workbench", samples: int = DEFAULT_CYCLES_SAMPLES, seed_look: int | None = None,
                 character=None):
        """``character``: None (the built-in capsule bodies) or a user's rigged character:
        a :class:`synth.blender.character.CharacterSpec` (see ``character_spec``), or a
        path / list of paths (default "mixamo" bone map); one file serves every subject
        (each gets its own imported copy), two files give one per subject."""
        if engine not in ENGINES:
            raise ValueError(f"unknown engine {engine!r}; choose one of: {', '.join(ENGINES)}")
        if np.any(seq.cameras.dist):
            raise ValueError("lens distortion cannot be rendered; drop --distortion or use --labels-only")
        spec = None
        if character is not None:
            spec = as_character_spec(character)  # checks paths and map before any work
        t0 = time.perf_counter()
        self.tex_dir = tempfile.mkdtemp(prefix="studio-tex-")
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.seq = seq
        self.scene = sc = bpy.context.scene
        W, H = seq.cameras.image_size
        sc.render.resolution_x, sc.render.resolution_y = int(W), int(H)
        sc.render.resolution_percentage = 100
        sc.render.fps = int(round(seq.scene.fps))
        sc.frame_start, sc.frame_end = 0, seq.scene.n_frames - 1
        sc.render.image_settings.file_format = "PNG"
        sc.render.image_settings.color_mode = "RGB"
        sc.view_settings.view_transform = "Standard"
        world = bpy.data.worlds.new("world")
        sc.world = world
        rng = np.random.default_rng(seq.scene.seed if seed_look is None else seed_look)
        coll = sc.collection
        self.set_objects = build_set(seq.scene.name, rng, coll, self.tex_dir)
        # per subject: armature, its mesh (one object), face -> capsule segment, and the bone
        # standing for each of our rig joints (None: not pinned to a bone)
        self.rigs, self.bodies, self.face_segment, self.rig_bones = [], [], [], []
        self.characters = []  # synth.blender.character.BuiltCharacter per subject (user characters)
        for k, (body, clip) in enumerate(zip(seq.scene.bodies, seq.scene.clips)):
            if spec is None and body.mesh is not None:
                arm, obj, fs = _build_human(k, body, clip, coll, self.tex_dir)
                bones = list(RIG_JOINTS)
            elif spec is None:
                arm, obj, fs = _build_character(k, body, clip, coll)
                bones = list(RIG_JOINTS)
            else:
                ch = build_user_character(k, spec, body, clip, coll)
                arm, obj, fs, bones = ch.armature, ch.body, ch.face_segment, ch.rig_bones
                self.characters.append(ch)
            self.rigs.append(arm)
            self.bodies.append(obj)
            self.face_segment.append(fs)
            self.rig_bones.append(bones)
        if spec is not None:  # importers may touch scene settings
            sc.render.resolution_x, sc.render.resolution_y = int(W), int(H)
            sc.render.fps = int(round(seq.scene.fps))
            sc.render.fps_base = 1.0
            sc.frame_start, sc.frame_end = 0, seq.scene.n_frames - 1
        self.cameras = _build_cameras(seq.cameras, coll)
        add_lights(coll, rng, seq.scene.name)
        self.engine = engine
        self.samples = samples
        self._configure(engine)
        self.build_s = time.perf_counter() - t0

    def _configure(self, mode: str):
        """mode: 'workbench' / 'cycles' colour render, or 'mask' (flat object colours)."""
        sc = self.scene
        if mode == "mask":
            sc.render.engine = ENGINES["workbench"]
            sh = sc.display.shading
            sh.light = "FLAT"
            sh.color_type = "OBJECT"
            sh.show_shadows = False
            sh.show_cavity = False
            sc.display.render_aa = "OFF"
            self._world_rgb = tuple(sc.world.color)
            sc.world.color = (0.0, 0.0, 0.0)
            for ob in self.set_objects:
                ob.hide_render = True
            for k, ob in enumerate(self.bodies):
                ob.color = (*MASK_COLOURS[k], 1.0)
            return
        for ob in self.set_objects:
            ob.hide_render = False
        if getattr(self, "_world_rgb", None) is not None:
            sc.world.color = self._world_rgb
        sc.render.engine = ENGINES[mode]
        if mode == "workbench":
            sh = sc.display.shading
            sh.light = "STUDIO"
            sh.color_type = "TEXTURE"   # image textures where a material has one, else its colour
            sh.show_shadows = True
            sh.shadow_intensity = 0.4
            sh.show_cavity = False
            # measured at 640x480 with two 27k-triangle bodies: shadows + 5-sample AA 0.93 s,
            # shadows + FXAA 0.29 s, no shadows + 5 samples 0.40 s; shadows ground the people
            sc.display.render_aa = "FXAA"
        else:
            configure_cycles_quality(sc, self.samples)

    def set_frame(self, t: int, cam: int):
        self.scene.frame_set(int(t))
        self.scene.camera = self.cameras[cam]

    def render_to(self, path: str) -> float:
        """Render the current frame/camera to a PNG file; returns seconds in the render call."""
        self.scene.render.filepath = path
        with quiet():
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=True)
            dt = time.perf_counter() - t0
        return dt

    def render_views(self, out_dir: Path, png: bool = False, progress: bool = True) -> RenderStats:
        """Render every camera x frame into ``out_dir``: views/cam{c}.mp4 (MPEG-4 part 2),
        masks/cam{c}.npz (uint8 (T, H, W): 0 background, 1 + subject id), optionally
        views/cam{c}/%06d.png."""
        import cv2
        
        seq = self.seq
        T, C = seq.scene.n_frames, seq.cameras.n_cams
        W, H = seq.cameras.image_size
        out_dir = Path(out_dir)
        (out_dir / "views").mkdir(parents=True, exist_ok=True)
        (out_dir / "masks").mkdir(parents=True, exist_ok=True)
        stats = RenderStats(n_view_frames=T * C, build_s=self.build_s)
        masks = np.zeros((C, T, H, W), np.uint8)
        writers = [cv2.VideoWriter(str(out_dir / "views" / f"cam{c}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                                   float(seq.scene.fps), (int(W), int(H))) for c in range(C)]
        if not all(w.isOpened() for w in writers):
            raise RuntimeError("OpenCV cannot open an MPEG-4 video writer here")
        tmp = tempfile.mkdtemp(prefix="render-")
        rgb_png, mask_png = os.path.join(tmp, "rgb.png"), os.path.join(tmp, "mask.png")
        t_start = time.perf_counter()
        bar = progress_bar(total=T * C, desc=f"rendering {seq.name} ({self.engine})", unit="view-frame",
                   disable=not progress)
        try:
            for t in range(T):
                for c in range(C):
                    self.set_frame(t, c)
                    self._configure(self.engine)
                    dt = self.render_to(rgb_png)
                    stats.render_s += dt
                    stats.colour_s += dt
                    img = cv2.imread(rgb_png, cv2.IMREAD_COLOR)
                    writers[c].write(img)
                    if png:
                        d = out_dir / "views" / f"cam{c}"
                        d.mkdir(exist_ok=True)
                        cv2.imwrite(str(d / f"{t:06d}.png"), img)
                    self._configure("mask")
                    dt = self.render_to(mask_png)
                    stats.render_s += dt
                    stats.mask_s += dt
                    m = cv2.imread(mask_png, cv2.IMREAD_COLOR)[..., ::-1]  # RGB
                    lab = np.zeros((H, W), np.uint8)
                    for k in range(len(self.bodies)):
                        ch = m[..., k]
                        lab[(ch > 127) & (m.sum(-1) - ch.astype(int) < 128)] = k + 1
                    masks[c, t] = lab
                    bar.update(1)
        finally:
            bar.close()
            for w in writers:
                w.release()
        for c in range(C):
            np.savez_compressed(out_dir / "masks" / f"cam{c}.npz", mask=masks[c])
        stats.total_s = time.perf_counter() - t_start
        return stats

    def save_blend(self, path: Path):
        bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False, compress=True)

    # ------------------------------------------------------------------ checks / queries
    def joints_world(self, t: int) -> np.ndarray:
        """(S, R, 3) world positions of every rig bone head after depsgraph evaluation (for a
        user character: the head of the bone mapped to each rig joint's H36M joint, the
        duplicates taking the pelvis / thorax bone; NaN where no bone is mapped)."""
        self.scene.frame_set(int(t))
        dg = bpy.context.evaluated_depsgraph_get()
        out = []
        for arm, bones in zip(self.rigs, self.rig_bones):
            ev = arm.evaluated_get(dg)
            mw = np.array(ev.matrix_world)
            heads = np.array([np.array(ev.pose.bones[n].head) if n is not None else np.full(3, np.nan)
                              for n in bones])
            out.append(heads @ mw[:3, :3].T + mw[:3, 3])
        return np.stack(out)


def _quat_to_look(d):
    """Quaternion (wxyz) turning a Blender object's -Z toward direction d."""
    z = -np.asarray(d, float)
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    return tuple(matrix_to_quat(np.stack([x, y, z], axis=1)))


def render_views(seq, out_dir, engine: str = "workbench", samples: int = DEFAULT_CYCLES_SAMPLES, png: bool = False,
                 progress: bool = True, blend: bool = False, character=None) -> RenderStats:
    """Build the studio for ``seq`` and render all views into ``out_dir`` (see Studio;
    ``character``: None = built-in bodies, else a user's rigged character)."""
    studio = Studio(seq, engine=engine, samples=samples, character=character)
    stats = studio.render_views(Path(out_dir), png=png, progress=progress)
    if blend:
        studio.save_blend(Path(out_dir) / "studio.blend")
    return stats
