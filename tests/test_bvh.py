"""Tests of synth.motion.bvh (parsing, FK, rig BVH round trip), synth.motion.retarget
(retargeting CMU mocap) and synth.motion.contacts (foot contact)."""
from __future__ import annotations


import numpy as np
import pytest

from geometry.rotations import axis_angle_to_quat, quat_mul
from geometry.skeleton import H36M_JOINTS, N_RIG, RIG_INDEX, bone_lengths_from_joints
from synth.body import bones_for_height, sample_body
from synth.motion.bvh import BvhError, bvh_global, read_bvh, read_rig_bvh, write_bvh
from synth.motion.clip import MotionClip
from synth.motion.contacts import detect_foot_contact
from synth.motion.retarget import bvh_to_h36m, detect_joint_map, retarget

H = {n: i for i, n in enumerate(H36M_JOINTS)}
ANKLES = [RIG_INDEX["r_ankle"], RIG_INDEX["l_ankle"]]


def _quat_err(a, b):
    """Max distance between quaternion arrays, up to sign (q and -q are one rotation)."""
    return float(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)).max())


def _random_clip(seed=0, T=60, fps=30.0) -> MotionClip:
    rng = np.random.default_rng(seed)
    body = sample_body(rng)
    axis = rng.normal(size=(T, N_RIG, 3))
    angle = np.clip(rng.normal(0.0, 0.35, size=(T, N_RIG)), -1.2, 1.2)      # small local rotations
    q = axis_angle_to_quat(axis, angle)
    yaw = axis_angle_to_quat(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))
    q[:, 0] = quat_mul(np.broadcast_to(yaw, (T, 4)), q[:, 0])             # any heading
    root = np.cumsum(rng.normal(0.0, 0.02, size=(T, 3)), axis=0) + [0.3, -1.2, 0.95]
    joints = MotionClip(q, root, body.bone_lengths, np.zeros((T, 2), bool), fps).joints_rig()
    contact = detect_foot_contact(joints[:, ANKLES], fps)
    return MotionClip(q, root, body.bone_lengths, contact, fps, name="random")


# --------------------------------------------------------------------------------------
# Rig BVH round trip
# --------------------------------------------------------------------------------------
def test_round_trip_write_read(tmp_path):
    """write_bvh -> read_rig_bvh is exact: the file stores angles with 1e-10 deg and
    positions/offsets with 1e-10 / 1e-12 m resolution, so rotations agree to 1e-6 (up to
    quaternion sign), root and FK joints to 1e-6 m, bone lengths to 1e-9 m, and the
    recomputed foot contact equals the original (same rule on the same ankles)."""
    clip = _random_clip()
    path = tmp_path / "clip.bvh"
    write_bvh(path, clip)
    back = read_rig_bvh(path)
    assert back.n_frames == 60
    assert back.fps == 30.0                                    # Frame Time = 1/30
    assert _quat_err(back.rotations, clip.rotations) < 1e-6
    assert np.abs(back.root_pos - clip.root_pos).max() < 1e-6
    assert np.abs(back.bone_lengths - clip.bone_lengths).max() < 1e-9
    assert np.abs(back.joints_rig() - clip.joints_rig()).max() < 1e-6
    np.testing.assert_array_equal(back.foot_contact, clip.foot_contact)
    # atomic write: no temporary file left behind, and overwriting works
    write_bvh(path, clip)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.bvh"]


def test_written_file_layout_is_blender_style(tmp_path):
    """The file follows the line layout Blender's importer parses line by line: ROOT/JOINT
    then '{', OFFSET, CHANNELS on their own lines; End Site, '{', OFFSET, '}'; MOTION,
    'Frames: N', 'Frame Time: dt', then one line of 6 + 19 * 3 = 63 numbers per frame.
    20 joints (the rig), 5 End Sites (ankles, wrists, head)."""
    clip = _random_clip(seed=1, T=5, fps=25.0)
    path = tmp_path / "layout.bvh"
    write_bvh(path, clip)
    lines = [l.split() for l in path.read_text().splitlines()]
    assert lines[0] == ["HIERARCHY"]
    n_joints = n_end = 0
    for i, l in enumerate(lines):
        if l[0] in ("ROOT", "JOINT"):
            n_joints += 1
            assert len(l) == 2 and lines[i + 1] == ["{"]
            assert lines[i + 2][0] == "OFFSET" and len(lines[i + 2]) == 4
            assert lines[i + 3][0] == "CHANNELS" and int(lines[i + 3][1]) == len(lines[i + 3]) - 2
        if l[:2] == ["End", "Site"]:
            n_end += 1
            assert lines[i + 1] == ["{"] and lines[i + 2][0] == "OFFSET" and lines[i + 3] == ["}"]
    assert (n_joints, n_end) == (20, 5)
    m = lines.index(["MOTION"])
    assert lines[m + 1] == ["Frames:", "5"]
    assert lines[m + 2][:2] == ["Frame", "Time:"] and float(lines[m + 2][2]) == pytest.approx(0.04, abs=1e-15)
    assert all(len(l) == 63 for l in lines[m + 3:]) and len(lines) - m - 3 == 5
    assert read_bvh(path).channels[0] == ["Xposition", "Yposition", "Zposition",
                                          "Zrotation", "Xrotation", "Yrotation"]


def test_write_never_writes_nan(tmp_path):
    """Zero and NaN quaternions are written as the identity (0 0 0 degrees), never NaN."""
    clip = _random_clip(seed=2, T=4)
    q = clip.rotations.copy()
    q[0, 3] = 0.0
    q[1, 5] = np.nan
    clip = MotionClip(q, clip.root_pos, clip.bone_lengths, clip.foot_contact, clip.fps)
    path = tmp_path / "nan.bvh"
    write_bvh(path, clip)
    text = path.read_text().lower()
    assert "nan" not in text and "inf" not in text
    back = read_rig_bvh(path)
    assert _quat_err(back.rotations[0, 3], np.array([1.0, 0, 0, 0])) < 1e-12
    assert _quat_err(back.rotations[1, 5], np.array([1.0, 0, 0, 0])) < 1e-12
    with pytest.raises(ValueError):
        bad = clip.root_pos.copy()
        bad[2, 0] = np.nan
        write_bvh(tmp_path / "bad.bvh", MotionClip(clip.rotations, bad, clip.bone_lengths,
                                                   clip.foot_contact, clip.fps))
    assert not (tmp_path / "bad.bvh").exists()


# --------------------------------------------------------------------------------------
# Hand-written files: Euler orders, position channels
# --------------------------------------------------------------------------------------
EULER_BVH = """HIERARCHY
ROOT a
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT b
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT c
    {
      OFFSET 0 0 5
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 0 2
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
1 2 3 90 0 0 90 0 0 0 0 0
1 2 3 90 90 0 90 90 0 90 90 0
"""


def _rz(v):  # 90 deg about z: x -> y, y -> -x
    return np.array([-v[1], v[0], v[2]])


def _rx(v):  # 90 deg about x: y -> z, z -> -y
    return np.array([v[0], -v[2], v[1]])


def _ry(v):  # 90 deg about y: z -> x, x -> -z
    return np.array([v[2], v[1], -v[0]])


def test_euler_channel_orders_hand_computed(tmp_path, write_file):
    """Rotation channels compose in their listed order (R = R1 R2 R3, intrinsic).
    Frame 0: root Zrot 90 (ZXY), b Xrot 90 (XYZ):
      a = (1,2,3); b = a + Rz(0,10,0) = (-9,2,3); c = b + Rz Rx (0,0,5) = (-4,2,3).
    Frame 1: root Z=90 then X=90 (ZXY: Rz Rx), b X=90 then Y=90 (XYZ: Rx Ry):
      b = a + Rz Rx (0,10,0) = (1,2,13); c = b + Rz Rx Rx Ry (0,0,5) = (1,7,13).
      Reading either order backwards gives b = (-9,2,3) or c = (1,2,8) instead.
    c's own rotation (Z=90, X=90, ZXY) only shows in its global matrix."""
    bvh = read_bvh(write_file("euler.bvh", EULER_BVH))
    assert bvh.names == ["a", "b", "c"] and bvh.parents == [-1, 0, 1]
    assert bvh.channels[1] == ["Xrotation", "Yrotation", "Zrotation"]
    np.testing.assert_allclose(bvh.end_sites[2], [0, 0, 2])
    pos, rot = bvh_global(bvh)
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [-9, 2, 3], [-4, 2, 3]], atol=1e-12)
    np.testing.assert_allclose(pos[1], [[1, 2, 3], [1, 2, 13], [1, 7, 13]], atol=1e-12)
    # global frame of c at frame 1 = Rz Rx (root) Rx Ry (b) Rz Rx (c), applied to each axis
    for e in np.eye(3):
        want = _rz(_rx(_rx(_ry(_rz(_rx(e))))))
        np.testing.assert_allclose(rot[1, 2] @ e, want, atol=1e-12)


POSCH_BVH = """HIERARCHY
ROOT r
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT p
  {
    OFFSET 0 10 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT q
    {
      OFFSET 0 4 0
      CHANNELS 4 Yposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.0083333
10 0 0 90 0 0 3 4 5 90 0 0 7 0 0 0
"""


def test_position_channels_replace_offset(tmp_path, write_file):
    """Position channels on a non-root joint replace its OFFSET (axes without a channel
    keep the OFFSET's value). Root at (10,0,0), Zrot 90. p's channels say (3,4,5):
    p = r + Rz (3,4,5) = (6,3,5) (adding the OFFSET would give (-4,3,5)). p turns Zrot 90
    too; q has only Yposition = 7, so its translation is (0,7,0) instead of (0,4,0):
    q = p + Rz Rz (0,7,0) = (6,-4,5)."""
    bvh = read_bvh(write_file("posch.bvh", POSCH_BVH))
    assert bvh.fps == 120.0  # 1/0.0083333 snapped
    pos, _ = bvh_global(bvh)
    np.testing.assert_allclose(pos[0], [[10, 0, 0], [6, 3, 5], [6, -4, 5]], atol=1e-12)


# --------------------------------------------------------------------------------------
# Joint maps
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("prefix,spine2", [("mixamorig:", True), ("", True), ("mixamorig:", False)])
def test_mixamo_names_detected_and_retargeted(tmp_path, prefix, spine2, write_file, mixamo_text):
    """Mixamo names with and without the 'mixamorig:' prefix, thorax = Spine2 or (when
    absent) Spine1, are detected as 'mixamo'; a T-pose figure retargets (frame 0 is a
    T-pose, so it is skipped: 6 frames at 30 fps -> 5 output frames) with the lowest
    ankle at ankle_height."""
    bvh = read_bvh(write_file("mixamo.bvh", mixamo_text(prefix, spine2, frames=6)))
    assert detect_joint_map(bvh) == "mixamo"
    clip = retarget(bvh, bones_for_height(1.7), fps=30.0, ankle_height=0.07)
    assert clip.n_frames == 5 and clip.meta["joint_map"] == "mixamo"
    assert clip.meta["tpose_skipped"] and clip.meta["units_to_m"] == 0.01
    assert clip.joints_rig()[:, ANKLES, 2].min() == pytest.approx(0.07, abs=1e-9)
    assert np.all(np.isfinite(clip.rotations))


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    with pytest.raises(BvhError, match="nope.bvh"):
        read_bvh(tmp_path / "nope.bvh")


def test_empty_file(tmp_path, write_file):
    with pytest.raises(BvhError, match=r"empty\.bvh.*empty"):
        read_bvh(write_file("empty.bvh", "  \n"))


def test_truncated_motion_block(tmp_path, write_file):
    """The last frame (line 25) lacks 3 of its 12 numbers -> error naming file and line."""
    text = EULER_BVH.rstrip("\n").rsplit(" ", 3)[0] + "\n"
    with pytest.raises(BvhError, match=r"trunc\.bvh: line 25: frame 1 has 9 numbers, expected 12"):
        read_bvh(write_file("trunc.bvh", text))
    # header promises 3 frames, only 2 lines present
    with pytest.raises(BvhError, match=r"short\.bvh.*truncated MOTION block"):
        read_bvh(write_file("short.bvh", EULER_BVH.replace("Frames: 2", "Frames: 3")))


def test_syntax_error_has_line_number(tmp_path, write_file):
    """OFFSET of joint b misspelt on line 8; a non-number in frame 1 on line 25."""
    with pytest.raises(BvhError, match=r"syntax\.bvh: line 8: expected 'OFFSET'"):
        read_bvh(write_file("syntax.bvh", EULER_BVH.replace("OFFSET 0 10 0", "OFSET 0 10 0")))
    bad = EULER_BVH.replace("1 2 3 90 90 0 90 90 0 90 90 0", "1 2 3 90 90 0 90 x 0 90 90 0")
    with pytest.raises(BvhError, match=r"nonnum\.bvh: line 25: not a number: 'x'"):
        read_bvh(write_file("nonnum.bvh", bad))


def test_unknown_joint_names(tmp_path, write_file):
    """Joints a, b, c fit no map: the error names the file and the missing joints."""
    path = write_file("alien.bvh", EULER_BVH)
    with pytest.raises(BvhError, match=r"alien\.bvh.*cmu: missing pelvis=hip.*mixamo: missing"):
        detect_joint_map(read_bvh(path))
    with pytest.raises(BvhError, match=r"alien\.bvh"):
        retarget(path, bones_for_height(1.75), fps=25.0)


# --------------------------------------------------------------------------------------
# Real CMU mocap
# --------------------------------------------------------------------------------------
LIMBS = [("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
         ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist")]


@pytest.mark.mocap("cmu")
def test_cmu_walk_retarget(tmp_path, mocap_dir):
    """CMU 02_01 (walk, 344 frames at 120 fps, 43 joints per the README) onto a 1.75 m
    body at 25 fps.
    * frames: the T-pose frame 0 and 3 blend-in frames are skipped, so
      floor((344 - 4 - 1) * 25 / 120) + 1 = 71 frames, ~ (344 - 1) * 25 / 120 = 71.5.
    * FK bone lengths are the body's, constant (std < 1e-9 m).
    * the walker travels > 1 m (about 3.6 m).
    * each foot is in contact 30-80% of frames (measured: right ~35%, left ~52%; a walk's
      stance is ~60%, the frames where the ankle rolls faster than 0.5 m/s are excluded).
    * while in contact, median horizontal ankle drift < 1 cm/frame (measured ~0.9 cm at
      25 fps; the source's own ankles, scaled, drift ~1.0 cm: the CMU ankle joint rolls
      over heel and toes during stance, retargeting adds no sliding).
    * lowest ankle height = ankle_height (0.08 m) to 1 mm.
    * limb directions equal the source's (mean cosine > 0.99; IK keeps them: ~1.0).
    * write_bvh/read_rig_bvh of the result gives back the same foot contact labels."""
    path = mocap_dir / "cmu" / "everyday" / "02_01.bvh"
    bvh = read_bvh(path)
    assert len(bvh.names) == 43 and bvh.n_frames == 344 and bvh.fps == 120.0
    assert detect_joint_map(bvh) == "cmu"

    bones = bones_for_height(1.75)
    clip = retarget(bvh, bones, fps=25.0, ankle_height=0.08)
    assert abs(clip.n_frames - (344 - 1) * 25 / 120) <= 2
    assert clip.meta["joint_map"] == "cmu" and clip.meta["source_fps"] == 120.0
    assert clip.meta["tpose_skipped"] and clip.meta["units_to_m"] == 0.01
    assert clip.name == "02_01"

    j17 = clip.joints3d()
    bl = bone_lengths_from_joints(j17)
    assert bl.std(axis=0).max() < 1e-9
    np.testing.assert_allclose(bl.mean(axis=0), bones, atol=1e-9)

    travel = np.linalg.norm(clip.root_pos[-1, :2] - clip.root_pos[0, :2])
    assert travel > 1.0

    frac = clip.foot_contact.mean(axis=0)
    assert np.all((frac >= 0.3) & (frac <= 0.8)), frac
    ank = clip.joints_rig()[:, ANKLES]
    step = np.linalg.norm(np.diff(ank[:, :, :2], axis=0), axis=-1)           # (T-1, 2) m/frame
    both = clip.foot_contact[1:] & clip.foot_contact[:-1]
    drift = [float(np.median(step[both[:, k], k])) for k in range(2)]
    print(f"\n02_01 @25fps: {clip.n_frames} frames, travel {travel:.2f} m, contact {frac.round(2)}, "
          f"median contact drift {np.round(np.array(drift) * 100, 2)} cm/frame")
    assert max(drift) < 0.01

    assert ank[..., 2].min() == pytest.approx(0.08, abs=1e-3)
    assert clip.joints_rig()[..., 2].min() >= -1e-9                          # nothing below the floor

    src = bvh_to_h36m(bvh, fps=25.0).joints17
    assert src.shape == j17.shape
    for a, b in LIMBS:
        u, v = j17[:, H[b]] - j17[:, H[a]], src[:, H[b]] - src[:, H[a]]
        cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        assert cos.mean() > 0.99, (a, b, cos.mean())

    out = tmp_path / "walk_rig.bvh"
    write_bvh(out, clip)
    back = read_rig_bvh(out)
    np.testing.assert_array_equal(back.foot_contact, clip.foot_contact)
    assert np.abs(back.joints_rig() - clip.joints_rig()).max() < 1e-6


@pytest.mark.mocap("cmu")
@pytest.mark.parametrize("rel,src_fps", [("salsa_pairs/60_01.bvh", 60.0), ("fight_karate/135_04.bvh", 120.0)])
def test_cmu_other_clips_retarget(rel, src_fps, mocap_dir):
    """A salsa clip (60 fps per its corrected Frame Time) and a karate clip retarget
    without error; the first 150 output frames at 30 fps (5 s) keep the test fast."""
    clip = retarget(mocap_dir / "cmu" / rel, bones_for_height(1.62), fps=30.0, max_frames=150)
    assert clip.n_frames == 150 and clip.meta["source_fps"] == src_fps
    assert clip.meta["frames_used"][1] - clip.meta["frames_used"][0] == int(round(149 * src_fps / 30)) + 1
    assert np.all(np.isfinite(clip.rotations)) and np.all(np.isfinite(clip.root_pos))
    assert clip.joints_rig()[:, ANKLES, 2].min() == pytest.approx(0.08, abs=1e-9)
    assert clip.foot_contact.any()
