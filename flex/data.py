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

from geometry.camera import camera_to_subject, subject_frame_rotation, world_to_cam
from geometry.progress import progress_bar
from geometry.rotations import matrix_to_quat, quat_to_matrix

from synth.detector_sim import (DetectorNoise, detector_profile, keypoint_offsets, oracle_detections, simulate_detections,
                                simulate_sequence)
from synth.motion.retarget import bvh_to_h36m, retarget
from synth.cameras import studio_rig
from synth.motion.library import SCENES, Scene, make_scene, scene_rng
from synth.seeds import train_seed
from synth.sequence import build_sequence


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


#: retargeting source joints (axes, units, resampling, twist hints) per (file, fps): the
#: body-independent part of retargeting, computed once per clip for a training run
_SOURCE_CACHE: dict = {}


def _source(path, fps: float):
    key = (str(path), float(fps))
    if key not in _SOURCE_CACHE:
        _SOURCE_CACHE[key] = bvh_to_h36m(path, fps)
    return _SOURCE_CACHE[key]


def _as_files(bvh) -> tuple:
    if bvh is None:
        return ()
    if isinstance(bvh, (str, Path)):
        return (str(bvh),)
    files = tuple(str(f) for f in bvh)
    if len(files) > 2:
        raise ValueError(f"at most two BVH files (one per subject), got {len(files)}")
    return files


#: two single clips put in one scene: their pelvises stay at least this far apart (m)
MIN_SEPARATION_M = 0.8


def generate(scene: str, seed: int, n_frames: int, n_cams: int, fps: float = 25.0,
             bvh=None, rig_knobs: bool = False, body: str = "capsule", pair: bool = False,
             min_frames: int | None = None, studio: bool = False) -> PoolSequence:
    """One pool sequence; with ``bvh`` (a file or up to two, one per subject) subject k
    performs clip k from a random start.

    pair: the two clips were captured together (CMU salsa 60_NN / 61_NN): one start, one
    common offset, so the couple keeps its spacing. Otherwise a second clip is placed
    1.5-3 m from the first (further, in 0.5 m steps, until their pelvises stay
    ``MIN_SEPARATION_M`` apart over the sequence); with one clip the procedural partner is
    placed so. min_frames: a clip shorter than ``n_frames`` gives a sequence of its own
    length (at least ``min_frames``; past its end the last frame is held) instead of a
    held pose filling ``n_frames``; None = always ``n_frames``.

    body: the bodies' model (synth.motion.library.BODIES). FLEX's pool uses the capsule
    bodies by default: the shipped weights were trained on their proportions, and the pool
    only needs joints and visibility (mesh ray casts would cost ~2 s per sequence).

    rig_knobs: half of the sequences get random occlusion knobs of the rig
    (``make_rig``'s ``difficulty`` and ``axis_pull``, uniform in [-1, 1], seeded by
    (scene, seed)), so the model also sees the high, loosely framed and the eye-level,
    tightly framed rigs the occlusion bands of ``synth.difficulty`` use.

    studio: film with a calibrated lab's static rig instead (``synth.cameras.studio_rig``:
    fixed, high cameras looking down, landscape or portrait frames; seeded by (scene,
    seed)); ``rig_knobs`` is then unused."""
    files = _as_files(bvh)
    if not files:
        sc = make_scene(scene, seed, n_frames, fps, body=body)
    else:
        rng = scene_rng(scene, seed, "bvh-offset")
        sources = [_source(f, fps) for f in files]
        n_src = min(len(s.joints17) for s in sources)
        n = n_frames if min_frames is None else max(min(n_frames, n_src), int(min_frames))
        base = make_scene(scene, seed, n, fps, body=body)
        clips = []
        start = int(rng.integers(0, max(1, n_src - n)))
        for k, (f, src) in enumerate(zip(files, sources)):
            clip = retarget(src, base.bodies[k].bone_lengths, fps=fps, ankle_height=base.bodies[k].ankle_height_m,
                            name=f"bvh:{Path(f).name}")
            s0 = start if (pair or k == 0) else int(rng.integers(0, max(1, clip.n_frames - n)))
            idx = np.minimum(np.arange(s0, s0 + n), clip.n_frames - 1)
            clip.rotations, clip.root_pos, clip.foot_contact = clip.rotations[idx], clip.root_pos[idx], clip.foot_contact[idx]
            clips.append(clip)
        if len(clips) == 1:
            clips.append(base.clips[1])
        if not pair:
            # the second subject (procedural or another clip) 1.5-3 m from the first, further
            # until the two pelvises keep MIN_SEPARATION_M apart
            other = clips[1]
            d, u = rng.uniform(1.5, 3.0), _unit2(rng)
            base_shift = clips[0].root_pos[:, :2].mean(0) - other.root_pos[:, :2].mean(0)
            for _ in range(8):
                gap = np.linalg.norm(clips[0].root_pos[:, :2] - (other.root_pos[:, :2] + base_shift + d * u), axis=-1)
                if gap.min() >= MIN_SEPARATION_M:
                    break
                d += 0.5
            other.root_pos[:, :2] += base_shift + d * u
        sc = Scene(name=scene, seed=seed, fps=fps, bodies=base.bodies, clips=clips,
                   info={"bvh": list(files), "pair": bool(pair)})
    d = p = 0.0
    if rig_knobs and not studio:
        krng = scene_rng(scene, seed, "rig-knobs")
        if krng.random() < 0.5:
            d, p = (float(v) for v in krng.uniform(-1.0, 1.0, 2))
    if studio:
        joints = np.stack([c.joints3d() for c in sc.clips])
        rig = studio_rig(n_cams, joints, fps, scene_rng(scene, seed, "studio-rig"))
        seq = build_sequence(sc, n_cams, rig=rig)
    else:
        seq = build_sequence(sc, n_cams, rig_difficulty=d, rig_axis_pull=p)
    cam = seq.cameras
    tag = "".join(f"+{Path(f).stem}" for f in files)
    return PoolSequence(name=f"{seq.name}{tag}", joints2d=seq.joints2d,
                        visibility=seq.visibility, joints3d=seq.joints3d_world, rotations=seq.rotations,
                        bones=seq.bone_lengths, contact=seq.foot_contact, K=cam.K, R=cam.R, t=cam.t, fps=fps)


def _unit2(rng):
    a = rng.uniform(0, 2 * np.pi)
    return np.array([np.cos(a), np.sin(a)])


def sample_window(ps: PoolSequence, rng: np.random.Generator, window: int, n_views: int,
                  detector: str = "sim", noise_scale: float = 1.0, subject: int | None = None,
                  start: int | None = None, views=None, noise=None, offsets=None) -> dict:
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
    ``ideal`` profile, the one the shipped weights were trained with). ``offsets``: where
    the imitated detector aims (``synth.detector_sim.keypoint_offsets``, (17, 3) m), None:
    at the rig's joints. With offsets or a shared 3D error (``noise.shared_3d_m``) the 2D
    comes from ``simulate_sequence``, as in the evaluator: the network sees BlazePose-like
    keypoints and learns the rig's joints from them; otherwise from
    ``simulate_detections`` (the random stream of earlier versions).
    """
    S, C, T = ps.visibility.shape[:3]
    s = int(rng.integers(S)) if subject is None else subject
    t0 = int(rng.integers(0, T - window + 1)) if start is None else start
    v = rng.permutation(C)[:n_views] if views is None else np.asarray(views)
    sl = slice(t0, t0 + window)
    j2 = ps.joints2d[:, v, sl]
    vis = ps.visibility[:, v, sl]
    if detector == "sim":
        noise = (DetectorNoise() if noise is None else noise).scaled(noise_scale)
        if offsets is not None or np.any(np.asarray(noise.shared_3d_m) > 0):
            gt_w = {"rotations": ps.rotations[:, sl], "bone_lengths": ps.bones, "root_pos": ps.joints3d[:, sl, 0],
                    "joints2d": j2, "visibility": vis}
            kp_all = simulate_sequence(gt_w, {"K": ps.K[v, sl], "R": ps.R[v, sl], "t": ps.t[v, sl]}, rng, noise, offsets)
        else:
            kp_all = simulate_detections(j2, vis, rng, noise)
    else:
        kp_all = oracle_detections(j2, vis)
    kp = kp_all[s]
    X = ps.joints3d[s, sl]  # (W, 17, 3)
    R, tt, K = ps.R[v, sl], ps.t[v, sl], ps.K[v, sl]  # (V, W, ...)
    Xc = world_to_cam(X[None], R, tt)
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
                 human_share: float = 0.0, noise_profile: str = "ideal", p_second: float = 0.0,
                 min_frames: int | None = None, studio_share: float = 0.0):
        """human_share: share of the sequences with realistic bodies (synth.human: their
        proportions, their mesh visibility); the rest use the capsule mannequins. At 0 the
        pool's random stream is the one of earlier versions. noise_profile: the simulated
        detector's profile (synth.detector_sim.PROFILE_NAMES; default ideal).

        Real motion: a sequence performs a clip of ``bvh_files`` with probability
        ``p_bvh`` (subject 0). A clip with a partner captured with it (:func:`partner_of`,
        CMU salsa pairs) brings its partner as subject 1 (either may be subject 0); else,
        with probability ``p_second``, subject 1 performs another random clip (two single
        clips composed into one scene, kept apart, see :func:`generate`), otherwise its
        procedural motion. At p_second = 0 and no pairs in ``bvh_files`` the random stream
        is the one of earlier versions. min_frames: see :func:`generate`. studio_share:
        share of the sequences filmed by a lab's static rig (:func:`generate`'s ``studio``);
        at 0 the random stream is the one of earlier versions.

        Sequence seeds are ``synth.seeds.train_seed(i)`` for i drawn in ``train_index_range``:
        the training namespace, which no user, validation or test seed can reach."""
        self.n_frames, self.n_cams, self.p_bvh, self.rig_knobs = n_frames, n_cams, p_bvh, rig_knobs
        self.p_second, self.min_frames = float(p_second), min_frames
        self.human_share = float(human_share)
        self.studio_share = float(studio_share)
        self.noise = detector_profile(noise_profile)
        self.offsets = keypoint_offsets(noise_profile)
        self.bvh_files = [str(f) for f in bvh_files]
        listed = set(self.bvh_files)
        self.partners = {f: str(q) for f in self.bvh_files if (q := partner_of(f)) is not None and str(q) in listed}
        self.rng = np.random.default_rng(seed)
        self.train_index_range = train_index_range
        self.items = [self._new() for _ in progress_bar(range(size), desc="generating training pool", disable=not progress)]

    def _new(self) -> PoolSequence:
        """A new sequence; one where a subject's root comes closer than ``MIN_DEPTH_M`` to
        a camera's image plane or behind it (a long real walk leaving the rig) is drawn
        again, at most 6 times, then a procedural one is taken."""
        for _ in range(6):
            ps = self._draw(allow_bvh=True)
            if roots_in_front(ps):
                return ps
        return self._draw(allow_bvh=False)

    def _draw(self, allow_bvh: bool) -> PoolSequence:
        scene = str(self.rng.choice(sorted(SCENES)))
        seed = train_seed(int(self.rng.integers(*self.train_index_range)))
        bvh, pair = None, False
        if allow_bvh and self.bvh_files and self.rng.random() < self.p_bvh:
            first = self.bvh_files[int(self.rng.integers(len(self.bvh_files)))]
            bvh = (first,)
            if first in self.partners:
                pair = True
                bvh = (first, self.partners[first]) if self.rng.random() < 0.5 else (self.partners[first], first)
            elif self.p_second > 0 and self.rng.random() < self.p_second:
                bvh = (first, self.bvh_files[int(self.rng.integers(len(self.bvh_files)))])
        body = "human" if self.human_share > 0 and self.rng.random() < self.human_share else "capsule"
        studio = self.studio_share > 0 and self.rng.random() < self.studio_share
        return generate(scene, seed, self.n_frames, self.n_cams, bvh=bvh, rig_knobs=self.rig_knobs, body=body,
                        pair=pair, min_frames=self.min_frames, studio=studio)

    def refresh(self, n: int = 1):
        for _ in range(n):
            self.items[int(self.rng.integers(len(self.items)))] = self._new()

    def batch(self, batch: int, window: int, n_views: int, p_sim: float = 0.8) -> dict:
        out = []
        for _ in range(batch):
            ps = self.items[int(self.rng.integers(len(self.items)))]
            det = "sim" if self.rng.random() < p_sim else "gt"
            out.append(sample_window(ps, self.rng, window, n_views, detector=det,
                                     noise_scale=float(self.rng.uniform(0.5, 1.5)), noise=self.noise,
                                     offsets=self.offsets))
        return {k: np.stack([o[k] for o in out]) for k in out[0]}


#: a training sequence's roots stay at least this far in front of every camera (m)
MIN_DEPTH_M = 0.5


def roots_in_front(ps: PoolSequence, min_depth: float = MIN_DEPTH_M) -> bool:
    """Every subject's root in front of every camera (depth >= ``min_depth``) in every frame."""
    root = ps.joints3d[:, :, 0]                                             # (S, T, 3) world
    z = np.einsum("ctj,stj->sct", ps.R[:, :, 2], root) + ps.t[None, :, :, 2]  # (S, C, T) depth
    return bool(np.all(z >= min_depth))


def partner_of(path) -> Path | None:
    """The clip captured together with ``path``, if any: in a folder whose name contains
    "pair", the file with the same name after its first "_" and another prefix (CMU salsa:
    60_07 <-> 61_07). None when there is none or it does not exist."""
    p = Path(path)
    if "pair" not in p.parent.name or "_" not in p.stem:
        return None
    head, tail = p.stem.split("_", 1)
    others = [q for q in sorted(p.parent.glob(f"*_{tail}{p.suffix}")) if q.stem.split("_", 1)[0] != head]
    return others[0] if len(others) == 1 else None


#: real clips never trained on, by (folder, stem) of CMU in ../shared/mocap: validation
#: (choosing settings) and test (reporting). Test: the two CMU clips that no shipped model
#: has trained on (held out in every run). Validation: run 5's other held-out clips, the
#: salsa pair 07 as a pair.
CMU_VALIDATION = ("everyday/06_01", "everyday/09_01", "everyday/13_39", "fight_karate/135_07",
                  "salsa_pairs/60_07", "salsa_pairs/61_07")
CMU_TEST = ("dance_indian/94_04", "dance_indian_aclstm/14")
#: Bandai-Namco dataset-2 has takes 001-006 of each action x style: 005 validation, 006 test
BANDAI_TAKES = {"005": "validation", "006": "test"}


@dataclass
class RealSplit:
    """Real-motion clips by role; whole clips (and captured pairs) never straddle roles."""

    train: list
    validation: list
    test: list


def split_real_clips(folder) -> RealSplit:
    """All .bvh files under ``folder`` (sorted) by role: CMU (a ``cmu`` folder) by
    :data:`CMU_VALIDATION` / :data:`CMU_TEST`, else train; Bandai-Namco by take
    (:data:`BANDAI_TAKES`); any other file by its
    rank among the others (every 6th validation, every 6th from the 4th test), a captured
    partner always with its pair's first file. Raises FileNotFoundError when there is none."""
    files = sorted(Path(folder).rglob("*.bvh"))
    if not files:
        raise FileNotFoundError(f"no .bvh files under {folder}")
    role, other = {}, []
    for f in files:
        key = f"{f.parent.name}/{f.stem}"
        take = f.stem.rsplit("_", 1)[-1]
        if key in CMU_VALIDATION:
            role[f] = "validation"
        elif key in CMU_TEST:
            role[f] = "test"
        elif f.stem.startswith("dataset-2_") and take.isdigit():
            role[f] = BANDAI_TAKES.get(take, "train")
        elif "cmu" in (p.name for p in f.parents):
            role[f] = "train"
        else:
            other.append(f)
    k = 0
    for f in other:
        q = partner_of(f)
        if q is not None and q in role:
            role[f] = role[q]
            continue
        role[f] = "validation" if k % 6 == 0 else "test" if k % 6 == 3 else "train"
        k += 1
    out = RealSplit([], [], [])
    for f in files:
        getattr(out, role[f]).append(f)
    return out
