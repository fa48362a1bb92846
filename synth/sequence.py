"""A sequence = a scene filmed by a camera rig, with all its ground truth.

This is the one source of ground truth: the labels-only writer stores it as is and the
Blender renderer consumes the same object (bodies, motions, cameras) to make pixels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body import body_capsules
from .cameras import CameraRig, make_rig
from .mesh_visibility import compute_mesh_visibility, joint_depth_limits, skin_vertices
from .motion.library import Scene, scene_rng
from .visibility import compute_visibility


@dataclass
class Sequence:
    """Ground truth of one sequence. S subjects, C cameras, T frames, 17 H36M joints.

    joints3d_world (S, T, 17, 3) m; joints2d (S, C, T, 17, 2) px (NaN behind a camera);
    visibility (S, C, T, 17) uint8 (0 visible, 1 self-occluded, 2 other person, 3 out of
    frame); rotations (S, T, 20, 4) local rig quaternions wxyz; root_pos (S, T, 3) m;
    bone_lengths (S, 10) m; foot_contact (S, T, 2) bool [right, left]; bbox (S, C, T, 4)
    px xyxy of the body (its mesh's vertices, or its capsules for the mannequin) clipped
    to the image (NaN where no part is in view). With realistic bodies visibility comes
    from rays cast against the skinned meshes (synth.mesh_visibility), else the capsules.
    """

    scene: Scene
    cameras: CameraRig
    joints3d_world: np.ndarray
    joints2d: np.ndarray
    visibility: np.ndarray
    bbox: np.ndarray
    #: what the occlusion search asked for and got (``synth.difficulty``); None: not searched
    occlusion_search: dict | None = None
    #: appended to the folder name (e.g. the difficulty band), "" for none
    label: str = ""
    #: the folder name, replacing <scene>_s<seed>[_<label>] ("" for the default)
    name_override: str = ""

    @property
    def name(self) -> str:
        if self.name_override:
            return self.name_override
        return f"{self.scene.name}_s{self.scene.seed}" + (f"_{self.label}" if self.label else "")

    @property
    def rotations(self) -> np.ndarray:
        return np.stack([c.rotations for c in self.scene.clips])

    @property
    def root_pos(self) -> np.ndarray:
        return np.stack([c.root_pos for c in self.scene.clips])

    @property
    def bone_lengths(self) -> np.ndarray:
        return np.stack([c.bone_lengths for c in self.scene.clips])

    @property
    def foot_contact(self) -> np.ndarray:
        return np.stack([c.foot_contact for c in self.scene.clips])

    @property
    def has_meshes(self) -> bool:
        """Every subject has a realistic mesh (labels come from mesh ray casts)."""
        return all(b.mesh is not None for b in self.scene.bodies)

    def depth_limits(self) -> np.ndarray:
        """(S, 17) metres: each joint's skin depth for the mesh visibility rule."""
        return np.stack([joint_depth_limits(b.radii) for b in self.scene.bodies])

    def posed_vertices(self, s: int, t0: int = 0, t1: int | None = None) -> np.ndarray:
        """(t1 - t0, V, 3) world metres: subject s's skinned mesh over frames t0..t1-1."""
        return posed_vertices(self.scene, s, t0, t1)

    def capsules(self):
        """Per subject (a (T, M, 3), b (T, M, 3), radius (M,)) of the posed bodies."""
        return [body_capsules(self.joints3d_world[s], clip.foot_forward(), body)
                for s, (clip, body) in enumerate(zip(self.scene.clips, self.scene.bodies))]


def body_bbox(caps, rig: CameraRig) -> np.ndarray:
    """(C, T, 4) xyxy pixel box of one body's capsules seen by each camera, clipped to
    the image; NaN where the body is entirely outside the image or behind the camera."""
    a, b, r = caps
    pts = np.concatenate([a, b, 0.5 * (a + b)], axis=1)  # (T, 3M, 3)
    rad = np.concatenate([r, r, r])
    uv, depth = rig.project(pts)  # (C, T, 3M, 2), (C, T, 3M)
    f = rig.K[:, :, 0, 0][..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        pr = f * rad / depth
    ok = (depth > 1e-3) & np.isfinite(uv).all(-1)
    w, h = rig.image_size
    big = np.where(ok, 0.0, np.inf)
    x0 = np.min(np.where(ok, uv[..., 0] - pr, np.inf) + big, axis=-1)
    y0 = np.min(np.where(ok, uv[..., 1] - pr, np.inf) + big, axis=-1)
    x1 = np.max(np.where(ok, uv[..., 0] + pr, -np.inf) - big, axis=-1)
    y1 = np.max(np.where(ok, uv[..., 1] + pr, -np.inf) - big, axis=-1)
    box = np.stack([np.clip(x0, 0, w), np.clip(y0, 0, h), np.clip(x1, 0, w), np.clip(y1, 0, h)], -1)
    empty = ~((box[..., 2] > box[..., 0]) & (box[..., 3] > box[..., 1]) & np.isfinite(box).all(-1))
    box[empty] = np.nan
    return box


def posed_vertices(scene: Scene, s: int, t0: int = 0, t1: int | None = None) -> np.ndarray:
    """(t1 - t0, V, 3) world metres: subject s's mesh skinned by its clip (linear blend
    skinning relative to the bind pose, synth.human)."""
    mesh, clip = scene.bodies[s].mesh, scene.clips[s]
    if mesh is None:
        raise ValueError(f"subject {s} has no mesh (capsule body)")
    f = slice(t0, clip.n_frames if t1 is None else t1)
    A = mesh.skinning_matrices(clip.rotations[f], clip.root_pos[f])
    return skin_vertices(mesh.vertices_bind, mesh.weights, A)


#: scenes whose rig puts one camera on the line through the pair (over-the-shoulder)
OVER_THE_SHOULDER = {"boxing"}


def build_sequence(scene: Scene, n_cams: int, image_size=(640, 480), distortion: bool = False,
                   rig_difficulty: float = 0.0, rig_axis_pull: float = 0.0, rig_stream=(),
                   rig: CameraRig | None = None) -> Sequence:
    """Film ``scene`` with a seeded rig of ``n_cams`` moving cameras and compute labels.

    rig_difficulty, rig_axis_pull: the rig's occlusion knobs (``synth.cameras.make_rig``);
    rig_stream: extra words of the rig's random stream (a search attempt); both default to
    the plain rig, so existing commands reproduce their files. ``rig``: film with these
    cameras instead (a user's rig, synth.rig_twin); the other rig arguments are then unused."""
    joints = np.stack([c.joints3d() for c in scene.clips])  # (S, T, 17, 3)
    if rig is None:
        rig = make_rig(n_cams, joints, scene.fps, image_size=image_size,
                       rng=scene_rng(scene.name, scene.seed, "cameras", n_cams, *rig_stream), distortion=distortion,
                       along_pair_axis=scene.name in OVER_THE_SHOULDER, difficulty=rig_difficulty,
                       axis_pull=rig_axis_pull)
    uv, _ = rig.project(joints)  # (C, S, T, 17, 2)
    joints2d = np.moveaxis(uv, 0, 1)
    seq = Sequence(scene=scene, cameras=rig, joints3d_world=joints, joints2d=joints2d,
                   visibility=np.zeros(joints2d.shape[:-1], np.uint8), bbox=np.zeros(joints2d.shape[:3] + (4,)))
    if seq.has_meshes:
        S = len(scene.bodies)
        skin = [lambda t0, t1, s=s: posed_vertices(scene, s, t0, t1) for s in range(S)]
        seq.visibility, seq.bbox = compute_mesh_visibility(
            joints, skin, [b.mesh.faces for b in scene.bodies], rig.K, rig.R, rig.t, rig.dist, rig.image_size,
            depth_limits=seq.depth_limits(), with_bbox=True)
        return seq
    caps = seq.capsules()
    seq.visibility = compute_visibility(joints, caps, rig.K, rig.R, rig.t, rig.dist, rig.image_size)
    seq.bbox = np.stack([body_bbox(c, rig) for c in caps])
    return seq
