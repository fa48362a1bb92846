"""The report's figures: MPJPE by visible views, by occlusion band and per joint, and per
sequence FLEX's error over time and its root trajectory (top view)."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from geometry import metrics as M
from geometry.camera import camera_centre, world_to_cam
from geometry.skeleton import H36M_JOINTS

from .markdown import single_view_shares
from .methods import METHODS
from .predictions import is_prediction


def _pyplot():
    # matplotlib imported here, not at the top: matplotlib.pyplot adds 1.2-1.8 s on top of
    # eval.run's other imports (-X importtime), which `eval.run --help` and the input
    # errors (they never plot) would pay
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def write_plots(rep: dict, out_dir: Path) -> list[Path]:
    """The report's figures over all sequences (report.md lists them) into ``out_dir``;
    returns their paths. Each sequence's own figures: :func:`write_sequence_plots`."""
    plt = _pyplot()
    files = []
    labels = rep["summary"].get("method_labels") or METHODS  # the registry's and any --predictions methods
    fig, ax = plt.subplots(figsize=(6, 4))
    for m, d in rep["mpjpe_by_views_visible_mm"].items():
        ks = [k for k, v in d.items() if v is not None]
        ax.plot(ks, [d[k] for k in ks], marker="o", label=labels[m])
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
                   w, label=labels[m])
        ax.set_xticks(np.arange(len(bands)),
                      [f"{b}\n({bb[b]['sequences']} seq, {bb[b]['mean_occluded_share']:.0%} occluded)" for b in bands])
        ax.set_ylabel("MPJPE (mm)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
        fig.tight_layout()
        fig.savefig(out_dir / "mpjpe_by_band.png", dpi=110)
        files.append(out_dir / "mpjpe_by_band.png")
        plt.close(fig)

    f = single_view_share_plot(plt, rep, out_dir)
    if f is not None:
        files.append(f)

    fig, ax = plt.subplots(figsize=(9, 4))
    w = 0.8 / len(labels)
    for i, m in enumerate(labels):
        v = rep["per_joint_mpjpe_mm"][m]
        ax.bar(np.arange(17) + i * w, [v[j] for j in H36M_JOINTS], width=w, label=labels[m])
    ax.set_xticks(np.arange(17) + 0.4)
    ax.set_xticklabels(H36M_JOINTS, rotation=60, fontsize=7)
    ax.set_ylabel("MPJPE (mm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "per_joint.png", dpi=110)
    files.append(out_dir / "per_joint.png")
    plt.close(fig)
    return files


def write_sequence_plots(r, out_dir: Path) -> list[Path]:
    """One sequence's figures (a SequenceResult ``r``) into ``out_dir``: its root trajectory
    (top view) and FLEX's error over time; returns their paths."""
    plt = _pyplot()
    files = []
    f = _trajectory_plot(plt, r, out_dir)
    if f is not None:
        files.append(f)
    fig, ax = plt.subplots(figsize=(9, 3.2))
    for k, sr in enumerate(r.subjects):
        colour = f"C{k}"
        top = 0.0
        for m, style in (("flex", "-"), ("flex_fit", "--")):
            ok = sr.present & np.isfinite(sr.preds[m]).all(axis=(-1, -2))
            if not ok.any():
                continue
            e = 1000 * M.per_joint_error(M.scale_to_gt_bones(sr.preds[m], sr.gt, ok), sr.gt).mean(-1)  # (C, T)
            e = np.where(ok, e, np.nan)
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # frames no view detected: NaN, a gap in the line
                line = np.nanmean(e, axis=0)  # (T,) mean over the views
                ax.plot(line, style, color=colour, label=f"subject {sr.true_subject}, {METHODS[m]}")
                top = max(top, float(np.nanmax(line)))
        occl = (sr.n_views_visible < r.n_cams).mean(-1)  # share of joints not seen by every camera
        ax.fill_between(np.arange(len(occl)), 0, occl * top, alpha=0.12, step="mid", color=colour)
    ax.set_xlabel("frame")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title(f"{r.name}: error over time (solid FLEX, dashed FLEX + fit); shaded = share of joints occluded in some view",
                 fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    f = out_dir / f"mpjpe_over_time_{r.name}.png"
    fig.savefig(f, dpi=100)
    files.append(f)
    plt.close(fig)
    return files


#: the methods mpjpe_vs_single_view_share.png shows (with every user's prediction, pred:*)
HEADLINE_METHODS = ("flex", "flex_fit", "triangulation_exact", "triangulation_exact_ransac")


def single_view_share_plot(plt, rep: dict, out_dir: Path):
    """``mpjpe_vs_single_view_share.png``: MPJPE (mm) of each sequence against its share of
    joint-frames seen by at most one camera (le1_share, meta.json), one colour per headline
    method (:data:`HEADLINE_METHODS` and every ``pred:*``), filled markers per sequence and a
    line through the per-band means; with true-identity results a second panel, the same
    with the true identities (hollow markers, dashed line). None (no file) when fewer than 2
    sequences have occlusion statistics."""
    shares = single_view_shares(rep)
    if len(shares) < 2:
        return None
    labels = rep["summary"].get("method_labels") or METHODS
    methods = [m for m in labels if m in HEADLINE_METHODS or is_prediction(m)]
    seqs = rep["sequences"]
    bb = rep.get("by_occlusion_band") or {}
    has_ti = any("methods_true_identity" in seqs[n] for n in shares)
    panels = [("methods", "mpjpe_mm", "identities from our tracking and association")]
    if has_ti:
        panels.append(("methods_true_identity", "mpjpe_mm_true_identity", "true identities (oracle association)"))
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.5), sharey=True, squeeze=False)
    for ax, (field, band_field, title) in zip(axes[0], panels):
        hollow = field == "methods_true_identity"
        for i, m in enumerate(methods):
            colour = f"C{i % 10}"
            pts = [(x, seqs[n].get(field, {}).get(m, {}).get("mpjpe_mm")) for n, x in shares.items()]
            pts = [(x, y) for x, y in pts if y is not None and np.isfinite(y)]
            if pts:
                xs, ys = zip(*pts)
                ax.scatter(xs, ys, s=22, edgecolors=colour, facecolors="none" if hollow else colour,
                           alpha=0.8, label=labels[m])
            line = sorted((bb[b]["mean_le1_share"], bb[b].get(band_field, {}).get(m, np.nan)) for b in bb)
            line = [(x, y) for x, y in line if np.isfinite(x) and np.isfinite(y)]
            if len(line) >= 2:
                ax.plot(*zip(*line), "--" if hollow else "-", color=colour, lw=1.5, marker="D", ms=4,
                        mfc="none" if hollow else colour)  # the band means
        for b in bb:  # where the bands sit along x
            ax.axvline(bb[b]["mean_le1_share"], color="0.7", lw=0.8, ls=":")
            ax.annotate(b, (bb[b]["mean_le1_share"], 0.99), xycoords=("data", "axes fraction"), fontsize=7,
                        ha="center", va="top", color="0.4")
        ax.set_xlabel("share of joint-frames seen by at most one camera (le1_share, per sequence)")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("MPJPE (mm)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("MPJPE vs single-view share: points = sequences, lines = per-band means"
                 + (" (right: true identities, hollow)" if has_ti else ""), fontsize=10)
    fig.tight_layout()
    f = out_dir / "mpjpe_vs_single_view_share.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f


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
    Gc = world_to_cam(sr.gt_root_world[:, None], R, t)[:, 0]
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
    c = camera_centre(r.cameras["R"][0, 0], r.cameras["t"][0, 0])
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
