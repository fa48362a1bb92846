"""Realistic bodies: the ``anny`` parametric human (MakeHuman topology) bound to our rig.

A :class:`HumanMesh` is one subject's skinned triangle mesh in *our* rig's terms:

* the anny mesh for the subject's phenotype, in anny's rest pose (an A-pose), turned into
  our body frame (Z up, facing +Y, right = +X) with the pelvis at the origin: the *bind
  pose*;
* our rig's joints in that pose, read off anny's skeleton (``_JOINT_SOURCES``), so the
  subject's bone lengths are that body's bone lengths and the joints sit where that body's
  joints are;
* anny's skinning weights gathered onto our 20 rig joints (``ANNY_TO_RIG``: each anny bone
  adds its weight to the rig joint whose global frame carries that part of the body);
* the bind pose as local rig rotations (``bind_rotations``): each rig joint's global frame
  is the smallest rotation taking our rest ("totem") direction onto the bone's direction
  in the bind pose, so a motion keyed on our rig moves the mesh the way it moves the rig.

Skinning is linear blend skinning relative to the bind pose,
``v(t) = sum_j w_vj M_j(t) M_j(bind)^-1 v_bind`` with ``M_j = [G_j | p_j]`` our rig's
global joint transforms; the Blender studio builds the same armature (rest = bind pose)
with the same vertex groups, so the rendered body is the body the labels see.

anny (and torch) are imported only to build a body; built bodies are cached on disk per phenotype
(``~/.cache/flexstudio/bodies``, or ``$FLEXSTUDIO_CACHE``), so labels and renders of a
seen phenotype do not need anny, and a process builds the anny model at most once.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import threading
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from importlib import metadata, resources

import cv2
import numpy as np
import yaml
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from geometry.files import atomic_file
from geometry.kinematics import forward_kinematics_global, rigid_matrix
from geometry.rotations import matrix_to_quat, quat_identity, rotation_between
from geometry.skeleton import (H36M_JOINTS, N_RIG, RIG_INDEX, RIG_PARENTS, RIG_REST_DIR,
                               bone_lengths_from_joints, rig_to_h36m)

from .body import SEGMENT_NAMES, SEGMENT_RIG_BONE, BodySpec, body_capsules, segment_distance

#: bumped whenever the way a body is built changes (part of the cache key)
BODY_VERSION = 1
#: anny's rest frame (Z up, facing -Y, subject's left = +X) -> our body frame (facing +Y)
_R_BODY_ANNY = np.diag([-1.0, -1.0, 1.0])

#: anny bone -> the rig joint whose global frame carries that part of the body. Hands ride
#: on the elbow and the head on the neck, as in the capsule model (synth.body.SEGMENT_RIG_BONE):
#: wrists and the head joint are end effectors without a rotation of their own.
ANNY_TO_RIG: dict[str, str] = {"root": "pelvis", "spine05": "pelvis_spine", "spine04": "pelvis_spine",
                               "spine03": "pelvis_spine", "spine02": "spine", "spine01": "spine",
                               "neck01": "thorax", "neck02": "thorax", "neck03": "neck", "head": "neck",
                               "eye.L": "neck", "eye.R": "neck"}
for _a, _s in (("L", "l"), ("R", "r")):
    ANNY_TO_RIG.update({f"pelvis.{_a}": "pelvis", f"upperleg01.{_a}": f"{_s}_hip", f"upperleg02.{_a}": f"{_s}_hip",
                        f"lowerleg01.{_a}": f"{_s}_knee", f"lowerleg02.{_a}": f"{_s}_knee",
                        f"foot.{_a}": f"{_s}_ankle", f"clavicle.{_a}": f"thorax_{_s}",
                        f"shoulder01.{_a}": f"thorax_{_s}", f"upperarm01.{_a}": f"{_s}_shoulder",
                        f"upperarm02.{_a}": f"{_s}_shoulder", f"lowerarm01.{_a}": f"{_s}_elbow",
                        f"lowerarm02.{_a}": f"{_s}_elbow", f"wrist.{_a}": f"{_s}_elbow"})
_PREFIX_TO_RIG = {"toe": "ankle", "finger": "elbow", "metacarpal": "elbow"}

#: H36M joint -> the anny bone heads it is the mean of (bind pose). The head joint is set
#: separately: on the head bone's axis, CROWN_DEPTH_FRAC of the height under the crown.
_JOINT_SOURCES = {
    "pelvis": ("upperleg01.L", "upperleg01.R"),   # midpoint of the hip joints (our rig's pelvis)
    "r_hip": ("upperleg01.R",), "l_hip": ("upperleg01.L",),
    "r_knee": ("lowerleg01.R",), "l_knee": ("lowerleg01.L",),
    "r_ankle": ("foot.R",), "l_ankle": ("foot.L",),
    "spine": ("spine02",), "thorax": ("clavicle.L", "clavicle.R"), "neck": ("neck03",),
    "r_shoulder": ("upperarm01.R",), "l_shoulder": ("upperarm01.L",),
    "r_elbow": ("lowerarm01.R",), "l_elbow": ("lowerarm01.L",),
    "r_wrist": ("wrist.R",), "l_wrist": ("wrist.L",),
}
CROWN_DEPTH_FRAC = 0.012      # H36M "head" joint under the top of the skull (as synth.body.CROWN_FRAC)
HEIGHT_RANGE = (1.5, 1.95)    # standing heights we draw (metres), as the capsule bodies
_SKIN_TONES = ((0.95, 0.80, 0.69), (0.87, 0.67, 0.53), (0.72, 0.52, 0.38), (0.55, 0.38, 0.26),
               (0.36, 0.24, 0.16))


class HumanBodyError(RuntimeError):
    """A realistic body cannot be built (anny missing, unexpected model data)."""


@dataclass(frozen=True)
class Phenotype:
    """anny's phenotype parameters (each in [0, 1], see anny.models.phenotype) plus the
    standing height we asked for.

    gender: 0 male .. 1 female; age: 0.667 = 25 years, 1.0 = 90 years (anny's anchors);
    muscle, weight, proportions: 0.5 = average; height_m: target standing height, metres
    (anny's height parameter is solved for it, :func:`build_human`)."""

    gender: float
    age: float
    muscle: float
    weight: float
    proportions: float
    height_m: float

    def key(self) -> str:
        """Cache key: the parameters rounded to 1e-6, the body version and anny's version."""
        words = {k: round(float(v), 6) for k, v in asdict(self).items()}
        words["version"] = BODY_VERSION
        words["anny"] = _anny_version()
        return hashlib.sha1(json.dumps(words, sort_keys=True).encode()).hexdigest()[:16]


def sample_phenotype(rng: np.random.Generator, height_range=HEIGHT_RANGE) -> Phenotype:
    """A seeded adult: either sex (mostly clearly one), 20-60 years, varied builds."""
    lo, hi = height_range
    female = bool(rng.random() < 0.5)
    gender = float(rng.uniform(0.75, 1.0) if female else rng.uniform(0.0, 0.25))
    # women are drawn from the lower part of the height range, men from the upper part
    h = float(rng.uniform(lo, lo + 0.7 * (hi - lo)) if female else rng.uniform(lo + 0.3 * (hi - lo), hi))
    return Phenotype(gender=gender, age=float(rng.uniform(0.64, 0.84)), muscle=float(rng.uniform(0.25, 0.8)),
                     weight=float(rng.uniform(0.2, 0.75)), proportions=float(rng.uniform(0.3, 0.7)), height_m=h)


@dataclass(frozen=True, eq=False)
class HumanMesh:
    """A subject's mesh bound to our rig (see the module docstring). V vertices, F faces.

    Attributes:
        vertices_bind: (V, 3) metres, body frame, bind pose, pelvis at the origin.
        faces: (F, 3) int32 triangles (outward normals, one closed surface).
        uv: (F, 3, 2) texture coordinates of each face corner in [0, 1].
        weights: (V, N_RIG) skinning weights on our rig joints, rows sum to 1.
        bind_rotations: (N_RIG, 4) local rig quaternions wxyz of the bind pose.
        bone_lengths: (10,) metres, this body's bones.
        height_m: standing height (floor to crown) in our rest pose, metres.
        ankle_height_m: ankle joint above the sole when standing, metres.
        foot_length_m: ankle to toe tip along the foot, horizontal, metres.
        part: (V,) int8 anny body-part label (0 body, see PARTS).
        phenotype: what it was built from.
    """

    vertices_bind: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    weights: np.ndarray
    bind_rotations: np.ndarray
    bone_lengths: np.ndarray
    height_m: float
    ankle_height_m: float
    foot_length_m: float
    part: np.ndarray
    phenotype: Phenotype

    @property
    def n_vertices(self) -> int:
        return int(self.vertices_bind.shape[0])

    def bind_transforms(self) -> np.ndarray:
        """(N_RIG, 4, 4) M_j(bind): our rig's global joint transforms in the bind pose."""
        pos, G = forward_kinematics_global(self.bind_rotations, self.bone_lengths)
        return rigid_matrix(G, pos)

    def joints_rest(self) -> np.ndarray:
        """(N_RIG, 3) rig joint positions in our rest ("totem") pose, pelvis at the origin."""
        return forward_kinematics_global(quat_identity((N_RIG,)), self.bone_lengths)[0]

    def joints_bind(self) -> np.ndarray:
        """(N_RIG, 3) rig joint positions in the bind pose, metres."""
        return self.bind_transforms()[:, :3, 3]

    def skinning_matrices(self, rotations, root_pos) -> np.ndarray:
        """(T, N_RIG, 3, 4) ``M_j(t) M_j(bind)^-1`` for local rig rotations (T, R, 4) and the
        root path (T, 3) metres."""
        pos, G = forward_kinematics_global(np.asarray(rotations, float), self.bone_lengths,
                                           np.asarray(root_pos, float))
        return (rigid_matrix(G, pos) @ np.linalg.inv(self.bind_transforms()))[..., :3, :]

    def skin(self, rotations, root_pos, chunk: int = 32) -> np.ndarray:
        """Posed vertices (T, V, 3) world metres (linear blend skinning, as Blender's
        armature modifier does it)."""
        A = self.skinning_matrices(rotations, root_pos)          # (T, R, 3, 4)
        T = A.shape[0]
        out = np.empty((T, self.n_vertices, 3))
        vb = self.vertices_bind
        for t0 in range(0, T, chunk):
            blend = (self.weights @ A[t0:t0 + chunk].reshape(-1, N_RIG, 12)).reshape(-1, self.n_vertices, 3, 4)
            out[t0:t0 + chunk] = np.einsum("tvij,vj->tvi", blend[..., :3], vb) + blend[..., 3]
        return out

    def rest_vertices(self) -> np.ndarray:
        """(V, 3) the mesh skinned into our rig's rest ("totem") pose, pelvis at the origin."""
        return self.skin(quat_identity((1, N_RIG)), np.zeros((1, 3)))[0]

    def dominant_joint(self) -> np.ndarray:
        """(V,) the rig joint with the largest weight on each vertex."""
        return np.argmax(self.weights, axis=1)


#: anny segmentation labels we keep per vertex (0 = body)
PARTS = ("body", "head", "hand.R", "hand.L", "foot.L", "foot.R", "eye_cavity.L", "eye_cavity.R")


# ----------------------------------------------------------------------------------------
# building (needs anny)

_MODEL = None
_MODEL_LOCK = threading.Lock()


def _anny_version() -> str:
    try:
        return metadata.version("anny")
    except Exception:  # noqa: BLE001 - any failure means "not installed"
        return "none"


def _cache_dir() -> Path:
    root = os.environ.get("FLEXSTUDIO_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "flexstudio")
    return Path(root) / "bodies"


@contextlib.contextmanager
def _one_thread():
    """anny on one intra-op thread: the same bytes whatever the machine's core count."""
    import torch
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def _model():
    global _MODEL
    with _MODEL_LOCK:
        if _MODEL is None:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    import anny
                    from anny.paths import get_anny_cache_path
                    cache = Path(get_anny_cache_path())
                    if not cache.is_dir() or not any(cache.iterdir()):
                        print(f"building the anny body model's cache in {cache} (first use on this machine, "
                              "about a minute on 2 cores)...", file=sys.stderr, flush=True)
                    with _one_thread():
                        _MODEL = anny.Anny().double()
            except ImportError as e:
                raise HumanBodyError(f"realistic bodies need the 'anny' package ({e}); install the project "
                                     "with `make install`, or use --body capsule") from None
        return _MODEL


def _forward(model, ph: Phenotype, height_param: float):
    import torch
    with torch.no_grad(), _one_thread():
        out = model(phenotype_kwargs=dict(gender=ph.gender, age=ph.age, muscle=ph.muscle, weight=ph.weight,
                                          proportions=ph.proportions, height=height_param))
    verts = out["rest_vertices"][0].numpy().astype(np.float64)
    heads = out["rest_bone_poses"][0, :, :3, 3].numpy().astype(np.float64)
    return verts, heads


def _main_component(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) bool: vertices of the largest connected surface (drops eyeballs, teeth, tongue)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    _, lab = connected_components(g, directed=False)
    return lab == np.bincount(lab).argmax()


def _gather_weights(model, keep: np.ndarray) -> np.ndarray:
    """(V, N_RIG) anny's sparse weights summed onto our rig joints."""
    idx = model.vertex_bone_indices.numpy()[keep]
    w = model.vertex_bone_weights.numpy().astype(np.float64)[keep]
    labels = list(model.bone_labels)
    bone_to_rig = np.empty(len(labels), dtype=np.int64)
    for b, name in enumerate(labels):
        rig = ANNY_TO_RIG.get(name)
        if rig is None:
            stem, _, side = name.partition(".")
            prefix = next((p for p in _PREFIX_TO_RIG if stem.startswith(p)), None)
            if prefix is None or side not in ("L", "R"):
                raise HumanBodyError(f"anny bone {name!r} has no rig joint (synth.human.ANNY_TO_RIG)")
            rig = f"{side.lower()}_{_PREFIX_TO_RIG[prefix]}"
        bone_to_rig[b] = RIG_INDEX[rig]
    W = np.zeros((len(idx), N_RIG))
    np.add.at(W, (np.repeat(np.arange(len(idx)), idx.shape[1]), bone_to_rig[idx].ravel()), w.ravel())
    s = W.sum(1, keepdims=True)
    if np.any(s <= 0):
        raise HumanBodyError("anny mesh has vertices without skinning weights")
    return W / s


def _bind_pose(joints17: np.ndarray, feet_forward: np.ndarray):
    """Local rig rotations (R, 4) and bone lengths (10,) whose FK reproduces the bind-pose
    joints (17, 3) (pelvis at the origin). Each joint's global frame is the smallest
    rotation from our rest direction onto the bone; the pelvis frame has the hip axis as X
    and stays upright; ankles turn about Z only, so their Y is the foot's forward direction."""
    bl = bone_lengths_from_joints(joints17)
    J = {n: joints17[i] for i, n in enumerate(H36M_JOINTS)}
    child = {"r_hip": "r_knee", "r_knee": "r_ankle", "l_hip": "l_knee", "l_knee": "l_ankle",
             "pelvis_spine": "spine", "spine": "thorax", "thorax": "neck", "neck": "head",
             "thorax_l": "l_shoulder", "l_shoulder": "l_elbow", "l_elbow": "l_wrist",
             "thorax_r": "r_shoulder", "r_shoulder": "r_elbow", "r_elbow": "r_wrist"}
    at = {"pelvis_spine": "pelvis", "thorax_l": "thorax", "thorax_r": "thorax"}
    G = np.tile(np.eye(3), (N_RIG, 1, 1))
    x = J["r_hip"] - J["l_hip"]
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    z /= np.linalg.norm(z)
    G[RIG_INDEX["pelvis"]] = np.stack([x, np.cross(z, x), z], axis=1)
    for j, c in child.items():
        rest = RIG_REST_DIR[RIG_INDEX[c]]
        G[RIG_INDEX[j]] = rotation_between(rest, J[c] - J[at.get(j, j)])
    for side, f in zip(("r", "l"), feet_forward):
        G[RIG_INDEX[f"{side}_ankle"]] = rotation_between([0.0, 1.0, 0.0], [f[0], f[1], 0.0])
    for w in ("r_wrist", "l_wrist"):   # end effectors: keep the parent's frame
        G[RIG_INDEX[w]] = G[RIG_PARENTS[RIG_INDEX[w]]]
    G[RIG_INDEX["head"]] = G[RIG_INDEX["neck"]]
    local = np.empty_like(G)
    for j, p in enumerate(RIG_PARENTS):
        local[j] = G[j] if p < 0 else G[p].T @ G[j]
    return matrix_to_quat(local), bl


def build_human(ph: Phenotype, cache: bool = True) -> HumanMesh:
    """The bound mesh of phenotype ``ph`` (from the disk cache when present)."""
    path = _cache_dir() / f"{ph.key()}.npz"
    if cache and path.is_file():
        try:
            return _load(path, ph)
        except (OSError, ValueError, KeyError):
            pass  # a damaged cache entry is rebuilt
    mesh = _build(ph)
    if cache:
        try:
            _save(mesh, path)
        except OSError as e:  # a read-only home: work on, just without the cache
            warnings.warn(f"body cache {path.parent} is not writable ({e}); set FLEXSTUDIO_CACHE", stacklevel=2)
    return mesh


def _stature(verts: np.ndarray) -> float:
    return float(verts[:, 2].max() - verts[:, 2].min())


def _build(ph: Phenotype) -> HumanMesh:
    model = _model()
    labels = list(model.bone_labels)
    # anny's height parameter for the requested stature (monotonic): bisection on the A-pose
    # mesh's vertical extent, then the exact standing height is measured in our rest pose
    lo, hi = 0.0, 1.0
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if _stature(_forward(model, ph, mid)[0]) < ph.height_m:
            lo = mid
        else:
            hi = mid
    verts, heads = _forward(model, ph, 0.5 * (lo + hi))
    faces_all = model.get_triangular_faces().numpy().astype(np.int64)
    keep = _main_component(faces_all, len(verts))
    new_index = np.cumsum(keep) - 1
    face_keep = keep[faces_all].all(1)
    faces = new_index[faces_all[face_keep]].astype(np.int32)
    uv_all = model.texture_coordinates.numpy().astype(np.float64)
    uv = uv_all[model.face_texture_coordinate_indices.numpy()[face_keep]]
    W = _gather_weights(model, keep)
    part = _vertex_parts(uv, faces, int(keep.sum()))

    # into our body frame, then joints from anny's bone heads
    verts = verts[keep] @ _R_BODY_ANNY.T
    heads = heads @ _R_BODY_ANNY.T
    B = {n: heads[i] for i, n in enumerate(labels)}
    J = {h: np.mean([B[b] for b in src], axis=0) for h, src in _JOINT_SOURCES.items()}
    crown = verts[:, 2].max()
    J["head"] = np.array([B["head"][0], B["head"][1], crown - CROWN_DEPTH_FRAC * ph.height_m])
    origin = J["pelvis"].copy()
    verts = verts - origin
    joints17 = np.stack([J[n] - origin for n in H36M_JOINTS])
    feet = [B[f"toe3-1.{s}"] - B[f"foot.{s}"] for s in ("R", "L")]
    bind_rot, bones = _bind_pose(joints17, feet)

    # standing geometry is measured in our rest pose (the stance the motion library assumes)
    mesh = HumanMesh(vertices_bind=verts, faces=faces, uv=uv, weights=W, bind_rotations=bind_rot,
                     bone_lengths=bones, height_m=0.0, ankle_height_m=0.0, foot_length_m=0.0,
                     part=part, phenotype=ph)
    rest = mesh.rest_vertices()
    sole = rest[:, 2].min()
    ankle = mesh.joints_rest()[RIG_INDEX["r_ankle"]]
    foot = rest[(part == PARTS.index("foot.R"))] if np.any(part == PARTS.index("foot.R")) else rest
    return replace(mesh, height_m=float(rest[:, 2].max() - sole), ankle_height_m=float(ankle[2] - sole),
                   foot_length_m=float(foot[:, 1].max() - ankle[1]))


def _vertex_parts(uv: np.ndarray, faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) index into PARTS from anny's UV segmentation image (body where unlabelled)."""
    seg_dir = resources.files("anny") / "data" / "segmentation"
    colours = yaml.safe_load((seg_dir / "body_parts_segmentation.yaml").read_text())["colors"]
    img = cv2.imread(str(seg_dir / "body_parts_segmentation.png"), cv2.IMREAD_COLOR)[..., ::-1].astype(int)
    H, W = img.shape[:2]
    centre = uv.mean(1)                                    # (F, 2) per face
    px = np.clip((centre[:, 0] * (W - 1)).round().astype(int), 0, W - 1)
    py = np.clip(((1.0 - centre[:, 1]) * (H - 1)).round().astype(int), 0, H - 1)
    rgb = img[py, px]
    face_part = np.zeros(len(faces), np.int8)
    for k, name in enumerate(PARTS):
        if k and name in colours:
            face_part[np.all(np.abs(rgb - np.array(colours[name])) < 8, axis=1)] = k
    part = np.zeros(n_vertices, np.int8)
    for c in range(3):  # a vertex takes the label of any labelled face around it
        lab = face_part > 0
        part[faces[lab, c]] = face_part[lab]
    return part


_FIELDS = ("vertices_bind", "faces", "uv", "weights", "bind_rotations", "bone_lengths", "part")
_SCALARS = ("height_m", "ankle_height_m", "foot_length_m")


def _save(mesh: HumanMesh, path: Path):
    with atomic_file(path) as f:
        np.savez(f, **{k: getattr(mesh, k) for k in _FIELDS}, **{k: getattr(mesh, k) for k in _SCALARS})


def _load(path: Path, ph: Phenotype) -> HumanMesh:
    with np.load(path) as z:
        return HumanMesh(**{k: z[k] for k in _FIELDS}, **{k: float(z[k]) for k in _SCALARS}, phenotype=ph)


# ----------------------------------------------------------------------------------------
# a subject: phenotype, outfit, fitted capsules

_HAIR = ((0.08, 0.06, 0.05), (0.22, 0.14, 0.08), (0.45, 0.30, 0.16), (0.75, 0.62, 0.40), (0.55, 0.55, 0.55))
#: per scene: (sleeve choices, leg choices, gloves)
_OUTFITS = {"boxing": (("none", "short"), ("shorts",), True),
            "dance": (("short", "long"), ("long", "shorts"), False),
            "crossing": (("short", "long"), ("long",), False)}


def sample_look(rng: np.random.Generator, scene: str = "") -> dict:
    """A seeded outfit: colours in [0, 1] and garment cuts (what the texture paints)."""
    sleeves, legs, gloves = _OUTFITS.get(scene, (("short", "long"), ("long", "shorts"), False))
    return {
        "skin_rgb": _SKIN_TONES[int(rng.integers(len(_SKIN_TONES)))],
        "shirt_rgb": tuple(float(c) for c in rng.uniform(0.05, 0.95, size=3)),
        "trousers_rgb": tuple(float(c) for c in rng.uniform(0.05, 0.6, size=3)),
        "shoes_rgb": tuple(float(c) for c in rng.uniform(0.02, 0.9, size=3) * rng.uniform(0.2, 1.0)),
        "hair_rgb": _HAIR[int(rng.integers(len(_HAIR)))],
        "glove_rgb": ((0.7, 0.05, 0.05), (0.05, 0.1, 0.6), (0.08, 0.08, 0.08))[int(rng.integers(3))],
        "sleeves": str(sleeves[int(rng.integers(len(sleeves)))]),
        "legs": str(legs[int(rng.integers(len(legs)))]),
        "gloves": bool(gloves),
        "hair": ("short", "long", "shaved")[int(rng.choice(3, p=[0.55, 0.3, 0.15]))],
        "fabric_seed": int(rng.integers(2**31)),
    }


def fit_capsule_radii(mesh: HumanMesh) -> np.ndarray:
    """(M,) capsule radii (synth.body segments) fitted to the mesh in the rest pose: each
    vertex goes to the nearest segment carried by its dominant rig joint, and a segment's
    radius is the 95th percentile of its vertices' distances to the segment axis (the
    motion library's contact checks stay close to the surface without the torso's
    flat-front corners inflating every capsule); hands take the 60th percentile, as the
    fingers reach past the wrist-to-knuckles segment."""
    rest = mesh.rest_vertices()
    joints = rig_to_h36m(mesh.joints_rest())
    proto = BodySpec(height_m=mesh.height_m, bone_lengths=mesh.bone_lengths, build=1.0,
                     ankle_height_m=mesh.ankle_height_m, foot_length_m=mesh.foot_length_m)
    a, b, r0 = body_capsules(joints[None], np.array([[[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]]), proto)
    a, b = a[0], b[0]
    d = segment_distance(rest[:, None], rest[:, None], a[None], b[None])       # (V, M)
    carrier = np.array([RIG_INDEX[SEGMENT_RIG_BONE[n]] for n in SEGMENT_NAMES])
    dom = mesh.dominant_joint()
    allowed = carrier[None, :] == dom[:, None]
    seg = np.argmin(np.where(allowed, d, np.inf), axis=1)
    has = allowed.any(1)
    radii = r0.copy()
    for m in range(len(SEGMENT_NAMES)):
        sel = has & (seg == m)
        if sel.sum() >= 10:
            radii[m] = float(np.percentile(d[sel, m], 60 if SEGMENT_NAMES[m].endswith("hand") else 95))
    return radii


def sample_human_body(rng: np.random.Generator, scene: str = "") -> BodySpec:
    """A realistic subject: seeded phenotype and outfit, its mesh (built or from the cache),
    bone lengths and foot geometry from that mesh, and capsules fitted to it."""
    ph = sample_phenotype(rng)
    look = sample_look(rng, scene)
    mesh = build_human(ph)
    return BodySpec(height_m=mesh.height_m, bone_lengths=mesh.bone_lengths.copy(), build=1.0,
                    ankle_height_m=mesh.ankle_height_m, foot_length_m=mesh.foot_length_m,
                    skin_rgb=look["skin_rgb"], shirt_rgb=look["shirt_rgb"], trousers_rgb=look["trousers_rgb"],
                    mesh=mesh, capsule_radii=tuple(float(r) for r in fit_capsule_radii(mesh)), look=look)
