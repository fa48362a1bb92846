"""Calibration files in and out (geometry.calibration): every format round-trips our cameras to
1e-9, the Pose2Sim demo's Qualisys file reads as its README says, and a calibration that makes
no sense is one line naming the file and the camera."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from geometry import calibration as CB
from geometry.camera import look_at

FOOTAGE = Path(__file__).resolve().parents[2] / "shared" / "footage" / "pose2sim_single"
QCA = FOOTAGE / "Calib.qca.txt"
needs_footage = pytest.mark.skipif(not QCA.is_file(), reason=f"real footage not found at {FOOTAGE}")


def rig(n=3, seed=0) -> CB.Calibration:
    """n cameras on a 4 m circle looking at (0, 0, 1), each with its own intrinsics and a
    distortion with all five coefficients non-zero."""
    cal = CB.ring_rig(n, seed)
    cal.source = "test rig"  # what the error messages name
    return cal


def assert_same(a: CB.Calibration, b: CB.Calibration, tol=1e-9):
    assert a.names == b.names
    np.testing.assert_array_equal(a.image_size, b.image_size)
    for k in ("K", "R", "t", "dist"):
        np.testing.assert_allclose(getattr(b, k), getattr(a, k), rtol=0, atol=tol, err_msg=k)


@pytest.mark.parametrize("name", ["calib.toml", "calib.qca.txt", "easymocap", "cameras.npz"])
def test_every_format_round_trips_to_1e9(tmp_path, name):
    cal = rig()
    back = CB.read_calibration(CB.write_calibration(cal, tmp_path / name))
    assert_same(cal, back)
    # and the projection is the same camera as OpenCV's (aniposelib and Pose2Sim project with it)
    X = np.random.default_rng(1).normal([0, 0, 1], 0.5, (50, 3))
    uv, _ = back.project(X)
    for c in range(cal.n_cams):
        ref, _ = cv2.projectPoints(X, cv2.Rodrigues(cal.R[c])[0], cal.t[c], cal.K[c], cal.dist[c])
        np.testing.assert_allclose(uv[c], ref[:, 0], atol=1e-6)


def test_toml_is_the_pose2sim_anipose_layout(tmp_path):
    import tomllib
    f = CB.write_calibration(rig(2), tmp_path / "c.toml")
    doc = tomllib.loads(f.read_text())
    assert list(doc) == ["cam_1", "cam_2", "metadata"]
    cam = doc["cam_1"]
    assert set(cam) == {"name", "size", "matrix", "distortions", "rotation", "translation", "fisheye"}
    assert cam["size"] == [1280.0, 720.0] and len(cam["distortions"]) == 5 and cam["fisheye"] is False
    np.testing.assert_allclose(cv2.Rodrigues(np.array(cam["rotation"]))[0], rig(2).R[0], atol=1e-12)


def test_a_moving_rig_is_read_at_one_frame_and_says_so(tmp_path):
    cal = rig()
    R = np.stack([cal.R, cal.R @ cv2.Rodrigues(np.array([0.0, 0.01, 0.0]))[0]], axis=1)  # 2 frames, turning
    np.savez(tmp_path / "cameras.npz", K=np.repeat(cal.K[:, None], 2, 1), R=R, t=np.repeat(cal.t[:, None], 2, 1),
             dist=cal.dist, image_size=np.array([1280, 720]))
    first = CB.read_calibration(tmp_path / "cameras.npz")
    assert first.notes == ["moving rig: the cameras of frame 0 of 2"]
    np.testing.assert_allclose(CB.read_calibration(tmp_path / "cameras.npz", frame=1).R, R[:, 1])


@needs_footage
def test_the_pose2sim_demo_qualisys_file():
    """Its README's conversion: intrinsics / 64, the centre minus fov_video's corner, the image
    size from inclusive bounds (1088 x 1920, the portrait videos), the camera at the stored
    position (mm), Z up; all four cameras see the treadmill the rig shares."""
    cal = CB.read_calibration(QCA)
    assert cal.names == ["cam01", "cam02", "cam03", "cam04"]
    assert cal.image_size.tolist() == [[1088, 1920]] * 4
    assert cal.K[0, 0, 0] == pytest.approx(107599.671875 / 64) and cal.K[0, 0, 2] == pytest.approx(34110.316406 / 64)
    np.testing.assert_allclose(cal.centres()[0], [1.4602323709212087, -1.9091590482454608, 1.8965058524092062], atol=1e-12)
    up = -cal.R[:, 1, :]  # each camera's image "up" in the world: close to +Z (upright portrait cameras)
    assert (up[:, 2] > 0.8).all()
    p = CB.shared_point(cal)
    assert 0.3 < p[2] < 1.0 and np.hypot(p[0], p[1]) < 1.5  # about a body's centre, near the origin


@needs_footage
def test_the_demo_calibration_written_as_toml_reads_back_identical(tmp_path):
    cal = CB.read_calibration(QCA)
    back = CB.read_calibration(CB.write_calibration(cal, tmp_path / "Calib.toml"))
    assert_same(cal, back, tol=1e-12)


def _bad(tmp_path, **change):
    cal = rig()
    for k, v in change.items():
        getattr(cal, k)[1] = v
    return CB.write_calibration(cal, tmp_path / "bad.toml") if "R" not in change else cal


@pytest.mark.parametrize("change, message", [
    ({"K": [[-900.0, 0, 640], [0, 900, 360], [0, 0, 1]]}, "camera 'cam_1': focal length fx=-900, fy=900 px; both must be positive"),
    ({"image_size": [0, 720]}, "camera 'cam_1': image size 0 x 720 px"),
    ({"t": [np.nan, 0, 0]}, "camera 'cam_1': its translation has non-finite numbers"),
])
def test_a_calibration_that_makes_no_sense_is_one_line(tmp_path, change, message):
    f = _bad(tmp_path, **change)
    with pytest.raises(CB.CalibrationError) as e:
        CB.read_calibration(f)
    assert str(e.value) == f"{f}: {message}" or str(e.value).startswith(f"{f}: {message}")
    assert "\n" not in str(e.value)


def test_non_orthonormal_rotation_and_a_camera_looking_away(tmp_path):
    cal = rig()
    cal.R[2] = cal.R[2] * 1.01
    with pytest.raises(CB.CalibrationError, match=r"test rig: camera 'cam_2': the rotation is not orthonormal"):
        CB.check(cal)
    cal = rig()
    cal.R[0], cal.t[0] = look_at(cal.centres()[0], cal.centres()[0] * 2)  # turned to face away from the others
    with pytest.raises(CB.CalibrationError, match=r"camera 'cam_0' does not see the volume the cameras share"):
        CB.check(cal)


def test_missing_size_fisheye_and_unknown_format(tmp_path):
    f = tmp_path / "nosize.toml"
    f.write_text('[cam_1]\nname = "a"\nmatrix = [[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]]\n'
                 'rotation = [0.0, 0.0, 0.0]\ntranslation = [0.0, 0.0, 4.0]\n')
    with pytest.raises(CB.CalibrationError, match=rf"^{f}: camera 'a': missing size$"):
        CB.read_calibration(f)
    g = CB.write_calibration(rig(1), tmp_path / "fish.toml")
    g.write_text(g.read_text().replace("fisheye = false", "fisheye = true"))
    with pytest.raises(CB.CalibrationError, match="fisheye cameras are not supported"):
        CB.read_calibration(g)
    with pytest.raises(CB.CalibrationError, match="unknown calibration format; accepted: Pose2Sim"):
        CB.read_calibration(tmp_path / "calib.json")
    (tmp_path / "broken.toml").write_text("[cam_1\nname=")
    with pytest.raises(CB.CalibrationError, match=r"broken.toml: not a readable Pose2Sim / aniposelib TOML"):
        CB.read_calibration(tmp_path / "broken.toml")
