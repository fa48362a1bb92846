"""Aggregate per-sequence results into report.json, report.md and plots."""
from __future__ import annotations

import json
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from geometry.camera import subject_to_camera
from geometry.skeleton import H36M_JOINTS

from . import detection_error as DE
from . import metrics as M
from .pipeline import METHODS, detector_label, method_metrics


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
    from synth.occlusion import BANDS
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
             _md_table(DE.MD_HEADER, rows), ""]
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


def _md_table(header, rows):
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
            _md_table(["", *bands], rows), ""]


def write_report(rep: dict, out_dir: Path, results) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "report.json", "w") as f:
        json.dump(strict_json(rep), f, indent=1, allow_nan=False)
    t1 = rep["table1_mpjpe_mm"]
    scenes = [k for k in next(iter(t1.values())) if k != "mean"]
    lines = ["# Evaluation report", "",
             f"Sequences: {len(rep['sequences'])}; detector: `{rep['config']['detector']}` ({rep['detector']['label']}); association: "
             f"`{rep['config']['association']}`. MPJPE protocol #1 in mm (17 joints, root-relative, in each view's subject-centred frame: the camera turned "
             "to look at the subject's root, the frame 2D without intrinsics determines; a rotation of the camera frame, so "
             "methods that know the cameras score the same in either), "
             "prediction rescaled once per sequence to the ground truth's mean bone length, as the paper evaluated it.", "",
             "## MPJPE by method and scene (cf. the paper's Table 1)", "",
             _md_table(["method"] + scenes + ["mean"], [[METHODS[m]] + [f"{t1[m][s]:.1f}" for s in scenes + ["mean"]] for m in t1]), ""]
    # all metrics, mean over sequences
    keys = ["mpjpe_mm", "mpjpe_metric_mm", "n_mpjpe_mm", "pa_mpjpe_mm", "accel_mm_per_frame2", "accel_mm_per_s2",
            "bone_error_mm", "bone_std_mm", "pck150", "auc150", "coverage"]
    rows = []
    for m in t1:
        vals = [np.nanmean([e["methods"][m].get(k, np.nan) for e in rep["sequences"].values()]) for k in keys]
        rows.append([METHODS[m]] + [f"{v:.3f}" if k in ("pck150", "auc150", "coverage") else f"{v:.1f}" for k, v in zip(keys, vals)])
    fps = sorted({r.fps for r in results})
    lines += ["## All metrics (mean over sequences)", "", f"Acceleration in mm/frame^2 and mm/s^2 at {fps} fps.", "",
              _md_table(["method"] + keys, rows), ""]
    ab = rep["views_ablation_mpjpe_mm"]
    lines += ["## FLEX with 1..C views (first k cameras)", "",
              _md_table(["views"] + [str(k) for k in ab], [["MPJPE (mm)"] + [f"{v:.1f}" for v in ab.values()]]), ""]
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
              _md_table(["sequence", "IDF1 naive", "ID switches naive", "IDF1 robust", "ID switches robust", "used",
                         "appearance", "association accuracy"], irows), ""]
    nv = rep["mpjpe_by_views_visible_mm"]["flex"]
    lines += ["## MPJPE by the number of cameras that see the joint", "",
              _md_table(["views visible"] + [str(k) for k in nv],
                        [[METHODS[m]] + ["-" if v is None else f"{v:.1f}" for v in rep["mpjpe_by_views_visible_mm"][m].values()] for m in t1]), ""]
    lines += band_md(rep)
    lines += detection_md({rep["config"]["detector"]: rep})
    lines += ["Plots: `mpjpe_vs_views_visible.png`, `mpjpe_by_band.png`, `per_joint.png`, `trajectory_<seq>.png`, `mpjpe_over_time_<seq>.png`. "
              "Per sequence: `<seq>/<method>/subject<s>.npz` (`joints3d_subj` (C, T, 17, 3) m, root-relative, "
              "subject-centred frames, NaN where missing; `joints3d_cam` the same in the camera frames; `R_subj` (C, T, 3, 3) "
              "camera -> subject-centred), `<seq>/flex/subject<s>.bvh`, and `<seq>/overlay/cam<c>.mp4` for rendered sequences.", ""]
    (out_dir / "report.md").write_text("\n".join(lines))
    return [out_dir / "report.json", out_dir / "report.md"] + _plots(rep, out_dir, results) + write_arrays(results, out_dir)


def write_arrays(results, out_dir: Path) -> list[Path]:
    """Per sequence, method and ground-truth subject: the reconstruction as npz (NaN where
    missing), FLEX's BVH, and overlay videos when the sequence has rendered views."""
    files = []
    for r in results:
        for sr in r.subjects:
            for m, pred in sr.preds.items():
                d = out_dir / r.name / m
                d.mkdir(parents=True, exist_ok=True)
                ok = sr.present & np.isfinite(pred).all(axis=(-1, -2))
                f = d / f"subject{sr.true_subject}.npz"
                pred = np.where(ok[..., None, None], pred, np.nan)
                np.savez_compressed(f, joints3d_subj=pred, joints3d_cam=subject_to_camera(pred, sr.R_subj),
                                    R_subj=sr.R_subj)
                files.append(f)
            f = out_dir / r.name / "flex" / f"subject{sr.true_subject}.bvh"
            if sr.flex_output is not None:
                sr.flex_output.to_bvh(f, fps=r.fps)
                files.append(f)
        files += _overlay_videos(r, out_dir / r.name / "overlay")
    return files


def _overlay_videos(r, out: Path) -> list[Path]:
    """Each view's video with the detected 2D (thin) and FLEX's skeleton reprojected with
    the ground-truth camera (thick): FLEX's root-relative pose, rescaled once per sequence
    to the true bone length and placed at the true root, for display only."""
    import cv2
    from geometry.skeleton import H36M_PARENTS
    if r.seq_dir is None or not (r.seq_dir / "views" / "cam0.mp4").is_file():
        return []
    out.mkdir(parents=True, exist_ok=True)
    cams = r.cameras
    files = []
    colours = [(0, 220, 255), (255, 120, 0), (0, 255, 0)]
    for c in range(r.n_cams):
        cap = cv2.VideoCapture(str(r.seq_dir / "views" / f"cam{c}.mp4"))
        W, H = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        f = out / f"cam{c}.mp4"
        wr = cv2.VideoWriter(str(f), cv2.VideoWriter_fourcc(*"mp4v"), r.fps, (W, H))
        proj = []
        for sr in r.subjects:
            P = subject_to_camera(M.scale_to_gt_bones(sr.preds["flex"], sr.gt, sr.present), sr.R_subj)[c]  # (T, 17, 3) camera frame, root-relative
            root = np.einsum("tij,tj->ti", cams["R"][c], sr.gt_root_world) + cams["t"][c]
            X = P + root[:, None]
            uv = np.einsum("tij,tnj->tni", cams["K"][c], X)
            proj.append(uv[..., :2] / uv[..., 2:3])
        t = 0
        while True:
            ok, img = cap.read()
            if not ok or t >= len(proj[0]):
                break
            for i, sr in enumerate(r.subjects):
                col = colours[i % 3]
                for a, p in enumerate(H36M_PARENTS):
                    if p < 0:
                        continue
                    for pts, th in ((sr.kp[c, t, :, :2], 1), (proj[i][t], 2)):
                        if np.all(np.isfinite(pts[[a, p]])):
                            cv2.line(img, tuple(np.round(pts[a]).astype(int)), tuple(np.round(pts[p]).astype(int)), col, th, cv2.LINE_AA)
            wr.write(img)
            t += 1
        cap.release()
        wr.release()
        files.append(f)
    return files


def _plots(rep, out_dir, results):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for m, d in rep["mpjpe_by_views_visible_mm"].items():
        ks = [k for k, v in d.items() if v is not None]
        ax.plot(ks, [d[k] for k in ks], marker="o", label=METHODS[m])
    ax.set_xlabel("cameras in which the joint is visible")
    ax.set_ylabel("MPJPE (mm)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "mpjpe_vs_views_visible.png", dpi=110)
    files.append(out_dir / "mpjpe_vs_views_visible.png")
    plt.close(fig)

    bb = rep.get("by_occlusion_band") or {}
    if bb:
        bands, methods = list(bb), list(rep["table1_mpjpe_mm"])
        fig, ax = plt.subplots(figsize=(7, 4))
        w = 0.8 / len(methods)
        for i, m in enumerate(methods):
            ax.bar(np.arange(len(bands)) + (i - (len(methods) - 1) / 2) * w, [bb[b]["mpjpe_mm"][m] for b in bands],
                   w, label=METHODS[m])
        ax.set_xticks(np.arange(len(bands)),
                      [f"{b}\n({bb[b]['sequences']} seq, {bb[b]['mean_occluded_share']:.0%} occluded)" for b in bands])
        ax.set_ylabel("MPJPE (mm)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
        fig.tight_layout()
        fig.savefig(out_dir / "mpjpe_by_band.png", dpi=110)
        files.append(out_dir / "mpjpe_by_band.png")
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4))
    w = 0.8 / len(METHODS)
    for i, m in enumerate(METHODS):
        v = rep["per_joint_mpjpe_mm"][m]
        ax.bar(np.arange(17) + i * w, [v[j] for j in H36M_JOINTS], width=w, label=METHODS[m])
    ax.set_xticks(np.arange(17) + 0.4)
    ax.set_xticklabels(H36M_JOINTS, rotation=60, fontsize=7)
    ax.set_ylabel("MPJPE (mm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "per_joint.png", dpi=110)
    files.append(out_dir / "per_joint.png")
    plt.close(fig)

    for r in results:
        f = _trajectory_plot(plt, r, out_dir)
        if f is not None:
            files.append(f)
        fig, ax = plt.subplots(figsize=(9, 3.2))
        for sr in r.subjects:
            e = 1000 * M.per_joint_error(M.scale_to_gt_bones(sr.preds["flex"], sr.gt, sr.present), sr.gt).mean(-1)  # (C, T)
            e = np.where(sr.present, e, np.nan)
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # frames no view detected: NaN, a gap in the line
                ax.plot(np.nanmean(e, axis=0), label=f"subject {sr.true_subject}")
            occl = (sr.n_views_visible < r.n_cams).mean(-1)  # share of joints not seen by every camera
            ax.fill_between(np.arange(len(occl)), 0, occl * np.nanmax(e), alpha=0.12, step="mid")
        ax.set_xlabel("frame")
        ax.set_ylabel("FLEX MPJPE (mm)")
        ax.set_title(f"{r.name}: error over time; shaded = share of joints occluded in some view")
        ax.legend(fontsize=7)
        fig.tight_layout()
        f = out_dir / f"mpjpe_over_time_{r.name}.png"
        fig.savefig(f, dpi=100)
        files.append(f)
        plt.close(fig)
    return files


def root_trajectory_world(sr, cams, view: int = 0):
    """FLEX's root path (T, 3) in world coordinates and its scale, for the global-position
    figure.

    FLEX gives the root depth in focal-length units and the detector the 2D pelvis; back-
    projecting them needs the intrinsics and placing them in the world the extrinsics of
    ``view``; both are used here for this visualisation only (FLEX never sees them). The
    path is compared to the truth up to one least-squares scale, fitted in the camera's
    frame (about the camera centre, so a subject standing still is well posed)."""
    K, R, t = cams["K"][view], cams["R"][view], cams["t"][view]
    d = sr.root_depth_over_focal[view]
    uv = sr.centre_px[view]
    z = d * K[:, 0, 0]
    Xc = np.stack([(uv[:, 0] - K[:, 0, 2]) / K[:, 0, 0] * z, (uv[:, 1] - K[:, 1, 2]) / K[:, 1, 1] * z, z], -1)
    Gc = np.einsum("tij,tj->ti", R, sr.gt_root_world) + t
    ok = sr.present[view] & np.isfinite(Xc).all(-1)
    k = float((Xc[ok] * Gc[ok]).sum() / max((Xc[ok] ** 2).sum(), 1e-12)) if ok.any() else np.nan
    return np.einsum("tji,tj->ti", R, k * Xc - t), k, ok


def _trajectory_plot(plt, r, out_dir):
    fig, ax = plt.subplots(figsize=(5, 5))
    drew = False
    for sr, col in zip(r.subjects, ("tab:blue", "tab:orange", "tab:green")):
        if sr.root_depth_over_focal is None:
            continue
        P, k, ok = root_trajectory_world(sr, r.cameras)
        if ok.sum() < 3:
            continue
        g = sr.gt_root_world
        ax.plot(g[:, 0], g[:, 1], color=col, lw=3, alpha=0.4, label=f"subject {sr.true_subject} truth")
        ax.plot(np.where(ok, P[:, 0], np.nan), np.where(ok, P[:, 1], np.nan), color=col, ls="--", lw=1,
                label=f"subject {sr.true_subject} FLEX (scale x{k:.2f})")
        drew = True
    if not drew:
        plt.close(fig)
        return None
    c = r.cameras["R"][0, 0].T @ -r.cameras["t"][0, 0]
    ax.plot(*c[:2], "k^", label="camera 0 (start)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{r.name}: root trajectory, top view (from camera 0)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    f = out_dir / f"trajectory_{r.name}.png"
    fig.savefig(f, dpi=100)
    plt.close(fig)
    return f


def write_combined_report(reps: dict, out_dir: Path) -> list[Path]:
    """Several detectors (``--detector sim,gt,mediapipe``): OUT/report.json and OUT/report.md
    with one Table-1 block per detector, FLEX and the baselines side by side, and the 2D
    error table of all of them. Each detector's full report is in OUT/<detector>/."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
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
    with open(out_dir / "report.json", "w") as f:
        json.dump(strict_json(combined), f, indent=1, allow_nan=False)
    lines = ["# Evaluation report: detectors compared", "",
             f"Detectors: {', '.join(f'`{d}`' for d in dets)}; association: `{first['association']}`. Same pipeline "
             "for each (tracking, association, FLEX and the baselines); MPJPE protocol #1 in mm as in each "
             "detector's own report (`<detector>/report.md`).", ""]
    means = []
    for d, r in reps.items():
        t1 = r["table1_mpjpe_mm"]
        scenes = [k for k in next(iter(t1.values())) if k != "mean"]
        lines += [f"## Table 1 with detector `{d}`: {r['detector']['label']} ({len(r['sequences'])} sequences)", "",
                  _md_table(["method"] + scenes + ["mean"],
                            [[METHODS[m]] + [f"{t1[m][s]:.1f}" for s in scenes + ["mean"]] for m in t1]), ""]
        means.append({m: t1[m]["mean"] for m in t1})
    lines += ["## MPJPE (mm), mean over scenes, by detector", "",
              _md_table(["method"] + [f"`{d}`" for d in dets], [[METHODS[m]] + [f"{mm[m]:.1f}" for mm in means] for m in METHODS]), ""]
    lines += detection_md(reps)
    (out_dir / "report.md").write_text("\n".join(lines))
    return [out_dir / "report.json", out_dir / "report.md"]
