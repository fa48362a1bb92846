"""The Blender studio against the ground truth it was built from (bpy, headless)."""
import json

import cv2
import numpy as np
import pytest

from geometry.skeleton import RIG_TO_H36M
from synth.io import read_sequence
from synth.motion.library import make_scene
from synth.render import main
from synth.sequence import build_sequence

bpy = pytest.importorskip("bpy")
from synth.blender.checks import raycast_visibility, raycast_visibility_mesh, render_marker  # noqa: E402
from synth.blender.studio import Studio  # noqa: E402

pytestmark = pytest.mark.blender
T, RES = 6, (320, 240)


@pytest.fixture(scope="module")
def studio():
    """The default studio: two realistic (anny) bodies."""
    seq = build_sequence(make_scene("boxing", 0, T, 25.0), 3, image_size=RES)
    assert seq.has_meshes
    return Studio(seq)


def test_armature_joints_equal_ground_truth(studio):
    """Evaluated armature bone heads = joints3d_world to < 1 mm (measured ~2e-4 mm: float32;
    the realistic bodies' armature rests in their bind pose)."""
    for t in range(T):
        heads = studio.joints_world(t)  # (S, 20, 3)
        err = np.abs(heads[:, RIG_TO_H36M] - studio.seq.joints3d_world[:, t]).max()
        assert err < 1e-3


def test_blender_deforms_the_mesh_as_the_labels_skin_it(studio):
    """Blender's armature modifier moves every vertex where synth.human's numpy skinning puts
    it (< 0.5 mm; measured ~1e-3 mm, float32): the rendered body is the labelled body."""
    for t in (0, T - 1):
        studio.scene.frame_set(t)
        dg = bpy.context.evaluated_depsgraph_get()
        for s, ob in enumerate(studio.bodies):
            me = ob.evaluated_get(dg).to_mesh()
            v = np.empty(len(me.vertices) * 3)
            me.vertices.foreach_get("co", v)
            mw = np.array(ob.evaluated_get(dg).matrix_world)
            v = v.reshape(-1, 3) @ mw[:3, :3].T + mw[:3, 3]
            ob.evaluated_get(dg).to_mesh_clear()
            ref = studio.seq.posed_vertices(s, t, t + 1)[0]
            assert v.shape == ref.shape
            assert np.abs(v - ref).max() < 5e-4


def test_marker_renders_at_projected_pixel(studio):
    """A 3 cm sphere at a known world point lands at the pixel the cameras.npz model
    predicts, to < 0.5 px (measured <= 0.1 px), in several cameras and frames."""
    seq = studio.seq
    for t, c in [(0, 0), (3, 1), (5, 2)]:
        p = seq.joints3d_world[0, t, 0] + np.array([0.3, -0.2, 0.5])
        u, v = render_marker(studio, p, t, c)
        uv, _ = seq.cameras.project(np.broadcast_to(p, (T, 1, 3)))
        assert np.hypot(u - uv[c, t, 0, 0], v - uv[c, t, 0, 1]) < 0.5


def test_raycast_visibility_agrees_with_labels(studio):
    """Blender's ray casts against its evaluated meshes reproduce the mesh visibility codes on
    >= 98% of joint-views (issue goal; measured 100%: the same triangles, the same rule)."""
    vb = raycast_visibility_mesh(studio)
    assert (vb == studio.seq.visibility).mean() >= 0.98



@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("render")
    rc = main(["--scene", "boxing", "--cams", "2", "--frames", "5", "--res", "640x480", "--out", str(out), "--overlay"])
    assert rc == 0
    return out / "boxing_s0"


def test_rendered_outputs(rendered):
    d = read_sequence(rendered)
    for c in range(2):
        cap = cv2.VideoCapture(str(rendered / "views" / f"cam{c}.mp4"))
        assert cap.get(cv2.CAP_PROP_FRAME_COUNT) == 5 and cap.get(cv2.CAP_PROP_FPS) == 25
        ok, img = cap.read()
        assert ok and img.shape == (480, 640, 3)
        assert img.std() > 5  # a real picture, not a blank frame
        m = np.load(rendered / "masks" / f"cam{c}.npz")["mask"]
        assert m.shape == (5, 480, 640) and set(np.unique(m)) <= {0, 1, 2}
        coco = json.loads((rendered / "coco" / f"cam{c}.json").read_text())
        assert len(coco["images"]) == 5 and coco["categories"][0]["keypoints"][0] == "pelvis"
        assert all(len(a["keypoints"]) == 51 for a in coco["annotations"])
    assert (rendered / "overlay" / "check.png").is_file()
    assert d.meta["n_frames"] == 5


def test_visible_joints_fall_inside_their_own_mask(rendered, visible_on_own_mask):
    """2D of joints marked visible lies on that subject's mask pixels at 640x480 (issue goal
    >= 98%; the ray to a visible joint enters its own body first, so only the pixel grid at
    silhouettes can miss)."""
    hits, n = visible_on_own_mask(rendered)
    assert n > 50 and hits / n >= 0.98


def test_distortion_cannot_be_rendered(tmp_path):
    assert main(["--distortion", "--frames", "3", "--out", str(tmp_path)]) == 2
    assert list(tmp_path.iterdir()) == []


def test_flex_bvh_export_loads_in_blenders_importer(tmp_path):
    """A FLEX reconstruction exported as BVH imports with Blender's own importer: 20 rig
    bones, one key per frame, no NaN (the release wrote zero quaternions as NaN)."""
    import addon_utils

    from flex.api import FlexReconstructor
    from flex.model import Flex, FlexConfig
    kp = np.random.default_rng(0).uniform(100, 300, size=(2, 20, 17, 3)).astype(np.float32)
    kp[..., 2] = 1.0
    out = FlexReconstructor(Flex(FlexConfig(width=32, heads=4))).reconstruct(kp)
    path = tmp_path / "flex.bvh"
    out.to_bvh(path, fps=25.0)
    assert "nan" not in path.read_text().lower()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh")
    assert bpy.ops.import_anim.bvh(filepath=str(path)) == {"FINISHED"}
    arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    assert len(arm.data.bones) == 20
    start, end = arm.animation_data.action.frame_range
    assert end - start + 1 == 20


def test_capsule_mannequin_still_matches_its_labels():
    """--body capsule: bone heads = joints3d_world (< 1 mm) and Blender ray casts against
    the capsule meshes reproduce the capsule labels on >= 95% of joint-views (measured
    98.5%; the difference is capsule tessellation). Builds its own studio (a new Blender
    scene replaces the module fixture's, so this runs last)."""
    seq = build_sequence(make_scene("boxing", 0, T, 25.0, body="capsule"), 3, image_size=RES)
    assert not seq.has_meshes
    st = Studio(seq)
    for t in range(T):
        assert np.abs(st.joints_world(t)[:, RIG_TO_H36M] - seq.joints3d_world[:, t]).max() < 1e-3
    assert (raycast_visibility(st) == seq.visibility).mean() >= 0.95
