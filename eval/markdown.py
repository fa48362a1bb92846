"""report.md: the text of the evaluation report (one detector, or several compared) from
the report dict of :mod:`eval.aggregate`. Method labels come from :data:`eval.methods.METHODS`."""
from __future__ import annotations

import numpy as np

from . import detection_error as DE
from .methods import METHODS


def detection_md(rep_by_det: dict) -> list[str]:
    """report.md lines: the 2D error table of one or several detectors."""
    rows = []
    for rep in rep_by_det.values():
        for det, table in rep["detection_2d_error"].items():
            rows += DE.md_rows(rep["detector"]["label"], table)
    lines = ["## 2D detections vs the ground-truth 2D, by visibility class", "",
             "Before tracking, with the true identities. Detection rate: share of the class's ground-truth joints "
             "detected (confidence > 0); errors over the detected ones; body size = diagonal of the subject's "
             "2D joint extent. Out-of-frame joints (code 3) are not scored.", "",
             md_table(DE.MD_HEADER, rows), ""]
    for rep in rep_by_det.values():
        d = rep["detector"]
        if "ms_per_view_frame" in d:
            lines += [f"{d['label']}: {d['ms_per_view_frame']:.0f} ms per view-frame, {d['ms_per_crop']:.1f} ms per "
                      f"BlazePose call ({d['crops_per_view_frame']:.2f} calls per view-frame), measured when the "
                      "detections were computed (they are cached per sequence).", ""]
        if d.get("name") == "mediapipe" and not d.get("oracle_boxes"):
            lines += [f"{d['label']}: for this table (and the scoring) each frame's detections are matched to the "
                      "ground-truth subjects by the instance mask under the detected pelvis; the tracker never sees it.", ""]
        if d.get("oracle_boxes"):
            lines += ["**Oracle boxes**: the person boxes and the other person's pixels come from the renderer's "
                      "instance masks, not from a detector; these numbers measure the pose network alone.", ""]
    return lines


def md_table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def band_md(rep: dict) -> list[str]:
    """report.md's difficulty section: MPJPE per occlusion band and method."""
    bb = rep.get("by_occlusion_band") or {}
    if not bb:
        return []
    bands = list(bb)
    methods = list(rep["table1_mpjpe_mm"])
    rows = [["sequences"] + [str(bb[b]["sequences"]) for b in bands],
            ["mean occluded share"] + [f"{bb[b]['mean_occluded_share']:.3f}" for b in bands],
            ["mean share hidden by the other person"] + [f"{bb[b]['mean_other_share']:.3f}" for b in bands],
            ["mean share seen by <= 1 camera"] + [f"{bb[b]['mean_le1_share']:.3f}" for b in bands]]
    rows += [[f"{METHODS[m]} MPJPE (mm)"] + [f"{bb[b]['mpjpe_mm'][m]:.1f}" for b in bands] for m in methods]
    return ["## MPJPE by occlusion band", "",
            "Band = the share of joint-views not visible (synth.occlusion: low < 0.20 <= medium < 0.30 <= hard; hard "
            "also has a joint seen by <= 1 camera for >= 0.5 s), from each sequence's meta.json.", "",
            md_table(["", *bands], rows), ""]


def report_md(rep: dict, results) -> str:
    """report.md of one detector's evaluation (``results``: the SequenceResults, for their fps)."""
    t1 = rep["table1_mpjpe_mm"]
    scenes = [k for k in next(iter(t1.values())) if k != "mean"]
    lines = ["# Evaluation report", "",
             f"Sequences: {len(rep['sequences'])}; detector: `{rep['config']['detector']}` ({rep['detector']['label']}); association: "
             f"`{rep['config']['association']}`. MPJPE protocol #1 in mm (17 joints, root-relative, in each view's subject-centred frame: the camera turned "
             "to look at the subject's root, the frame 2D without intrinsics determines; a rotation of the camera frame, so "
             "methods that know the cameras score the same in either), "
             "prediction rescaled once per sequence to the ground truth's mean bone length, as the paper evaluated it.", "",
             "## MPJPE by method and scene (cf. the paper's Table 1)", "",
             md_table(["method"] + scenes + ["mean"], [[METHODS[m]] + [f"{t1[m][s]:.1f}" for s in scenes + ["mean"]] for m in t1]), ""]
    # all metrics, mean over sequences
    keys = ["mpjpe_mm", "mpjpe_metric_mm", "n_mpjpe_mm", "pa_mpjpe_mm", "accel_mm_per_frame2", "accel_mm_per_s2",
            "bone_error_mm", "bone_std_mm", "pck150", "auc150", "coverage"]
    rows = []
    for m in t1:
        vals = [np.nanmean([e["methods"][m].get(k, np.nan) for e in rep["sequences"].values()]) for k in keys]
        rows.append([METHODS[m]] + [f"{v:.3f}" if k in ("pck150", "auc150", "coverage") else f"{v:.1f}" for k, v in zip(keys, vals)])
    fps = sorted({r.fps for r in results})
    lines += ["## All metrics (mean over sequences)", "", f"Acceleration in mm/frame^2 and mm/s^2 at {fps} fps.", "",
              md_table(["method"] + keys, rows), ""]
    ab = rep["views_ablation_mpjpe_mm"]
    lines += ["## FLEX with 1..C views (first k cameras)", "",
              md_table(["views"] + [str(k) for k in ab], [["MPJPE (mm)"] + [f"{v:.1f}" for v in ab.values()]]), ""]
    irows = []
    for n, v in rep["identity"].items():
        tr = v.get("trackers") or {}
        cells = []
        for name in ("naive", "robust"):
            t = tr.get(name)
            cells += ["-", "-"] if t is None else [f"{t['idf1']:.3f}", f"{t['idsw']} (max {t['idsw_max_view']})"]
        irows.append([n] + cells + [v.get("tracker", "naive"), "yes" if v.get("appearance") else "no",
                                    f"{v['cross_view_accuracy']:.2f}"])
    lines += ["## Identity (per-view tracking, cross-view association without cameras)", "",
              "Two per-view trackers are scored on the same detections: the paper's naive nearest-pose rule and the "
              "robust one (motion prediction, gates, re-identification by appearance; eval.tracking.track_view_robust). "
              "The tracks of the one named under 'used' feed the association and every method. ID switches are summed "
              "over the views (max: the worst view).", "",
              md_table(["sequence", "IDF1 naive", "ID switches naive", "IDF1 robust", "ID switches robust", "used",
                         "appearance", "association accuracy"], irows), ""]
    nv = rep["mpjpe_by_views_visible_mm"]["flex"]
    lines += ["## MPJPE by the number of cameras that see the joint", "",
              md_table(["views visible"] + [str(k) for k in nv],
                        [[METHODS[m]] + ["-" if v is None else f"{v:.1f}" for v in rep["mpjpe_by_views_visible_mm"][m].values()] for m in t1]), ""]
    lines += band_md(rep)
    lines += detection_md({rep["config"]["detector"]: rep})
    lines += ["Plots: `mpjpe_vs_views_visible.png`, `mpjpe_by_band.png`, `per_joint.png`, `trajectory_<seq>.png`, `mpjpe_over_time_<seq>.png`. "
              "Per sequence: `<seq>/<method>/subject<s>.npz` (`joints3d_subj` (C, T, 17, 3) m, root-relative, "
              "subject-centred frames, NaN where missing; `joints3d_cam` the same in the camera frames; `R_subj` (C, T, 3, 3) "
              "camera -> subject-centred), `<seq>/flex/subject<s>.bvh`, and `<seq>/overlay/cam<c>.mp4` for rendered sequences.", ""]
    return "\n".join(lines)


def combined_md(reps: dict) -> str:
    """report.md comparing several detectors ({detector: report dict})."""
    dets = list(reps)
    first = reps[dets[0]]["config"]
    lines = ["# Evaluation report: detectors compared", "",
             f"Detectors: {', '.join(f'`{d}`' for d in dets)}; association: `{first['association']}`. Same pipeline "
             "for each (tracking, association, FLEX and the baselines); MPJPE protocol #1 in mm as in each "
             "detector's own report (`<detector>/report.md`).", ""]
    means = []
    for d, r in reps.items():
        t1 = r["table1_mpjpe_mm"]
        scenes = [k for k in next(iter(t1.values())) if k != "mean"]
        lines += [f"## Table 1 with detector `{d}`: {r['detector']['label']} ({len(r['sequences'])} sequences)", "",
                  md_table(["method"] + scenes + ["mean"],
                            [[METHODS[m]] + [f"{t1[m][s]:.1f}" for s in scenes + ["mean"]] for m in t1]), ""]
        means.append({m: t1[m]["mean"] for m in t1})
    lines += ["## MPJPE (mm), mean over scenes, by detector", "",
              md_table(["method"] + [f"`{d}`" for d in dets], [[METHODS[m]] + [f"{mm[m]:.1f}" for mm in means] for m in METHODS]), ""]
    lines += detection_md(reps)
    return "\n".join(lines)
