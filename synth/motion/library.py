"""The motion library: named two-person scenes, seeded, plus BVH replacement."""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..body import BodySpec, sample_body
from ..human import sample_human_body
from . import boxing, crossing, dance
from .retarget import retarget
from .clip import MotionClip

SCENES = {
    "boxing": boxing.generate,
    "dance": dance.generate,
    "crossing": crossing.generate,
}


#: body models: realistic anny meshes (default) or the capsule mannequin
BODIES = ("human", "capsule")


class SceneError(ValueError):
    """A scene request that cannot be satisfied (unknown name, bad length...)."""


def scene_rng(scene: str, seed: int, *stream) -> np.random.Generator:
    """Independent generator for (scene, seed, *stream), stable across runs and machines
    (a name hash from zlib.crc32, not Python's salted hash())."""
    words = [zlib.crc32(scene.encode()), int(seed)] + [zlib.crc32(str(s).encode()) for s in stream]
    return np.random.default_rng(np.random.SeedSequence(words))


@dataclass
class Scene:
    """Two subjects' bodies and motions, and what the generator decided."""

    name: str
    seed: int
    fps: float
    bodies: list[BodySpec]
    clips: list[MotionClip]
    info: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.clips[0].n_frames


def make_scene(scene: str, seed: int, n_frames: int, fps: float, bvh: list[str | Path] | None = None,
               body: str = "human", bvh_map: dict | None = None) -> Scene:
    """Generate scene ``scene`` with ``seed``.

    body: "human" (realistic anny bodies, synth.human) or "capsule" (the mannequin; the
    same bytes as before realistic bodies existed).

    bvh: up to two BVH files; file k replaces subject k's procedural motion (retargeted
    onto that subject's body, resampled to ``fps``, trimmed or padded by holding the last
    frame to ``n_frames``). The other subject keeps its procedural motion. bvh_map: joint
    map for the BVH files (synth.motion.retarget.load_bvh_map); None = automatic.
    """
    if scene not in SCENES:
        raise SceneError(f"unknown scene {scene!r}; choose one of: {', '.join(SCENES)}")
    if n_frames < 2:
        raise SceneError(f"frames must be >= 2, got {n_frames}")
    if not (1.0 <= fps <= 240.0):
        raise SceneError(f"fps must be in [1, 240], got {fps}")
    bvh = list(bvh or [])
    if len(bvh) > 2:
        raise SceneError(f"at most two BVH files (one per subject), got {len(bvh)}")
    if body not in BODIES:
        raise SceneError(f"unknown body {body!r}; choose one of: {', '.join(BODIES)}")
    if body == "capsule":
        bodies = [sample_body(scene_rng(scene, seed, "body", k)) for k in range(2)]
    else:
        bodies = [sample_human_body(scene_rng(scene, seed, "human", k), scene) for k in range(2)]
    bodies = _distinct_looks(bodies)
    clips, info = SCENES[scene](scene_rng(scene, seed, "motion"), bodies, n_frames, float(fps))
    retargeted = {}
    for k, path in enumerate(bvh):
        clip = retarget(path, bodies[k].bone_lengths, fps=float(fps), ankle_height=bodies[k].ankle_height_m,
                        name=f"bvh:{Path(path).name}", joint_map=bvh_map)
        retargeted[k] = _fit_length(clip, n_frames)
        info.setdefault("bvh", {})[k] = str(path)
    if retargeted:
        # move the BVH subject(s) to where the procedural ones started; two files move by one
        # common offset, so a pair captured together (CMU salsa) keeps its spacing
        ks = sorted(retargeted)
        offset = (np.mean([clips[k].root_pos[0, :2] for k in ks], axis=0)
                  - np.mean([retargeted[k].root_pos[0, :2] for k in ks], axis=0))
        for k in ks:
            retargeted[k].root_pos[:, :2] += offset
            clips[k] = retargeted[k]
    return Scene(name=scene, seed=int(seed), fps=float(fps), bodies=bodies, clips=clips, info=info)


def _distinct_looks(bodies: list[BodySpec]) -> list[BodySpec]:
    """Make the second subject's shirt clearly different from the first's (RGB distance
    >= 0.5), so a person can tell the two apart in every view."""
    a, b = np.array(bodies[0].shirt_rgb), np.array(bodies[1].shirt_rgb)
    if np.linalg.norm(a - b) < 0.5:
        b = np.clip(1.0 - a, 0.05, 0.95)
        if np.linalg.norm(a - b) < 0.5:  # a mid-grey first shirt: go dark or light
            b = np.full(3, 0.1 if a.mean() > 0.5 else 0.9)
        b = tuple(float(v) for v in b)
        look = None if bodies[1].look is None else {**bodies[1].look, "shirt_rgb": b}
        bodies = [bodies[0], replace(bodies[1], shirt_rgb=b, look=look)]
    return bodies


def _fit_length(clip: MotionClip, n_frames: int) -> MotionClip:
    """Trim, or pad by holding the last frame, to exactly n_frames."""
    T = clip.n_frames
    idx = np.minimum(np.arange(n_frames), T - 1)
    return MotionClip(rotations=clip.rotations[idx], root_pos=clip.root_pos[idx].copy(),
                      bone_lengths=clip.bone_lengths, foot_contact=clip.foot_contact[idx],
                      fps=clip.fps, name=clip.name, meta=dict(clip.meta))
