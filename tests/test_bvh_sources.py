"""BVH import for any humanoid skeleton: names and structure (synth.motion.joint_names),
up axis, units, calibration poses, and the real sources in ../shared/mocap (CMU Daz,
Bandai-Namco) plus an odd skeleton written from them (Unreal-style names, Z up, inches,
XYZ rotation order), which must retarget to the same motion."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from geometry.bvh_writer import BVH_TO_WORLD
from geometry.rotations import matrix_to_quat, quat_conj, quat_mul, quat_to_euler
from geometry.skeleton import H36M_JOINTS, RIG_INDEX
from synth.body import bones_for_height
from synth.motion.bvh import BvhError, _local_transforms, read_bvh
from synth.motion.joint_names import JointMapError, auto_joint_map, split_name
from synth.motion.retarget import bvh_to_h36m, detect_joint_map, load_bvh_map, retarget, units_to_m

LEGS = [RIG_INDEX[n] for n in ("r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle")]
ANKLES = [RIG_INDEX["r_ankle"], RIG_INDEX["l_ankle"]]


# --------------------------------------------------------------------------------------
# Names
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,want", [
    ("mixamorig:LeftUpLeg", ("l", "upleg", "")), ("lThigh", ("l", "thigh", "")), ("rForeArm", ("r", "forearm", "")),
    ("UpperArm_L", ("l", "upperarm", "")), ("Bip01_R_Calf", ("r", "calf", "")), ("hip.R", ("r", "hip", "")),
    ("Spine2", (None, "spine", "2")), ("lhand", ("l", "hand", "")), ("LUpperArm", ("l", "upperarm", "")),
    ("rig:thigh_l", ("l", "thigh", "")), ("joint_Root", (None, "root", "")), ("leg", (None, "leg", "")),
    ("Right_Foot", ("r", "foot", "")), ("neck_01", (None, "neck", "01")),
])
def test_split_name(name, want):
    """Side from a prefix or suffix token (or a glued l/r before a known base), vendor
    prefixes and namespaces dropped, camelCase split; 'leg' alone has no side ('l' + 'eg'
    is not a base)."""
    assert split_name(name) == want


def _skeleton(names_parents):
    names = [n for n, _ in names_parents]
    return names, [names.index(p) if p else -1 for _, p in names_parents]


UNREAL = [("root", None), ("pelvis", "root"), ("spine_01", "pelvis"), ("spine_02", "spine_01"),
          ("spine_03", "spine_02"), ("neck_01", "spine_03"), ("head", "neck_01")] + [
    (f"{b}_{s}", p.format(s=s)) for s in ("l", "r") for b, p in (
        ("clavicle", "spine_03"), ("upperarm", "clavicle_{s}"), ("lowerarm", "upperarm_{s}"),
        ("hand", "lowerarm_{s}"), ("thigh", "pelvis"), ("calf", "thigh_{s}"), ("foot", "calf_{s}"),
        ("ball", "foot_{s}"))]


def test_auto_map_unreal_names():
    """Unreal-mannequin names (no preset): pelvis = common parent of the thighs (not
    'root'), thorax = common parent of the upper arms (spine_03, not the clavicles'),
    spine = the named spine joint nearest the pelvis (spine_01), neck_01, head."""
    names, parents = _skeleton(UNREAL)
    m = {h: names[j] for h, j in auto_joint_map(names, parents).items()}
    assert m == {"pelvis": "pelvis", "r_hip": "thigh_r", "r_knee": "calf_r", "r_ankle": "foot_r",
                 "l_hip": "thigh_l", "l_knee": "calf_l", "l_ankle": "foot_l", "spine": "spine_01",
                 "thorax": "spine_03", "neck": "neck_01", "head": "head", "l_shoulder": "upperarm_l",
                 "l_elbow": "lowerarm_l", "l_wrist": "hand_l", "r_shoulder": "upperarm_r",
                 "r_elbow": "lowerarm_r", "r_wrist": "hand_r"}


def test_auto_map_failures_name_the_joints():
    """No left arm names: the error lists l_shoulder, l_elbow, l_wrist and says why; a
    skeleton whose 'thigh' is not above its 'calf' fails the chain order."""
    names, parents = _skeleton([(n, p) for n, p in UNREAL if not n.endswith("_l") or n.startswith(("thigh", "calf", "foot", "ball"))])
    with pytest.raises(JointMapError, match=r"cannot place .*l_shoulder, l_elbow, l_wrist.*l_shoulder: no joint named"):
        auto_joint_map(names, parents)
    swapped = [(n, {"calf_l": "pelvis", "thigh_l": "calf_l", "foot_l": "thigh_l"}.get(n, p)) for n, p in UNREAL]
    names, parents = _skeleton(swapped)
    with pytest.raises(JointMapError, match=r"l hip/knee/ankle: no candidates that descend from one another"):
        auto_joint_map(names, parents)


def test_units_rule():
    """Leg length (file units) -> closest unit to a 0.85 m leg: 0.9 -> m, 33 -> inch,
    85 -> cm, 850 -> mm; the cm/inch boundary is at 53 units."""
    assert [units_to_m(v)[0] for v in (0.9, 33.0, 52.0, 54.0, 85.0, 850.0)] == ["m", "inch", "inch", "cm", "cm", "mm"]


# --------------------------------------------------------------------------------------
# An odd skeleton written from another: same motion after retargeting
# --------------------------------------------------------------------------------------
def _bvh_text(bvh, names, M, k, order="XYZ") -> str:
    """Write BvhData ``bvh`` with new joint names, axes (file vectors v -> M v) and units
    (x k), every joint with 6 channels (positions then rotations in ``order``): the same
    motion, expressed differently."""
    locs = _local_transforms(bvh)
    kids = {}
    for j, p in enumerate(bvh.parents):
        kids.setdefault(p, []).append(j)
    out = ["HIERARCHY"]
    ch = f"CHANNELS 6 Xposition Yposition Zposition {' '.join(a + 'rotation' for a in order)}"

    def emit(j, d):
        i = "\t" * d
        o = M @ bvh.offsets[j] * k
        out.extend([f"{i}{'ROOT' if d == 0 else 'JOINT'} {names[j]}", i + "{", f"{i}\tOFFSET {o[0]:.9g} {o[1]:.9g} {o[2]:.9g}",
                    f"{i}\t{ch}"])
        for c in kids.get(j, []):
            emit(c, d + 1)
        if j not in kids:
            e = M @ bvh.end_sites.get(j, np.zeros(3)) * k
            out.extend([f"{i}\tEnd Site", f"{i}\t{{", f"{i}\t\tOFFSET {e[0]:.9g} {e[1]:.9g} {e[2]:.9g}", f"{i}\t}}"])
        out.append(i + "}")

    emit(0, 0)
    cols = []
    for t, L in locs:
        cols.append((t @ M.T) * k)
        cols.append(quat_to_euler(matrix_to_quat(M @ L @ M.T), order))
    motion = np.concatenate(cols, axis=1)
    out += ["MOTION", f"Frames: {bvh.n_frames}", f"Frame Time: {bvh.frame_time:.9g}"]
    out += [" ".join(f"{v:.9g}" for v in row) for row in motion]
    return "\n".join(out) + "\n"


Z_UP = BVH_TO_WORLD  # a Y-up file vector (x, y, z) written Z up as (x, -z, y)
INCH = 1.0 / 2.54    # cm -> inches


def _retarget_same(tmp_path, bvh, names, fps=30.0, max_frames=60):
    (tmp_path / "odd.bvh").write_text(_bvh_text(bvh, names, Z_UP, INCH))
    odd = read_bvh(tmp_path / "odd.bvh")
    a = retarget(bvh, bones_for_height(1.7), fps=fps, max_frames=max_frames)
    b = retarget(odd, bones_for_height(1.7), fps=fps, max_frames=max_frames)
    return odd, a, b


def _rename(names, table):
    return [table.get(n, "rig:" + n) for n in names]


def test_odd_skeleton_same_motion_synthetic(tmp_path, write_file, mixamo_text):
    """A Mixamo figure with random joint rotations, rewritten with Unreal-style names
    under a namespace, Z up, in inches, XYZ order, positions on every joint, retargets to
    the same joints (to 1e-6 m) and rotations; the map is found automatically, the axes
    'z' and units 'inch'. Its frame 0 is a T-pose in both (skipped in both)."""
    bvh = read_bvh(write_file("mixamo.bvh", mixamo_text("", True, frames=20)))
    rng = np.random.default_rng(3)
    motion = bvh.motion.copy()
    motion[1:, 3:] += rng.normal(0, 12.0, size=motion[1:, 3:].shape)   # degrees, frames 1..
    motion[1:, :3] += np.cumsum(rng.normal(0, 1.0, (19, 3)), axis=0)
    bvh = replace(bvh, motion=motion)
    table = {"Hips": "pelvis", "Spine": "spine_01", "Spine1": "spine_02", "Spine2": "spine_03", "Neck": "neck_01",
             "Head": "head"}
    for side, s in (("Left", "l"), ("Right", "r")):
        table.update({f"{side}Shoulder": f"clavicle_{s}", f"{side}Arm": f"upperarm_{s}",
                      f"{side}ForeArm": f"lowerarm_{s}", f"{side}Hand": f"hand_{s}", f"{side}UpLeg": f"thigh_{s}",
                      f"{side}Leg": f"calf_{s}", f"{side}Foot": f"foot_{s}", f"{side}ToeBase": f"ball_{s}"})
    odd, a, b = _retarget_same(tmp_path, bvh, [f"rig:{table[n]}" for n in bvh.names], fps=30.0, max_frames=None)
    assert detect_joint_map(odd) == "auto"
    assert b.meta["up_axis"] == "z" and b.meta["units"] == "inch" and a.meta["units"] == "cm"
    assert a.meta["tpose_skipped"] and b.meta["tpose_skipped"] and a.n_frames == b.n_frames == 19
    np.testing.assert_allclose(b.joints_rig(), a.joints_rig(), atol=1e-6)
    dq = quat_mul(quat_conj(a.rotations), b.rotations)
    assert np.degrees(2 * np.arccos(np.clip(np.abs(dq[..., 0]), 0, 1))).max() < 1e-3


@pytest.mark.mocap("cmu")
def test_odd_skeleton_same_motion_cmu(tmp_path, mocap_dir):
    """CMU 02_01 rewritten (Unreal-style names: thigh_l, calf_l, ...; Z up; inches; XYZ)
    retargets to the same 60 frames as the original (1e-6 m): the up axis, units, the
    T-pose frame 0 and its blend-in frames are found the same way."""
    bvh = read_bvh(mocap_dir / "cmu" / "everyday" / "02_01.bvh")
    table = {"hip": "pelvis", "abdomen": "spine_01", "chest": "spine_02", "neck": "neck_01", "head": "head"}
    for s in ("l", "r"):
        table.update({f"{s}Collar": f"clavicle_{s}", f"{s}Shldr": f"upperarm_{s}", f"{s}ForeArm": f"lowerarm_{s}",
                      f"{s}Hand": f"hand_{s}", f"{s}Thigh": f"thigh_{s}", f"{s}Shin": f"calf_{s}", f"{s}Foot": f"foot_{s}"})
    odd, a, b = _retarget_same(tmp_path, bvh, _rename(bvh.names, table))
    assert b.meta["joint_map"] == "auto" and b.meta["up_axis"] == "z" and b.meta["units"] == "inch"
    assert a.meta["skipped_frames"] == b.meta["skipped_frames"] == 4
    np.testing.assert_allclose(b.joints_rig(), a.joints_rig(), atol=1e-6)


def test_a_pose_first_frame_skipped(tmp_path, write_file, mixamo_text):
    """Frame 0 with both arms straight 40 deg below horizontal (an A-pose) is a
    calibration pose and is skipped; a first frame with the arms hanging (80 deg) is not."""
    def text(arm_deg):
        bvh = read_bvh(write_file("m.bvh", mixamo_text("", True, frames=6)))
        motion = bvh.motion.copy()
        col = {n: 3 + 3 * (j - 1) for j, n in enumerate(bvh.names) if j > 0}  # first (Z) rotation column
        motion[0, col["LeftArm"]], motion[0, col["RightArm"]] = -arm_deg, arm_deg   # arms along +-X, turned down
        motion[1:, col["LeftArm"]], motion[1:, col["RightArm"]] = -80.0, 80.0
        return replace(bvh, motion=motion)
    assert retarget(text(40.0), bones_for_height(1.7), fps=30.0).meta["skipped_frames"] == 1
    assert retarget(text(80.0), bones_for_height(1.7), fps=30.0).meta["skipped_frames"] == 0


def test_bvh_map_file(tmp_path, write_file, mixamo_text):
    """--bvh-map: a partial map (one joint named, the rest automatic) plus units; unknown
    keys, bad values and a missing file are one-line BvhErrors."""
    bvh = read_bvh(write_file("mixamo.bvh", mixamo_text("", True, frames=4)))
    mp = tmp_path / "map.json"
    mp.write_text(json.dumps({"thorax": "Spine1", "units": "mm"}))
    table = load_bvh_map(mp)
    src = bvh_to_h36m(bvh, 30.0, joint_map=table)
    assert src.info["joint_map"] == "custom+auto" and src.info["joints"]["thorax"] == "Spine1"
    assert src.info["units"] == "mm" and src.info["leg_length_m"] == pytest.approx(0.084, abs=1e-3)
    for text, msg in (('{"knee": "x"}', "unknown key 'knee'"), ('{"up": "x"}', "'up' must be one of y, z"),
                      ('[1]', "JSON object"), ('{', "not a JSON joint map")):
        mp.write_text(text)
        with pytest.raises(BvhError, match=msg):
            load_bvh_map(mp)
    with pytest.raises(BvhError, match="--bvh-map file not found"):
        load_bvh_map(tmp_path / "nope.json")
    with pytest.raises(BvhError, match=r"does not fit: missing thorax=Chest9"):
        bvh_to_h36m(bvh, 30.0, joint_map={"thorax": "Chest9"})


def test_mirrored_names_are_refused(tmp_path, write_file, mixamo_text):
    """Left and right swapped in the names (every Left* renamed Right* and back): the toes
    point backward relative to the hips, so the map is refused with one line."""
    text = mixamo_text("", True, frames=4).replace("Left", "TMP").replace("Right", "Left").replace("TMP", "Right")
    bvh = read_bvh(write_file("mirror.bvh", text))
    with pytest.raises(BvhError, match=r"both feet point backward .* left and right are swapped"):
        retarget(bvh, bones_for_height(1.7), fps=30.0)


# --------------------------------------------------------------------------------------
# Real sources
# --------------------------------------------------------------------------------------
def _max_step_deg(q):
    dq = quat_mul(quat_conj(q[:-1]), q[1:])
    return np.degrees(2 * np.arccos(np.clip(np.abs(dq[..., 0]), 0, 1)))


@pytest.mark.mocap("bandai")
@pytest.mark.parametrize("rel", ["walk/dataset-2_walk_normal_001.bvh", "run/dataset-2_run_active_005.bvh",
                                 "wave-right-hand/dataset-2_wave-right-hand_youthful_002.bvh"])
def test_bandai_retarget(rel, mocap_dir):
    """Bandai-Namco dataset-2 (joint_Root > Hips ..., 6 channels per joint whose position
    channels carry the offsets, Y up, cm, 30 fps): mapped automatically to the README's
    joints; cm, Y up; nothing skipped (no calibration pose); onto a 1.7 m body at 30 fps:
    * lowest ankle at ankle_height (0.08 m), nothing below the floor;
    * planted feet still: median ankle drift while in contact < 1 cm/frame (measured
      0.05-0.7 cm over all 420 clips);
    * no leg joint turns more than 60 deg between frames (measured max 7.8 deg median,
      22 deg at the 95th percentile over all 420; before the foot heading was taken from
      the foot's rotation, feet kicked up in a run flipped ~170 deg);
    * the head faces where the hips face (median cosine > 0.9, measured > 0.96)."""
    path = mocap_dir / "bandai" / "dataset-2" / rel
    bvh = read_bvh(path)
    assert detect_joint_map(bvh) == "auto"
    clip = retarget(bvh, bones_for_height(1.7), fps=30.0)
    m = clip.meta
    assert m["joints"] == {"pelvis": "Hips", "r_hip": "UpperLeg_R", "r_knee": "LowerLeg_R", "r_ankle": "Foot_R",
                           "l_hip": "UpperLeg_L", "l_knee": "LowerLeg_L", "l_ankle": "Foot_L", "spine": "Spine",
                           "thorax": "Chest", "neck": "Neck", "head": "Head", "l_shoulder": "UpperArm_L",
                           "l_elbow": "LowerArm_L", "l_wrist": "Hand_L", "r_shoulder": "UpperArm_R",
                           "r_elbow": "LowerArm_R", "r_wrist": "Hand_R"}
    assert m["units"] == "cm" and m["up_axis"] == "y" and m["skipped_frames"] == 0
    J = clip.joints_rig()
    ank = J[:, ANKLES]
    assert ank[..., 2].min() == pytest.approx(0.08, abs=1e-6) and J[..., 2].min() >= -1e-9
    step = np.linalg.norm(np.diff(ank[:, :, :2], axis=0), axis=-1)
    both = clip.foot_contact[1:] & clip.foot_contact[:-1]
    assert both.any()
    drift = max(float(np.median(step[both[:, k], k])) for k in range(2) if both[:, k].any())
    assert drift < 0.01
    assert _max_step_deg(clip.rotations)[:, LEGS].max() < 60.0
    src = bvh_to_h36m(bvh, 30.0)
    j = src.joints17
    right = j[:, H36M_JOINTS.index("r_hip")] - j[:, H36M_JOINTS.index("l_hip")]
    right[:, 2] = 0
    fwd = np.cross([0.0, 0.0, 1.0], right)
    fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
    assert np.median(np.sum(src.head_forward * fwd, axis=-1)) > 0.9


@pytest.mark.mocap("cmu")
def test_cmu_run_feet_do_not_flip(mocap_dir):
    """CMU 09_01 (run): before the foot heading came from the foot's own rotation, a foot
    kicked up behind flipped its ankle ~176 deg in one frame; now no leg joint turns more
    than 60 deg between frames at 30 fps (measured 23 deg)."""
    clip = retarget(mocap_dir / "cmu" / "everyday" / "09_01.bvh", bones_for_height(1.7), fps=30.0)
    assert _max_step_deg(clip.rotations)[:, LEGS].max() < 60.0
