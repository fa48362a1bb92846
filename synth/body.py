"""Body proportions and the capsule body model of a subject.

The capsule model is the one geometric description of a body's volume: visibility
ray-casts against it, the interpenetration checks of the motion library use it, and the
Blender body mesh (synth/blender) is built with the same radii, so labels and pixels agree.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.skeleton import BONE_INDEX, H36M_JOINTS, MEAN_BONES_1P75, N_BONES

H = {n: i for i, n in enumerate(H36M_JOINTS)}

#: vertical bones whose sum, plus ankle height and crown, is the standing height
_VERTICAL = ("shin", "thigh", "pelvis_spine", "spine_thorax", "thorax_neck", "neck_head")
ANKLE_HEIGHT_FRAC = 0.046   # ankle joint above the floor, fraction of height
CROWN_FRAC = 0.012          # top of the skull above the H36M "head" joint

# Capsule segments: (name, joint a, joint b, radius at height 1.75 m and build 1.0)
# Joint names refer to H36M joints; "head_c" is the head sphere centre and "r_toe"/"l_toe"
# the toe points (derived, see body_capsules).
_SEGMENTS = (
    ("pelvis", "r_hip", "l_hip", 0.115),
    ("abdomen", "pelvis", "spine", 0.125),
    ("chest", "spine", "thorax", 0.135),
    ("r_clavicle", "thorax", "r_shoulder", 0.065),
    ("l_clavicle", "thorax", "l_shoulder", 0.065),
    ("neck", "thorax", "neck", 0.055),
    ("head", "head_c", "head_c", 0.105),
    ("r_thigh", "r_hip", "r_knee", 0.075),
    ("r_shin", "r_knee", "r_ankle", 0.055),
    ("r_foot", "r_ankle", "r_toe", 0.042),
    ("l_thigh", "l_hip", "l_knee", 0.075),
    ("l_shin", "l_knee", "l_ankle", 0.055),
    ("l_foot", "l_ankle", "l_toe", 0.042),
    ("r_upper_arm", "r_shoulder", "r_elbow", 0.046),
    ("r_forearm", "r_elbow", "r_wrist", 0.038),
    ("r_hand", "r_wrist", "r_hand_tip", 0.042),
    ("l_upper_arm", "l_shoulder", "l_elbow", 0.046),
    ("l_forearm", "l_elbow", "l_wrist", 0.038),
    ("l_hand", "l_wrist", "l_hand_tip", 0.042),
)
SEGMENT_NAMES = tuple(s[0] for s in _SEGMENTS)

#: the rig joint whose global frame carries each segment rigidly (the Blender body binds
#: every segment's vertices to this bone, so the rendered body is this capsule model)
SEGMENT_RIG_BONE = {
    "pelvis": "pelvis", "abdomen": "pelvis_spine", "chest": "spine", "r_clavicle": "thorax_r",
    "l_clavicle": "thorax_l", "neck": "thorax", "head": "neck",
    "r_thigh": "r_hip", "r_shin": "r_knee", "r_foot": "r_ankle",
    "l_thigh": "l_hip", "l_shin": "l_knee", "l_foot": "l_ankle",
    "r_upper_arm": "r_shoulder", "r_forearm": "r_elbow", "r_hand": "r_elbow",
    "l_upper_arm": "l_shoulder", "l_forearm": "l_elbow", "l_hand": "l_elbow",
}
#: which garment each segment is drawn with
SEGMENT_GARMENT = {
    "pelvis": "trousers", "abdomen": "shirt", "chest": "shirt", "r_clavicle": "shirt", "l_clavicle": "shirt",
    "neck": "skin", "head": "skin", "r_thigh": "trousers", "r_shin": "trousers", "r_foot": "shoes",
    "l_thigh": "trousers", "l_shin": "trousers", "l_foot": "shoes", "r_upper_arm": "shirt",
    "r_forearm": "skin", "r_hand": "skin", "l_upper_arm": "shirt", "l_forearm": "skin", "l_hand": "skin",
}

#: H36M joints that lie inside each segment (a joint is never occluded by its own segments)
SEGMENT_JOINTS: tuple[tuple[int, ...], ...] = tuple(
    tuple(H[j] for j in (s[1], s[2]) if j in H) + ((H["neck"], H["head"]) if s[0] == "head" else ())
    for s in _SEGMENTS
)


@dataclass(frozen=True, eq=False)
class BodySpec:
    """A subject's body.

    Attributes:
        height_m: standing height, metres (floor to crown).
        bone_lengths: (10,) metres, see geometry.skeleton.BONE_NAMES.
        build: girth factor (1 = average); capsule radii scale with it and with height.
        ankle_height_m: ankle joint above the floor when standing, metres.
        foot_length_m: ankle-to-toe horizontal distance, metres.
        skin_rgb, shirt_rgb, trousers_rgb: colours in [0, 1] for the renderer.
        mesh: the realistic body (:class:`synth.human.HumanMesh`) or None for the capsule
            mannequin; with a mesh, labels and renders use the mesh and the capsules
            (fitted to it, ``capsule_radii``) only serve the motion library's contact checks.
        capsule_radii: (M,) radii fitted to the mesh, metres; None = from height and build.
        look: the realistic body's seeded outfit (see synth.human.sample_look).
    """

    height_m: float
    bone_lengths: np.ndarray
    build: float
    ankle_height_m: float
    foot_length_m: float
    skin_rgb: tuple = (0.8, 0.6, 0.5)
    shirt_rgb: tuple = (0.2, 0.3, 0.8)
    trousers_rgb: tuple = (0.15, 0.15, 0.2)
    mesh: object = None
    capsule_radii: tuple | None = None
    look: dict | None = None

    @property
    def kind(self) -> str:
        """"human" (a realistic mesh) or "capsule" (the mannequin)."""
        return "capsule" if self.mesh is None else "human"

    @property
    def radii(self) -> np.ndarray:
        """(M,) capsule radii in metres, in SEGMENT_NAMES order."""
        if self.capsule_radii is not None:
            return np.asarray(self.capsule_radii, dtype=float)
        s = self.height_m / 1.75
        return np.array([r for *_, r in _SEGMENTS]) * s * self.build

    @property
    def leg_length_m(self) -> float:
        return float(self.bone_lengths[BONE_INDEX["thigh"]] + self.bone_lengths[BONE_INDEX["shin"]])


def bones_for_height(height_m: float, ratios=None) -> np.ndarray:
    """Bone lengths (10,) m for a standing height; ``ratios`` (10,) perturb proportions
    (1 = mean adult), then the vertical chain is rescaled so the height is exact."""
    b = MEAN_BONES_1P75 * (height_m / 1.75)
    if ratios is not None:
        b = b * np.asarray(ratios, dtype=float)
    vertical = sum(b[BONE_INDEX[n]] for n in _VERTICAL)
    target = height_m * (1.0 - ANKLE_HEIGHT_FRAC - CROWN_FRAC)
    k = target / vertical
    for n in _VERTICAL:
        b[BONE_INDEX[n]] *= k
    return b


_SKIN = ((0.95, 0.80, 0.69), (0.87, 0.67, 0.53), (0.72, 0.52, 0.38), (0.55, 0.38, 0.26), (0.36, 0.24, 0.16))


def sample_body(rng: np.random.Generator, height_range=(1.5, 1.95), height_m: float | None = None) -> BodySpec:
    """Draw a body: height uniform in ``height_range`` (unless given), limb ratios
    +-6% per bone (legs and arms vary together per side-symmetric bone), build 0.9-1.15."""
    lo, hi = height_range
    if not (1.0 <= lo <= hi <= 2.3):
        raise ValueError(f"height_range must satisfy 1.0 <= lo <= hi <= 2.3 m, got {height_range}")
    h = float(rng.uniform(lo, hi)) if height_m is None else float(height_m)
    ratios = 1.0 + rng.uniform(-0.06, 0.06, size=N_BONES)
    shirt = tuple(float(c) for c in rng.uniform(0.05, 0.95, size=3))
    trousers = tuple(float(c) for c in rng.uniform(0.05, 0.6, size=3))
    return BodySpec(
        height_m=h,
        bone_lengths=bones_for_height(h, ratios),
        build=float(rng.uniform(0.9, 1.15)),
        ankle_height_m=ANKLE_HEIGHT_FRAC * h,
        foot_length_m=0.145 * h / 1.75,
        skin_rgb=_SKIN[int(rng.integers(len(_SKIN)))],
        shirt_rgb=shirt,
        trousers_rgb=trousers,
    )


def body_capsules(joints3d, foot_dirs, spec: BodySpec):
    """Capsules of a posed body.

    Args:
        joints3d: (..., 17, 3) world metres (H36M order).
        foot_dirs: (..., 2, 3) unit horizontal forward direction of [right, left] foot.
        spec: the subject's body.

    Returns:
        a (..., M, 3), b (..., M, 3) segment end points (metres) and radius (M,) metres,
        M = len(SEGMENT_NAMES). A sphere has a == b.
    """
    j = np.asarray(joints3d, dtype=float)
    fd = np.asarray(foot_dirs, dtype=float)
    if j.shape[-2:] != (17, 3) or fd.shape[-2:] != (2, 3):
        raise ValueError(f"body_capsules: expected joints (..., 17, 3) and foot_dirs (..., 2, 3), got {j.shape}, {fd.shape}")
    pts = {n: j[..., i, :] for n, i in H.items()}
    pts["head_c"] = pts["neck"] + 0.45 * (pts["head"] - pts["neck"])
    r_foot = spec.radii[SEGMENT_NAMES.index("r_foot")]
    drop = np.array([0.0, 0.0, -max(spec.ankle_height_m - r_foot - 0.003, 0.0)])  # sole just above the floor
    pts["r_toe"] = pts["r_ankle"] + spec.foot_length_m * fd[..., 0, :] + drop
    pts["l_toe"] = pts["l_ankle"] + spec.foot_length_m * fd[..., 1, :] + drop
    hand = 0.085 * spec.height_m / 1.75
    for s in ("r", "l"):
        fore = pts[f"{s}_wrist"] - pts[f"{s}_elbow"]
        fore = fore / np.maximum(np.linalg.norm(fore, axis=-1, keepdims=True), 1e-9)
        pts[f"{s}_hand_tip"] = pts[f"{s}_wrist"] + hand * fore
    a = np.stack([pts[s[1]] for s in _SEGMENTS], axis=-2)
    b = np.stack([pts[s[2]] for s in _SEGMENTS], axis=-2)
    return a, b, spec.radii


def segment_distance(p1, q1, p2, q2):
    """Closest distance between segments [p1, q1] and [p2, q2], all (..., 3) -> (...)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    denom = a * e - b * b
    eps = 1e-12
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0, 1), 0.0)
    s = np.where(a > eps, s, 0.0)
    t = np.where(e > eps, (b * s + f) / np.maximum(e, eps), 0.0)
    # clamp t, then recompute s for the clamped t
    t_c = np.clip(t, 0, 1)
    s = np.where(a > eps, np.clip((b * t_c - c) / np.maximum(a, eps), 0, 1), 0.0)
    cp1 = p1 + s[..., None] * d1
    cp2 = p2 + t_c[..., None] * d2
    return np.linalg.norm(cp1 - cp2, axis=-1)


def capsule_clearance(caps_a, caps_b) -> np.ndarray:
    """Smallest surface-to-surface distance (T,) metres between two posed bodies (the
    output of :func:`body_capsules` for each); negative where the bodies interpenetrate."""
    a1, b1, r1 = caps_a
    a2, b2, r2 = caps_b
    d = segment_distance(a1[:, :, None], b1[:, :, None], a2[:, None, :], b2[:, None, :])
    return np.min(d - r1[:, None] - r2[None, :], axis=(1, 2))
