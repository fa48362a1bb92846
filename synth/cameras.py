"""Moving multi-camera rigs around a pair of subjects.

A rig holds C cameras over T frames. Every camera follows one trajectory *kind*:

* ``orbit``    -- circles the pair (azimuth advances 6-15 deg/s); radius and height drift
                  slowly (sinusoids with 6-15 s periods).
* ``dolly``    -- a straight track tangent to the circle around the pair: slides 0.25-0.5 m/s
                  (at most 3 m over the shot, eased), plus a push in/out of 0.3-0.8 m.
* ``handheld`` -- an operator at eye level following the pair with a lag; band-limited
                  shake (three sinusoids per axis, log-spaced in 0.3-2 Hz, amplitude ~ f^-1.5):
                  ~1-2.5 cm RMS position and ~0.4-0.8 deg RMS rotation per axis (incl. roll).
* ``ptz``      -- fixed position; pan/tilt follow the pair with a slow reframing wobble;
                  the focal length zooms out/in by 25-45 % relative to the fitted framing.
* ``cable``    -- SkyCam-like: 4-6 m high, gliding along a smooth arc over the scene,
                  looking down steeply (>= ~40 deg below horizontal) at the pair.

All cameras aim (``look_at``, zero roll except handheld shake) at the *aim point*: the
midpoint of the subjects' pelvises smoothed over ~0.25 s, at a fixed height of 1 m. The
focal length is fitted per frame so that every joint of every subject (padded by 0.1 m
for the body's volume) lies within ``fill`` (0.78-0.88) of the half-image around the
principal point; the fit is smoothed with a running minimum followed by a Gaussian so it
is smooth in time and never tighter than the per-frame fit. Focal lengths are clipped to
[300, 3000] px scaled by width / 640.

Conventions are those of ``geometry.camera`` (OpenCV: x right, y down, z forward,
``X_cam = R @ X_world + t``; world metres, Z up, floor z = 0). Plain numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d, minimum_filter1d
from scipy.spatial.transform import Rotation

from geometry.camera import camera_centre, intrinsics, look_at, project_points, world_to_cam
from geometry.skeleton import N_JOINTS, PELVIS

from .limits import MAX_CAMS, MIN_CAMS

TRAJECTORY_KINDS = ("orbit", "dolly", "handheld", "ptz", "cable")
AIM_HEIGHT_M = 1.0          # height of the aim point
MIN_CENTRE_DIST_M = 2.6     # camera <-> pair centre (spec: > 2.5 m)
MIN_JOINT_DIST_M = 1.0      # camera <-> any joint
MIN_CAM_HEIGHT_M = 0.3
BODY_PAD_M = 0.10           # angular padding of each joint for the body's volume
FOCAL_RANGE_640 = (300.0, 3000.0)
EYE_LEVEL_M = 1.5           # camera height the difficulty knob pulls toward (> 0)
HIGH_LEVEL_M = 3.3          # ... and pushes toward (< 0)


@dataclass
class CameraRig:
    """C moving cameras over T frames.

    Attributes:
        K: (C, T, 3, 3) intrinsics per frame, pixels (focal changes with zoom/framing).
        R: (C, T, 3, 3) R_cam_world.
        t: (C, T, 3) t_cam_world, metres.
        dist: (C, 5) OpenCV distortion (k1, k2, p1, p2, k3), constant per camera.
        image_size: (width, height) pixels.
        kinds: trajectory kind of each camera (entries of ``TRAJECTORY_KINDS``).
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    kinds: list[str]

    def __post_init__(self):
        self.K, self.R, self.t, self.dist = (np.asarray(a, dtype=float)
                                             for a in (self.K, self.R, self.t, self.dist))
        if self.R.ndim != 4 or self.R.shape[-2:] != (3, 3):
            raise ValueError(f"CameraRig: R must be (C, T, 3, 3), got {self.R.shape}")
        C, T = self.R.shape[:2]
        expected = (("K", self.K, (C, T, 3, 3)), ("t", self.t, (C, T, 3)), ("dist", self.dist, (C, 5)))
        for name, a, shp in expected:
            if a.shape != shp:
                raise ValueError(f"CameraRig: {name} must be {shp} (from R {self.R.shape}), got {a.shape}")
        self.image_size = _check_image_size(self.image_size)
        self.kinds = list(self.kinds)
        if len(self.kinds) != C:
            raise ValueError(f"CameraRig: {len(self.kinds)} kinds for {C} cameras")

    @property
    def n_cams(self) -> int:
        return self.R.shape[0]

    @property
    def n_frames(self) -> int:
        return self.R.shape[1]

    def project(self, points_world):
        """Project world points into every camera at every frame.

        Args:
            points_world: (..., T, N, 3) world metres; axis -3 is time and must be T (the
                rig's frame count) or 1 (static points); any leading batch dims ``...``
                (e.g. subjects S) are kept. ``(T, N, 3)`` and ``(S, T, N, 3)`` are typical.

        Returns:
            uv: (C, ..., T, N, 2) pixels (with the rig's distortion); NaN behind a camera.
            depth: (C, ..., T, N) metres along each camera's optical axis (z_cam).
        """
        P = np.asarray(points_world, dtype=float)
        C, T = self.n_cams, self.n_frames
        if P.ndim < 3 or P.shape[-1] != 3 or P.shape[-3] not in (T, 1):
            raise ValueError(f"CameraRig.project: points must be (..., T={T} or 1, N, 3), got {P.shape}")
        nb = P.ndim - 3                                  # leading batch dims of the points
        ex = (C,) + (1,) * nb + (T,)
        K = self.K.reshape(ex + (3, 3))
        R = self.R.reshape(ex + (3, 3))
        t = self.t.reshape(ex + (3,))
        d = self.dist.reshape((C,) + (1,) * (nb + 1) + (5,))
        return project_points(P[None], K, R, t, d)

    def centres(self) -> np.ndarray:
        """(C, T, 3) camera centres in world metres."""
        return camera_centre(self.R, self.t)


# --------------------------------------------------------------------------------------
# small time-series helpers (axis 0 is time)

def _gaussian_smooth(x, sigma):
    """Gaussian filter along axis 0 (sigma in frames, truncated at 3 sigma), edge-replicating."""
    x = np.asarray(x, dtype=float)
    if sigma <= 0 or x.shape[0] < 2:
        return x.copy()
    return gaussian_filter1d(x, sigma, axis=0, mode="nearest", truncate=3.0)


def _running_extreme(x, radius, fn):
    """Running min/max (fn = np.min / np.max) over a window of +-radius frames, (T,)."""
    if radius <= 0 or x.shape[0] < 2:
        return x.copy()
    filt = minimum_filter1d if fn is np.min else maximum_filter1d
    return filt(x, 2 * radius + 1, mode="nearest")


def _smooth_bound(x, sigma, upper):
    """Smooth (T,) signal that stays <= x (upper=True) or >= x (upper=False) everywhere:
    running min/max over +-3 sigma, then a Gaussian truncated at 3 sigma."""
    if sigma <= 0:
        return x.copy()
    r = int(np.ceil(3 * sigma))
    return _gaussian_smooth(_running_extreme(x, r, np.min if upper else np.max), sigma)


def _ease(u):
    """Smooth 0 -> 1 ramp on u in [0, 1] (zero velocity at both ends)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


def _band_limited(rng, time_s, rms, n_dims, fps, band=(0.3, 2.0)):
    """(T, n_dims) sum of three sinusoids per dim, one per log-spaced sub-band of ``band``
    (Hz, capped at 0.4 fps), amplitude ~ frequency^-1.5, random phases, normalised to ``rms``."""
    hi = min(band[1], 0.4 * fps)
    lo = min(band[0], 0.5 * hi)
    edges = np.geomspace(lo, hi, 4)
    f = rng.uniform(edges[:-1, None], edges[1:, None], size=(3, n_dims))
    a = rng.uniform(0.7, 1.0, size=(3, n_dims)) * (f[:1] / f) ** 1.5
    ph = rng.uniform(0, 2 * np.pi, size=(3, n_dims))
    s = (a[None] * np.sin(2 * np.pi * f[None] * time_s[:, None, None] + ph[None])).sum(1)
    return s * (rms / np.sqrt(0.5 * (a ** 2).sum(0)))


def _rotvec_to_matrix(w):
    """Rotation vectors (..., 3) radians -> matrices (..., 3, 3)."""
    w = np.asarray(w, dtype=float)
    return Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(w.shape[:-1] + (3, 3))


def _check_image_size(image_size):
    try:
        w, h = image_size
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height), got {image_size!r}") from None
    ints = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (w, h))
    if not ints or w <= 0 or h <= 0:
        raise ValueError(f"image_size must be two positive ints (width, height), got {image_size!r}")
    return int(w), int(h)


# --------------------------------------------------------------------------------------
# trajectories: each returns camera centres (T, 3) in world metres

def _horiz(az):
    return np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], -1)


def _circling(rng, ts, anchor, az0, radius, height, turn_deg, wobble_r, wobble_h, period, r_clip, h_clip):
    """Centres circling ``anchor`` at a steady angular speed (``turn_deg`` per second, either
    way round), radius and height wobbling sinusoidally; the draws are ranges (lo, hi),
    ``r_clip`` / ``h_clip`` bound the result (r_clip None: radius unbounded)."""
    r0, h0 = rng.uniform(*radius), rng.uniform(*height)
    w = np.deg2rad(rng.uniform(*turn_deg)) * rng.choice([-1.0, 1.0])
    ar, ah = rng.uniform(*wobble_r), rng.uniform(*wobble_h)
    pr, ph = rng.uniform(*period, size=2)
    fr, fh = rng.uniform(0, 2 * np.pi, size=2)
    r = r0 + ar * np.sin(2 * np.pi * ts / pr + fr)
    if r_clip is not None:
        r = np.clip(r, *r_clip)
    h = np.clip(h0 + ah * np.sin(2 * np.pi * ts / ph + fh), *h_clip)
    c = anchor + r[:, None] * _horiz(az0 + w * ts)
    c[:, 2] = h
    return c


def _traj_orbit(rng, ts, anchor, az0):
    return _circling(rng, ts, anchor, az0, radius=(3.8, 6.5), height=(1.2, 3.2), turn_deg=(6, 15),
                     wobble_r=(0.1, 0.4), wobble_h=(0.05, 0.25), period=(6, 15), r_clip=(3.5, 7.0), h_clip=(1.0, 3.5))


def _traj_dolly(rng, ts, anchor_mean, az0):
    r0, h0 = rng.uniform(4.3, 6.0), rng.uniform(1.0, 2.2)
    speed, push = rng.uniform(0.25, 0.5), rng.uniform(0.3, 0.8) * rng.choice([-1.0, 1.0])
    sign = rng.choice([-1.0, 1.0])
    dur = ts[-1] if ts[-1] > 0 else 1.0
    u = ts / dur
    L = min(speed * ts[-1], 3.0)
    radial, tangent = _horiz(np.array(az0)), _horiz(np.array(az0 + np.pi / 2))
    slide = sign * L * (_ease(u) - 0.5)
    rad = r0 - push * np.sin(np.pi * u)              # push in (push > 0) then back out
    c = anchor_mean + rad[:, None] * radial + slide[:, None] * tangent
    c[:, 2] = h0
    return c


def _traj_handheld(rng, ts, anchor, az0, fps):
    r0, h0 = rng.uniform(3.5, 5.5), rng.uniform(1.3, 1.8)
    c = anchor + r0 * _horiz(np.full(ts.shape, az0))
    c[:, 2] = h0
    return c + _band_limited(rng, ts, rng.uniform(0.01, 0.025), 3, fps)


def _traj_ptz(rng, ts, anchor_mean, az0):
    r0, h0 = rng.uniform(4.5, 7.0), rng.uniform(1.5, 3.0)
    c = anchor_mean + r0 * _horiz(np.array(az0))
    c[2] = h0
    return np.repeat(c[None], ts.shape[0], 0)


def _traj_cable(rng, ts, anchor, az0):
    return _circling(rng, ts, anchor, az0, radius=(2.0, 3.0), height=(4.4, 5.6), turn_deg=(8, 15),
                     wobble_r=(0.3, 0.6), wobble_h=(0.1, 0.4), period=(5, 12), r_clip=None, h_clip=(4.0, 6.0))


def _pull_azimuths(az, pelvis, pull):
    """Move slot azimuths (C,) toward the nearer end of the pair axis (pull > 0) or
    toward its nearer perpendicular (< 0), by 0.85 |pull| of their angular distance.
    pelvis: (S >= 2, T, 3). The axis is the mean direction of the line through the two
    pelvises taken modulo pi (doubled-angle mean), so a pair that swaps sides keeps it."""
    d = pelvis[1, :, :2] - pelvis[0, :, :2]
    theta = np.arctan2(d[:, 1], d[:, 0])
    axis = 0.5 * np.arctan2(np.sin(2 * theta).mean(), np.cos(2 * theta).mean())
    anchor = axis if pull > 0 else axis + np.pi / 2  # the two anchors are pi apart
    delta = (az - anchor + np.pi / 2) % np.pi - np.pi / 2   # to the nearer one, in [-pi/2, pi/2)
    return az - 0.85 * abs(pull) * delta


def _clearance_deficit(c, pair_centre, joints):
    """(T,) metres missing to the clearance from the pair centre and from every joint."""
    d_pc = np.linalg.norm(c - pair_centre, axis=-1)
    d_j = np.linalg.norm(joints - c[:, None], axis=-1).min(-1)          # joints (T, M, 3)
    return np.maximum(MIN_CENTRE_DIST_M - d_pc, MIN_JOINT_DIST_M - d_j).clip(0.0)


def _enforce_clearance(c, pair_centre, joints, az0, fixed, sigma):
    """Push camera centres (T, 3) horizontally away from the pair until clear: by a
    constant offset for fixed-position kinds, by a smooth per-frame push otherwise."""
    away = _horiz(np.array(az0))
    for _ in range(50):
        deficit = _clearance_deficit(c, pair_centre, joints)
        if not np.any(deficit > 0):
            return c
        if fixed:
            c = c + (deficit.max() + 0.05) * away
        else:
            dirn = c - pair_centre
            dirn[:, 2] = 0.0
            n = np.linalg.norm(dirn, axis=-1, keepdims=True)
            dirn = np.where(n > 1e-6, dirn / np.maximum(n, 1e-12), away)
            c = c + (_smooth_bound(deficit + 0.05, sigma, upper=False))[:, None] * dirn
    raise RuntimeError("make_rig: could not place a camera clear of the subjects")


def _fit_focal(image_wh, R, t, joints, fill, sigma, f_lo, f_hi):
    """(T,) focal px so all padded joints (T, M, 3) lie within ``fill`` of the half-image."""
    W, H = image_wh
    Xc = world_to_cam(joints, R, t)
    z = np.maximum(Xc[..., 2], 0.05)
    ex = ((np.abs(Xc[..., 0]) + BODY_PAD_M) / z).max(-1)
    ey = ((np.abs(Xc[..., 1]) + BODY_PAD_M) / z).max(-1)
    f_req = np.minimum(fill * W / 2 / ex, fill * H / 2 / ey)
    f = np.exp(_smooth_bound(np.log(f_req), sigma, upper=True))
    return np.clip(f, f_lo, f_hi)


# --------------------------------------------------------------------------------------

def make_rig(n_cams: int, subjects_joints3d: np.ndarray, fps: float, image_size=(640, 480),
             rng: np.random.Generator | None = None, kinds=None, distortion: bool = False,
             along_pair_axis: bool = False, difficulty: float = 0.0, axis_pull: float = 0.0) -> CameraRig:
    """Build a moving C-camera rig framing the subjects.

    Args:
        n_cams: number of cameras C, 1..16.
        subjects_joints3d: (S, T, 17, 3) world metres, H36M joints (joint 0 = pelvis).
        fps: frames per second (> 0); trajectory speeds are in real time.
        image_size: (width, height) px.
        rng: ``np.random.Generator`` (required); the rig is a deterministic function of it.
        kinds: optional list of C entries of ``TRAJECTORY_KINDS``. Default: the kinds are
            cycled from a random start (all five appear when C >= 5) and shuffled over
            the azimuth slots.
        along_pair_axis: put the first azimuth slot (a handheld camera; for even C >= 4 also slot
            C/2, a PTZ) on the line through the two subjects'
            pelvises (its mean direction over the shot, within +-9 degrees), so one camera looks past one person at
            the other, as an over-the-shoulder broadcast camera does (more inter-person
            occlusion); default: the slots start at a uniformly random azimuth.
        difficulty: occlusion knob in [-1, 1]; 0 (default) leaves the rig as described.
            Positive: centres move toward eye level (1.5 m, by d) and closer to the pair
            (horizontal distance x (1 - 0.3 d), the clearances still hold), framing tightens
            (fill x (1 + d): close-ups, hands and feet leave the frame), cable cams become PTZ
            (d > 0) and orbits dollies (d > 0.5). Negative: centres rise toward 3.3 m and
            framing loosens (fill x (1 - 0.2 |d|)).
        axis_pull: in [-1, 1], 0 (default) leaves the azimuths as described. Positive: slot
            azimuths are pulled toward the nearer end of the pair axis by 0.85 p of their
            angle to it (one person in front of the other); negative: toward the axis's
            perpendicular. Which one occludes more depends on the scene (two walkers seen
            along the axis overlap, but are seen from the front, with less self-occlusion),
            so ``synth.difficulty`` searches both knobs to land a requested band.
        distortion: draw small per-camera distortion (k1 U[-0.1, 0.05], k2 U[-0.02, 0.02],
            p1, p2 U[-1e-3, 1e-3], k3 = 0); else all zeros.

    Cameras sit in C azimuth slots around the pair (even spacing, random offset, jitter of
    +-25 % of a slot), 3.5-7 m (horizontal) from the pair centre at 1.0-3.5 m height (cable:
    4-6 m). All centres stay >= 2.6 m from the pair centre, >= 1 m from every joint and
    above z = 0.3 m.
    """
    J, fps, (W, H), difficulty, axis_pull = _check_rig_args(n_cams, subjects_joints3d, fps, image_size, rng, kinds,
                                                           difficulty, axis_pull)
    S, T = J.shape[:2]
    pair_centre = J[:, :, PELVIS].mean(0)                                # (T, 3) raw
    aim = _gaussian_smooth(pair_centre, 0.25 * fps)
    aim[:, 2] = AIM_HEIGHT_M
    anchor = _gaussian_smooth(pair_centre, 1.5 * fps)                    # slow follow
    anchor[:, 2] = 0.0
    shot = _Shot(ts=np.arange(T) / fps, fps=fps, image_wh=(W, H), pair_centre=pair_centre, aim=aim, anchor=anchor,
                 anchor_mean=anchor.mean(0), joints=J.transpose(1, 0, 2, 3).reshape(T, S * N_JOINTS, 3),
                 focal_range=tuple(v * W / 640.0 for v in FOCAL_RANGE_640), difficulty=difficulty)

    # kinds and azimuth slots, then each camera (fixed draw order -> deterministic)
    kinds = _draw_kinds(rng, n_cams, kinds, along_pair_axis, difficulty)
    az = _draw_azimuths(rng, n_cams, J, along_pair_axis, axis_pull)
    Ks, Rs, tt, dists = zip(*(_draw_camera(rng, shot, kind, az[c], distortion) for c, kind in enumerate(kinds)))

    rig = CameraRig(np.stack(Ks), np.stack(Rs), np.stack(tt), np.stack(dists), (W, H), list(kinds))
    cen = rig.centres()
    if np.any(cen[..., 2] <= MIN_CAM_HEIGHT_M) or np.any(np.linalg.norm(cen - pair_centre, axis=-1) <= 2.5):
        raise RuntimeError("make_rig: internal error, a camera is below 0.3 m or within 2.5 m of the pair")
    return rig


def _check_rig_args(n_cams, subjects_joints3d, fps, image_size, rng, kinds, difficulty, axis_pull):
    """make_rig's argument checks; returns J (S, T, 17, 3), fps, (W, H), difficulty, axis_pull."""
    if not isinstance(n_cams, (int, np.integer)) or isinstance(n_cams, bool) or not MIN_CAMS <= n_cams <= MAX_CAMS:
        raise ValueError(f"n_cams must be an int in {MIN_CAMS}..{MAX_CAMS}, got {n_cams!r}")
    J = np.asarray(subjects_joints3d, dtype=float)
    if J.ndim != 4 or J.shape[2:] != (N_JOINTS, 3) or J.shape[0] < 1 or J.shape[1] < 1:
        raise ValueError(f"subjects_joints3d must be (S, T, {N_JOINTS}, 3) world metres, got {J.shape}")
    if not np.all(np.isfinite(J)):
        raise ValueError("subjects_joints3d contains NaN/inf")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"fps must be a positive number, got {fps!r}") from None
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    image_wh = _check_image_size(image_size)
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a np.random.Generator (np.random.default_rng(seed)), "
                         f"got {type(rng).__name__}")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else list(kinds)
        bad = [k for k in kinds if k not in TRAJECTORY_KINDS]
        if len(kinds) != n_cams or bad:
            raise ValueError(f"kinds must be {n_cams} entries of {TRAJECTORY_KINDS}, got {kinds!r}")
    difficulty = float(difficulty)
    if not -1.0 <= difficulty <= 1.0:
        raise ValueError(f"difficulty must be in [-1, 1], got {difficulty!r}")
    axis_pull = float(axis_pull)
    if not -1.0 <= axis_pull <= 1.0:
        raise ValueError(f"axis_pull must be in [-1, 1], got {axis_pull!r}")
    return J, fps, image_wh, difficulty, axis_pull


@dataclass(frozen=True)
class _Shot:
    """What every camera of one make_rig call frames (T frames)."""

    ts: np.ndarray           # (T,) seconds
    fps: float
    image_wh: tuple
    pair_centre: np.ndarray  # (T, 3) the subjects' mean pelvis
    aim: np.ndarray          # (T, 3) smoothed pair centre at AIM_HEIGHT_M
    anchor: np.ndarray       # (T, 3) slowly following pair centre on the floor
    anchor_mean: np.ndarray  # (3,)
    joints: np.ndarray       # (T, S * 17, 3) every subject's joints
    focal_range: tuple       # (f_lo, f_hi) px
    difficulty: float


def _draw_kinds(rng, n_cams, user_kinds, along_pair_axis, difficulty) -> list:
    """The C trajectory kinds: ``user_kinds`` (a kind or C of them), else the kinds cycled
    from a random start, shuffled over the slots, adjusted for the pair axis and difficulty
    (see make_rig). Always draws the same numbers from ``rng``."""
    start = int(rng.integers(len(TRAJECTORY_KINDS)))
    perm = rng.permutation(n_cams)
    if user_kinds is not None:
        return [user_kinds] if isinstance(user_kinds, str) else list(user_kinds)
    cyc = [TRAJECTORY_KINDS[(start + i) % len(TRAJECTORY_KINDS)] for i in range(n_cams)]
    kinds = [cyc[p] for p in perm]
    if along_pair_axis:
        # over-the-shoulder operators on the pair axis: a handheld camera in slot 0 and, for
        # even C, a PTZ in slot C/2; both stay at their slot and near eye level, so they
        # keep looking past one person at the other. The other slots keep their mix.
        kinds[0] = "handheld"
        if n_cams % 2 == 0 and n_cams >= 4:  # with 2 cameras facing each other DLT would be degenerate
            kinds[n_cams // 2] = "ptz"
    if difficulty > 0:
        swap = {"cable": "ptz", **({"orbit": "dolly"} if difficulty > 0.5 else {})}
        kinds = [swap.get(k, k) for k in kinds]
    return kinds


def _draw_azimuths(rng, n_cams, J, along_pair_axis, axis_pull) -> np.ndarray:
    """(C,) camera azimuths: even slots from a random offset with jitter, on / around the
    pair axis with ``along_pair_axis``, pulled by ``axis_pull`` (see make_rig)."""
    S = J.shape[0]
    slot = 2 * np.pi / n_cams
    az0 = rng.uniform(0, 2 * np.pi)
    if along_pair_axis and S >= 2:
        d = J[1, :, PELVIS, :2] - J[0, :, PELVIS, :2]  # mean direction of the pair axis
        d = (d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)).mean(0)
        az0 = np.arctan2(d[1], d[0]) + (az0 / (2 * np.pi) - 0.5) * np.deg2rad(18.0)  # reuse the draw
    jitter = rng.uniform(-0.25, 0.25, n_cams) * slot
    if along_pair_axis and S >= 2:  # axis slots stay on the axis
        jitter[[0, n_cams // 2] if n_cams % 2 == 0 and n_cams >= 4 else [0]] *= 0.1
    az = az0 + slot * np.arange(n_cams) + jitter
    if along_pair_axis and S >= 2 and n_cams == 2:
        az[1] = az0 + np.pi / 2 + 0.5 * jitter[1]  # second view from the side, not facing the first
    if axis_pull != 0.0 and S >= 2:
        az = _pull_azimuths(az, J[:, :, PELVIS], axis_pull)
    return az


def _draw_centres(rng, shot: _Shot, kind: str, az) -> np.ndarray:
    """(T, 3) centres of one camera: its trajectory, moved by the difficulty, kept clear."""
    ts, fps, difficulty = shot.ts, shot.fps, shot.difficulty
    if kind == "orbit":
        centre = _traj_orbit(rng, ts, shot.anchor, az)
    elif kind == "dolly":
        centre = _traj_dolly(rng, ts, shot.anchor_mean, az)
    elif kind == "handheld":
        centre = _traj_handheld(rng, ts, shot.anchor, az, fps)
    elif kind == "ptz":
        centre = _traj_ptz(rng, ts, shot.anchor_mean, az)
    else:
        centre = _traj_cable(rng, ts, shot.anchor, az)
    if difficulty != 0.0:  # toward eye level and closer (harder) or up high (easier)
        h_to = EYE_LEVEL_M if difficulty > 0 else HIGH_LEVEL_M
        centre = np.array(centre, dtype=float)
        centre[..., 2] += abs(difficulty) * (h_to - centre[..., 2])
        if difficulty > 0:  # a near camera sees the near person cover more of the other
            m = shot.anchor_mean[:2]
            centre[..., :2] = m + (1 - 0.3 * difficulty) * (centre[..., :2] - m)
    centre = _enforce_clearance(centre, shot.pair_centre, shot.joints, az, kind in ("ptz", "dolly"), 0.5 * fps)
    centre[:, 2] = np.maximum(centre[:, 2], MIN_CAM_HEIGHT_M + 0.05)
    return centre


def _draw_camera(rng, shot: _Shot, kind: str, az, distortion: bool):
    """One camera: K (T, 3, 3), R (T, 3, 3), t (T, 3), distortion (5,)."""
    ts, fps, difficulty = shot.ts, shot.fps, shot.difficulty
    (W, H), (f_lo, f_hi) = shot.image_wh, shot.focal_range
    centre = _draw_centres(rng, shot, kind, az)
    target = shot.aim.copy()
    if kind == "ptz":   # operator reframing: slow wobble of the aim point
        amp, ph = rng.uniform(0.15, 0.3), rng.uniform(0, 2 * np.pi)
        u = ts / (ts[-1] if ts[-1] > 0 else 1.0)
        side = _horiz(np.array(az + np.pi / 2))
        target = target + amp * np.sin(2 * np.pi * u + ph)[:, None] * side
        target[:, 2] += 0.5 * amp * np.cos(2 * np.pi * u + ph)
    R, t = look_at(centre, target)
    if kind == "handheld":  # rotation shake in the camera frame, then keep the centre
        rot_rms = np.deg2rad(rng.uniform(0.4, 0.8))
        R = _rotvec_to_matrix(_band_limited(rng, ts, rot_rms, 3, fps)) @ R
        t = -np.einsum("tij,tj->ti", R, centre)

    fill = rng.uniform(0.78, 0.88)
    if difficulty != 0.0:
        fill *= 1.0 + (1.0 if difficulty > 0 else 0.2) * difficulty
    f = _fit_focal((W, H), R, t, shot.joints, fill, 0.4 * fps, f_lo, f_hi)
    if kind == "ptz":   # deliberate zoom: widen by up to 25-45 % and back (stays in frame)
        depth, m, phase = rng.uniform(0.25, 0.45), max(1, int(round(ts[-1] / 4.0))), rng.integers(2)
        u = ts / (ts[-1] if ts[-1] > 0 else 1.0)
        f = np.clip(f * (1 - depth * 0.5 * (1 - np.cos(np.pi * (m * u + phase)))), f_lo, f_hi)

    d = np.zeros(5)
    if distortion:
        d[:4] = [rng.uniform(-0.1, 0.05), rng.uniform(-0.02, 0.02),
                 rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3)]
    return intrinsics(f, W, H), R, t, d


#: a lab's static rig (studio_rig): image sizes drawn from, (w, h) px; portrait is a camera
#: turned on its side (the Pose2Sim demo's 1088 x 1920), as labs film standing people
STUDIO_SIZES = ((640, 480), (1920, 1080), (1080, 1920))


def studio_rig(n_cams: int, subjects_joints3d: np.ndarray, fps: float, rng: np.random.Generator,
               image_size=None) -> CameraRig:
    """A calibrated lab's static rig: ``n_cams`` cameras fixed for the whole shot, in azimuth
    slots around the pair's mean position (even spacing, random offset, +-25% jitter),
    2.5-4.5 m away horizontally and 1.5-2.8 m high, each looking down at a point 0.7-1.1 m
    above the floor near the pair; one image size for the rig (``image_size``, else one of
    :data:`STUDIO_SIZES`), the focal length chosen so that every joint of the shot stays
    inside the image with a 6-14% margin. What the moving broadcast rigs of :func:`make_rig`
    never show FLEX: cameras that do not follow, high and looking down, portrait frames."""
    J = np.asarray(subjects_joints3d, float)
    if J.ndim != 4 or J.shape[-2:] != (N_JOINTS, 3):
        raise ValueError(f"studio_rig: joints must be (S, T, 17, 3), got {J.shape}")
    S, T = J.shape[:2]
    W, H = image_size if image_size is not None else STUDIO_SIZES[int(rng.integers(len(STUDIO_SIZES)))]
    centre = np.nanmean(J[:, :, PELVIS], axis=(0, 1))
    pts = J.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(-1)]
    az0 = rng.uniform(0, 2 * np.pi)
    Ks, Rs, ts_ = [], [], []
    for c in range(n_cams):
        az = az0 + 2 * np.pi * (c + rng.uniform(-0.25, 0.25)) / n_cams
        dist, height = rng.uniform(2.5, 4.5), rng.uniform(1.5, 2.8)
        eye = np.array([centre[0] + dist * np.cos(az), centre[1] + dist * np.sin(az), height])
        target = np.array([centre[0], centre[1], rng.uniform(0.7, 1.1)]) + np.append(rng.normal(0, 0.15, 2), 0.0)
        R, t = look_at(eye, target)
        Xc = pts @ R.T + t
        Xc = Xc[Xc[:, 2] > 0.3]
        xy = np.abs(Xc[:, :2] / Xc[:, 2:3])
        margin = rng.uniform(0.86, 0.94)
        f = margin * min((W / 2) / max(xy[:, 0].max(), 1e-6), (H / 2) / max(xy[:, 1].max(), 1e-6))
        f = float(np.clip(f, FOCAL_RANGE_640[0] * W / 640.0, FOCAL_RANGE_640[1] * W / 640.0))
        Ks.append(np.repeat(intrinsics(f, W, H)[None], T, 0))
        Rs.append(np.repeat(R[None], T, 0))
        ts_.append(np.repeat(t[None], T, 0))
    return CameraRig(np.stack(Ks), np.stack(Rs), np.stack(ts_), np.zeros((n_cams, 5)), (W, H), ["static"] * n_cams)
