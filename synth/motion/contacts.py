"""Foot contact labels of a motion from its ankle trajectories.

:func:`detect_foot_contact` is the one rule used for a retargeted clip
(:func:`synth.motion.retarget.retarget`) and for a rig BVH read back
(:func:`synth.motion.bvh.read_rig_bvh`, as BVH does not store contact).
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter1d

from geometry.skeleton import RIG_INDEX

__all__ = [
    "detect_foot_contact", "rig_ankles",
    "CONTACT_HEIGHT_TOL_M", "CONTACT_SPEED_TOL_MPS", "CONTACT_HOLD_SPEED_TOL_MPS",
    "FLOOR_WINDOW_S", "FLOOR_GUARD_M",
]


#: foot contact: ankle within this height (m) of its floor height ...
CONTACT_HEIGHT_TOL_M = 0.03
#: ... and horizontal ankle speed below this (m/s)
CONTACT_SPEED_TOL_MPS = 0.25
#: ... a contact run may extend through frames up to this speed (m/s), see detect_foot_contact
CONTACT_HOLD_SPEED_TOL_MPS = 0.5
#: the floor height under a foot is the lowest ankle height within +- this many seconds
FLOOR_WINDOW_S = 0.5
#: ... but at most this much (m) above the lowest of both ankles
FLOOR_GUARD_M = 0.05


def detect_foot_contact(ankles, fps: float, floor_z: float | None = None,
                        height_tol: float = CONTACT_HEIGHT_TOL_M,
                        speed_tol: float = CONTACT_SPEED_TOL_MPS,
                        hold_speed_tol: float = CONTACT_HOLD_SPEED_TOL_MPS,
                        window_s: float = FLOOR_WINDOW_S,
                        floor_guard: float = FLOOR_GUARD_M) -> np.ndarray:
    """Foot contact labels from ankle trajectories (the one rule used by
    :func:`synth.motion.retarget.retarget` and :func:`synth.motion.bvh.read_rig_bvh`).

    A foot is in contact during a run of frames where its ankle is *low* (z within
    ``height_tol`` = 3 cm of its floor height) and *slow* (horizontal speed, central
    differences, below ``hold_speed_tol`` = 0.5 m/s), provided the run contains at least
    one frame where the ankle is nearly at rest (speed below ``speed_tol`` = 0.25 m/s).
    The hysteresis keeps the heel-strike and heel-off frames of a step, where the ankle
    rolls forward at 0.3-0.5 m/s while the foot is on the floor, without labelling a
    foot that merely slides slowly.

    The floor height is ``floor_z`` if given; else it is estimated locally per foot: the
    lowest height of that ankle within +-``window_s`` (0.5 s), but at most ``floor_guard``
    (5 cm) above the lowest height of either ankle in the same window (so a leg held up
    is not "on the floor"). Local, because captured floors are not always level in the
    file: CMU 02_01's stance ankles rise ~4 cm over its 3.5 m walk, 08_01's ~7 cm.

    Args:
        ankles: (T, 2, 3) [right, left] ankle positions, world metres, Z up, finite.
        fps: frame rate.

    Returns:
        (T, 2) bool.
    """
    a = np.asarray(ankles, float)
    T = a.shape[0]
    if T == 0:
        return np.zeros((0, 2), bool)
    z = a[..., 2]
    if floor_z is None:
        size = 2 * max(0, int(round(window_s * fps))) + 1  # frames t-h..t+h, edge values held
        both = minimum_filter1d(z.min(axis=1), size, mode="nearest")
        floor = np.minimum(minimum_filter1d(z, size, axis=0, mode="nearest"), both[:, None] + floor_guard)
    else:
        floor = np.full((T, 2), float(floor_z))
    if T > 1:
        speed = np.linalg.norm(np.gradient(a[..., :2], 1.0 / fps, axis=0), axis=-1)
    else:
        speed = np.zeros((T, 2))
    cand = (z <= floor + height_tol) & (speed < hold_speed_tol)
    rest = cand & (speed < speed_tol)
    out = np.zeros((T, 2), bool)
    for k in range(2):
        run = np.cumsum(np.r_[cand[0, k], cand[1:, k] & ~cand[:-1, k]])  # run id per frame
        keep = np.zeros(run.max() + 1, bool)
        keep[run[rest[:, k]]] = True
        out[:, k] = cand[:, k] & keep[run]
    return out


def rig_ankles(joints_rig):
    """(T, 2, 3) [right, left] ankle positions of rig joints (T, N_RIG, 3)."""
    return joints_rig[:, [RIG_INDEX["r_ankle"], RIG_INDEX["l_ankle"]]]
