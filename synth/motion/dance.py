"""Dance: a Macarena-like routine for two, with quarter turns and a pass behind.

Each 16-beat cycle: arms out one by one (palms down, then up), hands to the opposite
shoulders, behind the head, to the opposite hips, to the own hips, three beats of hip
circles, and a quarter turn on the last beat. In one cycle one dancer walks behind the
other to the far side (relative to where they face), which hides one body behind the
other for several views.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from geometry.skeleton import H36M_JOINTS, rig_to_h36m

from ..body import BodySpec
from .compose import BodyControls, compose, standing_pelvis_height, torso_joints
from .locomotion import plan_feet, yaw_forward, yaw_right
from .signals import body_to_world, ease, smooth_noise

H = {n: i for i, n in enumerate(H36M_JOINTS)}

# Hand keyposes, body frame (right, forward, up) relative to the neck, per unit height
# 1.75 m, for [right hand, left hand]; "x" marks the arm still held from the last move.
_KEYS = {
    "down":        ([0.20, 0.05, -0.62], [-0.20, 0.05, -0.62]),
    "out_down":    ([0.17, 0.58, -0.17], [-0.17, 0.58, -0.17]),
    "out_up":      ([0.15, 0.57, -0.12], [-0.15, 0.57, -0.12]),
    "shoulder":    ([-0.14, 0.14, -0.12], [0.14, 0.17, -0.12]),
    "head":        ([0.08, -0.10, 0.12], [-0.08, -0.10, 0.14]),
    "hip_front":   ([-0.10, 0.20, -0.50], [0.10, 0.20, -0.50]),
    "hip_own":     ([0.20, -0.10, -0.48], [-0.20, -0.10, -0.48]),
}
# beat -> (pose name, hand index that moves on that beat)
_ROUTINE = [("out_down", 0), ("out_down", 1), ("out_up", 0), ("out_up", 1),
            ("shoulder", 0), ("shoulder", 1), ("head", 0), ("head", 1),
            ("hip_front", 0), ("hip_front", 1), ("hip_own", 0), ("hip_own", 1)]


def _hand_track(T, fps, beat_s, t0, lag_s):
    """Hand targets (T, 2, 3) in body-frame offsets from the neck (unit height)."""
    t = np.arange(T) / fps - t0 - lag_s
    offs = np.zeros((T, 2, 3))
    cur = np.array([_KEYS["down"][0], _KEYS["down"][1]], float)
    cycle = 16 * beat_s
    offs[:] = cur
    n_cycles = int(np.ceil(T / fps / cycle)) + 1
    for c in range(n_cycles):
        for b, (pose, hand) in enumerate(_ROUTINE):
            start = c * cycle + b * beat_s
            e = ease(t, start, 0.6 * beat_s)[:, None]
            tgt = np.array(_KEYS[pose][hand])
            offs[:, hand] = offs[:, hand] * (1 - e) + tgt * e
        # beats 13-16: hands stay on the hips; the next cycle starts from there
    return offs


def generate(rng: np.random.Generator, bodies: list[BodySpec], n_frames: int, fps: float):
    """Two Macarena dancers side by side. Returns ([clip_0, clip_1], scene info)."""
    T = n_frames
    t = np.arange(T) / fps
    bpm = rng.uniform(96, 112)
    beat = 60.0 / bpm
    cycle = 16 * beat
    gap = rng.uniform(1.0, 1.35)
    yaw0 = rng.uniform(-np.pi, np.pi)
    turn_dir = float(rng.choice([-1, 1]))
    # heading: a quarter turn during beat 16 of every cycle
    n_cycles = int(np.ceil(T / fps / cycle)) + 1
    yaw = np.full(T, yaw0)
    for c in range(n_cycles):
        yaw += turn_dir * (np.pi / 2) * ease(t, c * cycle + 15 * beat, 0.8 * beat)
    # positions: a stage line perpendicular to the initial heading; dancer 1 passes behind
    # dancer 0 during cycle `pass_cycle` (behind = opposite the current facing direction)
    centre = np.zeros(2)
    r0 = yaw_right(np.array(yaw0))
    pos0 = np.broadcast_to(centre - 0.5 * gap * r0, (T, 2)).copy()
    pos1 = np.broadcast_to(centre + 0.5 * gap * r0, (T, 2)).copy()
    pass_cycle = 0 if T / fps < 2.2 * cycle else int(rng.integers(0, max(1, int(T / fps / cycle) - 1)))
    p_start = pass_cycle * cycle + 1.0 * beat
    p_dur = min(9 * beat, max(T / fps - p_start - 0.5, 2.0))
    s = ease(t, p_start, p_dur)
    ang = np.pi * s  # half circle around dancer 0, passing behind it
    back = -yaw_forward(yaw)  # behind dancer 0 in its current facing
    side = pos1[0] - pos0[0]
    side /= np.linalg.norm(side)
    radius = gap
    arc = pos0 + radius * (np.cos(ang)[:, None] * side + np.sin(ang)[:, None] * back)
    pos1 = np.where((s > 0)[:, None], arc, pos1)
    # smooth the heading change of the back vector during the arc (turn happens at beat 16)
    pos1 = gaussian_filter1d(pos1, 0.15 * fps, axis=0, mode="nearest")
    roots = [pos0, pos1]
    info = {"bpm": float(bpm), "gap_m": float(gap), "turn": "left" if turn_dir > 0 else "right",
            "pass_behind": {"mover": 1, "start_s": float(p_start), "duration_s": float(p_dur)}}

    clips = []
    for i, body in enumerate(bodies):
        sc = body.height_m / 1.75
        lag = rng.uniform(0.0, 0.12)
        amp = rng.uniform(0.85, 1.1)
        beat_t = (t - lag) / beat
        in_circle = ((beat_t % 16) >= 12) & ((beat_t % 16) < 15)
        phase = 2 * np.pi * beat_t
        sway = 0.05 * amp * sc * np.sin(phase) * gaussian_filter1d(in_circle.astype(float), 0.1 * fps)
        spine = np.zeros((T, 3))
        spine[:, 1] = -0.08 * amp * np.sin(phase) * gaussian_filter1d(in_circle.astype(float), 0.1 * fps)
        spine[:, 0] = 0.03 + smooth_noise(rng, T, fps, 0.8, 0.02)[:, 0]
        drop = 0.02 + 0.015 * (1 + np.sin(phase + np.pi / 2)) * amp
        walking = (s > 0) & (s < 1) if i == 1 else np.zeros(T, bool)
        offs = _hand_track(T, fps, beat, 0.0, lag) * sc
        offs[:, :, 1] *= amp
        # while walking behind the partner the arms swing low instead of dancing
        wmix = gaussian_filter1d(walking.astype(float), 0.2 * fps)[:, None, None]
        walk_off = np.array([[0.2, 0.0, -0.62], [-0.2, 0.0, -0.62]]) * sc
        offs = offs * (1 - wmix) + walk_off * wmix
        z = standing_pelvis_height(body) - drop
        trunk = rig_to_h36m(torso_joints(body, roots[i], yaw, z, spine, np.zeros((T, 2)), np.zeros((T, 2)), sway))
        wrist = body_to_world(trunk[:, H["neck"]], yaw + spine[:, 2], offs)
        pole = np.stack([body_to_world(np.zeros((T, 3)), yaw, np.array([sd * 0.8, -0.4, -1.0])) for sd in (1, -1)], 1)
        feet_off = np.array([[0.12, 0.0], [-0.12, 0.0]]) * sc
        feet = plan_feet(roots[i], yaw, feet_off, np.array([-0.15, 0.15]), body.ankle_height_m, fps,
                         swing_time=0.36, step_height=0.07, threshold=0.08 * sc, yaw_threshold=0.35)
        look = trunk[:, H["head"]] + np.concatenate([yaw_forward(yaw), np.zeros((T, 1))], -1) * 3.0
        controls = BodyControls(root_xy=roots[i], yaw=yaw, pelvis_drop=drop, spine=spine, hip_sway=sway,
                                shrug=np.zeros((T, 2)), wrist=wrist, elbow_pole=pole, look_at=look, feet=feet)
        clips.append(compose(body, controls, fps, name=f"dance/{i}"))
    return clips, info
