"""Realistic bodies (synth.human) and the mesh visibility labels (synth.mesh_visibility)."""
import numpy as np
import pytest
import trimesh

from geometry.kinematics import forward_kinematics
from geometry.rotations import quat_identity
from geometry.skeleton import H36M_JOINTS, N_RIG, RIG_INDEX, rig_to_h36m
from synth.human import HEIGHT_RANGE, build_human, fit_capsule_radii, sample_human_body, sample_phenotype
from synth.mesh_checks import embree_visibility, joints_inside, winding_number
from synth.mesh_visibility import (OUT_OF_FRAME, compute_mesh_visibility, joint_depth_limits,
                                   skin_vertices)
from synth.motion.library import make_scene
from synth.outfit import GARMENTS, face_garments, paint_texture
from synth.sequence import build_sequence, posed_vertices


@pytest.fixture(scope="module")
def body():
    return sample_human_body(np.random.default_rng(7), "dance")


def test_phenotypes_are_seeded_adults_in_the_height_range():
    a = [sample_phenotype(np.random.default_rng(s)) for s in range(40)]
    b = [sample_phenotype(np.random.default_rng(s)) for s in range(40)]
    assert a == b
    assert len({p.key() for p in a}) == 40
    assert all(HEIGHT_RANGE[0] <= p.height_m <= HEIGHT_RANGE[1] for p in a)
    assert all(0.64 <= p.age <= 0.84 for p in a)   # anny's age: 0.667 = 25 years, 1.0 = 90
    genders = np.array([p.gender for p in a])
    assert (genders < 0.25).sum() >= 10 and (genders > 0.75).sum() >= 10   # both sexes


def test_body_is_one_closed_surface_with_its_own_skeleton(body):
    m = body.mesh
    tm = trimesh.Trimesh(m.vertices_bind, m.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0.03  # m^3, outward normals
    # the standing height asked for is met within 3 cm (anny's height is solved on the A-pose)
    assert abs(m.height_m - m.phenotype.height_m) < 0.03
    # bone lengths are this body's: FK of the bind pose puts every joint at anny's joints,
    # which lie inside the mesh
    np.testing.assert_allclose(body.bone_lengths, m.bone_lengths)
    assert 0.03 < m.ankle_height_m < 0.12 and 0.1 < m.foot_length_m < 0.3
    np.testing.assert_allclose(np.abs(m.weights.sum(1) - 1).max(), 0, atol=1e-12)


def test_every_joint_is_inside_the_body_at_rest_and_bind(body):
    """Issue goal: every H36M joint inside its own mesh in the rest pose (winding >= 0.5;
    measured >= 0.99 for all 17)."""
    m = body.mesh
    rest_joints = rig_to_h36m(forward_kinematics(quat_identity((N_RIG,)), m.bone_lengths))
    bind_joints = rig_to_h36m(m.joints_bind())
    assert (winding_number(m.rest_vertices(), m.faces, rest_joints) > 0.5).all()
    assert (winding_number(m.vertices_bind, m.faces, bind_joints) > 0.5).all()


def test_winding_number_known_values():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    w = winding_number(sphere.vertices, sphere.faces, [[0, 0, 0], [0.5, 0.2, 0], [2, 0, 0]])
    np.testing.assert_allclose(w, [1, 1, 0], atol=1e-6)


def test_joints_stay_inside_their_body_when_moving():
    """Issue goal: >= 99% of frames for every joint (measured 100% on every scene, seeds 0-2,
    every 5th frame of 250)."""
    s = make_scene("dance", 0, 100, 25.0)
    for k in range(2):
        v = posed_vertices(s, k)[::10]
        inside = joints_inside(v, s.bodies[k].mesh.faces, s.clips[k].joints3d()[::10])
        assert inside.mean(0).min() >= 0.99, dict(zip(H36M_JOINTS, inside.mean(0)))


def test_bind_pose_skins_to_itself_and_numba_matches_numpy(body):
    m = body.mesh
    same = m.skin(m.bind_rotations[None], np.zeros((1, 3)))[0]
    np.testing.assert_allclose(same, m.vertices_bind, atol=1e-12)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(3, N_RIG, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = rng.normal(size=(3, 3))
    ref = m.skin(q, root)
    fast = skin_vertices(m.vertices_bind, m.weights, m.skinning_matrices(q, root))
    assert np.abs(ref - fast).max() < 1e-12


def test_cache_round_trip_is_exact(body, tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXSTUDIO_CACHE", str(tmp_path))
    ph = body.mesh.phenotype
    built = build_human(ph)                     # builds and writes the cache entry
    assert len(list((tmp_path / "bodies").glob("*.npz"))) == 1
    loaded = build_human(ph)                    # reads it back
    for k in ("vertices_bind", "faces", "uv", "weights", "bind_rotations", "bone_lengths", "part"):
        np.testing.assert_array_equal(getattr(built, k), getattr(loaded, k))
    assert built.height_m == loaded.height_m
    np.testing.assert_array_equal(built.vertices_bind, body.mesh.vertices_bind)   # same bytes as the user cache


def test_fitted_capsules_cover_the_limbs(body):
    """Capsule radii (motion library contacts) follow the mesh: thighs thicker than shins,
    upper arms than forearms, all between 2 and 20 cm."""
    r = dict(zip(__import__("synth.body", fromlist=["SEGMENT_NAMES"]).SEGMENT_NAMES, fit_capsule_radii(body.mesh)))
    assert r["r_thigh"] > r["r_shin"] and r["r_upper_arm"] > r["r_forearm"]
    assert all(0.02 < v < 0.2 for v in r.values())
    assert abs(r["r_thigh"] - r["l_thigh"]) < 0.005   # a symmetric body


def test_outfit_paints_every_garment_where_it_belongs(body):
    m, look = body.mesh, dict(body.look, sleeves="long", legs="long", gloves=True, hair="short")
    g = face_garments(m, look)
    names = [GARMENTS[i] for i in np.unique(g)]
    assert {"skin", "shirt", "trousers", "shoes", "hair", "gloves", "eyes"} <= set(names)
    # faces carried by the thighs are trousers, by the chest shirt, the feet shoes
    dom = m.dominant_joint()[m.faces[:, 0]]
    assert (g[dom == RIG_INDEX["r_hip"]] == GARMENTS.index("trousers")).mean() > 0.95
    assert (g[dom == RIG_INDEX["spine"]] == GARMENTS.index("shirt")).mean() > 0.95
    tex = paint_texture(m, look, size=256)
    assert tex.shape == (256, 256, 3) and tex.dtype == np.uint8 and tex.std() > 10


# ----------------------------------------------------------------------------------------
# mesh visibility

def _camera_looking_down_x(T=1):
    """One camera at x = -5 looking along +x (OpenCV axes), 640x480, f = 500 px."""
    R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])   # rows: cam x, y, z in world
    centre = np.array([-5.0, 0.0, 0.0])
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    return (np.tile(K, (1, T, 1, 1)), np.tile(R, (1, T, 1, 1)), np.tile(-R @ centre, (1, T, 1)))


def _sphere(c, r):
    s = trimesh.creation.icosphere(subdivisions=3, radius=r)
    return np.asarray(s.vertices) + c, np.asarray(s.faces)


def _codes(parts, joint, depth=0.2):
    """Subject 0 = the given spheres (joint inside the first), subject 1 = a far sphere."""
    v0 = np.concatenate([p[0] for p in parts])
    f0 = np.concatenate([p[1] + sum(len(q[0]) for q in parts[:i]) for i, p in enumerate(parts)])
    v1, f1 = _sphere(np.array([0.0, 3.0, 0.0]), 0.1)
    J = np.zeros((2, 1, 17, 3))
    J[0, 0] = joint
    J[1, 0] = [0.0, 3.0, 0.0]
    K, R, t = _camera_looking_down_x()
    return compute_mesh_visibility(J, [v0[None], v1[None]], [f0, f1], K, R, t, None, (640, 480),
                                   depth_limits=np.full((2, 17), depth))[0, 0, 0, 0]


def test_mesh_visibility_known_cases():
    joint = np.zeros(3)
    assert _codes([_sphere(joint, 0.1)], joint) == 0                      # skin over the joint: visible
    assert _codes([_sphere(joint, 0.1)], joint, depth=0.05) == 1          # deeper than its skin depth: through the body
    blocker = _sphere(np.array([-1.0, 0.0, 0.0]), 0.2)                    # own body part in front
    assert _codes([_sphere(joint, 0.1), blocker], joint) == 1
    # a self-overlapping fold (a second shell around the joint) is not an occluder
    assert _codes([_sphere(joint, 0.1), _sphere(joint, 0.15)], joint) == 0


def test_mesh_visibility_other_person_and_out_of_frame():
    v0, f0 = _sphere(np.zeros(3), 0.1)
    v1, f1 = _sphere(np.array([-1.0, 0.0, 0.0]), 0.2)                     # the other person in front
    J = np.zeros((2, 1, 17, 3))
    J[1, 0] = [-1.0, 0.0, 0.0]
    J[0, 0, 5] = [0.0, 0.0, 50.0]                                          # far above: outside the image
    K, R, t = _camera_looking_down_x()
    codes = compute_mesh_visibility(J, [v0[None], v1[None]], [f0, f1], K, R, t, None, (640, 480),
                                    depth_limits=np.full((2, 17), 0.3))
    assert codes[0, 0, 0, 0] == 2 and codes[0, 0, 0, 5] == OUT_OF_FRAME and codes[1, 0, 0, 0] == 0


@pytest.mark.slow
def test_mesh_visibility_matches_embree_on_rebuilt_meshes():
    """The culled numba kernel = embree ray casts against meshes rebuilt every frame, on
    >= 99.5% of joint-views (measured 100% on 4 cams x 10 frames of boxing)."""
    seq = build_sequence(make_scene("boxing", 0, 60, 25.0), 4)
    ref = embree_visibility(seq, range(0, 60, 6))
    same = [seq.visibility[k] == v for k, v in ref.items()]
    assert len(same) > 1000 and np.mean(same) >= 0.995
    v = seq.visibility
    assert 0.03 < (v == 1).mean() < 0.4 and 0.01 < (v == 2).mean() < 0.3   # both kinds of occlusion occur


def test_human_labels_are_deterministic_and_capsule_bodies_unchanged():
    a = build_sequence(make_scene("crossing", 3, 40, 25.0), 3)
    b = build_sequence(make_scene("crossing", 3, 40, 25.0), 3)
    np.testing.assert_array_equal(a.visibility, b.visibility)
    np.testing.assert_array_equal(a.bbox, b.bbox)
    np.testing.assert_array_equal(a.joints3d_world, b.joints3d_world)
    c = build_sequence(make_scene("crossing", 3, 40, 25.0, body="capsule"), 3)
    assert not c.has_meshes and a.has_meshes
    assert not np.allclose(a.joints3d_world, c.joints3d_world)   # different bodies, different bones


def test_depth_limits_come_from_the_parts_around_each_joint(body):
    d = joint_depth_limits(body.radii)
    H = {n: i for i, n in enumerate(H36M_JOINTS)}
    assert d[H["pelvis"]] > d[H["r_wrist"]] > 0 and d[H["r_knee"]] > d[H["r_ankle"]] * 0.5
    assert (d > 0).all()


def test_cli_body_choice_and_meta(tmp_path, capsys):
    """--body picks the body model; meta.json says which, with a realistic body's phenotype
    and outfit; an unknown body is one line, exit 2, nothing written."""
    import json

    from synth.render import main
    assert main(["--labels-only", "--frames", "5", "--cams", "2", "--body", "robot", "--out", str(tmp_path)]) == 2
    assert "unknown --body 'robot'; choose one of: human, capsule" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    for body in ("human", "capsule"):
        out = tmp_path / body
        assert main(["--labels-only", "--frames", "5", "--cams", "2", "--body", body, "--out", str(out)]) == 0
        meta = json.loads((out / "boxing_s0" / "meta.json").read_text())
        assert [s["body"] for s in meta["subjects"]] == [body, body]
        assert ("phenotype" in meta["subjects"][0]) == (body == "human")
    h = json.loads((tmp_path / "human" / "boxing_s0" / "meta.json").read_text())["subjects"][0]
    assert h["mesh"] == {"vertices": 13348, "triangles": 26692} and set(h["look"]) >= {"sleeves", "legs", "hair"}


def test_training_pool_can_mix_realistic_bodies():
    """flex.train --human-share: pool sequences with realistic bodies carry those bodies'
    proportions (anny's neck-to-head bone is 0.157-0.18 m on seeds 0-7; the mannequins'
    is <= 0.138 m on 200 seeds), and share 0 keeps the mannequins."""
    from geometry.skeleton import BONE_INDEX
    from flex.data import Pool
    i = BONE_INDEX["neck_head"]
    human = Pool(2, 48, seed=0, n_cams=2, progress=False, human_share=1.0)
    capsule = Pool(2, 48, seed=0, n_cams=2, progress=False)
    assert all(ps.bones[:, i].min() > 0.145 for ps in human.items)
    assert all(ps.bones[:, i].max() < 0.14 for ps in capsule.items)
