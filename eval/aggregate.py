"""The report's numbers: per-sequence results aggregated into the JSON-ready report dict
(report.json), and the several-detector comparison dict. No files, no text."""
from __future__ import annotations

from collections import defaultdict

import numpy as np

from geometry.skeleton import H36M_JOINTS
from synth.occlusion import BANDS

from . import detection_error as DE
from . import metrics as M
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


def aggregate(results, cfg_dict: dict) -> dict:
    """Every number of the report (JSON-ready)."""
    per_seq, per_scene = {}, defaultdict(lambda: defaultdict(list))
    per_joint = defaultdict(lambda: np.zeros((17, 2)))
    by_nvis = defaultdict(lambda: defaultdict(lambda: [0.0, 0]))
    for r in results:
        entry = {"scene": r.scene, "n_cams": r.n_cams, "identity": {k: v for k, v in r.identity.items() if k != "per_view"},
                 "identity_per_view": r.identity.get("per_view", []), "views_ablation_mpjpe_mm": r.views_ablation,
                 "methods": {}}
        for m in METHODS:
            subj = [method_metrics(sr.preds[m], sr.gt, sr.present, r.fps) for sr in r.subjects]
            keys = sorted({k for s in subj for k in s})
            entry["methods"][m] = {k: float(np.nanmean([s.get(k, np.nan) for s in subj])) for k in keys}
            entry["methods"][m]["per_subject"] = subj
            per_scene[r.scene][m].append(entry["methods"][m].get("mpjpe_mm", np.nan))
            for sr in r.subjects:
                ok = sr.present & np.isfinite(sr.preds[m]).all(axis=(-1, -2))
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
        entry["occlusion"] = r.occlusion
        per_seq[r.name] = entry
    scenes = sorted(per_scene)
    table = {m: {s: float(np.nanmean(per_scene[s][m])) for s in scenes} for m in METHODS}
    for m in METHODS:
        table[m]["mean"] = float(np.nanmean([table[m][s] for s in scenes]))
    ablation = defaultdict(list)
    for e in per_seq.values():
        for k, v in e["views_ablation_mpjpe_mm"].items():
            ablation[int(k)].append(v)
    ident = {n: e["identity"] for n, e in per_seq.items()}
    metric_keys = sorted({k for e in per_seq.values() for m in METHODS for k in e["methods"][m] if k != "per_subject"})
    summary = {m: {k: float(np.nanmean([e["methods"][m].get(k, np.nan) for e in per_seq.values()])) for k in metric_keys}
               for m in METHODS}
    det = cfg_dict.get("detector", "sim")
    boxes = cfg_dict.get("boxes", "tracks")
    return {
        "config": cfg_dict,
        "detector": detector_summary(results, det, boxes, cfg_dict.get("sim_profile", "calibrated")),
        "detection_2d_error": {det: DE.summarize([r.detection_2d for r in results if r.detection_2d])},
        "summary": {"methods": summary, "method_labels": METHODS,
                    "identity": {k: float(np.nanmean([v[k] for v in ident.values()])) for k in ("idsw", "idf1", "cross_view_accuracy")},
                    "identity_by_tracker": {name: {k: float(np.nanmean([v["trackers"][name][k] for v in ident.values()]))
                                                   for k in ("idsw", "idsw_max_view", "idf1")}
                                            for name in ("naive", "robust")
                                            if all(name in v.get("trackers", {}) for v in ident.values())}},
        "table1_mpjpe_mm": table,
        "views_ablation_mpjpe_mm": {k: float(np.nanmean(v)) for k, v in sorted(ablation.items())},
        "per_joint_mpjpe_mm": {m: dict(zip(H36M_JOINTS, (per_joint[m][:, 0] / np.maximum(per_joint[m][:, 1], 1)).round(2).tolist()))
                               for m in METHODS},
        "mpjpe_by_views_visible_mm": {m: {int(k): (v[0] / v[1] if v[1] else None) for k, v in sorted(by_nvis[m].items())}
                                      for m in METHODS},
        "joint_counts_by_views_visible": {int(k): v[1] for k, v in sorted(by_nvis["flex"].items())},
        "identity": ident,
        "by_occlusion_band": by_band(results, per_seq),
        "sequences": per_seq,
    }


def by_band(results, per_seq: dict) -> dict:
    """MPJPE of every method per occlusion band (the band each sequence landed in, from
    its meta.json), with the number of sequences and their mean occlusion statistics."""
    out = {}
    for band in BANDS:
        rs = [r for r in results if r.occlusion.get("band") == band]
        if not rs:
            continue
        out[band] = {"sequences": len(rs), "names": [r.name for r in rs],
                     **{f"mean_{k}": float(np.mean([r.occlusion[k] for r in rs]))
                        for k in ("occluded_share", "other_share", "self_share", "out_share", "le1_share")},
                     "mpjpe_mm": {m: float(np.nanmean([per_seq[r.name]["methods"][m].get("mpjpe_mm", np.nan) for r in rs]))
                                  for m in METHODS},
                     "pa_mpjpe_mm": {m: float(np.nanmean([per_seq[r.name]["methods"][m].get("pa_mpjpe_mm", np.nan) for r in rs]))
                                     for m in METHODS}}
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
