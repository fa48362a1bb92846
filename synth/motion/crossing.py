"""Crossing: two people walk toward each other on close parallel lines, pass shoulder to
shoulder, turn around at the ends and come back; sometimes one waves while passing.

The passing moments are the occlusion stress: for cameras near the walking line one
body hides the other completely for a fraction of a second.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from geometry.skeleton import H36M_JOINTS, rig_to_h36m

from ..body import BodySpec
from .compose import BodyControls, compose, standing_pelvis_height, torso_joints
from .locomotion import plan_feet, yaw_forward, yaw_right
from .signals import body_to_world, bump, ease

H = {n: i for i, n in enumerate(H36M_JOINTS)}


def _back_and_forth(t, half_len: float, speed: float, phase: float, fps: float):
    """Position along the line (T,) and turn times (s): constant speed, smoothed ends."""
    period = 4 * half_len / speed
    u = ((t / period + phase) % 1.0)
    tri = np.where(u < 0.5, -1 + 4 * u, 3 - 4 * u) * half_len
    x = gaussian_filter1d(tri, 0.45 * fps, mode="nearest")
    turns = [(k + 0.5 - phase) * period for k in range(-1, int(t[-1] / period) + 3)]
    turns += [(k - phase) * period for k in range(-1, int(t[-1] / period) + 3)]
    return x, sorted(tt for tt in turns if -1.0 < tt < t[-1] + 1.0)


def generate(rng: np.random.Generator, bodies: list[BodySpec], n_frames: int, fps: float):
    """Two walkers crossing. Returns ([clip_0, clip_1], scene info)."""
    T = n_frames
    t = np.arange(T) / fps
    heading = rng.uniform(-np.pi, np.pi)
    d = yaw_forward(np.array(heading))
    lat = yaw_right(np.array(heading))
    half_len = rng.uniform(2.0, 3.0)
    lateral = rng.uniform(0.28, 0.42)  # each walker's offset from the centre line
    speeds = rng.uniform(0.9, 1.35, size=2)
    phase0 = rng.uniform(0.1, 0.15)  # start just after a turn-around, walking
    waver = int(rng.integers(0, 2)) if rng.random() < 0.6 else -1
    info = {"heading_rad": float(heading), "lateral_gap_m": float(2 * lateral),
            "speeds_m_s": [float(s) for s in speeds], "waver": waver}
    clips = []
    for i, body in enumerate(bodies):
        sc = body.height_m / 1.75
        # walker 0 starts at -half_len going forward, walker 1 at +half_len going back
        x, turns = _back_and_forth(t, half_len, speeds[i], phase0 + 0.5 * i, fps)
        side = 1.0 if i == 0 else -1.0
        root = x[:, None] * d + side * lateral * lat
        v = np.gradient(x) * fps
        yaw = np.full(T, heading if v[0] >= 0 else heading + np.pi)
        for tt in turns:  # turn 180 degrees around each end, toward the centre line
            if tt <= 0:
                continue
            new_dir = np.sign(v[min(int((tt + 0.6) * fps), T - 1)]) or 1.0
            yaw += (-side * new_dir * np.pi) * ease(t, tt - 0.9, 1.8)
        drop = 0.015 + 0.01 * np.cos(4 * np.pi * t * speeds[i] / (1.3 * sc))
        spine = np.zeros((T, 3))
        spine[:, 0] = 0.05
        feet_off = np.array([[0.1, 0.0], [-0.1, 0.0]]) * sc
        feet = plan_feet(root, yaw, feet_off, np.array([-0.1, 0.1]), body.ankle_height_m, fps,
                         swing_time=0.38, step_height=0.06, threshold=0.06 * sc, lead=0.6)
        # arms swing opposite to the feet: each wrist follows minus the same-side foot's lead
        rel = feet.ankle[..., :2] - root[:, None, :]
        fwd = np.einsum("tkc,tc->tk", rel, yaw_forward(yaw))
        swing = -0.55 * gaussian_filter1d(fwd, 1.5, axis=0)
        offs = np.zeros((T, 2, 3))
        offs[:, 0] = np.stack([np.full(T, 0.21), 0.04 + swing[:, 0], np.full(T, -0.6)], -1)
        offs[:, 1] = np.stack([np.full(T, -0.21), 0.04 + swing[:, 1], np.full(T, -0.6)], -1)
        offs *= sc
        if i == waver:  # wave with the right hand as they pass (closest approach)
            t_pass = t[np.argmin(np.abs(x))]
            w = bump(t, t_pass - 1.0, 2.0, peak=0.5)[:, None]
            wave = np.stack([0.30 + 0.08 * np.sin(2 * np.pi * 2.0 * t), np.full(T, 0.1), np.full(T, 0.15)], -1) * sc
            offs[:, 0] = offs[:, 0] * (1 - w) + wave * w
        z = standing_pelvis_height(body) - drop
        trunk = rig_to_h36m(torso_joints(body, root, yaw, z, spine, np.zeros((T, 2)), np.zeros((T, 2))))
        wrist = body_to_world(trunk[:, H["neck"]], yaw, offs)
        pole = np.stack([body_to_world(np.zeros((T, 3)), yaw, np.array([sd * 0.3, -1.0, -0.6])) for sd in (1, -1)], 1)
        look = trunk[:, H["head"]] + np.concatenate([yaw_forward(yaw), np.zeros((T, 1))], -1) * 4.0 - [0, 0, 1.0]
        controls = BodyControls(root_xy=root, yaw=yaw, pelvis_drop=drop, spine=spine, hip_sway=np.zeros(T),
                                shrug=np.zeros((T, 2)), wrist=wrist, elbow_pole=pole, look_at=look, feet=feet)
        clips.append(compose(body, controls, fps, name=f"crossing/{i}"))
    return clips, info
