"""A user's rig in the studio: synth.render --rig (synth.rig_twin), synth.coverage, and the
calibrated reference of flex.video --calib (flex.people.calibrated) on exact 2D."""
import json
from types import SimpleNamespace

import numpy as np
import pytest

from flex.people import calibrated as CAL
from geometry.camera import subject_truth
from geometry import calibration as CB
from synth import rig_twin as RT
from synth.coverage import main as coverage_main
from synth.io import read_sequence
from synth.difficulty import RIG_HEADINGS_DEG as RT_HEADINGS
from synth.render import main as render


@pytest.fixture(scope="module")
def ring(tmp_path_factory):
    """A 4-camera ring rig at 640 x 480 as a Pose2Sim TOML."""
    d = tmp_path_factory.mktemp("rig")
    return CB.write_calibration(CB.ring_rig(4, seed=2, size=(640, 480)), d / "ring.toml")


def test_twin_labels_reproject_through_the_file_cameras(ring, tmp_path):
    """The ground truth mapped back with meta.json's transform and projected through the
    file's own cameras is joints2d to 1e-6 px (here the file is Z up: the transform is a
    translation to the stage)."""
    assert render(["--scene", "boxing", "--rig", str(ring), "--labels-only", "--frames", "30", "--body", "capsule",
                   "--out", str(tmp_path)]) == 0
    d = read_sequence(tmp_path / "boxing_s0")
    cal = CB.read_calibration(ring)
    m = d.meta["rig"]
    A, t = np.array(m["R_ours_file"]), np.array(m["t_ours_file"])
    np.testing.assert_allclose(A, np.eye(3), atol=1e-12)  # snapped to the file's z axis
    assert m["up_from"].startswith("the cameras' mean image-up") and "z axis" in m["up_from"]
    X = d.gt["joints3d_world"]
    uv, _ = cal.project(np.einsum("ij,stnj->stni", A.T, X - t).reshape(-1, 3))
    uv = np.moveaxis(uv.reshape((4,) + X.shape[:3] + (2,)), 0, 1)
    assert np.nanmax(np.abs(uv - d.gt["joints2d"])) < 1e-6
    assert d.meta["cameras"] == [{"id": c, "trajectory": "static"} for c in range(4)]
    assert d.meta["image_size"] == [640, 480]
    # the sequence's own calibration.toml is the file's rig in our world
    own = CB.read_calibration(tmp_path / "boxing_s0" / "calibration.toml")
    np.testing.assert_allclose(own.centres(), cal.centres() + t, atol=1e-9)
    np.testing.assert_allclose(own.dist, cal.dist, atol=0)


def test_up_is_found_from_the_cameras_and_the_stage_where_they_look():
    cal = CB.ring_rig(4, seed=2)
    y_up = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # X_file = y_up @ X_ours: the file's -y... is our +z
    f = cal.transformed(y_up)
    up, how = RT.file_up(f)
    np.testing.assert_allclose(up, y_up @ [0, 0, 1.0])
    tr = RT.twin_transform(f)
    np.testing.assert_allclose(tr["R_ours_file"] @ up, [0, 0, 1.0], atol=1e-12)
    back = f.transformed(tr["R_ours_file"], tr["t_ours_file"])
    assert (back.centres()[:, 2] > 1.0).all()  # above the floor again
    np.testing.assert_allclose(CB.shared_point(back)[:2], 0.0, atol=1e-9)  # the stage is at the scene's centre
    with pytest.raises(RT.RigError, match="--up must be one of"):
        RT.file_up(f, "up")


@pytest.mark.parametrize("extra, message", [
    (["--cams", "3"], "has 4 cameras, --cams says 3: the rig decides; leave --cams out"),
    (["--res", "320x240"], "films 640x480, --res says 320x240: the rig decides; leave --res out"),
    (["--distortion"], "with --rig the file's own distortion is used"),
    (["--up", "sideways"], "--up must be one of x, y, z, -x, -y, -z, got 'sideways'"),
])
def test_rig_conflicts_are_one_line(ring, tmp_path, capsys, extra, message):
    assert render(["--scene", "boxing", "--rig", str(ring), "--labels-only", "--out", str(tmp_path), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not any(tmp_path.iterdir())


def test_a_bad_rig_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[cam_1]\nname = "a"\nsize = [640.0, 480.0]\nmatrix = [[0.0, 0.0, 320.0], [0.0, 500.0, 240.0], '
                   '[0.0, 0.0, 1.0]]\nrotation = [0.0, 0.0, 0.0]\ntranslation = [0.0, 0.0, 4.0]\n')
    assert render(["--scene", "boxing", "--rig", str(bad), "--labels-only", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {bad}: camera 'a': focal length fx=0, fy=500 px; both must be positive"]
    assert render(["--scene", "boxing", "--stage", "1", "2", "--labels-only", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == "error: --up and --stage need --rig"


def test_coverage_report(ring, tmp_path):
    out = tmp_path / "cov"
    assert coverage_main([str(ring), "--scene", "boxing", "--frames", "30", "--out", str(out)]) == 0
    rep = json.loads((out / "coverage.json").read_text())
    sc = rep["scenes"]["boxing"]
    for cam, p in sc["per_camera"].items():
        assert sum(p.values()) == pytest.approx(1.0, abs=1e-3)  # every joint-frame has one cause
    for j, p in sc["per_joint_cameras_seeing"].items():
        assert p["0"] + p["1"] + p["2+"] == pytest.approx(1.0, abs=1e-3)
    # removing a camera never adds views; the one named hurts most
    assert all(v <= sc["seen_by_2plus"] + 1e-9 for v in sc["seen_by_2plus_without_camera"].values())
    worst = sc["camera_whose_loss_hurts_most"]
    assert sc["seen_by_2plus_without_camera"][worst] == min(sc["seen_by_2plus_without_camera"].values())
    assert sc["seen_by_2plus"] > 0.5  # a 4-camera ring 4 m around two boxers sees most joints twice
    for cam, p in sc["per_camera_joint_visible"].items():  # per camera, its joints' mean is its visible share
        assert np.mean(list(p.values())) == pytest.approx(sc["per_camera"][cam]["visible"], abs=1e-3)
    assert (out / "coverage.png").stat().st_size > 10_000 and "| camera | visible |" in (out / "coverage.md").read_text()


def _person(T=40, seed=0, x0=0.0):
    """A plausible moving skeleton (T, 17, 3): the rig's rest-like pose, swaying."""
    rng = np.random.default_rng(seed)
    base = np.array([[0, 0, 1.0], [0.1, 0, 1.0], [0.1, 0, 0.55], [0.1, 0, 0.1], [-0.1, 0, 1.0], [-0.1, 0, 0.55],
                     [-0.1, 0, 0.1], [0, 0, 1.25], [0, 0, 1.5], [0, 0, 1.6], [0, 0, 1.72], [-0.2, 0, 1.48],
                     [-0.3, 0, 1.2], [-0.35, 0, 0.95], [0.2, 0, 1.48], [0.3, 0, 1.2], [0.35, 0, 0.95]])
    sway = 0.05 * np.sin(np.linspace(0, 3, T))[:, None, None] + rng.normal(0, 0.01, (T, 17, 3))
    return base[None] + sway + [x0, 0, 0]


def test_calibrated_reference_on_exact_2d(tmp_path):
    """Exact 2D of two people through a ring rig: the reference reprojects at 0 px, a FLEX that
    output the truth scores 0 mm against it, and a view whose two tracks are exchanged is
    flagged by the identity check in that view only."""
    cal = CB.ring_rig(4, seed=1)
    people_X = [_person(seed=0, x0=-0.4), _person(seed=1, x0=0.4)]
    kps = []
    for X in people_X:
        uv, _ = cal.project(X.reshape(-1, 3))
        kps.append(np.concatenate([uv.reshape(4, *X.shape[:2], 2), np.ones((4,) + X.shape[:2] + (1,))], -1))
    R = np.broadcast_to(cal.R[:, None], (4, 40, 3, 3))
    t = np.broadcast_to(cal.t[:, None], (4, 40, 3))
    flex_out = [SimpleNamespace(joints3d=subject_truth(X, R, t)[0], view_mask=np.ones((4, 40), bool)) for X in people_X]
    sec, refs = CAL.compare(flex_out, kps, cal, [f"cam_{c}" for c in range(4)], [(1280, 720)] * 4)
    for p, X, ref in zip(sec["people"], people_X, refs):
        assert p["reprojection_median_px"] < 1e-6
        np.testing.assert_allclose(ref, X, atol=1e-6)
        assert p["flex_vs_reference"]["mean_mpjpe_mm"] == 0.0 and p["flex_vs_reference"]["mean_pa_mpjpe_mm"] == 0.0
        assert p["identity_consistent_share_per_view"] == [1.0] * 4
    swapped = [kps[0].copy(), kps[1].copy()]
    swapped[0][2], swapped[1][2] = kps[1][2], kps[0][2]
    sec, _ = CAL.compare(flex_out, swapped, cal, [f"cam_{c}" for c in range(4)], [(1280, 720)] * 4)
    for p in sec["people"]:
        assert p["identity_consistent_share_per_view"] == [1.0, 1.0, 0.0, 1.0]
    assert "FLEX vs reference, MPJPE mm" in CAL.report_md(sec)


def test_videos_are_matched_to_cameras_and_sizes_checked():
    cal = CB.ring_rig(3)
    assert CAL.match_views(["cam_2", "cam_0", "cam_1"], cal) == [2, 0, 1]
    assert CAL.match_views(["a", "b", "c"], cal) == [0, 1, 2]
    with pytest.raises(ValueError, match="3 cameras .* for 2 videos"):
        CAL.match_views(["a", "b"], cal)
    assert CAL.check_sizes([(1280, 720), (1272, 720), (1280, 720)], cal, [0, 1, 2]) == [
        "camera 'cam_1': video 1272 x 720 px, calibration 1280 x 720: pixels used as they are"]
    with pytest.raises(ValueError, match="camera 'cam_0' is 1280 x 720 px, its video 640 x 360"):
        CAL.check_sizes([(640, 360)] * 3, cal, [0, 1, 2])


def test_a_dataset_spec_with_a_rig(ring, tmp_path):
    """synth.dataset's spec key rig (relative to the spec's folder): every job films with it,
    cams and resolution come from it, and a conflicting cams is one line."""
    from synth.dataset import SpecError, generate, load_spec
    spec_f = ring.parent / "twin.yaml"
    spec_f.write_text("name: twin\nscenes: [boxing]\nseeds: [3]\nframes: 30\nbody: capsule\nrig: ring.toml\n")
    spec = load_spec(spec_f)
    assert spec["cams"] == [4] and spec["resolution"] == "640x480" and spec["rig"] == str(ring.resolve())
    ds = generate(spec, tmp_path / "ds", workers=1, progress=False)
    assert ds["status"] == "complete"
    meta = json.loads((tmp_path / "ds" / "boxing_s3_c4" / "meta.json").read_text())
    assert meta["rig"]["file"] == str(ring.resolve()) and "--rig" in meta["command"]
    spec_f.write_text("name: twin\nscenes: [boxing]\nseeds: [3]\ncams: 3\nrig: ring.toml\n")
    with pytest.raises(SpecError, match="has 4 cameras, cams says \\[3\\]: the rig decides"):
        load_spec(spec_f)


def test_studio_rig_is_static_high_and_frames_everyone():
    """synth.cameras.studio_rig (FLEX's training pool, --studio-share): fixed cameras 1.5-2.8 m
    high, 2.5-4.5 m from the pair, every joint of the shot inside the image, seeded."""
    from synth.cameras import studio_rig
    from synth.motion.library import make_scene
    sc = make_scene("dance", 5, 60, 25.0, body="capsule")
    J = np.stack([c.joints3d() for c in sc.clips])
    rig = studio_rig(5, J, 25.0, np.random.default_rng(3))
    again = studio_rig(5, J, 25.0, np.random.default_rng(3))
    np.testing.assert_array_equal(rig.R, again.R)
    assert rig.kinds == ["static"] * 5 and np.ptp(rig.R, axis=1).max() == 0 and np.ptp(rig.K, axis=1).max() == 0
    h = rig.centres()[:, 0, 2]
    assert ((h >= 1.5) & (h <= 2.8)).all()
    uv, z = rig.project(J)
    w, hh = rig.image_size
    assert (z > 0).all() and ((uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < hh)).all()


def test_occlusion_with_a_fixed_rig_searches_the_heading(ring, tmp_path):
    """--rig --occlusion: the rig stays the file's (labels still reproject through it exactly),
    the people's heading is searched and recorded; the occluded share lands in the band or the
    closest try is kept and says so."""
    assert render(["--scene", "boxing", "--rig", str(ring), "--labels-only", "--frames", "30", "--body", "capsule",
                   "--occlusion", "low", "--occlusion-tries", "4", "--out", str(tmp_path)]) == 0
    d = read_sequence(tmp_path / "boxing_s0_low")
    occ = d.meta["occlusion"]
    tries = occ["search"]["tries"]
    assert occ["search"]["searched"].startswith("heading") and 1 <= len(tries) <= 4
    assert [t["heading_deg"] for t in tries] == list(RT_HEADINGS[:len(tries)])
    chosen = tries[occ["search"]["chosen_try"]]
    assert d.meta["rig"]["heading_deg"] == chosen["heading_deg"]
    assert occ["occluded_share"] == chosen["occluded_share"]
    assert occ["search"]["landed"] == (occ["occluded_share"] < 0.20)
    cal = CB.read_calibration(ring)
    A, t = np.array(d.meta["rig"]["R_ours_file"]), np.array(d.meta["rig"]["t_ours_file"])
    X = d.gt["joints3d_world"]
    uv, _ = cal.project(np.einsum("ji,stnj->stni", A, X - t).reshape(-1, 3))
    uv = np.moveaxis(uv.reshape((4,) + X.shape[:3] + (2,)), 0, 1)
    assert np.nanmax(np.abs(uv - d.gt["joints2d"])) < 1e-6
