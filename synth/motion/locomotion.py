"""Footstep planning: planted feet that never slide, steps when the body moves away.

A reactive stepping controller, shared by every scene (walking, boxing footwork, dance
turns). Each foot has a *desired* placement relative to the moving pelvis. A planted foot
stays exactly where it landed; when its desired placement (predicted at landing time)
drifts beyond a threshold and the other foot is planted, it swings to that placement
(plus a velocity lead so walking feet land ahead of the body), along a smooth arc.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FootPlan:
    """Result for one subject, T frames, feet ordered [right, left].

    ankle: (T, 2, 3) ankle positions, world metres.
    forward: (T, 2, 3) unit horizontal forward direction of each foot.
    contact: (T, 2) bool, foot planted (no motion at all while True).
    """

    ankle: np.ndarray
    forward: np.ndarray
    contact: np.ndarray


def yaw_forward(yaw):
    """Body forward direction (..., 2) for yaw (...) radians; yaw 0 faces +Y."""
    yaw = np.asarray(yaw, float)
    return np.stack([-np.sin(yaw), np.cos(yaw)], axis=-1)


def yaw_right(yaw):
    """Body right direction (..., 2) for yaw (...) radians; yaw 0 -> +X."""
    yaw = np.asarray(yaw, float)
    return np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def plan_feet(root_xy, yaw, foot_offsets, foot_yaw_offsets, ankle_height: float, fps: float,
              swing_time: float = 0.32, step_height: float = 0.07, threshold: float = 0.07,
              yaw_threshold: float = 0.3, min_double_support: float = 0.08, lead: float = 0.5) -> FootPlan:
    """Plan both feet of one subject.

    Args:
        root_xy: (T, 2) pelvis ground-plane trajectory, metres.
        yaw: (T,) body heading, radians (0 faces +Y).
        foot_offsets: (2, 2) desired [right, left] foot placement in the body frame,
            (right, forward) metres, e.g. [[0.12, 0], [-0.12, 0]] for a parallel stance.
        foot_yaw_offsets: (2,) foot heading relative to the body, radians (toe-out/stance).
        ankle_height: ankle above the floor when planted, metres.
        fps: frame rate. swing_time: seconds a step takes. step_height: swing apex, metres.
        threshold / yaw_threshold: drift (m / rad) that triggers a step.
        min_double_support: seconds both feet stay down between steps.
        lead: fraction of the swing's body displacement added ahead of the landing spot.
    """
    root_xy = np.asarray(root_xy, float)
    yaw = np.asarray(yaw, float)
    T = root_xy.shape[0]
    n_sw = max(3, int(round(swing_time * fps)))
    n_ds = max(1, int(round(min_double_support * fps)))
    offs = np.asarray(foot_offsets, float)
    yoffs = np.asarray(foot_yaw_offsets, float)

    def desired(t):
        t = min(max(t, 0), T - 1)
        p = root_xy[t] + offs[:, 0:1] * yaw_right(yaw[t]) + offs[:, 1:2] * yaw_forward(yaw[t])
        return p, yaw[t] + yoffs

    p0, y0 = desired(0)
    pos = np.zeros((T, 2, 2))
    fyaw = np.zeros((T, 2))
    contact = np.ones((T, 2), bool)
    lift = np.zeros((T, 2))
    planted_p, planted_y = p0.copy(), y0.copy()
    swing = [None, None]  # (start frame, start pos, start yaw, target pos, target yaw)
    last_land = [-n_ds, -n_ds]
    for t in range(T):
        # start a step for the foot that drifted most, if the other foot is down
        if swing[0] is None and swing[1] is None:
            p_land, y_land = desired(t + n_sw)
            vel = (root_xy[min(t + n_sw, T - 1)] - root_xy[t]) if t + 1 < T else np.zeros(2)
            err = np.linalg.norm(p_land - planted_p, axis=1) + 0.25 * np.abs(_wrap(y_land - planted_y))
            yerr = np.abs(_wrap(y_land - planted_y))
            ready = [(t - last_land[k]) >= n_ds for k in range(2)]
            cand = [k for k in np.argsort(-err) if ready[k] and (err[k] > threshold or yerr[k] > yaw_threshold)]
            if cand and t + n_sw < T:
                k = int(cand[0])
                swing[k] = (t, planted_p[k].copy(), planted_y[k], p_land[k] + lead * vel, y_land[k])
        for k in range(2):
            if swing[k] is None:
                pos[t, k], fyaw[t, k] = planted_p[k], planted_y[k]
                continue
            t0, ps, ys, pt, yt = swing[k]
            s = (t - t0) / n_sw
            e = s * s * (3 - 2 * s)  # smoothstep: zero velocity at lift-off and landing
            pos[t, k] = ps + e * (pt - ps)
            fyaw[t, k] = ys + e * _wrap(yt - ys)
            lift[t, k] = step_height * np.sin(np.pi * s)
            contact[t, k] = s <= 0.0
            if s >= 1.0:
                planted_p[k], planted_y[k] = pt, ys + _wrap(yt - ys)
                swing[k] = None
                last_land[k] = t
                contact[t, k] = True
    ankle = np.concatenate([pos, (ankle_height + lift)[..., None]], axis=-1)
    fwd = np.concatenate([yaw_forward(fyaw), np.zeros((T, 2, 1))], axis=-1)
    return FootPlan(ankle=ankle, forward=fwd, contact=contact)
