"""The motion library: human-looking, exact, seeded two-person motion."""
import numpy as np
import pytest

from geometry.rotations import quat_angle
from geometry.skeleton import H36M_JOINTS, RIG_INDEX, bone_lengths_from_joints
from synth.body import SEGMENT_NAMES, body_capsules, capsule_clearance
from synth.motion.ik import hinge_angle_deg
from synth.motion.library import SCENES, SceneError, make_scene

H = {n: i for i, n in enumerate(H36M_JOINTS)}
FPS = 25.0
T = 250


@pytest.fixture(scope="module", params=[(s, seed) for s in SCENES for seed in (0, 1, 2)], ids=lambda p: f"{p[0]}-{p[1]}")
def scene(request):
    name, seed = request.param
    return make_scene(name, seed, T, FPS)


def test_bodies_have_own_proportions_in_height_range(scene):
    h = [b.height_m for b in scene.bodies]
    assert all(1.5 <= x <= 1.95 for x in h)
    assert not np.allclose(scene.bodies[0].bone_lengths, scene.bodies[1].bone_lengths)


def test_fk_bone_lengths_constant_and_equal_to_body(scene):
    for clip, body in zip(scene.clips, scene.bodies):
        measured = bone_lengths_from_joints(clip.joints3d())  # (T, 10)
        assert measured.std(axis=0).max() < 1e-9
        np.testing.assert_allclose(measured[0], body.bone_lengths, atol=1e-9)


def test_planted_feet_do_not_slide_and_steps_happen(scene):
    for clip in scene.clips:
        ankles = clip.joints3d()[:, [H["r_ankle"], H["l_ankle"]]]
        c = clip.foot_contact
        both = c[1:] & c[:-1]
        drift = np.linalg.norm(np.diff(ankles, axis=0), axis=-1)[both]
        assert drift.max() < 1e-6  # metres per frame: a planted foot is exactly still
        assert 0.3 < c.mean() < 0.98  # feet are down most of the time but do step
        assert (~c).any(axis=0).all(), "each foot lifts at least once"
        # planted feet sit at the ankle height above the floor, i.e. on the floor
        z = ankles[..., 2][c]
        assert np.abs(z - z.min()).max() < 1e-9


def test_nothing_below_the_floor(scene):
    for clip in scene.clips:
        assert clip.joints3d()[..., 2].min() > 0.03  # ankle height is ~0.07-0.09 m


def test_joint_limits(scene):
    for clip in scene.clips:
        q = clip.rotations
        knee = hinge_angle_deg(q[:, [RIG_INDEX["r_knee"], RIG_INDEX["l_knee"]]])
        elbow = hinge_angle_deg(q[:, [RIG_INDEX["r_elbow"], RIG_INDEX["l_elbow"]]])
        assert knee.max() < 2.0 and knee.min() > -140.0   # knees only flex (negative about x)
        assert elbow.min() > -2.0 and elbow.max() < 150.0  # elbows only flex (positive about x)
        for name, lim in (("pelvis_spine", 30), ("spine", 30), ("thorax", 30), ("neck", 80)):
            assert np.degrees(quat_angle(q[:, RIG_INDEX[name]])).max() < lim, name


def test_bodies_never_interpenetrate(scene):
    """The capsules fitted to both bodies (what the motion library avoids) keep a clearance
    > -5 mm (gloves may touch, not pass through)."""
    caps = [body_capsules(c.joints3d(), c.foot_forward(), b) for c, b in zip(scene.clips, scene.bodies)]
    assert capsule_clearance(*caps).min() > -0.005  # metres


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENES)
def test_meshes_never_interpenetrate(name):
    """The realistic meshes themselves: at most 0.5% of frames x vertices of one body lie
    inside the other (issue goal; measured 0 on seeds 0-2 of every scene, every 5th frame)."""
    from synth.mesh_checks import vertices_inside_other
    from synth.sequence import posed_vertices
    s = make_scene(name, 1, 150, FPS)
    va, vb = (posed_vertices(s, k)[::5] for k in range(2))
    n = vertices_inside_other(va, s.bodies[0].mesh.faces, vb, s.bodies[1].mesh.faces)
    assert n.sum() / (len(n) * (va.shape[1] + vb.shape[1])) <= 0.005


def test_vertices_inside_other_sees_an_overlap():
    """The interpenetration check is not blind: a body moved 10 cm into a copy of itself
    has thousands of vertices inside the copy."""
    from synth.mesh_checks import vertices_inside_other
    from synth.sequence import posed_vertices
    s = make_scene("crossing", 0, 2, FPS)
    va = posed_vertices(s, 0)
    vb = va + np.array([0.10, 0.0, 0.0])
    f = s.bodies[0].mesh.faces
    assert vertices_inside_other(va, f, vb, f).min() > 1000


def test_motion_is_continuous(scene):
    for clip in scene.clips:
        step = np.linalg.norm(np.diff(clip.joints3d(), axis=0), axis=-1)
        assert step.max() < 0.4  # m/frame at 25 fps = 10 m/s, faster than any punch


def test_seeded_reproducible_and_distinct():
    a = make_scene("boxing", 5, 60, FPS)
    b = make_scene("boxing", 5, 60, FPS)
    c = make_scene("boxing", 6, 60, FPS)
    np.testing.assert_array_equal(a.clips[0].rotations, b.clips[0].rotations)
    assert not np.allclose(a.clips[0].joints3d(), c.clips[0].joints3d())


def test_boxing_punches_reach_the_partner():
    """Punches end on the partner (mostly on its guard): each boxer's gloves touch the
    partner's body model (< 5 cm gap) at some point, and a wrist comes within 0.6 m of
    the partner's head/neck/thorax line (the guard distance is ~0.9-1.1 m; the realistic
    bodies' capsules, fitted to their meshes, are thicker than the mannequin's, so a punch
    stops on the guard farther out: measured 0.51 m for seed 0, 0.45 m with mannequins)."""
    s = make_scene("boxing", 0, T, FPS)
    assert min(len(e) for e in s.info["events"]) >= 4  # ~1-2 actions per second each
    caps = [body_capsules(c.joints3d(), c.foot_forward(), b) for c, b in zip(s.clips, s.bodies)]
    hands = [SEGMENT_NAMES.index("r_hand"), SEGMENT_NAMES.index("l_hand")]
    for i in range(2):
        a, b, r = caps[i]
        gloves = (a[:, hands], b[:, hands], r[hands])
        assert capsule_clearance(gloves, caps[1 - i]).min() < 0.05
        j0, j1 = s.clips[i].joints3d(), s.clips[1 - i].joints3d()
        centre = j1[:, [H["head"], H["neck"], H["thorax"]]]
        d = np.linalg.norm(j0[:, [H["r_wrist"], H["l_wrist"]]][:, :, None] - centre[:, None], axis=-1)
        assert d.min() < 0.6


def test_dance_turns_a_quarter_each_cycle_and_one_passes_behind():
    s = make_scene("dance", 0, 500, FPS)
    cycle = 16 * 60.0 / s.info["bpm"]
    g = s.clips[0].global_rotations()[:, 0]  # root frames
    fwd = g[:, :2, 1]
    yaw = np.unwrap(np.arctan2(-fwd[:, 0], fwd[:, 1]))
    f = int(cycle * FPS)
    assert abs(abs(yaw[f + 10] - yaw[0]) - np.pi / 2) < 0.1
    # dancer 1 starts on dancer 0's right and ends on its left after the pass (rel. to facing)
    p0, p1 = s.clips[0].root_pos, s.clips[1].root_pos
    pb = s.info["pass_behind"]
    a, b = int(pb["start_s"] * FPS) - 1, min(int((pb["start_s"] + pb["duration_s"]) * FPS) + 2, 499)
    right = g[:, :2, 0]
    side = np.sum((p1[:, :2] - p0[:, :2]) * right, axis=-1)
    assert side[a] * side[b] < 0
    mid = (a + b) // 2  # halfway through, dancer 1 is behind dancer 0
    assert np.dot(p1[mid, :2] - p0[mid, :2], fwd[mid]) < -0.5


def test_crossing_walkers_pass_each_other():
    s = make_scene("crossing", 0, T, FPS)
    d = np.array([-np.sin(s.info["heading_rad"]), np.cos(s.info["heading_rad"])])
    along = (s.clips[1].root_pos[:, :2] - s.clips[0].root_pos[:, :2]) @ d
    assert along.max() > 1.0 and along.min() < -1.0


def test_unknown_scene_names_the_choices():
    with pytest.raises(SceneError, match="unknown scene 'boxin'; choose one of: boxing, dance, crossing"):
        make_scene("boxin", 0, 10, FPS)


def test_subjects_look_different():
    for seed in range(20):
        b = make_scene("dance", seed, 3, FPS).bodies
        assert np.linalg.norm(np.subtract(b[0].shirt_rgb, b[1].shirt_rgb)) >= 0.5
