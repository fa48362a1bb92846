"""Pose composer: per-frame controls of one subject -> an exact MotionClip.

Scenes describe *what* a body does (where the pelvis goes, how the spine bends, where
the hands and feet should be, where the head looks); this module turns that into joint
positions with the subject's exact bone lengths (torso by forward kinematics, limbs by
two-bone IK) and then into rig rotations, so FK of the stored rotations reproduces the
stored joints and rotation ground truth exists exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d, minimum_filter1d

from geometry.kinematics import forward_kinematics
from geometry.rotations import euler_to_quat, quat_identity
from geometry.skeleton import BONE_INDEX, H36M_JOINTS, N_RIG, RIG_INDEX, rig_to_h36m

from ..body import BodySpec
from .clip import MotionClip
from .ik import rig_rotations_from_joints, two_bone_ik
from .locomotion import FootPlan, yaw_forward, yaw_right

H = {n: i for i, n in enumerate(H36M_JOINTS)}

# Anatomical ranges the composer enforces (radians)
SPINE_LIMITS = np.radians([40.0, 30.0, 45.0])   # total forward/back flex, lateral bend, twist
NECK_LIMITS = np.radians([35.0, 70.0])          # pitch, yaw of the head relative to the thorax


@dataclass
class BodyControls:
    """Per-frame controls of one subject (T frames). Angles in radians, positions metres.

    root_xy: (T, 2) pelvis ground position. yaw: (T,) heading (0 faces +Y).
    pelvis_drop: (T,) how far the pelvis is below its standing height (crouch, duck).
    spine: (T, 3) total spine (forward flex, lateral bend to the right, twist to the left),
        spread over the three spine joints.
    hip_sway: (T,) lateral pelvis shift in the body frame, metres (dance hip circles).
    shrug: (T, 2) [right, left] shoulder protraction (forward) angle.
    wrist: (T, 2, 3) [right, left] wrist targets, world metres.
    elbow_pole: (T, 2, 3) direction the elbows point to, world.
    look_at: (T, 3) world point the head faces.
    feet: the footstep plan (ankles, foot directions, contact labels).
    """

    root_xy: np.ndarray
    yaw: np.ndarray
    pelvis_drop: np.ndarray
    spine: np.ndarray
    hip_sway: np.ndarray
    shrug: np.ndarray
    wrist: np.ndarray
    elbow_pole: np.ndarray
    look_at: np.ndarray
    feet: FootPlan


def standing_pelvis_height(body: BodySpec) -> float:
    """Pelvis height (m) of a relaxed stance: legs 1% short of straight."""
    b = body.bone_lengths
    return body.ankle_height_m + 0.99 * (b[BONE_INDEX["thigh"]] + b[BONE_INDEX["shin"]])


def torso_joints(body: BodySpec, root_xy, yaw, pelvis_z, spine, shrug, neck_pitch_yaw, hip_sway=None):
    """Forward kinematics of the trunk alone. Returns rig joints (T, R, 3) world metres
    (limbs still in rest pose) and the root's local quaternions (T, R, 4) used."""
    T = root_xy.shape[0]
    q = quat_identity((T, N_RIG))
    q[:, RIG_INDEX["pelvis"]] = euler_to_quat(np.stack([np.degrees(yaw), np.zeros(T), np.zeros(T)], -1), "ZXY")
    # spread the spine over the pelvis duplicate, spine and thorax: flex = -X rotation
    # (leans toward +Y, the facing direction), lateral bend = +Y rotation, twist = +Z
    part = np.array([0.3, 0.35, 0.35])
    for name, w in zip(("pelvis_spine", "spine", "thorax"), part):
        ang = np.degrees(np.stack([w * spine[:, 2], -w * spine[:, 0], w * spine[:, 1]], -1))
        q[:, RIG_INDEX[name]] = euler_to_quat(ang, "ZXY")
    # shoulder protraction: rotating each thorax duplicate about Z swings the shoulder forward
    q[:, RIG_INDEX["thorax_r"]] = euler_to_quat(np.stack([np.degrees(shrug[:, 0]), 0 * yaw, 0 * yaw], -1), "ZXY")
    q[:, RIG_INDEX["thorax_l"]] = euler_to_quat(np.stack([-np.degrees(shrug[:, 1]), 0 * yaw, 0 * yaw], -1), "ZXY")
    q[:, RIG_INDEX["neck"]] = euler_to_quat(
        np.degrees(np.stack([neck_pitch_yaw[:, 1], -neck_pitch_yaw[:, 0], 0 * yaw], -1)), "ZXY")
    root = np.concatenate([root_xy, pelvis_z[:, None]], axis=-1)
    if hip_sway is not None:
        root[:, :2] += hip_sway[:, None] * yaw_right(yaw)
    return forward_kinematics(q, body.bone_lengths, root)


def _neck_angles(thorax_pos, yaw, spine, look_at):
    """Head pitch/yaw (T, 2) relative to the trunk that faces ``look_at``, within limits."""
    d = look_at - thorax_pos
    body_yaw = yaw + spine[:, 2]
    want_yaw = np.arctan2(-d[:, 0], d[:, 1])
    rel_yaw = (want_yaw - body_yaw + np.pi) % (2 * np.pi) - np.pi
    horiz = np.linalg.norm(d[:, :2], axis=-1)
    pitch = np.arctan2(-d[:, 2], np.maximum(horiz, 1e-6)) - spine[:, 0]  # + = look down
    out = np.stack([np.clip(pitch, -NECK_LIMITS[0], NECK_LIMITS[0]), np.clip(rel_yaw, -NECK_LIMITS[1], NECK_LIMITS[1])], -1)
    return gaussian_filter1d(out, 1.0, axis=0, mode="nearest")


def compose(body: BodySpec, c: BodyControls, fps: float, name: str = "") -> MotionClip:
    """Build the exact motion of one subject from its controls."""
    T = c.root_xy.shape[0]
    b = body.bone_lengths
    thigh, shin = b[BONE_INDEX["thigh"]], b[BONE_INDEX["shin"]]
    upper, fore = b[BONE_INDEX["upper_arm"]], b[BONE_INDEX["forearm"]]
    spine = np.clip(c.spine, -SPINE_LIMITS, SPINE_LIMITS)
    z_pelvis = standing_pelvis_height(body) - c.pelvis_drop
    # lower the pelvis where a planted foot would be out of reach (never stretch the leg)
    for _ in range(2):
        rig = torso_joints(body, c.root_xy, c.yaw, z_pelvis, spine, c.shrug, np.zeros((T, 2)), c.hip_sway)
        hips = rig[:, [RIG_INDEX["r_hip"], RIG_INDEX["l_hip"]]]
        horiz = np.linalg.norm(hips[..., :2] - c.feet.ankle[..., :2], axis=-1)
        reach = 0.985 * (thigh + shin)
        vmax = np.sqrt(np.maximum(reach ** 2 - horiz ** 2, 0.05))
        limit = np.min(c.feet.ankle[..., 2] + vmax - (hips[..., 2] - z_pelvis[:, None]), axis=1)
        # a min-filter then blur keeps the pelvis path smooth where the limit bites
        z_new = minimum_filter1d(np.minimum(z_pelvis, limit), size=5, mode="nearest")
        z_new = np.minimum(gaussian_filter1d(z_new, 1.5, mode="nearest"), limit)
        z_pelvis = z_new
    head_yaw_pitch = _neck_angles(rig[:, RIG_INDEX["thorax"]], c.yaw, spine, c.look_at)
    rig = torso_joints(body, c.root_xy, c.yaw, z_pelvis, spine, c.shrug, head_yaw_pitch, c.hip_sway)
    j = rig_to_h36m(rig).copy()
    for side, k in (("r", 0), ("l", 1)):
        hip = j[:, H[f"{side}_hip"]]
        # knees point between the foot and the pelvis heading (the hip absorbs the twist)
        body_fwd = np.concatenate([yaw_forward(c.yaw), np.zeros((T, 1))], -1)
        pole = c.feet.forward[:, k] + body_fwd + np.array([0.0, 0.0, 0.05])
        knee, ankle = two_bone_ik(hip, c.feet.ankle[:, k], thigh, shin, pole)
        j[:, H[f"{side}_knee"]], j[:, H[f"{side}_ankle"]] = knee, ankle
        sh = j[:, H[f"{side}_shoulder"]]
        # keep elbows from folding past ~150 degrees: wrist at least 0.3 (l1 + l2) away
        w = c.wrist[:, k]
        d = w - sh
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        w = np.where(n < 0.3 * (upper + fore), sh + d / np.maximum(n, 1e-9) * 0.3 * (upper + fore), w)
        elbow, wrist = two_bone_ik(sh, w, upper, fore, c.elbow_pole[:, k])
        j[:, H[f"{side}_elbow"]], j[:, H[f"{side}_wrist"]] = elbow, wrist
    head_fwd = np.concatenate([yaw_forward(c.yaw + spine[:, 2] + head_yaw_pitch[:, 1]), np.zeros((T, 1))], -1)
    rotations, root = rig_rotations_from_joints(j, c.feet.forward, head_fwd)
    return MotionClip(rotations=rotations, root_pos=root, bone_lengths=b.copy(),
                      foot_contact=c.feet.contact.copy(), fps=fps, name=name)
