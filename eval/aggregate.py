"""The report's numbers: per-sequence results aggregated into the JSON-ready report dict
(report.json), and the several-detector comparison dict. No files, no text."""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from geometry import metrics as M
from geometry.skeleton import H36M_JOINTS
from synth.occlusion import BANDS

from . import detection_error as DE
from . import predictions as PR
from .methods import METHODS
from .pipeline import detector_label


def strict_json(obj):
    """``obj`` made valid JSON: NaN and infinities become null (json.dump would write bare
    NaN, which strict parsers refuse), numpy scalars and arrays plain Python, keys strings."""
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def method_labels(results) -> dict[str, str]:
    """The methods the results carry, in report order, with their labels: the registry's
    (:data:`eval.methods.METHODS`), then any other key of the subjects' ``preds`` (a user's
    predictions, ``pred:<name>``, eval.predictions) in the order first met. Without
    predictions this is exactly METHODS. ``results``: SequenceResults or SequenceScores."""
    keys = list(METHODS)
    for r in results:
        own = r.method_keys if isinstance(r, SequenceScore) else [k for sr in r.subjects for k in sr.preds]
        keys += [k for k in own if k not in keys]
    return {k: METHODS[k] if k in METHODS else PR.label(k) for k in keys}


@dataclass
class SequenceScore:
    """One sequence's share of the report, small enough to keep thousands in memory and
    to write to a file as it completes (eval.batch): everything :func:`aggregate` and the
    report read of a SequenceResult, without the reconstructions themselves."""

    name: str
    scene: str
    fps: float
    n_cams: int
    occlusion: dict
    detector_info: dict
    detection_2d: dict        # raw 2D errors by visibility class (eval.detection_error.joint_errors)
    method_keys: list         # the methods its subjects carry, in order
    entry: dict               # report.json's sequences.<name>
    per_joint: dict           # method -> (17, 2) [sum of errors mm, count]
    by_nvis: dict             # method -> {views visible k: [sum of errors mm, count]}
    files: list = field(default_factory=list)       # the per-sequence files written (eval.export, plots), relative to the report folder
    predictions: dict = field(default_factory=dict)  # eval.predictions.attach's record


def score_sequence(r) -> SequenceScore:
    """A SequenceResult's :class:`SequenceScore`: each method's metrics per subject and
    their mean (scored on :func:`eval.predictions.scored_frames`), the per-joint and
    by-views-visible error sums, the true-identity reruns and the identity cost."""
    keys = list(method_labels([r]))
    entry = {"scene": r.scene, "n_cams": r.n_cams, "identity": {k: v for k, v in r.identity.items() if k != "per_view"},
             "identity_per_view": r.identity.get("per_view", []), "views_ablation_mpjpe_mm": r.views_ablation,
             "methods": {}}
    per_joint = {m: np.zeros((17, 2)) for m in keys}
    by_nvis = {m: defaultdict(lambda: [0.0, 0]) for m in keys}
    for m in keys:
        subj = [method_metrics(sr.preds[m], sr.gt, PR.scored_frames(sr, m), r.fps) for sr in r.subjects]
        ks = sorted({k for s in subj for k in s})
        entry["methods"][m] = {k: float(np.nanmean([s.get(k, np.nan) for s in subj])) for k in ks}
        entry["methods"][m]["per_subject"] = subj
        for sr in r.subjects:
            ok = PR.scored_frames(sr, m) & np.isfinite(sr.preds[m]).all(axis=(-1, -2))
            if not ok.any():
                continue
            e = 1000 * M.per_joint_error(M.scale_to_gt_bones(sr.preds[m], sr.gt, ok), sr.gt)
            e = np.where(ok[..., None], e, np.nan)  # (C, T, 17)
            per_joint[m][:, 0] += np.nansum(e, axis=(0, 1))
            per_joint[m][:, 1] += np.sum(np.isfinite(e), axis=(0, 1))
            nv = np.broadcast_to(sr.n_views_visible[None], e.shape)
            for k in range(r.n_cams + 1):
                sel = (nv == k) & np.isfinite(e)
                by_nvis[m][k][0] += float(e[sel].sum())
                by_nvis[m][k][1] += int(sel.sum())
    ti = true_identity_subjects(r)
    if ti:
        # the same methods rerun on the same detections with the true identities; a
        # method the true-identity subjects lack (a prediction attach did not fill) is left out
        entry["methods_true_identity"] = {m: _subjects_metrics(ti, m, r.fps) for m in keys
                                          if all(m in sr.preds for sr in ti)}
        entry["identity_cost_mpjpe_mm"] = {m: entry["methods"][m].get("mpjpe_mm", np.nan) - v.get("mpjpe_mm", np.nan)
                                           for m, v in entry["methods_true_identity"].items()}
    entry["occlusion"] = r.occlusion
    return SequenceScore(name=r.name, scene=r.scene, fps=r.fps, n_cams=r.n_cams, occlusion=r.occlusion,
                         detector_info=r.detector_info, detection_2d=r.detection_2d, method_keys=keys, entry=entry,
                         per_joint=per_joint, by_nvis={m: dict(v) for m, v in by_nvis.items()})


def as_scores(results) -> list:
    """SequenceResults (or SequenceScores, passed through) as SequenceScores."""
    return [r if isinstance(r, SequenceScore) else score_sequence(r) for r in results]


def _nanmean(values) -> float:
    """Mean of the finite values, NaN (and no warning) when there is none."""
    v = np.asarray([np.nan if x is None else x for x in values], float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def true_identity_subjects(r) -> list:
    """The SubjectResults of ``r`` reconstructed with the true identities (oracle per-view
    tracking and cross-view association, one per ground-truth subject), [] where the result
    has none (``subjects_true_identity`` missing or empty)."""
    return list(getattr(r, "subjects_true_identity", None) or [])


def _subjects_metrics(subjects, m: str, fps: float) -> dict:
    """One method's metrics on one sequence: :func:`method_metrics` per subject, their
    nanmean, and the per-subject dicts under ``per_subject``."""
    subj = [method_metrics(sr.preds[m], sr.gt, PR.scored_frames(sr, m), fps) for sr in subjects]
    keys = sorted({k for s in subj for k in s})
    out = {k: _nanmean([s.get(k, np.nan) for s in subj]) for k in keys}
    out["per_subject"] = subj
    return out


def _scene_table(per_seq: dict, labels, field: str) -> dict:
    """Table-1 layout {method: {scene: mm, ..., "mean": mean over scenes}} of the per-sequence
    ``per_seq[name][field][method]["mpjpe_mm"]`` (sequences without ``field`` left out)."""
    scenes = sorted({e["scene"] for e in per_seq.values()})
    table = {}
    for m in labels:
        table[m] = {s: _nanmean([e[field][m].get("mpjpe_mm", np.nan) for e in per_seq.values()
                                 if e["scene"] == s and m in e.get(field, {})]) for s in scenes}
        table[m]["mean"] = _nanmean([table[m][s] for s in scenes])
    return table


def aggregate(results, cfg_dict: dict) -> dict:
    """Every number of the report (JSON-ready) from SequenceResults or their
    :class:`SequenceScore` (the same numbers), for every method the results carry
    (:func:`method_labels`); each is scored on its :func:`eval.predictions.scored_frames`.

    Results that carry ``subjects_true_identity`` (every method rerun with the true
    identities) add ``methods_true_identity`` and ``identity_cost_mpjpe_mm`` (pipeline minus
    true identities) per sequence, ``summary.methods_true_identity``,
    ``table1_true_identity_mpjpe_mm`` and ``table1_identity_cost_mm``; identity records with
    a ``camera_free`` association add its low-confidence sequences and the mean frame
    accuracies to ``summary.identity``. Without them the report has none of these keys."""
    results = as_scores(results)
    labels = method_labels(results)
    per_seq, per_scene = {}, defaultdict(lambda: defaultdict(list))
    per_joint = defaultdict(lambda: np.zeros((17, 2)))
    by_nvis = defaultdict(lambda: defaultdict(lambda: [0.0, 0]))
    for r in results:
        per_seq[r.name] = r.entry
        for m in labels:
            per_scene[r.scene][m].append(r.entry["methods"][m].get("mpjpe_mm", np.nan))
        for m, pj in r.per_joint.items():
            per_joint[m] += pj
        for m, d in r.by_nvis.items():
            for k, (tot, n) in d.items():
                by_nvis[m][k][0] += tot
                by_nvis[m][k][1] += n
    scenes = sorted(per_scene)
    table = {m: {s: float(np.nanmean(per_scene[s][m])) for s in scenes} for m in labels}
    for m in labels:
        table[m]["mean"] = float(np.nanmean([table[m][s] for s in scenes]))
    ablation = defaultdict(list)
    for e in per_seq.values():
        for k, v in e["views_ablation_mpjpe_mm"].items():
            ablation[int(k)].append(v)
    ident = {n: e["identity"] for n, e in per_seq.items()}
    metric_keys = sorted({k for e in per_seq.values() for m in labels for k in e["methods"][m] if k != "per_subject"})
    summary = {m: {k: float(np.nanmean([e["methods"][m].get(k, np.nan) for e in per_seq.values()])) for k in metric_keys}
               for m in labels}
    det = cfg_dict.get("detector", "sim")
    boxes = cfg_dict.get("boxes", "tracks")
    rep = {
        "config": cfg_dict,
        "detector": detector_summary(results, det, boxes, cfg_dict.get("sim_profile", "calibrated")),
        "detection_2d_error": {det: DE.summarize([r.detection_2d for r in results if r.detection_2d])},
        "summary": {"methods": summary, "method_labels": labels,
                    "identity": {k: float(np.nanmean([v[k] for v in ident.values()])) for k in ("idsw", "idf1", "cross_view_accuracy")},
                    "identity_by_tracker": {name: {k: float(np.nanmean([v["trackers"][name][k] for v in ident.values()]))
                                                   for k in ("idsw", "idsw_max_view", "idf1")}
                                            for name in ("naive", "robust")
                                            if all(name in v.get("trackers", {}) for v in ident.values())}},
        "table1_mpjpe_mm": table,
        "views_ablation_mpjpe_mm": {k: float(np.nanmean(v)) for k, v in sorted(ablation.items())},
        "per_joint_mpjpe_mm": {m: dict(zip(H36M_JOINTS, (per_joint[m][:, 0] / np.maximum(per_joint[m][:, 1], 1)).round(2).tolist()))
                               for m in labels},
        "mpjpe_by_views_visible_mm": {m: {int(k): (v[0] / v[1] if v[1] else None) for k, v in sorted(by_nvis[m].items())}
                                      for m in labels},
        "joint_counts_by_views_visible": {int(k): v[1] for k, v in sorted(by_nvis["flex"].items())},
        "identity": ident,
        "by_occlusion_band": by_band(results, per_seq, labels),
        "sequences": per_seq,
    }
    rep["summary"]["identity"] |= association_summary(ident)
    assoc = association_of_methods(ident, labels)
    if assoc:
        rep["summary"]["association_of_method"] = assoc
    ti_seqs = [e for e in per_seq.values() if "methods_true_identity" in e]
    if ti_seqs:
        rep["summary"]["methods_true_identity"] = {
            m: {k: _nanmean([e["methods_true_identity"][m].get(k, np.nan) for e in ti_seqs
                             if m in e["methods_true_identity"]]) for k in metric_keys}
            for m in labels}
        rep["table1_true_identity_mpjpe_mm"] = _scene_table(per_seq, labels, "methods_true_identity")
        rep["table1_identity_cost_mm"] = identity_cost_table(per_seq, labels)
    if rep["by_occlusion_band"]:
        rep["by_occlusion_band_and_scene"] = by_band_and_scene(results, per_seq, labels)
        rep["breaking_point_le1_share"] = breaking_points(rep["by_occlusion_band"], labels)
    # the new tables beside the ones they extend (report.json is read top-down; "sequences" is long)
    after = {"table1_mpjpe_mm": ("table1_true_identity_mpjpe_mm", "table1_identity_cost_mm"),
             "by_occlusion_band": ("by_occlusion_band_and_scene", "breaking_point_le1_share")}
    moved = {k for ks in after.values() for k in ks}
    ordered = {}
    for k, v in rep.items():
        if k in moved:
            continue
        ordered[k] = v
        ordered |= {x: rep[x] for x in after.get(k, ()) if x in rep}
    return ordered


def identity_cost_table(per_seq: dict, labels) -> dict:
    """Table-1 layout of the identity cost (mm): per sequence the pipeline's MPJPE minus the
    true-identity MPJPE, averaged over the scene's sequences where both are scored, then
    over the scenes (the two tables' difference when every sequence is scored by both)."""
    scenes = sorted({e["scene"] for e in per_seq.values()})
    table = {}
    for m in labels:
        table[m] = {s: _nanmean([e["identity_cost_mpjpe_mm"].get(m, np.nan) for e in per_seq.values()
                                 if e["scene"] == s and "identity_cost_mpjpe_mm" in e]) for s in scenes}
        table[m]["mean"] = _nanmean([table[m][s] for s in scenes])
    return table


#: the associations a sequence's identity record may carry: report key -> (where, label)
ASSOCIATIONS = {"camera_free": ("camera_free", None), "calibrated_exact": ("calibrated", "exact"),
                "calibrated_perturbed_3pct": ("calibrated", "perturbed_3pct"),
                "calibrated_perturbed_4pct": ("calibrated", "perturbed_4pct")}
#: how the report names the association of a user's predictions (not the pipeline's)
OWN_ASSOCIATION = "the method's own (file)"


def association_record(identity: dict, which: str) -> dict | None:
    """One association's record ({"frame_accuracy", "cross_view_accuracy", "confidence",
    "low_confidence", "margins", "switches"}) of a sequence's identity dict, ``which`` a key
    of :data:`ASSOCIATIONS`; None where the record does not carry it."""
    where, sub = ASSOCIATIONS[which]
    rec = identity.get(where)
    if isinstance(rec, dict) and sub is not None:
        rec = rec.get(sub)
    return rec if isinstance(rec, dict) else None


def association_summary(ident: dict) -> dict:
    """summary.identity's association part ({} when no sequence has a camera-free
    association record): ``low_confidence_sequences`` (the names whose camera-free
    association has low confidence), ``n_sequences_camera_free`` and
    ``mean_frame_accuracy`` / ``mean_cross_view_accuracy`` {association: mean over the
    sequences carrying it}, plus the camera-free ``mean_confidence``."""
    if not any(association_record(v, "camera_free") for v in ident.values()):
        return {}
    cf = {n: association_record(v, "camera_free") for n, v in ident.items()}
    cf = {n: c for n, c in cf.items() if c is not None}
    out = {"low_confidence_sequences": [n for n, c in cf.items() if c.get("low_confidence")],
           "n_sequences_camera_free": len(cf)}
    for k in ("frame_accuracy", "cross_view_accuracy"):
        out[f"mean_{k}"] = {a: _nanmean([(association_record(v, a) or {}).get(k, np.nan) for v in ident.values()])
                            for a in ASSOCIATIONS if any(association_record(v, a) for v in ident.values())}
    out["mean_camera_free_confidence"] = _nanmean([c.get("confidence", np.nan) for c in cf.values()])
    return out


def association_of_methods(ident: dict, labels) -> dict:
    """{method: which association its identities came from} over the sequences (distinct
    labels joined by " / "); a user's predictions: :data:`OWN_ASSOCIATION`. {} when no
    sequence's identity record says (``association_of_method``)."""
    per = defaultdict(list)
    for v in ident.values():
        for m, a in (v.get("association_of_method") or {}).items():
            if a not in per[m]:
                per[m].append(a)
    if not per:
        return {}
    return {m: OWN_ASSOCIATION if PR.is_prediction(m) else " / ".join(per[m]) for m in labels
            if PR.is_prediction(m) or per.get(m)}


def by_band_and_scene(results, per_seq: dict, methods) -> dict:
    """{band: {scene: cell}} over the sequences whose occlusion band is one of
    synth.occlusion.BANDS: cell = {"sequences", "names", "mean_occluded_share",
    "mean_le1_share", "mpjpe_mm": {method: mean over the cell's sequences}} and, when any
    sequence has true-identity results, "mpjpe_mm_true_identity" likewise."""
    has_ti = any("methods_true_identity" in e for e in per_seq.values())
    out = {}
    for band in BANDS:
        rs = [r for r in results if r.occlusion.get("band") == band]
        if not rs:
            continue
        out[band] = {}
        for scene in sorted({r.scene for r in rs}):
            cell = [per_seq[r.name] for r in rs if r.scene == scene]
            occ = [r.occlusion for r in rs if r.scene == scene]
            out[band][scene] = {
                "sequences": len(cell), "names": [r.name for r in rs if r.scene == scene],
                "mean_occluded_share": _nanmean([o.get("occluded_share", np.nan) for o in occ]),
                "mean_le1_share": _nanmean([o.get("le1_share", np.nan) for o in occ]),
                "mpjpe_mm": {m: _nanmean([e["methods"][m].get("mpjpe_mm", np.nan) for e in cell]) for m in methods}}
            if has_ti:
                out[band][scene]["mpjpe_mm_true_identity"] = {
                    m: _nanmean([e["methods_true_identity"][m].get("mpjpe_mm", np.nan) for e in cell
                                 if m in e.get("methods_true_identity", {})]) for m in methods}
    return out


#: a method "breaks" where its MPJPE first exceeds this many times its lowest-band MPJPE
BREAK_FACTOR = 2.0
#: the lowest-band MPJPE the factor is applied to is at least this (mm): exact triangulation
#: of exact 2D scores ~0 mm, and 2 x 0 would call any rounding a break
BREAK_FLOOR_MM = 1.0


def breaking_points(bands: dict, methods) -> dict:
    """Where each method breaks along the share of joints seen by at most one camera: the
    per-band mean MPJPE (``by_occlusion_band``) as a curve over the bands' mean le1_share,
    ordered by le1_share; the threshold is :data:`BREAK_FACTOR` x the MPJPE of the lowest
    (least occluded) band present; ``le1_share`` is where the curve first crosses it,
    linearly interpolated between the two band means around the crossing (None: never within
    the measured range, or not measurable)."""
    order = list(bands)  # BANDS order: least occluded first
    out = {}
    for m in methods:
        pts = sorted((bands[b]["mean_le1_share"], bands[b]["mpjpe_mm"].get(m, np.nan), b) for b in order)
        pts = [p for p in pts if np.isfinite(p[0]) and np.isfinite(p[1])]
        base_band = next((b for b in order if np.isfinite(bands[b]["mpjpe_mm"].get(m, np.nan))), None)
        e = {"lowest_band": base_band, "lowest_band_mpjpe_mm": None, "threshold_mm": None, "le1_share": None,
             "band_before": None, "band_after": None, "max_le1_share": max((p[0] for p in pts), default=None),
             "max_ratio": None}
        if base_band is not None:
            base = bands[base_band]["mpjpe_mm"][m]
            thr = BREAK_FACTOR * max(base, BREAK_FLOOR_MM)
            e |= {"lowest_band_mpjpe_mm": base, "threshold_mm": thr,
                  "max_ratio": max((p[1] for p in pts), default=np.nan) / max(base, BREAK_FLOOR_MM)}
            for (x0, y0, b0), (x1, y1, b1) in zip([(np.nan, -np.inf, None)] + pts[:-1], pts):
                if y1 > thr:
                    x = x1 if b0 is None or y1 == y0 else x0 + (thr - y0) / (y1 - y0) * (x1 - x0)
                    e |= {"le1_share": float(x), "band_before": b0, "band_after": b1}
                    break
        out[m] = e
    return out


def by_band(results, per_seq: dict, methods=METHODS) -> dict:
    """MPJPE of every method (keys of ``methods``) per occlusion band (the band each
    sequence landed in, from its meta.json), with the number of sequences and their mean
    occlusion statistics."""
    out = {}
    for band in BANDS:
        rs = [r for r in results if r.occlusion.get("band") == band]
        if not rs:
            continue
        out[band] = {"sequences": len(rs), "names": [r.name for r in rs],
                     **{f"mean_{k}": float(np.mean([r.occlusion[k] for r in rs]))
                        for k in ("occluded_share", "other_share", "self_share", "out_share", "le1_share")},
                     "mpjpe_mm": {m: float(np.nanmean([per_seq[r.name]["methods"][m].get("mpjpe_mm", np.nan) for r in rs]))
                                  for m in methods},
                     "pa_mpjpe_mm": {m: float(np.nanmean([per_seq[r.name]["methods"][m].get("pa_mpjpe_mm", np.nan) for r in rs]))
                                     for m in methods}}
        ti = [per_seq[r.name]["methods_true_identity"] for r in rs if "methods_true_identity" in per_seq[r.name]]
        if any("methods_true_identity" in e for e in per_seq.values()):
            out[band]["mpjpe_mm_true_identity"] = {m: _nanmean([e[m].get("mpjpe_mm", np.nan) for e in ti if m in e])
                                                   for m in methods}
    return out


def detector_summary(results, detector: str, boxes: str, sim_profile: str = "calibrated") -> dict:
    """Which detector produced the 2D and, for mediapipe, its measured speed: the timings
    were measured when each sequence's detections were computed (a cached run keeps them)."""
    out = {"name": detector, "label": detector_label(detector, boxes, sim_profile)}
    if detector == "mediapipe":
        infos = {r.name: r.detector_info for r in results}
        out["boxes"] = boxes
        out["oracle_boxes"] = boxes == "oracle"
        out["per_sequence"] = infos
        n_vf = sum(i.get("n_view_frames", 0) for i in infos.values())
        n_calls = sum(i.get("n_model_calls", 0) for i in infos.values())
        if n_vf:
            out["ms_per_view_frame"] = 1000 * sum(i.get("total_s", 0.0) for i in infos.values()) / n_vf
            out["ms_per_crop"] = 1000 * sum(i.get("model_s", 0.0) for i in infos.values()) / max(n_calls, 1)
            out["crops_per_view_frame"] = n_calls / n_vf
    return out


def method_metrics(pred, gt, present, fps) -> dict:
    """All scalar metrics of one method on one subject (C, T, 17, 3)."""
    ok = present & np.isfinite(pred).all(axis=(-1, -2))
    if not ok.any():
        return {"coverage": 0.0}
    p = np.where(ok[..., None, None], pred, gt)  # placeholders only: every metric below (scales included) uses ok frames
    a_f, a_s = M.accel_error(p, gt, fps=fps, valid=ok)
    return {
        "coverage": float(ok.mean()),
        "mpjpe_mm": M.mpjpe(p, gt, ok), "mpjpe_metric_mm": M.mpjpe_metric(p, gt, ok),
        "n_mpjpe_mm": M.n_mpjpe(p, gt, ok), "pa_mpjpe_mm": M.pa_mpjpe(p, gt, ok),
        "accel_mm_per_frame2": a_f, "accel_mm_per_s2": a_s,
        "bone_error_mm": M.bone_length_error(p, gt, ok), "bone_std_mm": M.bone_length_std(p, ok),
        "pck150": M.pck3d(p, gt, 150.0, ok), "auc150": M.auc(p, gt, 150.0, valid=ok),
    }


def combine(reps: dict) -> dict:
    """Several detectors' reports ({detector: aggregate(...)}) -> the comparison report
    (OUT/report.json of ``--detector sim,gt,mediapipe``)."""
    dets = list(reps)
    first = reps[dets[0]]["config"]
    combined = {
        "config": {k: v for k, v in first.items() if k not in ("detector", "sequences", "skipped")}
        | {"detectors": dets, "sequences": {d: r["config"]["sequences"] for d, r in reps.items()},
           "skipped": {d: r["config"]["skipped"] for d, r in reps.items()}},
        "by_detector": {d: {"report_dir": d, "detector": r["detector"], "table1_mpjpe_mm": r["table1_mpjpe_mm"],
                            "summary": r["summary"], "views_ablation_mpjpe_mm": r["views_ablation_mpjpe_mm"],
                            "detection_2d_error": r["detection_2d_error"][d]}
                        for d, r in reps.items()},
        "detection_2d_error": {d: r["detection_2d_error"][d] for d, r in reps.items()},
    }
    return combined
