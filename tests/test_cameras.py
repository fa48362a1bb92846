"""Tests for synth/cameras.py and the pinhole helpers of geometry/camera.py."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from geometry.camera import camera_centre, intrinsics, look_at, project_points
from synth.cameras import TRAJECTORY_KINDS, CameraRig, make_rig

FPS = 30.0
T = 150  # 5 s shot

# A standing H36M skeleton, 1.75 m tall (crown ~1.75 m; the "head" joint sits at 1.65 m),
# facing +Y with its right at +X (same order as geometry.skeleton.H36M_JOINTS).
_STAND = np.array([
    [0.00, 0, 0.93],                                     # pelvis
    [0.12, 0, 0.93], [0.12, 0, 0.50], [0.12, 0, 0.08],   # r hip, knee, ankle
    [-0.12, 0, 0.93], [-0.12, 0, 0.50], [-0.12, 0, 0.08],  # l hip, knee, ankle
    [0.00, 0, 1.15], [0.00, 0, 1.40], [0.00, 0, 1.52], [0.00, 0, 1.65],  # spine .. head
    [-0.18, 0, 1.42], [-0.22, 0, 1.15], [-0.24, 0, 0.90],  # l shoulder, elbow, wrist
    [0.18, 0, 1.42], [0.22, 0, 1.15], [0.24, 0, 0.90],     # r shoulder, elbow, wrist
])


def make_pair(n_frames=T, fps=FPS, seed=0):
    """(2, T, 17, 3): two standing people 1.5 m apart, swaying ~10 cm and waving arms."""
    g = np.random.default_rng(seed)
    ts = np.arange(n_frames) / fps
    out = np.zeros((2, n_frames, 17, 3))
    for s, x0 in enumerate((-0.75, 0.75)):
        ph = g.uniform(0, 2 * np.pi, 3)
        j = np.repeat(_STAND[None], n_frames, 0).copy()
        j[:, :, 0] += x0 + 0.10 * np.sin(2 * np.pi * 0.3 * ts + ph[0])[:, None]
        j[:, :, 1] += 0.10 * np.sin(2 * np.pi * 0.2 * ts + ph[1])[:, None]
        wave = 0.3 * (1 + np.sin(2 * np.pi * 0.5 * ts + ph[2]))        # raise the wrists
        j[:, [13, 16], 2] += wave[:, None]
        out[s] = j
    return out


def random_camera(g):
    eye = g.uniform(-5, 5, 3) + np.array([0, 0, 2.0])
    R, t = look_at(eye, g.uniform(-0.5, 0.5, 3) + np.array([0, 0, 1.0]))
    K = intrinsics(g.uniform(400, 1200), 640, 480)
    K[0, 1] = 0.0
    return K, R, t


def points_in_front(g, K, R, t, n=200):
    """World points with depth 1-10 m that project near/inside the image."""
    z = g.uniform(1.0, 10.0, n)
    u, v = g.uniform(-50, 690, n), g.uniform(-50, 530, n)
    xc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)
    return (xc - t) @ R                                  # R^T (X_cam - t)


def cv2_project(P, K, R, t, dist):
    rvec, _ = cv2.Rodrigues(R)
    uv, _ = cv2.projectPoints(P.reshape(-1, 1, 3), rvec, t.astype(float), K, np.asarray(dist, float))
    return uv.reshape(-1, 2)


def inside(uv, size):
    w, h = size
    u, v = uv[..., 0], uv[..., 1]
    return np.isfinite(uv).all(-1) & (u >= 0) & (u < w) & (v >= 0) & (v < h)


def rot_angle_deg(Ra, Rb):
    c = (np.trace(Ra @ np.swapaxes(Rb, -1, -2), axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


@pytest.fixture(scope="module")
def pair():
    return make_pair()


# ---------------------------------------------------------------- projection vs OpenCV

@pytest.mark.parametrize("dist", [np.zeros(5), np.array([-0.08, 0.015, 8e-4, -6e-4, 0.002])])
def test_project_points_matches_opencv(dist):
    """geometry.camera.project_points == cv2.projectPoints to < 1e-6 px (same model)."""
    g = np.random.default_rng(1)
    for _ in range(5):
        K, R, t = random_camera(g)
        P = points_in_front(g, K, R, t)
        uv, z = project_points(P, K, R, t, dist)
        assert np.all(z > 0.99)
        assert np.max(np.abs(uv - cv2_project(P, K, R, t, dist))) < 1e-6


@pytest.mark.parametrize("distortion", [False, True])
def test_rig_project_matches_opencv(pair, distortion):
    """CameraRig.project (C, S, T, N, 2) == cv2.projectPoints per camera/frame, < 1e-6 px."""
    rig = make_rig(4, pair, FPS, rng=np.random.default_rng(3), distortion=distortion)
    assert np.any(rig.dist) == distortion
    g = np.random.default_rng(2)
    pts = g.uniform([-2, -2, 0], [2, 2, 2], size=(2, T, 30, 3))   # (S=2, T, N, 3) near the pair
    uv, depth = rig.project(pts)
    assert uv.shape == (4, 2, T, 30, 2) and depth.shape == (4, 2, T, 30)
    for c in range(4):
        for f in (0, 77, T - 1):
            for s in range(2):
                ref = cv2_project(pts[s, f], rig.K[c, f], rig.R[c, f], rig.t[c, f], rig.dist[c])
                assert np.all(depth[c, s, f] > 0)
                assert np.max(np.abs(uv[c, s, f] - ref)) < 1e-6
    # static points (T axis of size 1) broadcast over frames
    uv1, _ = rig.project(pts[0, :1])
    assert uv1.shape == (4, T, 30, 2)
    assert np.allclose(uv1[:, 0], uv[:, 0, 0])


# ---------------------------------------------------------------- look_at

def test_look_at_target_at_principal_point_and_up_is_up():
    """target -> (cx, cy) within 1e-9 px; a point 0.5 m above it has smaller v."""
    g = np.random.default_rng(4)
    K = intrinsics(800.0, 640, 480)
    for steep in (False, True):
        for _ in range(10):
            target = g.uniform(-1, 1, 3) + [0, 0, 1.0]
            off = g.uniform(-6, 6, 3)
            off[2] = g.uniform(3, 5) if steep else g.uniform(-0.5, 2.5)
            if np.hypot(off[0], off[1]) < 0.5:
                off[0] += 1.0
            R, t = look_at(target + off, target)
            assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1)
            assert np.allclose(camera_centre(R, t), target + off)
            uv, z = project_points(np.stack([target, target + [0, 0, 0.5]]), K, R, t)
            assert np.max(np.abs(uv[0] - [320, 240])) < 1e-9
            assert uv[1, 1] < uv[0, 1] - 1.0      # up is up, by more than a pixel


# ---------------------------------------------------------------- trajectory kinds

def _single_kind(pair, kind, seed=0, n=3):
    return make_rig(n, pair, FPS, rng=np.random.default_rng(seed), kinds=[kind] * n)


def _azimuth(c, pc):
    d = c - pc
    return np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=-1)


@pytest.mark.parametrize("seed", [0, 1])
def test_orbit_moves_in_azimuth(pair, seed):
    """orbit: >= 6 deg/s -> azimuth changes >= 25 deg over the 5 s shot; radius 3.5-7 m."""
    rig = _single_kind(pair, "orbit", seed)
    pc = pair[:, :, 0].mean(0)
    az = np.degrees(_azimuth(rig.centres(), pc))
    assert np.all(np.abs(az[:, -1] - az[:, 0]) >= 25)
    r = np.linalg.norm((rig.centres() - pc)[..., :2], axis=-1)
    assert r.min() > 3.2 and r.max() < 7.3


def test_dolly_slides_and_pushes(pair):
    """dolly: the centre travels >= 1 m (0.25-0.5 m/s for 5 s) at constant height."""
    rig = _single_kind(pair, "dolly")
    c = rig.centres()
    assert np.all(np.linalg.norm(c[:, -1] - c[:, 0], axis=-1) >= 1.0)
    assert np.allclose(c[..., 2], c[:, :1, 2])
    # push in/out: distance to the pair centre changes by >= 0.2 m
    d = np.linalg.norm((c - pair[:, :, 0].mean(0))[..., :2], axis=-1)
    assert np.all(d.max(1) - d.min(1) >= 0.2)


def test_handheld_shake_small_but_nonzero(pair):
    """handheld: shake (centre minus its 1 s moving average) 2 mm..8 cm RMS; rotation
    shake 0.1..3 deg RMS about the smooth aim (pair nearly static)."""
    rig = _single_kind(pair, "handheld")
    c = rig.centres()
    k = int(FPS)
    series = np.swapaxes(c, 1, 2).reshape(-1, T)                      # (C*3, T)
    smooth = np.stack([np.convolve(x, np.ones(k) / k, mode="valid") for x in series]).reshape(3, 3, -1)
    resid = c[:, k // 2: k // 2 + smooth.shape[-1]] - np.swapaxes(smooth, 1, 2)
    rms = np.sqrt((resid ** 2).sum(-1).mean(-1))
    assert np.all(rms > 0.002) and np.all(rms < 0.08)
    R0, _ = look_at(c, np.broadcast_to([0, 0, 1.0], c.shape))  # pair centre is ~(0, 0, 1)
    ang = rot_angle_deg(rig.R, R0)
    assert np.all(np.sqrt((ang ** 2).mean(-1)) > 0.1) and ang.max() < 6.0
    # band-limited: frame-to-frame centre step stays well under a cm at 30 fps
    assert np.abs(np.diff(c, axis=1)).max() < 0.01


def test_ptz_fixed_centre_rotating_and_zooming(pair):
    """ptz: centre fixed (< 1e-9 m), rotation changes >= 1 deg, focal max/min >= 1.2."""
    rig = _single_kind(pair, "ptz")
    c = rig.centres()
    assert np.abs(c - c[:, :1]).max() < 1e-9
    assert np.all(rot_angle_deg(rig.R, rig.R[:, :1]).max(1) >= 1.0)
    f = rig.K[..., 0, 0]
    assert np.all(f.max(1) / f.min(1) >= 1.2)


def test_cable_high_moving_looking_down(pair):
    """cable: 4-6 m high, travels >= 1 m, optical axis >= 30 deg below horizontal."""
    rig = _single_kind(pair, "cable")
    c = rig.centres()
    assert c[..., 2].min() >= 4.0 and c[..., 2].max() <= 6.0
    assert np.all(np.linalg.norm(c[:, -1] - c[:, 0], axis=-1) >= 1.0)
    fwd_z = rig.R[..., 2, 2]                                # z component of the optical axis
    assert np.degrees(np.arcsin(-fwd_z)).min() >= 30.0


def test_kind_mix_and_focal_smooth(pair):
    """n >= 5: all 5 kinds appear; focal in [300, 3000] px and (ptz zoom included) changes
    < 1 % per frame."""
    for seed in range(4):
        rig = make_rig(5, pair, FPS, rng=np.random.default_rng(seed))
        assert sorted(rig.kinds) == sorted(TRAJECTORY_KINDS)
        f = rig.K[..., 0, 0]
        assert f.min() >= 300 and f.max() <= 3000
        assert np.abs(np.diff(np.log(f), axis=1)).max() < 0.01
    kinds3 = {tuple(make_rig(3, pair, FPS, rng=np.random.default_rng(s)).kinds) for s in range(6)}
    assert len(kinds3) > 1                                  # seeded mix, not always the same


# ---------------------------------------------------------------- framing, safety

@pytest.mark.parametrize("n_cams", [4, 8])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pair_in_frame_and_cameras_safe(n_cams, seed):
    """>= 95 % of all joint projections inside the 640x480 image; cameras above 0.3 m,
    > 2.5 m from the pair centre, azimuths spread (largest gap < 2 slots)."""
    joints = make_pair(seed=seed + 10)
    rig = make_rig(n_cams, joints, FPS, rng=np.random.default_rng(seed), distortion=seed == 1)
    uv, depth = rig.project(joints)
    assert uv.shape == (n_cams, 2, T, 17, 2)
    assert inside(uv, rig.image_size).mean() >= 0.95
    assert np.all(depth > 0)
    c = rig.centres()
    pc = joints[:, :, 0].mean(0)
    assert c[..., 2].min() > 0.3
    assert np.linalg.norm(c - pc, axis=-1).min() > 2.5
    az = np.sort(np.arctan2(c[:, 0, 1] - pc[0, 1], c[:, 0, 0] - pc[0, 0]))
    gaps = np.diff(np.concatenate([az, az[:1] + 2 * np.pi]))
    assert gaps.max() < 2 * (2 * np.pi / n_cams)


def test_clearance_when_pair_walks_far():
    """subjects walking 6 m across the studio: cameras stay > 2.5 m from the pair
    centre and >= 1 m from every joint, for all kinds."""
    joints = make_pair()
    joints[..., 0] += np.linspace(-3, 3, T)[None, :, None]
    for seed in range(3):
        rig = make_rig(10, joints, FPS, rng=np.random.default_rng(seed))
        c = rig.centres()
        assert np.linalg.norm(c - joints[:, :, 0].mean(0), axis=-1).min() > 2.5
        dj = np.linalg.norm(c[:, None, :, None] - joints[None], axis=-1)
        assert dj.min() >= 0.99


# ---------------------------------------------------------------- determinism, validation

def test_determinism(pair):
    """same seed -> bit-identical rig; different seed -> different centres/focals."""
    a = make_rig(6, pair, FPS, rng=np.random.default_rng(42), distortion=True)
    b = make_rig(6, pair, FPS, rng=np.random.default_rng(42), distortion=True)
    c = make_rig(6, pair, FPS, rng=np.random.default_rng(43), distortion=True)
    for name in ("K", "R", "t", "dist"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.kinds == b.kinds
    assert not np.allclose(a.t, c.t) and not np.allclose(a.dist, c.dist)


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_cams=0), "n_cams"),
    (dict(n_cams=17), "n_cams"),
    (dict(n_cams=2.5), "n_cams"),
    (dict(subjects_joints3d=np.zeros((2, 10, 16, 3))), "subjects_joints3d"),
    (dict(subjects_joints3d=np.zeros((10, 17, 3))), "subjects_joints3d"),
    (dict(subjects_joints3d=np.full((2, 10, 17, 3), np.nan)), "NaN"),
    (dict(fps=0), "fps"),
    (dict(image_size=(640, 0)), "image_size"),
    (dict(image_size=(640,)), "image_size"),
    (dict(rng=None), "rng"),
    (dict(rng=42), "rng"),
    (dict(kinds=["orbit", "steadicam"]), "kinds"),
    (dict(kinds=["orbit"]), "kinds"),
])
def test_bad_input_raises_value_error(kwargs, match):
    args = dict(n_cams=2, subjects_joints3d=make_pair(10), fps=FPS, image_size=(640, 480),
                rng=np.random.default_rng(0))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        make_rig(**args)


def test_rig_validation_and_project_shape_errors(pair):
    rig = make_rig(2, pair, FPS, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="points"):
        rig.project(np.zeros((17, 3)))                  # no time axis
    with pytest.raises(ValueError, match="points"):
        rig.project(np.zeros((T - 1, 17, 3)))           # wrong frame count
    with pytest.raises(ValueError, match="K"):
        CameraRig(rig.K[:, :-1], rig.R, rig.t, rig.dist, rig.image_size, rig.kinds)
    with pytest.raises(ValueError, match="kinds"):
        CameraRig(rig.K, rig.R, rig.t, rig.dist, rig.image_size, rig.kinds[:1])
