"""The evaluation of one sequence: detect -> track -> associate -> reconstruct -> score.

Identity handling is the same for every method: the per-view tracks and the cross-view
association chosen once (by FLEX consistency, or the oracle for ablation) feed FLEX, the
triangulation baselines and the averaged-monocular variant alike. Each reconstructed
subject is scored against the ground-truth person its tracks mostly belong to.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from flex.fit import FitConfig, align_scale_offset
from synth.detector_sim import detector_profile, keypoint_offsets, oracle_detections, simulate_sequence
from synth.io import SequenceData
from synth.occlusion import band_of, occlusion_stats

from . import mediapipe_detector as MD
from . import metrics as M
from .appearance import sequence_appearance
from .baselines import subject_truth
from .detection_error import joint_errors, matches_person
from .methods import METHODS, MethodInput, run_methods  # noqa: F401 (METHODS re-exported)
from .tracking import (RobustTracking, appearance_disagreement, associate_views, association_accuracy,
                       identity_metrics, motion_disagreement, oracle_association, shuffle_people, track_features,
                       track_views)

#: the 2D sources; mediapipe needs the optional extra (eval/mediapipe_detector.py)
DETECTORS = ("sim", "gt", "mediapipe")
#: per-view trackers: the paper's naive nearest-pose rule and eval.tracking.track_view_robust
TRACKERS = ("robust", "naive")


@dataclass
class EvalConfig:
    """What to run. detector: sim | gt | mediapipe; association: flex | oracle;
    tracker: robust | naive (the per-view tracks every method is built from; both are scored).
    sim_profile: the simulated detector's profile (synth.detector_sim.PROFILE_NAMES).
    appearance: use the detector's appearance descriptors (mediapipe) in tracking and
    association (False: poses and motion only, for ablation).
    keypoint_offsets: "FLEX + fit" models where the detector puts its keypoints (see
    :func:`detector_offsets`; False: ablation).

    boxes (mediapipe only): tracks | oracle (person boxes from the renderer's masks).
    cache_dir: where mediapipe detections are cached when the sequence folder is read-only."""

    detector: str = "sim"
    association: str = "flex"
    seed: int = 0
    views_ablation: bool = True
    noise_scale: float = 1.0
    boxes: str = "tracks"
    cache_dir: str | None = None
    tracker: str = "robust"
    sim_profile: str = "calibrated"
    appearance: bool = True
    #: fit with the detector's keypoint definition (geometry.keypoints): mediapipe and a sim
    #: profile that carries BlazePose's measured offsets; False: keypoints taken for joints
    keypoint_offsets: bool = True


def detector_label(detector: str, boxes: str = "tracks", sim_profile: str = "calibrated") -> str:
    """How reports name a detector (mediapipe's oracle-box mode says so)."""
    if detector == "mediapipe":
        return ("mediapipe BlazePose, ORACLE boxes (renderer masks)" if boxes == "oracle"
                else "mediapipe BlazePose, tracked boxes")
    if detector == "sim":
        return f"simulated (synth.detector_sim, {sim_profile} profile)"
    return {"gt": "ground-truth 2D"}.get(detector, detector)


@dataclass
class SubjectResult:
    """Per reconstructed subject: predictions per method and the GT, (C, T, 17, 3) metres,
    root-relative, in each view's subject-centred frame (``R_subj`` turns camera-frame
    vectors into it)."""

    true_subject: int
    gt: np.ndarray
    preds: dict
    present: np.ndarray          # (C, T) the track has a detection in that view and frame
    n_views_visible: np.ndarray  # (T, 17) in how many views the joint is visible (code 0)
    kp: np.ndarray = None                     # (C, T, 17, 3) the tracked, associated detections
    flex_output: object = None                # the FlexOutput (rotations, bones, BVH export)
    root_depth_over_focal: np.ndarray = None  # (C, T) FLEX root depth / focal length
    centre_px: np.ndarray = None              # (C, T, 2) detected 2D pelvis
    gt_root_world: np.ndarray = None          # (T, 3) true pelvis trajectory
    R_subj: np.ndarray = None                 # (C, T, 3, 3) camera -> subject-centred frame


@dataclass
class SequenceResult:
    name: str
    scene: str
    fps: float
    n_cams: int
    subjects: list
    identity: dict = field(default_factory=dict)
    views_ablation: dict = field(default_factory=dict)
    cameras: dict = field(default_factory=dict)
    seq_dir: object = None
    detection_2d: dict = field(default_factory=dict)  # raw 2D errors by visibility class (eval.detection_error)
    detector_info: dict = field(default_factory=dict)  # timings, cache file (mediapipe)
    occlusion: dict = field(default_factory=dict)  # meta.json's occlusion statistics, band and request


def detector_offsets(detector: str, sim_profile: str = "calibrated"):
    """Where a 2D source puts its keypoints relative to the rig's joints, (17, 3) metres in
    bone frames (geometry.keypoints), or None: exact 2D and the ideal sim aim at the joints;
    mediapipe and the calibrated sim at BlazePose's keypoints, measured on the calibration
    renders and stored with the calibrated profile."""
    if detector == "gt":
        return None
    return keypoint_offsets("calibrated" if detector == "mediapipe" else sim_profile)


def sequence_occlusion(d: SequenceData) -> dict:
    """The sequence's occlusion statistics and band: from meta.json, or computed from the
    visibility labels for folders written before meta.json carried them."""
    occ = d.meta.get("occlusion")
    if not occ:
        st = occlusion_stats(d.gt["visibility"], float(d.meta["fps"]))
        occ = {**st, "band": band_of(st), "search": None}
    search = occ.get("search") or {}
    return {**{k: v for k, v in occ.items() if k != "search"}, "requested": search.get("requested"),
            "landed": search.get("landed")}


def _seq_rng(name: str, seed: int, what: str):
    return np.random.default_rng(np.random.SeedSequence([zlib.crc32(name.encode()), seed, zlib.crc32(what.encode())]))


def run_detector(d: SequenceData, cfg: EvalConfig) -> tuple[np.ndarray, dict]:
    """2D detections (S, C, T, 17, 3) with the true identities still attached, and an info
    dict (for mediapipe: timings, the cache file). mediapipe raises
    ``mediapipe_detector.NoViews`` for a labels-only sequence."""
    j2, vis = d.gt["joints2d"], d.gt["visibility"]
    if cfg.detector in ("gt", "sim"):
        if cfg.detector == "gt":
            kp = oracle_detections(j2, vis)
        else:
            # the calibrated sim aims where BlazePose does (its keypoint offsets), then errs like
            # it: partly in 3D (the error all views share), partly per view
            kp = simulate_sequence(d.gt, d.cameras, _seq_rng(d.path.name, cfg.seed, "detector"),
                                   detector_profile(cfg.sim_profile).scaled(cfg.noise_scale),
                                   offsets=keypoint_offsets(cfg.sim_profile), image_size=tuple(d.meta["image_size"]))
        info = {}
        if cfg.appearance and MD.has_views(d.path, vis.shape[1]):
            # rendered views: the same clothing-colour cue mediapipe's detections carry,
            # read under these detections, so every 2D source feeds the same tracker and association
            with tqdm(total=vis.shape[1] * vis.shape[2], desc=f"appearance {d.path.name}", unit="view-frame", leave=False) as bar:
                info["appearance"] = sequence_appearance(d.path, kp, progress=bar.update)
        return kp, info
    if cfg.detector == "mediapipe":
        S, C, T = vis.shape[:3]
        with tqdm(total=C * T, desc=f"mediapipe {d.path.name}", unit="view-frame", leave=False) as bar:
            kp, info = MD.detect_sequence(d.path, S, C, T, boxes=cfg.boxes, cache_dir=cfg.cache_dir, progress=bar.update)
        return kp, {k: v for k, v in info.items() if k != "landmarks"}  # keeps "appearance" (S, C, T, F)
    raise ValueError(f"unknown detector {cfg.detector!r}; choose one of: {', '.join(DETECTORS)}")


def hide_identities(d: SequenceData, kp_true, cfg: EvalConfig, appearance=None, score_false_detections: bool = True):
    """The detections without their identities, as the trackers get them
    (``tracking.shuffle_people``, seeded per sequence): ``(dets, true_id, feats)``, feats
    None without ``appearance``. Identities are scored on real detections only: a detection
    that is nobody (mediapipe's labels are attached by pose, every detection gets one;
    ``detection_error.matches_person``) gets true id -1, a false positive, not a switch
    (``score_false_detections=False``: scored as its label, as before 2026-12-18)."""
    unmatched = ~matches_person(kp_true, d.gt["joints2d"]) if score_false_detections else None
    dets, true_id, *feats = shuffle_people(kp_true, _seq_rng(d.path.name, cfg.seed, "shuffle"), features=appearance,
                                           unmatched=unmatched)
    return dets, true_id, (feats[0] if feats else None)


def consistency_score(model, kp):
    """How well one FLEX reconstruction explains every view it was built from: each view's
    3D output projected with a weak-perspective camera fitted to that view's 2D (scale and
    offset, least squares), the confidence-weighted residual relative to the 2D size.
    Lower is better; a wrong cross-view association cannot explain all views at once."""
    xy, w = np.nan_to_num(kp[..., :2]), np.nan_to_num(kp[..., 2])
    if not (w > 0).any():
        return 0.0  # a hypothesised subject nobody detected: nothing to explain
    out = model.reconstruct(kp)
    res, _ = align_scale_offset(torch.from_numpy(out.joints3d[..., :2]), torch.from_numpy(xy.astype(float)),
                                torch.from_numpy(w.astype(float)))
    r = np.linalg.norm(res.numpy(), axis=-1)  # (C, T, 17)
    x0 = xy - (xy * w[..., None]).sum(-2, keepdims=True) / np.maximum(w.sum(-1), 1e-9)[..., None, None]
    size = np.sqrt((w * (x0 ** 2).sum(-1)).sum(-1) / np.maximum(w.sum(-1), 1e-9))  # (C, T) 2D body size
    num = float((w * r / np.maximum(size, 1e-6)[..., None]).sum())
    den = float(w.sum())
    return num / max(den, 1e-9)


def association_cues(model, subjects, subject_feats=None) -> tuple:
    """The two cues the cross-view association weighs (``tracking.associate_views``
    standardises each over the hypotheses): FLEX's multi-view consistency
    (:func:`consistency_score`) and the model-free motion agreement
    (``tracking.motion_disagreement``), summed over the hypothesised subjects. On the
    18-sequence occlusion dataset (specs/occlusion_stress.yaml) with the simulated detector
    the association accuracy was 0.89 with consistency alone, 0.79 with motion alone and
    0.89 combined (exact 2D: 0.88 / 0.90 / 0.96); consistency fails on boxers, motion on
    walkers. With ``subject_feats`` (rendered views, a detector that reads pixels) a third
    cue, ``tracking.appearance_disagreement`` (clothes look alike from every view)."""
    cons = sum(consistency_score(model, h) for h in subjects)
    mot = [motion_disagreement(h) for h in subjects]
    cues = (cons, (float(np.sum(mot)) if np.all(np.isfinite(mot)) else 0.0))
    if subject_feats is not None:
        app = [appearance_disagreement(f) for f in subject_feats]
        cues += (float(np.sum(app)) if np.all(np.isfinite(app)) else 0.0,)
    return cues


def evaluate_sequence(d: SequenceData, model, cfg: EvalConfig) -> SequenceResult:
    """One sequence through detection, tracking, association and every method of
    :data:`eval.methods.REGISTRY` (the same tracked 2D for all)."""
    if cfg.tracker not in TRACKERS:
        raise ValueError(f"unknown tracker {cfg.tracker!r}; choose one of: {', '.join(TRACKERS)}")
    gt, cams = d.gt, d.cameras
    S, C, T = gt["visibility"].shape[:3]
    kp_true, det_info = run_detector(d, cfg)
    appearance = det_info.pop("appearance", None)
    if not cfg.appearance:
        appearance = None
    det_err = joint_errors(kp_true, gt["joints2d"], gt["visibility"])
    dets, true_id, feats = hide_identities(d, kp_true, cfg, appearance)
    # both trackers run and are scored; cfg.tracker's tracks feed everything downstream
    tracks, assigned, ident = [], [], {"per_view": [], "tracker": cfg.tracker, "appearance": feats is not None,
                                       "trackers": {}}
    per_tracker = {}
    for name in TRACKERS:
        views = track_views(dets, feats, n_tracks=S, robust=None if name == "naive" else RobustTracking())
        per_tracker[name] = [(tr, asg, identity_metrics(asg, true_id[c])) for c, (tr, asg) in enumerate(views)]
        m = [x[2] for x in per_tracker[name]]
        ident["trackers"][name] = {"idsw": int(sum(v["id_switches"] for v in m)),
                                   "idsw_max_view": int(max(v["id_switches"] for v in m)),
                                   "idf1": float(np.mean([v["idf1"] for v in m]))}
    for tr, asg, m in per_tracker[cfg.tracker]:
        tracks.append(tr)
        assigned.append(asg)
        ident["per_view"].append(m)
    track_feats = None if feats is None else [track_features(assigned[c], feats[c]) for c in range(C)]
    # the oracle: each view's tracks matched one-to-one to the true people (Hungarian on
    # frame counts); oracle_assign[c, s] = track of view c that is true subject s
    oracle, oracle_assign = oracle_association(tracks, assigned, true_id, n_subjects=S, return_assignment=True)
    if cfg.association == "oracle" or C == 1:
        chosen, chosen_assign = oracle, oracle_assign
    else:
        chosen, chosen_assign = associate_views(tracks, lambda *hyp: association_cues(model, *hyp), return_assignment=True,
                                                features_per_view=track_feats)
    ident["cross_view_accuracy"] = association_accuracy(chosen_assign, oracle_assign)
    # true subject of each (view, track) and, per reconstructed subject, the majority over views
    track_truth = np.zeros((C, S), int)
    for c in range(C):
        track_truth[c, oracle_assign[c]] = np.arange(S)
    ident["idsw"] = int(sum(v["id_switches"] for v in ident["per_view"]))
    ident["idf1"] = float(np.mean([v["idf1"] for v in ident["per_view"]]))

    rng = _seq_rng(d.path.name, cfg.seed, "perturb")
    offsets = detector_offsets(cfg.detector, cfg.sim_profile) if cfg.keypoint_offsets else None
    fit = FitConfig(keypoint_offsets=offsets)
    subjects = []
    vis = gt["visibility"]
    for i in range(S):
        kp = chosen[i]  # (C, T, 17, 3)
        present = (np.nan_to_num(kp[..., 2]) > 0).sum(-1) >= 4
        # the ground-truth person behind this reconstructed subject
        votes = [track_truth[c, chosen_assign[c, i]] for c in range(C)]
        s_true = int(np.bincount(votes, minlength=S).argmax())
        g, R_subj = subject_truth(gt["joints3d_world"][s_true], cams["R"], cams["t"])
        # None: the detector never found this person in any view, FLEX reconstructs nothing
        out = model.reconstruct(kp) if present.any() else None
        preds = run_methods(MethodInput(model=model, kp=kp, cameras=cams, R_subj=R_subj, rng=rng, flex_output=out, fit=fit))
        centre = kp[:, :, 0, :2]  # detected 2D pelvis per view (C, T, 2), for the trajectory plot
        subjects.append(SubjectResult(true_subject=s_true, gt=g, preds=preds, present=present,
                                      n_views_visible=(vis[s_true] == 0).sum(0), kp=kp, flex_output=out,
                                      root_depth_over_focal=None if out is None else out.root_depth_over_focal,
                                      centre_px=centre,
                                      gt_root_world=gt["joints3d_world"][s_true, :, 0], R_subj=R_subj))
    res = SequenceResult(name=d.path.name, scene=d.meta["scene"], fps=float(d.meta["fps"]), n_cams=C,
                         subjects=subjects, identity=ident, cameras=cams, seq_dir=d.path,
                         detection_2d=det_err, detector_info=det_info, occlusion=sequence_occlusion(d))
    if cfg.views_ablation:
        for k in range(1, C + 1):
            errs = []
            for i, sr in enumerate(subjects):
                if not sr.present[:k].any():
                    continue
                pk = model.reconstruct(chosen[i][:k]).joints3d
                errs.append(M.mpjpe(pk, sr.gt[:k], valid=sr.present[:k]))
            res.views_ablation[k] = float(np.nanmean(errs)) if errs else float("nan")
    return res
