"""report.md: the text of the evaluation report (one detector, or several compared) from
the report dict of :mod:`eval.aggregate`. Method labels come from the report's
``summary.method_labels`` (:data:`eval.methods.METHODS` plus a user's predictions)."""
from __future__ import annotations

import numpy as np

from . import detection_error as DE
from .aggregate import association_record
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


def labels_of(rep: dict) -> dict:
    """{method key: label} of a report dict (the registry's for a report without them)."""
    return rep.get("summary", {}).get("method_labels") or METHODS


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
    labels = labels_of(rep)
    rows = [["sequences"] + [str(bb[b]["sequences"]) for b in bands],
            ["mean occluded share"] + [f"{bb[b]['mean_occluded_share']:.3f}" for b in bands],
            ["mean share hidden by the other person"] + [f"{bb[b]['mean_other_share']:.3f}" for b in bands],
            ["mean share seen by <= 1 camera"] + [f"{bb[b]['mean_le1_share']:.3f}" for b in bands]]
    rows += [[f"{labels[m]} MPJPE (mm)"] + [f"{bb[b]['mpjpe_mm'][m]:.1f}" for b in bands] for m in methods]
    return ["## MPJPE by occlusion band", "",
            "Band = the share of joint-views not visible (synth.occlusion: low < 0.20 <= medium < 0.30 <= hard; hard "
            "also has a joint seen by <= 1 camera for >= 0.5 s), from each sequence's meta.json.", "",
            md_table(["", *bands], rows), ""]


def _mm(v, fmt: str = ".1f") -> str:
    """A millimetre cell: '-' for a missing (None / NaN) value."""
    return "-" if v is None or not np.isfinite(v) else format(v, fmt)


def table1_md(rep: dict) -> list[str]:
    """report.md's Table 1: MPJPE per method and scene (+ mean over scenes). With the
    true-identity results (``table1_true_identity_mpjpe_mm``) each scene has three columns:
    the pipeline's MPJPE, the true-identity MPJPE and the identity cost (pipeline minus true
    identities), followed by a note on what they are; with ``summary.association_of_method``
    the association each method used, one line per distinct association."""
    t1 = rep["table1_mpjpe_mm"]
    labels = labels_of(rep)
    cols = [k for k in next(iter(t1.values())) if k != "mean"] + ["mean"]
    ti, cost = rep.get("table1_true_identity_mpjpe_mm"), rep.get("table1_identity_cost_mm")
    if ti is None:
        lines = [md_table(["method"] + cols, [[labels[m]] + [f"{t1[m][s]:.1f}" for s in cols] for m in t1]), ""]
    else:
        header = ["method"] + [h for s in cols for h in (s, f"{s} true ids", f"{s} identity cost")]
        rows = [[labels[m]] + [c for s in cols for c in (_mm(t1[m][s]), _mm(ti.get(m, {}).get(s)),
                                                           _mm(cost.get(m, {}).get(s), "+.1f"))] for m in t1]
        lines = [md_table(header, rows), "",
                 "Per scene: the pipeline's MPJPE (each method on the identities our per-view tracking and cross-view "
                 "association produced), beside it `true ids`, the same method rerun on the same detections with the true "
                 "identities (oracle per-view tracking and cross-view association, one reconstruction per ground-truth "
                 "subject), and `identity cost` = pipeline minus true ids (mean over the sequences both scored): the "
                 "MPJPE that wrong identities cost; what is left in `true ids` is the reconstruction's own error.", ""]
    assoc = rep.get("summary", {}).get("association_of_method") or {}
    if assoc:
        by = {}
        for m in t1:
            if m in assoc:
                by.setdefault(assoc[m], []).append(labels[m])
        lines += ["Association each method's identities came from:", ""]
        lines += [f"- {a}: {', '.join(ms)}" for a, ms in by.items()] + [""]
    return lines


def _acc(rec: dict | None, key: str) -> str:
    v = None if rec is None else rec.get(key)
    return "-" if v is None or not np.isfinite(v) else f"{v:.3f}"


def association_md(rep: dict) -> list[str]:
    """report.md's cross-view association table (the identity section), [] when no sequence
    carries the association records: per sequence the camera-free association's frame and
    cross-view accuracy and confidence, the calibrated associations' frame accuracy (exact /
    3% perturbed cameras), and a WARNING on rows whose camera-free association has low
    confidence, announced above the table."""
    ident = rep.get("identity") or {}
    if not any(association_record(v, a) for v in ident.values() for a in ("camera_free", "calibrated_exact")):
        return []
    rows, flagged, n_cf = [], [], 0
    for n, v in ident.items():
        cf = association_record(v, "camera_free")
        low = bool(cf and cf.get("low_confidence"))
        n_cf += cf is not None
        if low:
            flagged.append(n)
        rows.append([n, _acc(cf, "frame_accuracy"), _acc(cf, "cross_view_accuracy"), _acc(cf, "confidence"),
                     _acc(association_record(v, "calibrated_exact"), "frame_accuracy"),
                     _acc(association_record(v, "calibrated_perturbed_3pct"), "frame_accuracy"),
                     "**WARNING: low confidence**" if low else ""])
    lines = ["### Cross-view association per sequence", "",
             "Camera-free: the association FLEX, FLEX + fit and averaged monocular use (no cameras); calibrated: the one "
             "each triangulation baseline makes with the cameras it is given (exact or 3% perturbed). Frame accuracy: "
             "share of frames whose cross-view assignment is the true one; cross-view accuracy: of the whole-sequence "
             "assignment; confidence: how clearly the chosen assignment beat the next best (low: the identities may be "
             "wrong).", ""]
    if flagged:
        lines += [f"**{len(flagged)} of {n_cf} sequences have a low-confidence camera-free association: "
                  f"{', '.join(flagged)}**", ""]
    lines += [md_table(["sequence", "camera-free frame acc.", "camera-free cross-view acc.", "camera-free confidence",
                        "calibrated (exact) frame acc.", "calibrated (3%) frame acc.", "warning"], rows), ""]
    return lines


def single_view_shares(rep: dict) -> dict:
    """{sequence: le1_share} of the sequences whose occlusion statistics give the share of
    joint-frames seen by at most one camera (the x of ``mpjpe_vs_single_view_share.png``)."""
    out = {}
    for n, e in rep.get("sequences", {}).items():
        v = (e.get("occlusion") or {}).get("le1_share")
        if v is not None and np.isfinite(v):
            out[n] = float(v)
    return out


def band_scene_md(rep: dict) -> list[str]:
    """report.md's stress test: per method a table band x scene of MPJPE (mm), in brackets
    the true-identity MPJPE where the report has it, the first column the band's measured
    occlusion; then where each method breaks (``breaking_point_le1_share``). [] without
    occlusion bands."""
    bs, bb = rep.get("by_occlusion_band_and_scene") or {}, rep.get("by_occlusion_band") or {}
    if not bs:
        return []
    labels = labels_of(rep)
    methods = list(rep["table1_mpjpe_mm"])
    scenes = sorted({s for cells in bs.values() for s in cells})
    has_ti = any("mpjpe_mm_true_identity" in c for cells in bs.values() for c in cells.values())

    def cell(mm, ti):
        return _mm(mm) + (f" ({_mm(ti)})" if has_ti else "")

    def band_cell(b):
        return (f"{b}: {bb[b]['sequences']} seq, {bb[b]['mean_occluded_share']:.0%} occluded, "
                f"{bb[b]['mean_le1_share']:.1%} seen by <= 1 camera")
    lines = ["## Stress test: MPJPE by occlusion band and scene", "",
             "Per method, MPJPE (mm) of the sequences of each band and scene"
             + (", in brackets the same with the true identities (oracle tracking and association)" if has_ti else "")
             + ". First column: the band's sequences, their mean share of joint-views not visible and mean share of "
             "joint-frames seen by at most one camera (from meta.json); `all`: mean over the band's sequences. "
             "Sequences per cell: report.json `by_occlusion_band_and_scene`.", ""]
    for m in methods:
        rows = []
        for b, cells in bs.items():
            rows.append([band_cell(b)] + [cell(cells[s]["mpjpe_mm"].get(m), cells[s].get("mpjpe_mm_true_identity", {}).get(m))
                                          if s in cells else "-" for s in scenes]
                        + [cell(bb[b]["mpjpe_mm"].get(m), bb[b].get("mpjpe_mm_true_identity", {}).get(m))])
        lines += [f"### {labels[m]}", "", md_table(["band", *scenes, "all"], rows), ""]
    bp = rep.get("breaking_point_le1_share") or {}
    if bp:
        lines += ["Where each method breaks: the share of joint-frames seen by at most one camera (le1_share) at which "
                  "its per-band mean MPJPE first exceeds 2x its lowest band's (at least 2 mm), interpolated linearly "
                  "between the band means"
                  + (" (`mpjpe_vs_single_view_share.png` shows every sequence):" if len(single_view_shares(rep)) >= 2 else ":"),
                  ""]
        lines += [f"- {break_sentence(labels[m], bp[m])}" for m in methods if m in bp] + [""]
    return lines


def break_sentence(label: str, e: dict) -> str:
    """One method's breaking point (an entry of ``breaking_point_le1_share``) as a sentence."""
    if e.get("lowest_band") is None or e.get("lowest_band_mpjpe_mm") is None:
        return f"{label}: not measurable (no MPJPE in any band)."
    base = f"{e['lowest_band_mpjpe_mm']:.1f} mm in the {e['lowest_band']} band"
    if e.get("le1_share") is None:
        top = e.get("max_le1_share")
        ratio = e.get("max_ratio")
        upto = (f" (at most {ratio:.1f}x its {base}, up to le1_share {top:.3f})"
                if top is not None and ratio is not None and np.isfinite(ratio) else f" (its {base})")
        return f"{label}: does not break within the measured range{upto}."
    where = (f"between the {e['band_before']} and {e['band_after']} band means" if e.get("band_before")
             else f"already at the {e['band_after']} band's mean")
    return (f"{label}: exceeds {e['threshold_mm']:.1f} mm (2x {base}) from le1_share {e['le1_share']:.3f} "
            f"({where}).")


def predictions_md(rep: dict) -> list[str]:
    """report.md's section on the user's predictions (``--predictions``): folders, the
    sequences each scored and missed, and how identities were matched; [] without any."""
    preds = rep.get("predictions") or {}
    if not preds:
        return []
    rows = []
    for key, p in preds.items():
        matched = []
        for n in p["sequences_scored"]:
            e = rep["sequences"][n].get("predictions", {}).get(key, {})
            if e.get("identities") == "unknown":
                matched.append(f"{n}: {e['matching']}" + ("" if e["matching_is_given_order"] else " (reordered)"))
        rows.append([p["label"], f"`{p['folder']}`", str(len(p["sequences_scored"])),
                     ", ".join(p["missing_sequences"]) or "none", "/".join(p["identities"]) or "-",
                     "; ".join(matched) or "given order"])
    return ["## Your predictions (`--predictions`)", "",
            "Scored on every frame of the ground-truth person, not only the frames the detector found (the built-in "
            "methods' rows): coverage is the share of those frames predicted. A sequence a folder has no file for "
            "counts as coverage 0 and is left out of its MPJPE means. Identities `unknown`: predicted subjects matched "
            "to the ground-truth ones per sequence (Hungarian algorithm on root-relative MPJPE); matching[s] is the "
            "predicted subject scored as ground-truth subject s. Exported as `<seq>/pred-<name>/subject<s>.npz`.", "",
            md_table(["method", "folder", "sequences scored", "missing sequences", "identities", "matching"], rows), ""]


def report_md(rep: dict, results) -> str:
    """report.md of one detector's evaluation (``results``: the SequenceResults, for their fps)."""
    t1 = rep["table1_mpjpe_mm"]
    labels = labels_of(rep)
    lines = ["# Evaluation report", "",
             f"Sequences: {len(rep['sequences'])}; detector: `{rep['config']['detector']}` ({rep['detector']['label']}); association: "
             f"`{rep['config']['association']}`. MPJPE protocol #1 in mm (17 joints, root-relative, in each view's subject-centred frame: the camera turned "
             "to look at the subject's root, the frame 2D without intrinsics determines; a rotation of the camera frame, so "
             "methods that know the cameras score the same in either), "
             "prediction rescaled once per sequence to the ground truth's mean bone length, as the paper evaluated it.", "",
             "## MPJPE by method and scene (cf. the paper's Table 1)", ""] + table1_md(rep)
    # all metrics, mean over sequences
    keys = ["mpjpe_mm", "mpjpe_metric_mm", "n_mpjpe_mm", "pa_mpjpe_mm", "accel_mm_per_frame2", "accel_mm_per_s2",
            "bone_error_mm", "bone_std_mm", "pck150", "auc150", "coverage"]
    rows = []
    for m in t1:
        vals = [np.nanmean([e["methods"][m].get(k, np.nan) for e in rep["sequences"].values()]) for k in keys]
        rows.append([labels[m]] + [f"{v:.3f}" if k in ("pck150", "auc150", "coverage") else f"{v:.1f}" for k, v in zip(keys, vals)])
    fps = sorted({r.fps for r in results})
    lines += ["## All metrics (mean over sequences)", "", f"Acceleration in mm/frame^2 and mm/s^2 at {fps} fps.", "",
              md_table(["method"] + keys, rows), ""]
    lines += predictions_md(rep)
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
              "robust one (motion prediction, gates, re-identification by appearance; flex.people.tracking.track_view_robust). "
              "The tracks of the one named under 'used' feed the association and every method. ID switches are summed "
              "over the views (max: the worst view).", "",
              md_table(["sequence", "IDF1 naive", "ID switches naive", "IDF1 robust", "ID switches robust", "used",
                         "appearance", "association accuracy"], irows), ""]
    lines += association_md(rep)
    nv = rep["mpjpe_by_views_visible_mm"]["flex"]
    lines += ["## MPJPE by the number of cameras that see the joint", "",
              md_table(["views visible"] + [str(k) for k in nv],
                        [[labels[m]] + ["-" if v is None else f"{v:.1f}" for v in rep["mpjpe_by_views_visible_mm"][m].values()] for m in t1]), ""]
    lines += band_md(rep)
    lines += band_scene_md(rep)
    lines += detection_md({rep["config"]["detector"]: rep})
    single = "`mpjpe_vs_single_view_share.png`, " if len(single_view_shares(rep)) >= 2 else ""
    lines += [f"Plots: `mpjpe_vs_views_visible.png`, `mpjpe_by_band.png`, {single}`per_joint.png`, `trajectory_<seq>.png`, `mpjpe_over_time_<seq>.png`. "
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
    means, labels = [], {}
    for d, r in reps.items():
        t1 = r["table1_mpjpe_mm"]
        labels |= {m: v for m, v in labels_of(r).items() if m not in labels}
        scenes = [k for k in next(iter(t1.values())) if k != "mean"]
        lines += [f"## Table 1 with detector `{d}`: {r['detector']['label']} ({len(r['sequences'])} sequences)", "",
                  md_table(["method"] + scenes + ["mean"],
                            [[labels[m]] + [f"{t1[m][s]:.1f}" for s in scenes + ["mean"]] for m in t1]), ""]
        means.append({m: t1[m]["mean"] for m in t1})
    lines += ["## MPJPE (mm), mean over scenes, by detector", "",
              md_table(["method"] + [f"`{d}`" for d in dets],
                        [[labels[m]] + [f"{mm[m]:.1f}" if m in mm else "-" for mm in means] for m in labels]), ""]
    lines += detection_md(reps)
    return "\n".join(lines)
