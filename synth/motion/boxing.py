"""Boxing: a sparring pair circling, with jabs, crosses, hooks, uppercuts, slips, ducks.

Punches are aimed at the partner's head or chest at the moment of impact and stop at
its surface (capsule radius + a gap), so arms cross in front of the partner's body, which
is what creates inter-person occlusion, without the bodies passing through each other.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from geometry.skeleton import H36M_JOINTS, rig_to_h36m

from ..body import SEGMENT_NAMES, BodySpec, body_capsules, segment_distance
from .compose import BodyControls, compose, standing_pelvis_height, torso_joints
from .locomotion import plan_feet
from .signals import body_to_world, bump, facing_yaw, smooth_noise, unwrap_smooth

H = {n: i for i, n in enumerate(H36M_JOINTS)}

MIN_PELVIS_GAP_M = 1.05  # the step-ins of both boxers never bring the pelvises closer
ACTIONS = ("jab", "cross", "hook", "uppercut", "slip", "duck")
_ACTION_P = np.array([0.32, 0.24, 0.16, 0.10, 0.12, 0.06])
_DURATION = {"jab": (0.32, 0.42), "cross": (0.42, 0.55), "hook": (0.5, 0.62),
             "uppercut": (0.5, 0.62), "slip": (0.45, 0.6), "duck": (0.6, 0.8)}


def _schedule(rng, duration_s: float, rate: float):
    """Non-overlapping action events [(kind, start_s, dur_s, hand)] for one boxer."""
    events, t = [], float(rng.uniform(0.3, 1.0))
    while t < duration_s - 0.9:
        kind = str(rng.choice(ACTIONS, p=_ACTION_P))
        dur = float(rng.uniform(*_DURATION[kind]))
        hand = {"jab": "lead", "cross": "rear"}.get(kind, str(rng.choice(["lead", "rear"])))
        events.append((kind, t, dur, hand))
        t += dur + float(rng.exponential(1.0 / rate)) + 0.1
    return events


def generate(rng: np.random.Generator, bodies: list[BodySpec], n_frames: int, fps: float):
    """Two boxers. Returns ([clip_0, clip_1], scene info dict)."""
    T = n_frames
    t = np.arange(T) / fps
    spacing0 = rng.uniform(1.05, 1.35)
    spacing = np.maximum(spacing0 + smooth_noise(rng, T, fps, 1.2, 0.1)[:, 0], 1.05)
    # circling: the pair axis swings left and right (a sparring pair circles both ways)
    omega = rng.uniform(0.25, 0.6)  # rad/s of the swing's phase
    swing = rng.uniform(0.25, 0.5)  # rad amplitude
    phi = (rng.uniform(0, 2 * np.pi) + swing * np.sin(omega * t + rng.uniform(0, 2 * np.pi))
           + smooth_noise(rng, T, fps, 1.5, 0.08)[:, 0])
    centre = smooth_noise(rng, T, fps, 2.0, 0.25, dims=2)
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    stance = [int(rng.choice([1, -1], p=[0.75, 0.25])) for _ in range(2)]  # 1 orthodox (left lead)
    rate = rng.uniform(1.0, 2.2)
    events_all = [_schedule(rng, T / fps, rate) for _ in range(2)]
    # punches are thrown with a step-in: the pelvis shifts toward the partner and back
    lunge = np.zeros((2, T))
    for i in range(2):
        for kind, s0, dur, _ in events_all[i]:
            if kind not in ("slip", "duck"):
                lunge[i] += rng.uniform(0.12, 0.25) * bump(t, s0 - 0.05, dur + 0.15, peak=0.4)
    total = lunge.sum(0)
    room = np.maximum(spacing - MIN_PELVIS_GAP_M, 0.0)
    lunge *= np.where(total > room, room / np.maximum(total, 1e-9), 1.0)
    roots = [centre - (0.5 * spacing - lunge[0])[:, None] * u, centre + (0.5 * spacing - lunge[1])[:, None] * u]
    info = {"spacing_m": float(spacing0), "circling_amplitude_rad": float(swing), "circling_rate_rad_s": float(omega), "rate_per_s": float(rate),
            "stance": ["orthodox" if s > 0 else "southpaw" for s in stance], "events": []}

    # --- trunk controls first (both boxers), so punches can aim at the partner's head ---
    ctl = []
    for i, body in enumerate(bodies):
        other = roots[1 - i]
        face = unwrap_smooth(facing_yaw(roots[i], other), fps)
        yaw = face - stance[i] * rng.uniform(0.3, 0.45)  # lead shoulder toward the partner
        bounce = 0.012 * (1 + np.sin(2 * np.pi * rng.uniform(1.4, 2.2) * t + rng.uniform(0, 6)))
        drop = np.full(T, rng.uniform(0.04, 0.08)) + bounce
        spine = np.zeros((T, 3))
        spine[:, 0] = rng.uniform(0.08, 0.16)
        shrug = np.zeros((T, 2))
        events = events_all[i]
        info["events"].append([(k, round(s, 3), round(d, 3), h) for k, s, d, h in events])
        lead_side = -stance[i]  # orthodox: lead = left = -X side in the body frame
        for kind, s0, dur, hand in events:
            side = lead_side if hand == "lead" else -lead_side
            b = bump(t, s0, dur, peak=0.45)
            if kind == "slip":
                spine[:, 1] += side * rng.uniform(0.18, 0.3) * b
                spine[:, 2] += -side * 0.15 * b
                drop += 0.05 * b
            elif kind == "duck":
                spine[:, 0] += rng.uniform(0.2, 0.32) * b
                drop += rng.uniform(0.12, 0.2) * b
            else:
                twist = {"jab": 0.12, "cross": 0.38, "hook": 0.34, "uppercut": 0.2}[kind]
                spine[:, 2] += (side * twist) * b  # right hand (+X side) turns the trunk left (+Z)
                spine[:, 0] += 0.1 * b  # lean into the punch
                shrug[:, 0 if side > 0 else 1] += 0.22 * b
                if kind == "uppercut":
                    drop += 0.06 * b
        ctl.append(dict(yaw=yaw, drop=drop, spine=spine, shrug=shrug, events=events, lead_side=lead_side))

    trunks = []
    for i, body in enumerate(bodies):
        c = ctl[i]
        z = standing_pelvis_height(body) - c["drop"]
        trunks.append(rig_to_h36m(torso_joints(body, roots[i], c["yaw"], z, np.asarray(c["spine"]),
                                               c["shrug"], np.zeros((T, 2)))))

    controls_all, guards = [], []
    for i, body in enumerate(bodies):
        c, j, pj = ctl[i], trunks[i], trunks[1 - i]
        partner = bodies[1 - i]
        s = body.height_m / 1.75
        trunk_yaw = c["yaw"] + c["spine"][:, 2]
        neck = j[:, H["neck"]]
        # guard: fists in front of the chin, lead hand further out
        guard = np.zeros((T, 2, 3))
        elbow_pole = np.zeros((T, 2, 3))
        for k, side in ((0, 1.0), (1, -1.0)):
            lead = side == c["lead_side"]
            off = np.array([side * (0.09 if lead else 0.12), 0.30 if lead else 0.20, -0.03 if lead else 0.0]) * s
            guard[:, k] = body_to_world(neck, trunk_yaw, off)
            elbow_pole[:, k] = body_to_world(np.zeros((T, 3)), trunk_yaw, np.array([side * 0.5, -0.2, -1.0]))
        wrist = guard.copy()
        for kind, s0, dur, hand in c["events"]:
            if kind in ("slip", "duck"):
                continue
            side = c["lead_side"] if hand == "lead" else -c["lead_side"]
            k = 0 if side > 0 else 1
            b = bump(t, s0, dur, peak=0.45)
            f_imp = min(int(round((s0 + 0.45 * dur) * fps)), T - 1)
            head = pj[f_imp, H["neck"]] + 0.4 * (pj[f_imp, H["head"]] - pj[f_imp, H["neck"]])
            chest = 0.5 * (pj[f_imp, H["spine"]] + pj[f_imp, H["thorax"]])
            body_shot = kind in ("hook", "uppercut") and rng.random() < 0.35
            aim = chest if body_shot else head
            r_aim = (0.14 if body_shot else 0.11) * partner.height_m / 1.75 * partner.build
            shoulder = j[f_imp, H["r_shoulder" if k == 0 else "l_shoulder"]]
            u = aim - shoulder
            u /= np.linalg.norm(u)
            impact = aim - u * (r_aim + 0.05 * s + 0.03)
            w = guard[:, k] + b[:, None] * (impact - guard[:, k])
            arc = np.sin(np.pi * np.clip((t - s0) / dur, 0, 1)) * (b > 0)
            if kind == "hook":  # wide arc from the side, elbow raised to shoulder height
                wide = (arc * (1 - 0.8 * b))[:, None]
                w = w + wide * body_to_world(np.zeros((T, 3)), trunk_yaw, np.array([side * 0.25 * s, -0.05, 0.05]))
                elbow_pole[:, k] += b[:, None] * body_to_world(np.zeros((T, 3)), trunk_yaw, np.array([side * 1.5, 0.0, 1.6]))
                wrist[:, k] = np.where((b > 0)[:, None], w, wrist[:, k])
            elif kind == "uppercut":
                w += arc[:, None] * np.array([0.0, 0.0, -0.22 * s])
                wrist[:, k] = np.where((b > 0)[:, None], w, wrist[:, k])
            else:
                wrist[:, k] = np.where((b > 0)[:, None], w, wrist[:, k])
        wrist = gaussian_filter1d(wrist, 0.8, axis=0, mode="nearest")
        st = c["lead_side"]
        feet_off = np.array([[0.16, -0.20 if st < 0 else 0.17], [-0.16, 0.17 if st < 0 else -0.20]]) * s
        # orthodox (lead = left, st = -1): left foot forward, right foot back
        feet_yaw = np.array([-0.55, -0.15]) if st < 0 else np.array([0.15, 0.55])
        feet = plan_feet(roots[i], c["yaw"], feet_off, feet_yaw, body.ankle_height_m, fps,
                         swing_time=0.26, step_height=0.05, threshold=0.09 * s, lead=0.3)
        look = pj[:, H["neck"]] + 0.5 * (pj[:, H["head"]] - pj[:, H["neck"]])
        controls = BodyControls(root_xy=roots[i], yaw=c["yaw"], pelvis_drop=c["drop"], spine=c["spine"],
                                hip_sway=np.zeros(T), shrug=c["shrug"], wrist=wrist,
                                elbow_pole=elbow_pole, look_at=look, feet=feet)
        controls_all.append(controls)
        guards.append(guard)
    clips = _resolve_glove_contacts(bodies, controls_all, guards, fps)
    return clips, info


_ARM_SEGMENTS = {0: [SEGMENT_NAMES.index("r_hand"), SEGMENT_NAMES.index("r_forearm")],
                 1: [SEGMENT_NAMES.index("l_hand"), SEGMENT_NAMES.index("l_forearm")]}


def _resolve_glove_contacts(bodies, controls, guards, fps, margin=0.005, max_iter=10):
    """Compose both boxers, pulling a punch back toward the guard wherever its glove or
    forearm would pass into the partner (a blocked punch stops at the block)."""
    for _ in range(max_iter):
        clips = [compose(b, c, fps, name=f"boxing/{i}") for i, (b, c) in enumerate(zip(bodies, controls))]
        caps = [body_capsules(cl.joints3d(), cl.foot_forward(), b) for cl, b in zip(clips, bodies)]
        changed = False
        for i in range(2):
            a1, b1, r1 = caps[i]
            a2, b2, r2 = caps[1 - i]
            for k, segs in _ARM_SEGMENTS.items():
                d = segment_distance(a1[:, segs, None], b1[:, segs, None], a2[:, None], b2[:, None])
                gap = np.min(d - r1[segs][:, None] - r2[None, :], axis=(1, 2))
                hit = gap < margin
                if not hit.any():
                    continue
                changed = True
                w = gaussian_filter1d(hit.astype(float), 1.5, mode="constant") * 2.5
                retract = np.clip(w, 0, 1) * 0.4
                wr = controls[i].wrist
                wr[:, k] = guards[i][:, k] + (wr[:, k] - guards[i][:, k]) * (1 - retract[:, None])
        if not changed:
            break
    return clips
