"""Set dressing (bpy, headless): textured, UV-mapped set objects in the right places,
textures reproducible from the seed, and a Workbench TEXTURE render that shows them."""
import os
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from mathutils import Vector  # noqa: E402

from synth.blender.set_dressing import SCENES, WALL_DISTANCE_M, add_lights, build_set  # noqa: E402

pytestmark = pytest.mark.blender


def _build(scene_name, seed, tex_dir):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    rng = np.random.default_rng(seed)
    objs = build_set(scene_name, rng, sc.collection, str(tex_dir))
    add_lights(sc.collection, rng, scene_name)
    bpy.context.view_layer.update()  # matrix_world of new objects is identity until then
    return sc, objs


def _world_verts(ob):
    M = np.array(ob.matrix_world)
    v = np.array([tuple(p.co) for p in ob.data.vertices])
    return v @ M[:3, :3].T + M[:3, 3]


def _render_floor_std(sc, tmp_path, color_type):
    """Std (0-255) of the lower image half (the floor) of a 160x120 Workbench render from
    (0, -6, 1.6) m looking at the origin."""
    import cv2

    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    sc.collection.objects.link(cam)
    cam.location = (0.0, -6.0, 1.6)
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = (-Vector(cam.location)).to_track_quat("-Z", "Y")
    sc.camera = cam
    sc.render.engine = "BLENDER_WORKBENCH"
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 160, 120, 100
    sc.view_settings.view_transform = "Standard"
    sc.display.shading.light = "STUDIO"
    sc.display.shading.color_type = color_type
    path = str(tmp_path / f"{color_type}.png")
    sc.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE).astype(float)
    return float(img[60:].std())


@pytest.mark.parametrize("scene_name", SCENES)
def test_set_is_textured_placed_and_renders_texture(scene_name, tmp_path):
    """Every set object: a packed image texture feeding Base Color through a UV map, a
    diffuse_color equal to the texture's linear mean; the floor top at z = 0 m; nothing
    above the floor nearer than 12 m horizontally (walls at 14 m). The Workbench
    TEXTURE render's floor varies: lower-half std measured 6.5-27 (0-255) over the three
    scenes x seeds 0-2, against 0.5-2.0 for the same views in MATERIAL mode (each
    material's flat mean colour; the residue is shading and the set's edges), so the
    threshold 4 separates "texture shown" from "flat colour" with margin on both sides."""
    sc, objs = _build(scene_name, 0, tmp_path / "tex")
    assert len(objs) == 6  # ground, the scene's floor, four walls
    top_z = []
    for ob in objs:
        assert len(ob.data.uv_layers) == 1, ob.name
        mat = ob.data.materials[0]
        tex = [n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE"]
        assert len(tex) == 1 and tex[0].image.packed_file is not None, ob.name
        assert tex[0].extension == "REPEAT" and mat.node_tree.nodes.active == tex[0]
        link = tex[0].outputs["Color"].links[0]
        assert link.to_node.type == "BSDF_PRINCIPLED" and link.to_socket.name == "Base Color"
        assert tex[0].inputs["Vector"].links[0].from_socket.name == "UV"
        px = np.empty(len(tex[0].image.pixels), np.float32)
        tex[0].image.pixels.foreach_get(px)
        srgb = px.reshape(-1, 4)[:, :3].astype(float)
        lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4).mean(0)
        np.testing.assert_allclose(mat.diffuse_color[:3], lin, atol=2e-3)
        v = _world_verts(ob)
        if v[:, 2].max() > 1e-3:  # stands above the floor: must be a far wall
            lo, hi = v[:, :2].min(0), v[:, :2].max(0)
            gap = np.hypot(max(0.0, lo[0], -hi[0]), max(0.0, lo[1], -hi[1]))
            assert gap >= 12.0 and gap >= WALL_DISTANCE_M - 1e-4, (ob.name, gap)  # float32 vertices
        else:
            top_z.append(v[:, 2].max())
    assert abs(max(top_z)) < 1e-6  # the people stand on z = 0
    assert sum(abs(z) < 1e-6 for z in top_z) == 1  # one floor on top, the ground below it
    std_texture = _render_floor_std(sc, tmp_path, "TEXTURE")
    std_flat = _render_floor_std(sc, tmp_path, "MATERIAL")
    assert std_texture > 4.0 > std_flat, (std_texture, std_flat)


def test_textures_follow_the_seed(tmp_path):
    """Same seed -> byte-identical PNGs; another seed -> every texture differs."""
    def pngs(seed, d):
        _build("crossing", seed, tmp_path / d)
        return {f: Path(tmp_path / d / f).read_bytes() for f in sorted(os.listdir(tmp_path / d))}

    a, b, c = pngs(3, "a"), pngs(3, "b"), pngs(4, "c")
    assert a == b
    shared = set(a) & set(c)
    assert len(shared) >= 2 and all(a[f] != c[f] for f in shared)  # wall kind may differ


def test_unknown_scene_is_refused(tmp_path):
    with pytest.raises(ValueError, match="choose one of: boxing, dance, crossing"):
        build_set("boxin", np.random.default_rng(0), bpy.context.scene.collection, str(tmp_path))
