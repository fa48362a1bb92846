"""Simulated 2D pose detector: corrupts ground-truth 2D joints the way a real one fails.

This is *the* corruption model of the project: FLEX training (input augmentation) and the
evaluator's simulated detector both call :func:`simulate_detections`, so what the model
learns to be robust to is exactly what it is tested against.

Input is the ground truth of :mod:`synth.sequence` / ``gt.npz`` (``joints2d`` (S, C, T, 17, 2)
px, ``visibility`` (S, C, T, 17) codes 0 visible / 1 self-occluded / 2 occluded by the other
person / 3 out of frame). Output is ``kp`` (S, C, T, 17, 3): x px, y px, confidence in
[0, 1]; identities are kept (``kp[s]`` is still subject ``s``).

What a real detector does, and how it is imitated (in this order):

0. **Its own keypoints.** A detector's hip is not the rig's hip joint. A profile may carry
   the detector's keypoint offsets (:func:`keypoint_offsets`; the calibrated one carries
   BlazePose's, :mod:`geometry.keypoints`); the caller turns the truth into the 2D the
   detector aims at with :func:`detector_keypoints_2d` and corrupts that. Part of a real
   detector's error is the same in every view (it infers a wrong pose, not wrong pixels):
   ``shared_3d_m`` moves the 3D keypoints by a smooth random displacement before they are
   projected (:func:`shared_errors_3d`); :func:`simulate_sequence` does all of this.

1. **Jitter.** Every joint gets an error ``z * std * size``: ``size`` is the subject's 2D body
   size in that view and frame (:func:`geometry.detections.body_size_px`), ``std`` the per-coordinate standard
   deviation for the joint's visibility case (``jitter_visible`` / ``jitter_self`` /
   ``jitter_other``, smoothed over time so the error grows gradually as a joint becomes
   occluded), and ``z`` a unit-variance Gaussian field smoothed over time with a Gaussian
   of ``temporal_sigma_frames``: a detector's errors drift smoothly, they are not white
   (lag-k autocorrelation ``exp(-k^2 / (4 sigma^2))``, 0.94 at lag 1 for sigma = 2);
   ``slow_share`` of the variance can come from a second, slower field
   (``slow_sigma_frames``), as a real detector's errors persist; and ``jitter_bias`` adds
   an error constant over the sequence per subject, view and keypoint (the same person
   seen from the same side is misread the same way). ``joint_corr`` correlates the jitter
   of neighbouring joints (a detector's pose is coherent: its errors move whole limbs).
   Gross errors (``p_outlier`` per case, a real detector's heavy tail): in runs of frames
   of a person's detection the std is ``outlier_scale`` times larger (all its joints at once).
2. **Confidence.** Uniform in the case's range (``conf_visible`` / ``conf_self`` /
   ``conf_other``; more than two values are quantiles at equally spaced probabilities of
   a piecewise-linear distribution, as the calibrated profile stores BlazePose's deciles), temporally smooth (a Gaussian copula of a smoothed field) and
   correlated with the size of the joint's own error (``conf_error_corr``): large errors
   tend to come with low confidence, as with a real heatmap peak.
3. **Snapping.** For each run of consecutive frames in which a joint is occluded by another
   person (code 2), with probability ``p_snap_other`` the whole run is replaced by the
   position of the nearest joint (codes 0/1) of another subject in that view (per frame),
   plus a small smooth jitter (``jitter_snap``), with a mid confidence (``conf_snap``).
4. **Drops.** Each detection is missed with probability ``p_drop`` (confidence 0, NaN), and
   the whole person in runs of frames with probability ``miss_person`` (base + slope x the
   share of its joints the other person hides). Out-of-frame (code 3) and non-finite
   ground-truth joints are always missed.
5. **Swaps.** Per subject and view, runs of ``swap_frames`` frames (uniform, 3-15 by
   default) in which a limb pair is exchanged (one of :data:`LIMB_SWAP_GROUPS`, e.g. the
   two wrists, or the two forearms) or the whole body is mirrored left/right
   (``H36M_FLIP``); coordinates and confidences move together (the output slot of the
   left wrist holds the detection of the right wrist).
6. **Image bounds.** With ``image_size`` (w, h), detections outside ``[0, w) x [0, h)`` are
   missed (confidence 0, NaN), as for ``synth.visibility``.

Profiles (:func:`detector_profile`): ``ideal`` (the dataclass defaults) and ``calibrated``
(fitted to MediaPipe BlazePose by ``benchmarks/calibrate_detector.py``).

Everything is vectorised over (S, C, T, 17) and deterministic given ``rng``; random numbers
are drawn in a fixed order with shapes that depend only on (S, C, T), never on the data.
"""
from __future__ import annotations

from functools import lru_cache
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import convolve1d, gaussian_filter1d
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
from scipy.special import ndtr, ndtri

from geometry.camera import project_points
from geometry.detections import body_size_px
from geometry.keypoints import keypoint_frames, offset_keypoints
from geometry.kinematics import forward_kinematics_global
from geometry.skeleton import H36M_FLIP, H36M_JOINTS, H36M_PARENTS, N_JOINTS, RIG_TO_H36M
from synth.visibility import OTHER_OCCLUDED, OUT_OF_FRAME, SELF_OCCLUDED, VISIBLE

_H = {n: i for i, n in enumerate(H36M_JOINTS)}


def _pair_perm(*names: str) -> np.ndarray:
    """Permutation of the 17 joints swapping ``l_<name>`` and ``r_<name>`` for each name."""
    p = np.arange(N_JOINTS)
    for n in names:
        li, ri = _H[f"l_{n}"], _H[f"r_{n}"]
        p[li], p[ri] = ri, li
    return p


#: limb pairs a detector confuses, as joint permutations (one is picked per limb-swap run)
LIMB_SWAP_GROUPS: dict[str, np.ndarray] = {
    "wrists": _pair_perm("wrist"),
    "forearms": _pair_perm("elbow", "wrist"),
    "ankles": _pair_perm("ankle"),
    "shins": _pair_perm("knee", "ankle"),
}
_LIMB_PERMS = np.stack(list(LIMB_SWAP_GROUPS.values()))  # (G, 17)


@dataclass(frozen=True)
class DetectorNoise:
    """Parameters of the simulated detector.

    Fractions are of the subject's 2D body size in that view and frame: the diagonal of the
    axis-aligned extent of its projected joints, in px (:func:`geometry.detections.body_size_px`; ~1.05 x the
    subject's pixel height when standing). Jitters are per-coordinate standard deviations
    (the median 2D error is 1.18 x that). Probabilities are in [0, 1]; confidence ranges
    are (low, high) of a uniform distribution, 0 <= low <= high <= 1, or more knots: the
    quantiles at equally spaced probabilities (0, ..., 1) of a piecewise-linear one.
    """

    #: std (per coordinate) of the error of a visible joint, fraction of body size
    jitter_visible: float = 0.012
    #: ... of a self-occluded joint (the detector guesses from the body's context)
    jitter_self: float = 0.035
    #: ... of a joint occluded by another person (not snapped)
    jitter_other: float = 0.06
    #: ... of a snapped joint around the occluder's joint it snapped to
    jitter_snap: float = 0.02
    #: std, in frames, of the Gaussian that smooths the errors over time (0: white noise)
    temporal_sigma_frames: float = 2.0
    #: share of the error variance in a slow component (a real detector's error on a pose
    #: persists for many frames: BlazePose's autocorrelation is 0.75 at lag 1 and still
    #: 0.41 at lag 8) ...
    slow_share: float = 0.0
    #: ... smoothed over time with a Gaussian of this std, in frames
    slow_sigma_frames: float = 10.0
    #: std (per coordinate, fraction of body size) of an error that stays the same for the
    #: whole sequence, per subject, view and keypoint: a real detector errs the same way on
    #: the same person seen from the same side (BlazePose: 42% of its visible error variance
    #: is such a per-series mean, white or smooth noise leaves ~12% over 100 frames). Views
    #: disagree on it and time cannot average it away, so it bends a multi-view fit.
    jitter_bias: float = 0.0
    #: std of the log of a factor on ``jitter_bias`` drawn once per subject and view (median
    #: 1): a real detector errs much more on some people seen from some sides than on
    #: others (``benchmarks/calibrate_detector.py``'s "person-view p90 / median" of the
    #: per-series bias on the calibration set: BlazePose 1.83, this sim with 0 1.21, 0.7 1.90)
    bias_spread: float = 0.0
    #: correlation of the jitter of two neighbouring joints (parent and child) in one
    #: detection, ``joint_corr ** hops`` along the skeleton for joints farther apart: a real
    #: detector returns a coherent pose, so its errors move whole limbs (BlazePose: 0.54
    #: between neighbours; independent errors, 0, are averaged away by a skeleton fit)
    joint_corr: float = 0.0
    #: P(a run of frames in which a joint is other-occluded snaps to the occluder's nearest joint)
    p_snap_other: float = 0.25
    #: P(a (subject, view, frame) detection lies in a whole-body left/right swap run)
    p_swap_lr: float = 0.02
    #: P(a (subject, view, frame) detection lies in a run where one limb pair is swapped)
    p_swap_limb: float = 0.02
    #: (min, max) length in frames of a swap run (uniform integer, inclusive)
    swap_frames: tuple = (3, 15)
    #: P(a joint detection is missed: confidence 0, NaN), independently per joint and frame
    p_drop: float = 0.03
    #: confidence ranges (uniform) or quantile knots per case
    conf_visible: tuple = (0.75, 1.0)
    conf_self: tuple = (0.35, 0.75)
    conf_other: tuple = (0.15, 0.55)
    conf_snap: tuple = (0.35, 0.7)
    #: rank correlation in [0, 1] between low confidence and a large error of the joint
    conf_error_corr: float = 0.5
    #: P(a joint's error is a gross one, ``outlier_scale`` x its case's jitter), per case
    #: (visible, self-occluded, other-occluded); decided per person, view and run of frames
    #: (one thresholded smooth field for all the person's joints, nested across cases): a
    #: real detector's gross errors are whole bad detections (a wrong or distorted person)
    #: lasting a few frames, not independent joints
    p_outlier: tuple = (0.0, 0.0, 0.0)
    #: how many times the case's jitter a gross error's std is, per case (visible, self, other)
    outlier_scale: tuple = (1.0, 1.0, 1.0)
    #: P(the whole person is missed in a view and frame): ``miss_person[0]`` + ``miss_person[1]``
    #: x the share of its in-frame joints occluded by another person (a real detector loses
    #: the person behind), clipped to [0, 1]; decided on a smooth field, so misses come in runs.
    #: base in [0, 1], slope in [0, 4]
    miss_person: tuple = (0.0, 0.0)
    #: std per axis, metres, of the part of each keypoint's error that *every view shares*:
    #: a 3D displacement of the keypoint (smooth over time like the jitter) that each view
    #: projects (:func:`shared_errors_3d`, :func:`simulate_sequence`). A real detector's
    #: error comes from the pose it infers, so views agree on part of it and more views
    #: cannot average it away; 0: errors independent per view. Scalar or one per keypoint.
    shared_3d_m: float | tuple = 0.0

    def __post_init__(self):
        for f in ("jitter_visible", "jitter_self", "jitter_other", "jitter_snap", "jitter_bias", "temporal_sigma_frames",
                  "bias_spread"):
            v = getattr(self, f)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"DetectorNoise.{f}: expected a finite value >= 0, got {v}")
        if not 0.0 <= self.joint_corr < 1.0:
            raise ValueError(f"DetectorNoise.joint_corr: expected a value in [0, 1), got {self.joint_corr}")
        if not (np.isfinite(self.slow_sigma_frames) and self.slow_sigma_frames > 0):
            raise ValueError(f"DetectorNoise.slow_sigma_frames: expected a finite value > 0, got {self.slow_sigma_frames}")
        for f in ("p_snap_other", "p_swap_lr", "p_swap_limb", "p_drop", "conf_error_corr", "slow_share"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"DetectorNoise.{f}: expected a value in [0, 1], got {v}")
        for f in ("conf_visible", "conf_self", "conf_other", "conf_snap"):
            v = getattr(self, f)
            if len(v) < 2 or not all(0.0 <= a <= b <= 1.0 for a, b in zip(v[:-1], v[1:])):
                raise ValueError(f"DetectorNoise.{f}: expected (low, high) or more non-decreasing quantiles in [0, 1], got {v}")
        if len(self.p_outlier) != 3 or not all(0.0 <= v <= 1.0 for v in self.p_outlier):
            raise ValueError(f"DetectorNoise.p_outlier: expected three values in [0, 1] (visible, self, other), got {self.p_outlier}")
        if len(self.outlier_scale) != 3 or not all(np.isfinite(v) and v >= 1.0 for v in self.outlier_scale):
            raise ValueError(f"DetectorNoise.outlier_scale: expected three finite values >= 1 (visible, self, other), got {self.outlier_scale}")
        if len(self.miss_person) != 2 or not (0.0 <= self.miss_person[0] <= 1.0 and 0.0 <= self.miss_person[1] <= 4.0):
            raise ValueError(f"DetectorNoise.miss_person: expected (base in [0, 1], slope in [0, 4]), got {self.miss_person}")
        a, b = self.swap_frames
        if not (int(a) == a and int(b) == b and 1 <= a <= b):
            raise ValueError(f"DetectorNoise.swap_frames: expected integers 1 <= min <= max, got {self.swap_frames}")
        sh = np.asarray(self.shared_3d_m, dtype=float)
        if sh.shape not in ((), (N_JOINTS,)) or not (np.isfinite(sh).all() and (sh >= 0).all()):
            raise ValueError(f"DetectorNoise.shared_3d_m: expected one value or {N_JOINTS} (metres, finite, >= 0), "
                             f"got {self.shared_3d_m}")

    def scaled(self, k: float) -> "DetectorNoise":
        """All error magnitudes and probabilities times ``k`` (probabilities clipped to 1);
        confidence ranges move towards 1 by the same factor (``1 - k (1 - c)``, clipped to
        [0, 1]). ``k = 0`` gives exact 2D with confidence 1 for codes 0, 1, 2; the temporal
        smoothing, run lengths and ``conf_error_corr`` are unchanged."""
        k = float(k)
        if not (np.isfinite(k) and k >= 0):
            raise ValueError(f"DetectorNoise.scaled: expected k >= 0, got {k}")
        kw = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.startswith("jitter_"):
                kw[f.name] = v * k
            elif f.name == "shared_3d_m":
                kw[f.name] = v * k if np.ndim(v) == 0 else tuple(x * k for x in v)
            elif f.name == "p_outlier":
                kw[f.name] = tuple(min(1.0, x * k) for x in v)
            elif f.name == "miss_person":
                kw[f.name] = (min(1.0, v[0] * k), min(4.0, v[1] * k))
            elif f.name.startswith("p_"):
                kw[f.name] = min(1.0, v * k)
            elif f.name.startswith("conf_") and f.name != "conf_error_corr":
                kw[f.name] = v if k == 1 else tuple(float(np.clip(1.0 - k * (1.0 - c), 0.0, 1.0)) for c in v)
        return replace(self, **kw)


#: the simulated detector's named parameter sets: ``ideal`` (the dataclass defaults, hand-set
#: and kinder than a real detector: FLEX's shipped weights were trained with it) and
#: ``calibrated`` (fitted to MediaPipe BlazePose on rendered sequences of the validation
#: namespace by ``benchmarks/calibrate_detector.py``, stored in ``detector_profiles.json``
#: beside this file; the evaluator's default)
PROFILE_NAMES = ("calibrated", "ideal")
PROFILES_FILE = Path(__file__).with_name("detector_profiles.json")


def _stored_profile(name: str) -> dict:
    """The stored entry of a non-ideal profile (``params`` and optional ``keypoint_offsets_m``),
    or one clear error for an unknown or unreadable one."""
    if name not in PROFILE_NAMES:
        raise ValueError(f"unknown detector profile {name!r}; choose one of: {', '.join(PROFILE_NAMES)}")
    import json  # only the stored profiles need it
    try:
        entry = json.loads(PROFILES_FILE.read_text())[name]
        entry["params"]
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"detector profile {name!r} not readable from {PROFILES_FILE} ({e}); "
                         "rerun benchmarks/calibrate_detector.py") from None
    return entry


def detector_profile(name: str) -> DetectorNoise:
    """The named :class:`DetectorNoise` (:data:`PROFILE_NAMES`)."""
    if name == "ideal":
        return DetectorNoise()
    params = _stored_profile(name)["params"]
    return DetectorNoise(**{k: tuple(v) if isinstance(v, list) else v for k, v in params.items()})


def keypoint_offsets(name: str):
    """Where the detector that profile ``name`` imitates puts its keypoints relative to the
    rig's joints: (17, 3) metres in each keypoint's bone frame (:mod:`geometry.keypoints`),
    measured with the profile by ``benchmarks/calibrate_detector.py``; None for ``ideal``
    (its keypoints are the joints) or a profile stored without them."""
    if name == "ideal":
        return None
    v = _stored_profile(name).get("keypoint_offsets_m")
    if v is None:
        return None
    off = np.asarray(v, dtype=float)
    if off.shape != (N_JOINTS, 3) or not np.isfinite(off).all():
        raise ValueError(f"detector profile {name!r}: keypoint_offsets_m must be {N_JOINTS} x 3 finite metres, "
                         f"got shape {off.shape}; rerun benchmarks/calibrate_detector.py")
    return off


def detector_keypoints_3d(gt: dict, offsets=None) -> np.ndarray:
    """Where a detector with these keypoint offsets (17, 3 metres in bone frames, or None:
    the rig's joints) puts its keypoints in 3D: (S, T, 17, 3) world metres, from the
    truth's ``rotations``, ``bone_lengths`` and ``root_pos``."""
    pos, g_rot = forward_kinematics_global(gt["rotations"], gt["bone_lengths"][:, None], gt["root_pos"])
    marks = pos[..., RIG_TO_H36M, :]
    if offsets is not None:
        marks = offset_keypoints(marks, keypoint_frames(g_rot), np.asarray(offsets, dtype=float))
    return marks


def detector_keypoints_2d(gt: dict, cameras: dict, offsets=None, error_3d_m=None) -> np.ndarray:
    """The 2D a detector with these keypoint offsets would aim at: (S, C, T, 17, 2) px.

    gt: a sequence's ``rotations`` (S, T, 20, 4), ``bone_lengths`` (S, 10), ``root_pos``
    (S, T, 3) and ``joints2d``; cameras: ``K``, ``R``, ``t`` per view and frame and
    ``dist``. offsets None: the rig's joints. error_3d_m: optional (S, T, 17, 3) world
    metres added to the keypoints before projection (the error every view shares,
    :func:`shared_errors_3d`). Both None: the true joints2d."""
    if offsets is None and error_3d_m is None:
        return np.asarray(gt["joints2d"], dtype=float)
    marks = detector_keypoints_3d(gt, offsets)
    if error_3d_m is not None:
        err = np.asarray(error_3d_m, dtype=float)
        if err.shape != marks.shape:
            raise ValueError(f"error_3d_m: expected {marks.shape} (S, T, 17, 3) metres, got {err.shape}")
        marks = marks + err
    dist = cameras.get("dist")
    uv = np.stack([project_points(marks[s][None], cameras["K"], cameras["R"], cameras["t"],
                                  None if dist is None else dist[:, None])[0] for s in range(marks.shape[0])])
    # keep the truth's missing entries missing (behind a camera)
    return np.where(np.isfinite(gt["joints2d"]), uv, np.nan)


def shared_errors_3d(rng, shape, noise: "DetectorNoise") -> np.ndarray:
    """The part of a detector's error that every view shares: (S, T, 17, 3) world metres,
    std ``noise.shared_3d_m`` per axis (per keypoint if it has 17 values), smooth over time
    with the same temporal model as the per-view jitter (``temporal_sigma_frames``,
    ``slow_share`` of the variance at ``slow_sigma_frames``). shape: (S, T, 17)."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    S, T, J = (int(v) for v in shape)
    z = _smooth_normal(rng, (S, 1, T, J, 3), float(noise.temporal_sigma_frames))
    if noise.slow_share > 0:
        w = float(noise.slow_share)
        z = np.sqrt(1.0 - w) * z + np.sqrt(w) * _smooth_normal(rng, (S, 1, T, J, 3), float(noise.slow_sigma_frames))
    std = np.broadcast_to(np.asarray(noise.shared_3d_m, dtype=float), (J,))
    return z[:, 0] * std[:, None]


def simulate_sequence(gt: dict, cameras: dict, rng, noise: "DetectorNoise", offsets=None,
                      image_size=None) -> np.ndarray:
    """The simulated detector on one sequence's ground truth, as the evaluator and the
    calibration run it: aim at the detector's keypoints (``offsets``, :func:`keypoint_offsets`),
    move them by the error all views share (:func:`shared_errors_3d`, when
    ``noise.shared_3d_m`` is not 0), then corrupt each view (:func:`simulate_detections`).
    Returns (S, C, T, 17, 3) like :func:`simulate_detections`."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    vis = gt["visibility"]
    err = None
    if np.any(np.asarray(noise.shared_3d_m) > 0):
        S, _, T, J = vis.shape
        err = shared_errors_3d(rng, (S, T, J), noise)
    j2 = detector_keypoints_2d(gt, cameras, offsets, err)
    return simulate_detections(j2, vis, rng, noise, image_size=image_size)


# --- helpers --------------------------------------------------------------------------------
def _validate(joints2d, visibility):
    j2d = np.asarray(joints2d, dtype=float)
    if j2d.ndim != 5 or j2d.shape[-2:] != (N_JOINTS, 2):
        raise ValueError(f"joints2d: expected (S, C, T, {N_JOINTS}, 2), got {j2d.shape}")
    vis = np.asarray(visibility)
    if vis.shape != j2d.shape[:-1]:
        raise ValueError(f"visibility: expected {j2d.shape[:-1]} (joints2d's S, C, T, 17), got {vis.shape}")
    if not (np.issubdtype(vis.dtype, np.integer) or np.issubdtype(vis.dtype, np.bool_)):
        raise ValueError(f"visibility: expected integer codes 0..3, got dtype {vis.dtype}")
    if vis.size and (vis.min() < 0 or vis.max() > OUT_OF_FRAME):
        raise ValueError(f"visibility: codes must be 0..3, got range [{vis.min()}, {vis.max()}]")
    return j2d, vis.astype(np.intp)


def _missing(shape) -> np.ndarray:
    kp = np.empty(shape[:-1] + (3,))
    kp[..., :2] = np.nan
    kp[..., 2] = 0.0
    return kp


def _skeleton_hops() -> np.ndarray:
    """(17, 17) number of bones between two H36M joints along the skeleton tree."""
    child = [j for j, p in enumerate(H36M_PARENTS) if p >= 0]
    bones = csr_matrix((np.ones(len(child)), (child, [H36M_PARENTS[j] for j in child])), shape=(N_JOINTS, N_JOINTS))
    return shortest_path(bones, directed=False, unweighted=True).astype(np.int64)


@lru_cache(maxsize=8)
def _joint_mixing(rho: float) -> np.ndarray:
    """(17, 17) lower-triangular L with ``L @ L.T = rho ** hops``: mixes independent unit
    normals per joint into ones correlated along the skeleton (an exponential kernel of
    the tree distance, positive definite for a tree), each still of unit variance."""
    return np.linalg.cholesky(float(rho) ** _skeleton_hops())


def _smooth_normal(rng, shape, sigma: float) -> np.ndarray:
    """Unit-variance Gaussian noise of ``shape`` (time on axis 2), smoothed over time by a
    Gaussian of std ``sigma`` frames (stationary: drawn with margins, valid part kept)."""
    if sigma <= 0:
        return rng.standard_normal(shape)
    r = int(np.ceil(4.0 * sigma))
    x = np.arange(-r, r + 1, dtype=float)
    w = np.exp(-0.5 * (x / sigma) ** 2)
    w /= np.sqrt(np.sum(w ** 2))
    T = shape[2]
    z = rng.standard_normal(shape[:2] + (T + 2 * r,) + shape[3:])
    return convolve1d(z, w, axis=2, mode="constant")[:, :, r:r + T]


def _swap_runs(rng, lead: tuple, T: int, p: float, run_len: tuple) -> np.ndarray:
    """Boolean (*lead, T): frames inside swap runs. Runs start independently at each frame
    (including the run_len[1] - 1 frames before 0, so frame 0 is like any other) with a
    rate chosen so that a frame is covered with probability ~p; lengths uniform in run_len."""
    a, b = int(run_len[0]), int(run_len[1])
    n = T + b - 1
    u = rng.random(lead + (n,))
    L = rng.integers(a, b + 1, size=lead + (n,))
    if p <= 0 or T == 0:
        return np.zeros(lead + (T,), bool)
    rate = 1.0 if p >= 1 else min(1.0, -np.log1p(-p) / (0.5 * (a + b)))
    st = u < rate
    m = int(np.prod(lead, dtype=int))
    st2, L2 = st.reshape(m, n), L.reshape(m, n)
    diff = np.zeros((m, n + b + 1), np.int32)
    diff[:, :n] += st2
    rows, cols = np.nonzero(st2)
    np.add.at(diff, (rows, cols + L2[rows, cols]), -1)
    cover = np.cumsum(diff, axis=1)[:, b - 1:b - 1 + T] > 0
    return cover.reshape(lead + (T,))


def _quantile_lookup(ranges, case, u):
    """Confidence of each joint: ``u`` in [0, 1] through the inverse CDF of its case, the
    piecewise-linear curve through the case's knots at equally spaced probabilities (two
    knots (low, high): uniform on [low, high])."""
    out = np.empty_like(u)
    for k, knots in enumerate(ranges):
        sel = case == k
        if sel.any():
            out[sel] = np.interp(u[sel], np.linspace(0.0, 1.0, len(knots)), np.asarray(knots, float))
    return out


# --- public API -----------------------------------------------------------------------------
def oracle_detections(joints2d, visibility) -> np.ndarray:
    """A perfect detector, same format as :func:`simulate_detections`: exact 2D with
    confidence 1 for codes 0, 1, 2; confidence 0 and NaN for code 3 (and non-finite input)."""
    j2d, vis = _validate(joints2d, visibility)
    kp = _missing(j2d.shape)
    ok = (vis != OUT_OF_FRAME) & np.isfinite(j2d).all(-1)
    kp[ok, :2] = j2d[ok]
    kp[ok, 2] = 1.0
    return kp


def simulate_detections(joints2d, visibility, rng, noise: DetectorNoise = DetectorNoise(),
                        image_size=None) -> np.ndarray:
    """Corrupt ground-truth 2D joints like a real 2D pose detector (see the module docstring).

    Args:
        joints2d: (S, C, T, 17, 2) px, NaN allowed (behind the camera).
        visibility: (S, C, T, 17) integer codes 0 visible, 1 self-occluded, 2 occluded by
            another subject, 3 out of frame.
        rng: ``np.random.Generator`` (an int seed is accepted too); the output is a
            deterministic function of its state and the inputs.
        noise: :class:`DetectorNoise`.
        image_size: optional (width, height) px; detections outside ``[0, w) x [0, h)`` are
            missed.

    Returns:
        (S, C, T, 17, 3) float64: x px, y px, confidence in [0, 1]; missed joints
        (out of frame, dropped, outside the image) have confidence 0 and x = y = NaN.
        Index ``s`` is still the true subject ``s``.
    """
    j2d, vis = _validate(joints2d, visibility)
    if not isinstance(noise, DetectorNoise):
        raise ValueError(f"noise: expected a DetectorNoise, got {type(noise).__name__}")
    if image_size is not None:
        if len(image_size) != 2 or not all(np.isfinite(float(v)) and float(v) > 0 for v in image_size):
            raise ValueError(f"image_size: expected (width, height) > 0, got {image_size}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    S, C, T, J, _ = j2d.shape
    if j2d.size == 0:
        return _missing(j2d.shape)
    n = noise
    sigma = float(n.temporal_sigma_frames)

    # --- all random draws, fixed order and data-independent shapes ---
    z_err = _smooth_normal(rng, (S, C, T, J, 2), sigma)
    z_conf = _smooth_normal(rng, (S, C, T, J), sigma)
    u_snap = rng.random((S, C, T, J))
    u_drop = rng.random((S, C, T, J))
    G = len(_LIMB_PERMS)
    limb_runs = _swap_runs(rng, (G, S, C), T, 1.0 - (1.0 - n.p_swap_limb) ** (1.0 / G), n.swap_frames)
    lr_runs = _swap_runs(rng, (S, C), T, n.p_swap_lr, n.swap_frames)
    # drawn last, and only when used, so profiles without them keep the stream of earlier versions
    run_sigma = max(sigma, 2.0)  # gross errors and misses last a few frames at least
    z_outlier = _smooth_normal(rng, (S, C, T), run_sigma) if any(n.p_outlier) else None
    z_miss = _smooth_normal(rng, (S, C, T), run_sigma) if any(n.miss_person) else None
    if n.slow_share > 0:  # a slow part of the error (unit variance kept)
        w = float(n.slow_share)
        z_err = np.sqrt(1.0 - w) * z_err + np.sqrt(w) * _smooth_normal(rng, (S, C, T, J, 2), float(n.slow_sigma_frames))
    z_bias = rng.standard_normal((S, C, 1, J, 2)) if n.jitter_bias > 0 else None
    if z_bias is not None and n.bias_spread > 0:  # some person-views err much more than others
        z_bias = z_bias * np.exp(n.bias_spread * rng.standard_normal((S, C, 1, 1, 1)))
    if n.joint_corr > 0:  # coherent across the skeleton (unit variance per joint kept)
        z_err = np.einsum("kj,...jd->...kd", _joint_mixing(float(n.joint_corr)), z_err)

    finite = np.isfinite(j2d).all(-1)
    valid = finite & (vis != OUT_OF_FRAME)
    size = body_size_px(j2d)[..., None]  # (S, C, T, 1)

    # 1. jitter: case std, smoothed over time so it ramps up as a joint becomes occluded
    std = np.array([n.jitter_visible, n.jitter_self, n.jitter_other, n.jitter_other])[vis]
    if sigma > 0 and T > 1:
        std = gaussian_filter1d(std, sigma, axis=2, mode="nearest")
    if z_outlier is not None:
        p_out = np.array(list(n.p_outlier) + [n.p_outlier[2]])[vis]
        k_out = np.array(list(n.outlier_scale) + [n.outlier_scale[2]])[vis]
        std = std * np.where(ndtr(z_outlier)[..., None] < p_out, k_out, 1.0)
    pos = j2d + z_err * (std * size)[..., None]
    if z_bias is not None:  # the per-series bias: one draw per subject, view and keypoint
        pos = pos + z_bias * (n.jitter_bias * size)[..., None]

    # 2. confidence: uniform per case, via a Gaussian copula mixing the error's own rank
    #    (exp(-|z|^2 / 2) is U(0, 1) for a 2D standard normal z; high when the error is small)
    u_err = np.exp(-0.5 * np.sum(z_err ** 2, axis=-1))
    rho = n.conf_error_corr
    zc = rho * ndtri(np.clip(u_err, 1e-12, 1 - 1e-12)) + np.sqrt(1.0 - rho ** 2) * z_conf
    u_c = ndtr(zc)
    conf = _quantile_lookup((n.conf_visible, n.conf_self, n.conf_other, n.conf_other), vis, u_c)

    # 3. snapping to the nearest joint of another subject, decided once per code-2 run
    if S > 1 and n.p_snap_other > 0:
        occ = valid & (vis == OTHER_OCCLUDED)
        prev = np.concatenate([np.zeros_like(occ[:, :, :1]), occ[:, :, :-1]], axis=2)
        t_idx = np.arange(T)[None, None, :, None]
        run_start = np.maximum.accumulate(np.where(occ & ~prev, t_idx, 0), axis=2)
        snap = occ & (np.take_along_axis(u_snap, run_start, axis=2) < n.p_snap_other)
        if snap.any():
            # only the joints that snap: distances to every joint of the other subjects
            si, ci, ti, ji = np.nonzero(snap)
            cand = finite & ((vis == VISIBLE) | (vis == SELF_OCCLUDED))  # what the image shows
            other = np.arange(S)[None, :] != si[:, None]  # (N, S)
            pts = j2d[:, ci, ti]  # (S, N, J, 2)
            d2 = np.sum((pts - j2d[si, ci, ti, ji][None, :, None]) ** 2, axis=-1)  # (S, N, J)
            d2 = np.where(cand[:, ci, ti] & other.T[:, :, None], d2, np.inf)
            d2 = np.moveaxis(d2, 0, 1).reshape(len(si), S * J)
            k = np.argmin(d2, axis=-1)
            has = np.isfinite(d2[np.arange(len(si)), k])
            si, ci, ti, ji, k = si[has], ci[has], ti[has], ji[has], k[has]
            target = j2d[k // J, ci, ti, k % J]  # (N, 2)
            pos[si, ci, ti, ji] = target + z_err[si, ci, ti, ji] * (n.jitter_snap * size[si, ci, ti])
            conf[si, ci, ti, ji] = _quantile_lookup((n.conf_snap,), np.zeros(len(si), np.intp), u_c[si, ci, ti, ji])

    # 4. drops and missing joints (and whole people, the one behind more often)
    miss = ~valid | (u_drop < n.p_drop)
    if z_miss is not None:
        in_frame = valid.sum(-1)
        share = np.where(in_frame > 0, (valid & (vis == OTHER_OCCLUDED)).sum(-1) / np.maximum(in_frame, 1), 0.0)
        p_miss = np.clip(n.miss_person[0] + n.miss_person[1] * share, 0.0, 1.0)
        miss |= (ndtr(z_miss) < p_miss)[..., None]
    kp = np.concatenate([pos, conf[..., None]], axis=-1)
    kp[miss] = (np.nan, np.nan, 0.0)

    # 5. swaps: compose limb-pair swaps, then the whole-body mirror, as one slot permutation
    perm = np.broadcast_to(np.arange(J), (S, C, T, J))
    for g in range(G):
        perm = np.where(limb_runs[g][..., None], perm[..., _LIMB_PERMS[g]], perm)
    perm = np.where(lr_runs[..., None], perm[..., H36M_FLIP], perm)
    kp = np.take_along_axis(kp, perm[..., None], axis=3)

    # 6. image bounds
    if image_size is not None:
        w, h = float(image_size[0]), float(image_size[1])
        x, y = kp[..., 0], kp[..., 1]
        with np.errstate(invalid="ignore"):
            out = ~((x >= 0) & (x < w) & (y >= 0) & (y < h))
        kp[out] = (np.nan, np.nan, 0.0)
    kp[..., 2] = np.clip(kp[..., 2], 0.0, 1.0)
    return kp
