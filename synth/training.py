"""Training samples for FLEX drawn from the labels-only generator.

A *pool* of generated sequences (every scene of the motion library with fresh seeds, and
BVH clips retargeted onto random bodies) is sampled into windows: one subject, a random
subset of 1-6 of the sequence's moving cameras in random order, 2D from the simulated
detector (synth.detector_sim, the same module the evaluator uses) or exact 2D, and the
3D targets in each camera's frame. Everything is numpy; flex.train turns it into tensors.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geometry.camera import camera_to_subject, subject_frame_rotation
from geometry.rotations import matrix_to_quat, quat_to_matrix

from .motion.library import SCENES, Scene, make_scene, scene_rng
from .sequence import build_sequence
from .seeds import train_seed


@dataclass
class PoolSequence:
    """Ground truth of one generated sequence (S subjects, C cameras, T frames)."""

    name: str
    joints2d: np.ndarray       # (S, C, T, 17, 2) px
    visibility: np.ndarray     # (S, C, T, 17)
    joints3d: np.ndarray       # (S, T, 17, 3) world m
    rotations: np.ndarray      # (S, T, 20, 4)
    bones: np.ndarray          # (S, 10)
    contact: np.ndarray        # (S, T, 2)
    K: np.ndarray              # (C, T, 3, 3)
    R: np.ndarray              # (C, T, 3, 3)
    t: np.ndarray              # (C, T, 3)
    fps: float


def generate(scene: str, seed: int, n_frames: int, n_cams: int, fps: float = 25.0,
             bvh: str | Path | None = None, rig_knobs: bool = False, body: str = "capsule") -> PoolSequence:
    """One pool sequence; with ``bvh`` subject 0 performs that clip (random start).

    body: the bodies' model (synth.motion.library.BODIES). FLEX's pool uses the capsule
    bodies by default: the shipped weights were trained on their proportions, and the pool
    only needs joints and visibility (mesh ray casts would cost ~2 s per sequence).

    rig_knobs: half of the sequences get random occlusion knobs of the rig
    (``make_rig``'s ``difficulty`` and ``axis_pull``, uniform in [-1, 1], seeded by
    (scene, seed)), so the model also sees the high, loosely framed and the eye-level,
    tightly framed rigs the occlusion bands of ``synth.difficulty`` use."""
    if bvh is None:
        sc = make_scene(scene, seed, n_frames, fps, body=body)
    else:
        from .motion.bvh import retarget
        base = make_scene(scene, seed, n_frames, fps, body=body)
        rng = scene_rng(scene, seed, "bvh-offset")
        clip = retarget(bvh, base.bodies[0].bone_lengths, fps=fps, ankle_height=base.bodies[0].ankle_height_m,
                        name=f"bvh:{Path(bvh).name}")
        start = int(rng.integers(0, max(1, clip.n_frames - n_frames)))
        idx = np.minimum(np.arange(start, start + n_frames), clip.n_frames - 1)
        clip.rotations, clip.root_pos, clip.foot_contact = clip.rotations[idx], clip.root_pos[idx], clip.foot_contact[idx]
        # keep the partner 1.5-3 m away from the BVH subject's mean position
        other = base.clips[1]
        shift = clip.root_pos[:, :2].mean(0) - other.root_pos[:, :2].mean(0) + rng.uniform(1.5, 3.0) * _unit2(rng)
        other.root_pos[:, :2] += shift
        sc = Scene(name=scene, seed=seed, fps=fps, bodies=base.bodies, clips=[clip, other], info={"bvh": str(bvh)})
    d = p = 0.0
    if rig_knobs:
        krng = scene_rng(scene, seed, "rig-knobs")
        if krng.random() < 0.5:
            d, p = (float(v) for v in krng.uniform(-1.0, 1.0, 2))
    seq = build_sequence(sc, n_cams, rig_difficulty=d, rig_axis_pull=p)
    cam = seq.cameras
    return PoolSequence(name=f"{seq.name}" + (f"+{Path(bvh).stem}" if bvh else ""), joints2d=seq.joints2d,
                        visibility=seq.visibility, joints3d=seq.joints3d_world, rotations=seq.rotations,
                        bones=seq.bone_lengths, contact=seq.foot_contact, K=cam.K, R=cam.R, t=cam.t, fps=fps)


def _unit2(rng):
    a = rng.uniform(0, 2 * np.pi)
    return np.array([np.cos(a), np.sin(a)])


def sample_window(ps: PoolSequence, rng: np.random.Generator, window: int, n_views: int,
                  detector: str = "sim", noise_scale: float = 1.0, subject: int | None = None,
                  start: int | None = None, views=None, noise=None) -> dict:
    """One training example (numpy), from a random subject / window / view subset.

    Returns kp (V, W, 17, 3) px + confidence; joints_cam (V, W, 17, 3) root-relative metres
    in each camera frame; joints_subj (V, W, 17, 3) the same in each view's subject-centred
    frame (geometry.camera.subject_frame_rotation: the camera turned to look at the root;
    FLEX's target frame); R_subj (V, W, 3, 3) camera -> subject-centred frame;
    root_quat_subj (V, W, 4) root rotation in the subject-centred frame; log_zf (V, W)
    log(root depth / focal length); root_cam (V, W, 3) root position in camera frame (m);
    K_cam (V, W, 3, 3) intrinsics (for reporting only, never a network input);
    rotations (W, 20, 4); bones (10,); contact (W, 2).

    ``noise``: the simulated detector's DetectorNoise before ``noise_scale`` (default: the
    ``ideal`` profile, the one the shipped weights were trained with).
    """
    S, C, T = ps.visibility.shape[:3]
    s = int(rng.integers(S)) if subject is None else subject
    t0 = int(rng.integers(0, T - window + 1)) if start is None else start
    v = rng.permutation(C)[:n_views] if views is None else np.asarray(views)
    sl = slice(t0, t0 + window)
    j2 = ps.joints2d[:, v, sl]
    vis = ps.visibility[:, v, sl]
    if detector == "sim":
        from .detector_sim import DetectorNoise, simulate_detections
        kp_all = simulate_detections(j2, vis, rng, (DetectorNoise() if noise is None else noise).scaled(noise_scale))
    else:
        from .detector_sim import oracle_detections
        kp_all = oracle_detections(j2, vis)
    kp = kp_all[s]
    X = ps.joints3d[s, sl]  # (W, 17, 3)
    R, tt, K = ps.R[v, sl], ps.t[v, sl], ps.K[v, sl]  # (V, W, ...)
    Xc = np.einsum("vwij,wnj->vwni", R, X) + tt[:, :, None, :]
    root_cam = Xc[:, :, 0].copy()
    joints_cam = Xc - root_cam[:, :, None]
    G0 = quat_to_matrix(ps.rotations[s, sl, 0])  # (W, 3, 3) root orientation in the world
    R_subj = subject_frame_rotation(root_cam)  # (V, W, 3, 3)
    joints_subj = camera_to_subject(joints_cam, R_subj)
    root_quat_subj = matrix_to_quat(np.einsum("vwij,vwjk,wkl->vwil", R_subj, R, G0))
    log_zf = np.log(np.maximum(root_cam[..., 2], 1e-3) / K[..., 0, 0])
    return {"kp": kp.astype(np.float32), "joints_cam": joints_cam.astype(np.float32),
            "joints_subj": joints_subj.astype(np.float32), "R_subj": R_subj.astype(np.float32),
            "root_quat_subj": root_quat_subj.astype(np.float32), "log_zf": log_zf.astype(np.float32),
            "root_cam": root_cam.astype(np.float32), "K_cam": K.astype(np.float32), "rotations": ps.rotations[s, sl].astype(np.float32),
            "bones": ps.bones[s].astype(np.float32), "contact": ps.contact[s, sl].astype(np.float32)}


class Pool:
    """A refreshable pool of generated sequences for on-the-fly training data."""

    def __init__(self, size: int, n_frames: int, seed: int, bvh_files=(), p_bvh: float = 0.35,
                 train_index_range=(0, 10_000), n_cams: int = 6, progress: bool = True, rig_knobs: bool = False,
                 human_share: float = 0.0, noise_profile: str = "ideal"):
        """human_share: share of the sequences with realistic bodies (synth.human: their
        proportions, their mesh visibility); the rest use the capsule mannequins. At 0 the
        pool's random stream is the one of earlier versions. noise_profile: the simulated
        detector's profile (synth.detector_sim.PROFILE_NAMES; default ideal).

        Sequence seeds are ``synth.seeds.train_seed(i)`` for i drawn in ``train_index_range``:
        the training namespace, which no user, validation or test seed can reach."""
        self.n_frames, self.n_cams, self.p_bvh, self.rig_knobs = n_frames, n_cams, p_bvh, rig_knobs
        self.human_share = float(human_share)
        from .detector_sim import detector_profile
        self.noise = detector_profile(noise_profile)
        self.bvh_files = [str(f) for f in bvh_files]
        self.rng = np.random.default_rng(seed)
        self.train_index_range = train_index_range
        from tqdm import tqdm
        self.items = [self._new() for _ in tqdm(range(size), desc="generating training pool", disable=not progress)]

    def _new(self) -> PoolSequence:
        scene = str(self.rng.choice(sorted(SCENES)))
        seed = train_seed(int(self.rng.integers(*self.train_index_range)))
        bvh = None
        if self.bvh_files and self.rng.random() < self.p_bvh:
            bvh = self.bvh_files[int(self.rng.integers(len(self.bvh_files)))]
        body = "human" if self.human_share > 0 and self.rng.random() < self.human_share else "capsule"
        return generate(scene, seed, self.n_frames, self.n_cams, bvh=bvh, rig_knobs=self.rig_knobs, body=body)

    def refresh(self, n: int = 1):
        for _ in range(n):
            self.items[int(self.rng.integers(len(self.items)))] = self._new()

    def batch(self, batch: int, window: int, n_views: int, p_sim: float = 0.8) -> dict:
        out = []
        for _ in range(batch):
            ps = self.items[int(self.rng.integers(len(self.items)))]
            det = "sim" if self.rng.random() < p_sim else "gt"
            out.append(sample_window(ps, self.rng, window, n_views, detector=det,
                                     noise_scale=float(self.rng.uniform(0.5, 1.5)), noise=self.noise))
        return {k: np.stack([o[k] for o in out]) for k in out[0]}


def split_bvh_files(folder, every: int = 6):
    """All .bvh files under ``folder`` sorted by path, split into (train, held_out): every
    ``every``-th file is held out for validation (deterministic)."""
    files = sorted(Path(folder).rglob("*.bvh"))
    if not files:
        raise FileNotFoundError(f"no .bvh files under {folder}")
    held = files[::every]
    return [f for f in files if f not in held], held
