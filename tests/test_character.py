"""A user's rigged character (--character) driven by the ground truth (bpy, headless).

Nothing can be downloaded here, so the character is made with bpy: a Mixamo-named
armature in a T-pose with its own proportions (facing -Y like Mixamo exports, 1.8 m,
long arms, short trunk) and a mesh of one 8-sided cylinder per bone, skinned rigidly, in
two mesh objects (body + head); exported to .glb and .fbx (connected bone chains, as in
Mixamo files).
"""
import json

import numpy as np
import pytest

from geometry.skeleton import RIG_TO_H36M
from synth.motion.retarget import JOINT_MAPS
from synth.motion.library import make_scene
from synth.render import main
from synth.sequence import build_sequence

bpy = pytest.importorskip("bpy")
from synth.blender.character_checks import character_spec  # noqa: E402
from synth.blender.studio import Studio  # noqa: E402

pytestmark = pytest.mark.blender
T, RES = 6, (320, 240)


def _bones():
    """(name, parent, head, tail, radius), metres; faces -Y, its right is -X (Mixamo in Blender)."""
    B = [("Hips", None, (0, 0, 1.0), (0, 0, 1.1), 0.13),
         ("Spine", "Hips", (0, 0, 1.1), (0, 0, 1.22), 0.13),
         ("Spine1", "Spine", (0, 0, 1.22), (0, 0, 1.35), 0.14),
         ("Spine2", "Spine1", (0, 0, 1.35), (0, 0, 1.5), 0.15),
         ("Neck", "Spine2", (0, 0, 1.5), (0, 0, 1.6), 0.05),
         ("Head", "Neck", (0, 0, 1.6), (0, 0, 1.8), 0.10)]
    for s, sx in (("Left", 1.0), ("Right", -1.0)):
        B += [(f"{s}Shoulder", "Spine2", (0.04 * sx, 0, 1.45), (0.17 * sx, 0, 1.45), 0.05),
              (f"{s}Arm", f"{s}Shoulder", (0.17 * sx, 0, 1.45), (0.42 * sx, 0, 1.45), 0.045),
              (f"{s}ForeArm", f"{s}Arm", (0.42 * sx, 0, 1.45), (0.66 * sx, 0, 1.45), 0.04),
              (f"{s}Hand", f"{s}ForeArm", (0.66 * sx, 0, 1.45), (0.74 * sx, 0, 1.45), 0.035),
              (f"{s}HandIndex1", f"{s}Hand", (0.74 * sx, 0, 1.45), (0.80 * sx, 0, 1.45), 0.012),
              (f"{s}UpLeg", "Hips", (0.1 * sx, 0, 0.97), (0.1 * sx, 0, 0.52), 0.07),
              (f"{s}Leg", f"{s}UpLeg", (0.1 * sx, 0, 0.52), (0.1 * sx, 0, 0.09), 0.05),
              (f"{s}Foot", f"{s}Leg", (0.1 * sx, 0, 0.09), (0.1 * sx, -0.12, 0.03), 0.04),
              (f"{s}ToeBase", f"{s}Foot", (0.1 * sx, -0.12, 0.03), (0.1 * sx, -0.2, 0.03), 0.03)]
    return B


def make_character(path, prefix="mixamorig:", rename=None, armature=True, cm_yup=False):
    """Build the test character with bpy and export it to ``path`` (.glb or .fbx).
    rename: {bone: new name}; armature=False: the mesh alone (no rig); cm_yup: bones in
    centimetres, Y up, under an armature object rotated +90 deg about X and scaled 0.01
    (how Mixamo FBX files arrive)."""
    import bmesh
    from mathutils import Matrix
    rename = rename or {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    arm = None
    A = np.eye(4)
    if cm_yup:
        A[:3, :3] = 0.01 * np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    Ainv = np.linalg.inv(A)
    if armature:
        arm = bpy.data.objects.new("Armature", bpy.data.armatures.new("Armature"))
        sc.collection.objects.link(arm)
        arm.matrix_world = Matrix(A.tolist())
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.mode_set(mode="EDIT")
        eb = {}
        for n, p, h, t, _ in _bones():
            e = arm.data.edit_bones.new(prefix + rename.get(n, n))
            e.head, e.tail = Ainv[:3, :3] @ np.array(h, float), Ainv[:3, :3] @ np.array(t, float)
            if p:
                e.parent = eb[p]
                e.use_connect = bool(np.allclose(eb[p].tail, e.head))  # connected chains, as in Mixamo files
            eb[n] = e
        bpy.ops.object.mode_set(mode="OBJECT")
    for part, keep in (("Body", lambda n: n != "Head"), ("HeadMesh", lambda n: n == "Head")):
        me = bpy.data.meshes.new(part)
        bm = bmesh.new()
        groups = []
        for n, _, h, t, r in _bones():
            if not keep(n):
                continue
            h, t = np.array(h, float), np.array(t, float)
            z = (t - h) / np.linalg.norm(t - h)
            x = np.cross(z, [0, 1, 0]) if abs(z[1]) < 0.9 else np.cross(z, [1, 0, 0])
            x /= np.linalg.norm(x)
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = np.stack([x, np.cross(z, x), z], 1), (h + t) / 2
            vs = bmesh.ops.create_cone(bm, cap_ends=True, segments=8, radius1=r, radius2=r,
                                       depth=float(np.linalg.norm(t - h)))["verts"]
            bmesh.ops.transform(bm, matrix=Matrix(M.tolist()), verts=vs)
            groups.append((prefix + rename.get(n, n), vs))
        bm.verts.index_update()
        idx = [(g, [v.index for v in vs]) for g, vs in groups]
        bm.to_mesh(me)
        bm.free()
        ob = bpy.data.objects.new(part, me)
        sc.collection.objects.link(ob)
        mat = bpy.data.materials.new(part + "_mat")
        mat.diffuse_color = (0.8, 0.5, 0.3, 1.0)
        me.materials.append(mat)
        if arm is not None:
            for g, ii in idx:
                ob.vertex_groups.new(name=g).add(ii, 1.0, "REPLACE")
            ob.parent = arm
            ob.matrix_parent_inverse = Matrix(Ainv.tolist())  # the mesh stays where it was built
            ob.modifiers.new("Armature", "ARMATURE").object = arm
    path = str(path)
    if path.endswith(".glb"):
        bpy.ops.export_scene.gltf(filepath=path, export_format="GLB", export_animations=False)
    else:
        bpy.ops.export_scene.fbx(filepath=path, add_leaf_bones=False, bake_anim=False)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("characters")
    f = {"glb": make_character(d / "hero.glb"),
         # no "mixamorig:" prefix (must match too); cm, Y up, armature object rotated and scaled
         "fbx": make_character(d / "hero.fbx", prefix="", cm_yup=True),
         "renamed": make_character(d / "renamed.glb", rename={"LeftForeArm": "L_Elbow"}),
         "mesh_only": make_character(d / "statue.glb", armature=False)}
    table = dict(JOINT_MAPS["mixamo"])
    table["l_elbow"] = "mixamorig:L_Elbow|LeftForeArm"  # one map for both files: "|" alternatives
    (d / "renamed.json").write_text(json.dumps(table))
    f["renamed_map"] = str(d / "renamed.json")
    f["dir"] = d
    return f


@pytest.fixture(scope="module")
def seq():
    return build_sequence(make_scene("boxing", 0, T, 25.0), 2, image_size=RES)


def _max_head_error(studio, seq):
    return max(np.abs(studio.joints_world(t)[:, RIG_TO_H36M] - seq.joints3d_world[:, t]).max() for t in range(T))


def test_character_bones_equal_ground_truth(files, seq):
    """Every mapped bone's evaluated head = joints3d_world to < 1 mm on every frame, for
    both subjects (each a separate copy, fitted to its own body). Measured 2e-4 mm (float32)."""
    studio = Studio(seq, character=files["glb"])
    assert _max_head_error(studio, seq) < 1e-3
    assert [ob.name for ob in studio.bodies] == ["subject_0", "subject_1"]
    assert all(ob.type == "MESH" for ob in studio.bodies)  # body + head joined into one mesh
    assert studio.rigs[0] != studio.rigs[1]
    for k, ch in enumerate(studio.characters):
        assert len(ch.mapped) == 17
        assert 0.5 < ch.size_factor < 2.0
        assert len(studio.face_segment[k]) == len(studio.bodies[k].data.polygons)
    # the built-in capsule bodies are not built
    assert not any(o.name.startswith("subject_") and o.name.endswith("_body") for o in bpy.data.objects)


def test_fbx_and_json_map(files, seq):
    """FBX in centimetres under a rotated, scaled armature object, without the "mixamorig:"
    prefix, plus a glTF with a renamed bone and a JSON map: < 1 mm too (measured 3e-4 mm)."""
    studio = Studio(seq, character=character_spec([files["fbx"], files["renamed"]], files["renamed_map"]))
    assert _max_head_error(studio, seq) < 1e-3


def test_render_with_character(files, tmp_path, visible_on_own_mask):
    """The CLI renders with two character files (one per subject): both subjects get
    non-empty masks in every camera, and visible joints lie on their own subject's mask."""
    out = tmp_path / "out"
    rc = main(["--scene", "boxing", "--cams", "2", "--frames", "3", "--res", "320x240", "--out", str(out),
               "--character", files["glb"], files["fbx"]])
    assert rc == 0
    for c in range(2):
        m = np.load(out / "boxing_s0" / "masks" / f"cam{c}.npz")["mask"]
        assert m.shape == (3, 240, 320)
        assert (m == 1).sum() > 200 and (m == 2).sum() > 200
    hits, n = visible_on_own_mask(out / "boxing_s0")
    assert n > 30 and hits / n >= 0.8  # measured 0.92: joints at the rim of thin parts miss


@pytest.mark.parametrize("case", ["extension", "map", "json", "missing_bones", "no_armature", "labels_only", "three"])
def test_bad_character_input(files, tmp_path, capsys, case):
    """One line naming the file and the problem, exit code 2, no sequence folder left."""
    bad_ext = files["dir"] / "hero.obj"
    bad_ext.write_text("o nothing\n")
    bad_json = files["dir"] / "bad.json"
    bad_json.write_text(json.dumps({"pelvis": "Hips"}))
    args = {"extension": ["--character", str(bad_ext)],
            "map": ["--character", files["glb"], "--character-map", "nosuchmap"],
            "json": ["--character", files["glb"], "--character-map", str(bad_json)],
            "missing_bones": ["--character", files["renamed"]],
            "no_armature": ["--character", files["mesh_only"]],
            "labels_only": ["--character", files["glb"], "--labels-only"],
            "three": ["--character", files["glb"], files["glb"], files["glb"]]}[case]
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["--frames", "2", "--cams", "1", "--res", "64x48", "--out", str(out)] + args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1
    expect = {"extension": "hero.obj", "map": "nosuchmap", "json": "bad.json", "missing_bones": "l_elbow",
              "no_armature": "no armature", "labels_only": "--labels-only", "three": "two"}[case]
    assert expect in err[0]
    assert not out.exists() or list(out.iterdir()) == []
