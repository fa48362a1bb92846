"""Small smooth-signal helpers the scenes are written with (all seeded, all vectorised)."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from .locomotion import yaw_forward, yaw_right


def smooth_noise(rng: np.random.Generator, T: int, fps: float, sigma_s: float, amp: float, dims: int = 1) -> np.ndarray:
    """Band-limited noise (T, dims): white noise blurred by a Gaussian of ``sigma_s``
    seconds, scaled to an expected standard deviation of ``amp`` (the theoretical one of
    blurred unit white noise, 1 / sqrt(2 sqrt(pi) sigma), so short clips are not inflated)."""
    sigma = max(sigma_s * fps, 1e-3)
    pad = int(4 * sigma) + 1
    x = rng.normal(size=(T + 2 * pad, dims))
    x = gaussian_filter1d(x, sigma, axis=0, mode="wrap")[pad:pad + T]
    return x * np.sqrt(2.0 * np.sqrt(np.pi) * sigma) * amp


def bump(t, t0: float, dur: float, peak: float = 0.5) -> np.ndarray:
    """Smooth 0 -> 1 -> 0 profile over [t0, t0 + dur] (seconds), reaching 1 at fraction
    ``peak`` of the duration, C1-continuous (smoothstep rise and fall)."""
    s = (np.asarray(t, float) - t0) / dur
    up = np.clip(s / peak, 0, 1)
    down = np.clip((1 - s) / (1 - peak), 0, 1)
    e = np.minimum(up, down)
    return e * e * (3 - 2 * e) * ((s >= 0) & (s <= 1))


def ease(t, t0: float, dur: float) -> np.ndarray:
    """Smooth 0 -> 1 step over [t0, t0 + dur] seconds (smoothstep)."""
    s = np.clip((np.asarray(t, float) - t0) / dur, 0, 1)
    return s * s * (3 - 2 * s)


def body_to_world(origin, yaw, offset) -> np.ndarray:
    """Body-frame offsets (right, forward, up) metres at heading ``yaw`` (T,) -> world
    points about ``origin`` (T, 3). ``offset`` is (3,) (constant) or (T, ..., 3) (per
    frame); the result is (T, 3) or (T, ..., 3)."""
    off = np.asarray(offset, float)
    if off.ndim == 1:
        off = off[None]
    extra = (None,) * (off.ndim - 2)
    r = yaw_right(yaw)
    f = yaw_forward(yaw)
    r3 = np.concatenate([r, np.zeros_like(r[:, :1])], -1)[(slice(None),) + extra]
    f3 = np.concatenate([f, np.zeros_like(f[:, :1])], -1)[(slice(None),) + extra]
    z3 = np.array([0.0, 0.0, 1.0])
    o = np.asarray(origin, float)[(slice(None),) + extra]
    return o + off[..., 0:1] * r3 + off[..., 1:2] * f3 + off[..., 2:3] * z3


def facing_yaw(src_xy, dst_xy) -> np.ndarray:
    """Heading (T,) radians that faces from src (T, 2) toward dst (T, 2)."""
    d = np.asarray(dst_xy, float) - np.asarray(src_xy, float)
    return np.arctan2(-d[..., 0], d[..., 1])


def unwrap_smooth(yaw, fps: float, sigma_s: float = 0.1) -> np.ndarray:
    """Unwrap a heading signal and blur it (removes 2 pi jumps before smoothing)."""
    return gaussian_filter1d(np.unwrap(yaw), sigma_s * fps, mode="nearest")
