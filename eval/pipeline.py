"""The evaluation of one sequence: detect -> track -> associate -> reconstruct -> score.

Tracking, association and FLEX are the ground-truth-free stages of :mod:`flex.people`
(:mod:`flex.people.reconstruct`, the ones ``python -m flex.video`` runs); this module adds
what needs the ground truth. Identities: the detections' true identities are hidden
(:func:`eval.identity.shuffle_people`), every view is tracked alone (the robust tracker, or
the paper's naive nearest-pose rule; both are scored, :func:`eval.identity.identity_metrics`).
The methods that know no cameras (FLEX, FLEX + fit, averaged monocular) take the camera-free
association over time (flex.people.association: FLEX's consistency and a self-calibrated
epipolar cue, decided per frame so a tracker's swap is followed); each triangulation
baseline takes the association a calibrated pipeline makes with the cameras it is given
(epipolar distances under its exact or perturbed cameras). Each associated person is scored
against the ground-truth person most of its detections belong to. The number of people is
the ground truth's (passed to the stages). Every method is also run on the detections with
their true identities, so the report can say how much of each error is identity.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from flex.fit import FitConfig
from flex.people import reconstruct as PR
from flex.people.appearance import sequence_appearance
from flex.people.association import stack_over_time
from flex.people.detector import blazepose_offsets
from flex.people.reconstruct import TRACKERS
from geometry import metrics as M
from geometry.camera import subject_truth
from geometry.detections import MIN_JOINTS, detected_person, usable_joints
from geometry.progress import progress_bar
from synth.detector_sim import detector_profile, keypoint_offsets, oracle_detections, simulate_sequence
from synth.io import SequenceData
from synth.occlusion import band_of, occlusion_stats

from . import mediapipe_detector as MD
from .detection_error import joint_errors, matches_person
from .identity import identity_metrics, oracle_over_time, score_over_time, shuffle_people, track_truth
from .methods import ASSOCIATION_OF_METHOD, CAMERA_SETS, METHODS, REGISTRY, MethodInput, run_methods  # noqa: F401 (METHODS re-exported)
from .triangulate import perturb_extrinsics

#: the 2D sources; mediapipe needs the optional extra (eval/mediapipe_detector.py)
DETECTORS = ("sim", "gt", "mediapipe")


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
    #: also run every method on the detections with their true identities (the report's
    #: "true ids" and identity-cost columns); False: faster, without them
    true_identity: bool = True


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
    kp_by_cameras: dict = None                # camera set -> (C, T, 17, 3) the detections associated with those cameras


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
    #: every method on the detections with their true identities (perfect tracking and
    #: association), one per ground-truth subject: how much of each error is identity
    subjects_true_identity: list = field(default_factory=list)


def detector_offsets(detector: str, sim_profile: str = "calibrated"):
    """Where a 2D source puts its keypoints relative to the rig's joints, (17, 3) metres in
    bone frames (geometry.keypoints), or None: exact 2D and the ideal sim aim at the joints;
    mediapipe and the calibrated sim at BlazePose's keypoints, measured on the calibration
    renders and stored with the calibrated profile."""
    if detector == "gt":
        return None
    return blazepose_offsets() if detector == "mediapipe" else keypoint_offsets(sim_profile)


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
            with progress_bar(total=vis.shape[1] * vis.shape[2], desc=f"appearance {d.path.name}", unit="view-frame", leave=False) as bar:
                info["appearance"] = sequence_appearance(d.path, kp, progress=bar.update)
        return kp, info
    if cfg.detector == "mediapipe":
        S, C, T = vis.shape[:3]
        with progress_bar(total=C * T, desc=f"mediapipe {d.path.name}", unit="view-frame", leave=False) as bar:
            kp, info = MD.detect_sequence(d.path, S, C, T, boxes=cfg.boxes, cache_dir=cfg.cache_dir, progress=bar.update)
        return kp, {k: v for k, v in info.items() if k != "landmarks"}  # keeps "appearance" (S, C, T, F)
    raise ValueError(f"unknown detector {cfg.detector!r}; choose one of: {', '.join(DETECTORS)}")


def hide_identities(d: SequenceData, kp_true, cfg: EvalConfig, appearance=None, score_false_detections: bool = True):
    """The detections without their identities, as the trackers get them
    (:func:`eval.identity.shuffle_people`, seeded per sequence): ``(dets, true_id, feats)``, feats
    None without ``appearance``. Identities are scored on real detections only: a detection
    that is nobody (mediapipe's labels are attached by pose, every detection gets one;
    ``detection_error.matches_person``) gets true id -1, a false positive, not a switch
    (``score_false_detections=False``: scored as its label, as before 2026-12-18)."""
    unmatched = ~matches_person(kp_true, d.gt["joints2d"]) if score_false_detections else None
    dets, true_id, *feats = shuffle_people(kp_true, _seq_rng(d.path.name, cfg.seed, "shuffle"), features=appearance,
                                           unmatched=unmatched)
    return dets, true_id, (feats[0] if feats else None)


def _reuse(a: np.ndarray, b: np.ndarray) -> bool:
    """The same detections (NaN equal to NaN): a true-identity method run can reuse the pipeline's."""
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))


def true_identity_detections(kp_true: np.ndarray, min_joints: int = MIN_JOINTS) -> np.ndarray:
    """The detections with their true identities (perfect tracking and association),
    (S, C, T, 17, 3): a person's detection with fewer than ``min_joints`` confident joints is
    dropped, as :func:`eval.identity.shuffle_people` drops it for the trackers."""
    kp = np.array(kp_true, dtype=float)
    keep = usable_joints(kp).sum(-1) >= min_joints
    kp[~keep] = np.nan
    kp[~keep, ..., 2] = 0.0
    return kp


def camera_sets(d: SequenceData, cfg: EvalConfig) -> dict:
    """The cameras each calibrated baseline is given (:data:`eval.methods.CAMERA_SETS`):
    exact, and the extrinsics perturbed once per sequence and set (seeded by the sequence
    name and ``cfg.seed``, drawn in the sets' order)."""
    rng = _seq_rng(d.path.name, cfg.seed, "perturb")
    out = {}
    for name, sigma in CAMERA_SETS.items():
        cams = dict(d.cameras)
        if sigma > 0:
            cams["R"], cams["t"] = perturb_extrinsics(d.cameras["R"], d.cameras["t"], sigma, rng)
        out[name] = cams
    return out


def _record(assign: np.ndarray, truth: np.ndarray, dec: dict | None = None) -> dict:
    """An association's identity record (report.json ``identity.camera_free`` and
    ``identity.calibrated.<set>``) for ``assign`` (T, C, n) scored against ``truth``; ``dec``
    the decision of :func:`flex.people.association.associate_over_time` when there was one."""
    sc = score_over_time(assign, truth)
    C = assign.shape[1]
    return {"frame_accuracy": sc["frame_accuracy"], "cross_view_accuracy": sc["cross_view_accuracy"],
            "view_accuracy": sc["view_accuracy"].tolist(),
            "confidence": float("nan") if dec is None else dec["confidence"],
            "low_confidence": False if dec is None else dec["low_confidence"],
            "margins": [float("nan")] * C if dec is None else dec["margins"].tolist(),
            "switches": [0] * C if dec is None else dec["switches"].tolist(), "labels": sc["labels"]}


def evaluate_sequence(d: SequenceData, model, cfg: EvalConfig) -> SequenceResult:
    """One sequence through detection, tracking, association and every method of
    :data:`eval.methods.REGISTRY`; every method is also run on the detections with their
    true identities (``SequenceResult.subjects_true_identity``)."""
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
    ident = {"per_view": [], "tracker": cfg.tracker, "appearance": feats is not None, "trackers": {}}
    per_tracker = {}
    for name in TRACKERS:
        per_tracker[name] = v = PR.track(dets, feats, n_people=S, tracker=name)
        m = [identity_metrics(asg, true_id[c]) for c, asg in enumerate(v.assigned)]
        ident["trackers"][name] = {"idsw": int(sum(x["id_switches"] for x in m)),
                                   "idsw_max_view": int(max(x["id_switches"] for x in m)),
                                   "idf1": float(np.mean([x["idf1"] for x in m]))}
        if name == cfg.tracker:
            ident["per_view"] = m
    chosen_tracks = per_tracker[cfg.tracker]
    tracks, assigned = chosen_tracks.tracks, chosen_tracks.assigned
    ident["idsw"] = int(sum(v["id_switches"] for v in ident["per_view"]))
    ident["idf1"] = float(np.mean([v["idf1"] for v in ident["per_view"]]))
    truth = track_truth(assigned, true_id, S)  # (C, S, T) true person of each track's detection

    # camera-free association (FLEX, its fit, averaged monocular): per frame for two people,
    # the whole-sequence hypotheses otherwise (flex.people.reconstruct.associate)
    if cfg.association == "oracle" or C == 1:
        assign = oracle_over_time(truth, S)
        chosen, free = stack_over_time(tracks, assign), _record(assign, truth)
        free["method"] = "oracle (true identities of the tracks' detections)"
    else:
        asc = PR.associate(model, tracks, chosen_tracks.features)
        chosen, free = asc.people, _record(asc.assign, truth, asc.decision)
        if asc.decision is not None:
            free["method"] = ("camera-free over time (FLEX consistency + self-calibrated epipolar"
                              + (" + appearance" if chosen_tracks.features is not None else "") + "), flex.people.association")
        else:
            free["method"] = ("camera-free whole-sequence hypotheses (FLEX consistency + motion), "
                              "flex.people.tracking.associate_views")
    ident["camera_free"] = free
    ident["cross_view_accuracy"] = free["cross_view_accuracy"]

    # calibrated association: each camera set's own (the triangulation baselines); without
    # a per-frame association (oracle, one view, not two people) they share the camera-free one
    cam_sets = camera_sets(d, cfg)
    calibrated, ident["calibrated"] = {}, {}
    for name, cs in cam_sets.items():
        if cfg.association == "oracle" or C == 1 or S != 2:
            people, rec = chosen, dict(free)
        else:
            asc = PR.associate_with_cameras(tracks, cs)
            people, rec = asc.people, _record(asc.assign, truth, asc.decision)
            rec["method"] = f"calibrated over time (epipolar, {name} cameras), flex.people.association"
        ident["calibrated"][name] = rec
        calibrated[name] = (people, rec["labels"])
    ident["association_of_method"] = dict(ASSOCIATION_OF_METHOD)

    offsets = detector_offsets(cfg.detector, cfg.sim_profile) if cfg.keypoint_offsets else None
    fit = FitConfig(keypoint_offsets=offsets)
    vis = gt["visibility"]
    kp_ideal = true_identity_detections(kp_true)

    def run_subject(s_true: int, kp: np.ndarray, kp_by_cameras: dict, reuse: "SubjectResult | None" = None):
        """Every method on one person; with ``reuse``, a method whose detections are the
        same as there (the association was right) takes its result instead of running again."""
        present = detected_person(kp)
        g, R_subj = subject_truth(gt["joints3d_world"][s_true], cams["R"], cams["t"])
        same_free = reuse is not None and _reuse(kp, reuse.kp)
        if same_free:
            out = reuse.flex_output
        else:  # None: the detector never found this person in any view, FLEX reconstructs nothing
            out = PR.reconstruct_person(model, kp)
        x = MethodInput(model=model, kp=kp, cameras_by_set=cam_sets, kp_by_cameras=kp_by_cameras, R_subj=R_subj,
                        flex_output=out, fit=fit)
        preds = {}
        for m in REGISTRY:
            same = same_free if m.cameras is None else (
                reuse is not None and _reuse(kp_by_cameras[m.cameras], reuse.kp_by_cameras[m.cameras]))
            preds[m.key] = reuse.preds[m.key] if same else m.run(x)
        return SubjectResult(true_subject=s_true, gt=g, preds=preds, present=present,
                             n_views_visible=(vis[s_true] == 0).sum(0), kp=kp, flex_output=out,
                             root_depth_over_focal=None if out is None else out.root_depth_over_focal,
                             centre_px=kp[:, :, 0, :2],  # detected 2D pelvis per view (C, T, 2), for the trajectory plot
                             gt_root_world=gt["joints3d_world"][s_true, :, 0], R_subj=R_subj, kp_by_cameras=kp_by_cameras)

    def calibrated_person(name: str, s_true: int) -> np.ndarray:
        people, labels = calibrated[name]
        return people[labels.index(s_true)] if s_true in labels else np.full((C, T, 17, 3), np.nan)

    subjects = []
    labels = free["labels"]
    for i in range(S):
        s_true = int(labels[i])  # the ground-truth person behind this associated person
        subjects.append(run_subject(s_true, chosen[i], {n: calibrated_person(n, s_true) for n in cam_sets}))
    by_truth = {sr.true_subject: sr for sr in subjects}
    true_subjects = ([run_subject(s, kp_ideal[s], {n: kp_ideal[s] for n in cam_sets}, reuse=by_truth.get(s)) for s in range(S)]
                     if cfg.true_identity else [])
    res = SequenceResult(name=d.path.name, scene=d.meta["scene"], fps=float(d.meta["fps"]), n_cams=C,
                         subjects=subjects, identity=ident, cameras=cams, seq_dir=d.path,
                         detection_2d=det_err, detector_info=det_info, occlusion=sequence_occlusion(d),
                         subjects_true_identity=true_subjects)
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
