"""What knowing the cameras would have given: ``flex.video --calib CALIB``.

FLEX stays camera-free. Beside it, with the user's calibration (geometry.calibration):

* **the calibrated reference**: a RANSAC triangulation (geometry.triangulate.triangulate_ransac,
  distortion removed) of the same tracked 2D of each person, and its reprojection error
  (px, through the full camera model with distortion) per view and per person: how well the
  calibration and the 2D agree;
* **FLEX vs the reference**, per view: MPJPE in each view's subject-centred frame with the
  paper's one rescale per sequence to the reference's bone length (geometry.metrics, as eval.run
  scores FLEX),
  and PA-MPJPE; over the frames where FLEX used that view and the reference has the joint;
* **a cross-view identity check**: in each view, the share of frames where a person's 2D lies
  closer to the reprojection of their own reference than to the other person's, and within
  :data:`IDENTITY_GATE` body sizes of it.

There is no ground truth in real footage: the reference has its own error, so differences far
above its reprojection error are FLEX's.
"""
from __future__ import annotations

import warnings

import numpy as np

from geometry import metrics as M
from geometry.calibration import Calibration
from geometry.camera import project_points, subject_truth
from geometry.detections import MIN_JOINTS, body_size_px
from geometry.triangulate import triangulate_ransac

#: a view's 2D counts as its person's when the median joint distance to the reprojected
#: reference is within this many 2D body sizes (eval.detection_error.MATCH_GATE, the same
#: gate that decides whether a detection is a person)
IDENTITY_GATE = 0.2
#: a joint is used by the reference where its confidence is at least this
MIN_CONF = 0.3


def match_views(video_names: list[str], cal: Calibration) -> list[int]:
    """The calibration camera of each video: by name (video file stem == camera name, for
    every video), else by order when the counts are equal; ValueError (one line) otherwise."""
    names = list(cal.names)
    if all(v in names for v in video_names) and len(set(video_names)) == len(video_names):
        return [names.index(v) for v in video_names]
    if len(video_names) == len(names):
        return list(range(len(names)))
    raise ValueError(f"{cal.source}: {len(names)} cameras ({', '.join(names)}) for {len(video_names)} videos "
                     f"({', '.join(video_names)}); name the videos after the cameras or give one video per camera")


def check_sizes(video_sizes, cal: Calibration, order, tol: float = 0.02) -> list[str]:
    """Notes on videos whose size differs from their camera's (within ``tol``: used as is);
    ValueError where it differs by more (the pixels would not mean the calibration's)."""
    notes = []
    for (w, h), c in zip(video_sizes, order):
        cw, ch = (int(v) for v in cal.image_size[c])
        if (w, h) == (cw, ch):
            continue
        if abs(w / cw - 1) > tol or abs(h / ch - 1) > tol:
            raise ValueError(f"{cal.source}: camera {cal.names[c]!r} is {cw} x {ch} px, its video {w} x {h}; "
                             "give the calibration of these videos (sizes within 2% are used as they are)")
        notes.append(f"camera {cal.names[c]!r}: video {w} x {h} px, calibration {cw} x {ch}: pixels used as they are")
    return notes


def reference(kp, cal: Calibration, order) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One person's calibrated reference: ``kp`` (K, T, 17, 3) tracked 2D of the K videos
    (``order[k]`` their camera). Returns X_world (T, 17, 3) m (NaN where fewer than two
    views agree), its reprojection (K, T, 17, 2) px and the reprojection error (K, T, 17) px
    (NaN where not detected)."""
    kp = np.asarray(kp, float)
    K_, R, t, d = cal.K[order], cal.R[order], cal.t[order], cal.dist[order]
    X, _ = triangulate_ransac(kp, K_, R, t, dist=d, min_conf=MIN_CONF)
    uv = reproject(X, cal, order)
    det = (np.nan_to_num(kp[..., 2]) >= MIN_CONF) & np.isfinite(kp[..., :2]).all(-1)
    err = np.where(det, np.linalg.norm(uv - kp[..., :2], axis=-1), np.nan)
    return X, uv, err


def reproject(X_world, cal: Calibration, order) -> np.ndarray:
    """(T, 17, 3) world -> (K, T, 17, 2) px in the cameras ``order``, with distortion."""
    X = np.asarray(X_world, float)
    uv, _ = project_points(X[None], cal.K[order][:, None], cal.R[order][:, None], cal.t[order][:, None],
                           cal.dist[order][:, None])
    return uv


def flex_vs_reference(joints3d, view_mask, X_ref, cal: Calibration, order) -> dict:
    """FLEX's (K, T, 17, 3) (subject-centred frames) against the reference, per view:
    {"mpjpe_mm": [K], "pa_mpjpe_mm": [K], "frames": [K]} and their means over views."""
    T = joints3d.shape[1]
    R = np.broadcast_to(cal.R[order][:, None], (len(order), T, 3, 3))
    t = np.broadcast_to(cal.t[order][:, None], (len(order), T, 3))
    have = np.isfinite(X_ref).all(-1).all(-1)  # (T,) the reference has every joint
    X_fill = np.where(have[:, None, None], X_ref, 0.0)
    ref, _ = subject_truth(X_fill, R, t)  # the reference in each view's subject-centred frame, as FLEX predicts
    out = {"mpjpe_mm": [], "pa_mpjpe_mm": [], "frames": []}
    for k in range(len(order)):
        ok = np.asarray(view_mask[k], bool) & have
        out["frames"].append(int(ok.sum()))
        if ok.sum() < 2:
            out["mpjpe_mm"].append(None)
            out["pa_mpjpe_mm"].append(None)
            continue
        out["mpjpe_mm"].append(round(M.mpjpe(joints3d[k:k + 1], ref[k:k + 1], ok[None]), 1))
        out["pa_mpjpe_mm"].append(round(M.pa_mpjpe(joints3d[k:k + 1], ref[k:k + 1], ok[None]), 1))
    for key in ("mpjpe_mm", "pa_mpjpe_mm"):
        v = [x for x in out[key] if x is not None]
        out[f"mean_{key}"] = round(float(np.mean(v)), 1) if v else None
    return out


def identity_check(kps, reps) -> list[list[float | None]]:
    """[person][view] share of the frames the person is detected in whose 2D is within
    IDENTITY_GATE body sizes of their own reprojected reference (``reps[p]`` (K, T, 17, 2)
    px, :func:`reference`) and closer to it than to any other person's (None: never
    detected in that view)."""
    shares = []
    for p, kp in enumerate(kps):
        kp = np.asarray(kp, float)
        det = (np.nan_to_num(kp[..., 2]) >= MIN_CONF) & np.isfinite(kp[..., :2]).all(-1)  # (K, T, 17)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # frames without a joint: NaN
            dist = [np.nanmedian(np.where(det, np.linalg.norm(r - kp[..., :2], axis=-1), np.nan), axis=-1) for r in reps]
            size = body_size_px(reps[p])  # (K, T) the reference's own 2D size
        own = dist[p]
        ok = np.isfinite(own) & (own <= IDENTITY_GATE * size)
        for q in range(len(reps)):
            if q != p:
                ok &= ~(dist[q] < own)
        seen = det.sum(-1) >= MIN_JOINTS
        row = []
        for k in range(kp.shape[0]):
            n = int(seen[k].sum())
            row.append(round(float((ok[k] & seen[k]).sum() / n), 3) if n else None)
        shares.append(row)
    return shares


def compare(people, kps, cal: Calibration, video_names: list[str], video_sizes) -> dict:
    """The ``calibrated`` section of flex.video's summary.json: every person's reference,
    its reprojection error, FLEX vs it, and the identity check. ``people``: FlexOutputs."""
    order = match_views(video_names, cal)
    notes = list(cal.notes) + check_sizes(video_sizes, cal, order)
    refs, reps, persons = [], [], []
    for o, kp in zip(people, kps):
        X, uv, err = reference(kp, cal, order)
        refs.append(X)
        reps.append(uv)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a view without detections: NaN
            per_view = [None if not np.isfinite(e).any() else round(float(np.nanmedian(e)), 1) for e in err]
        persons.append({"reprojection_median_px": round(float(np.nanmedian(err)), 1) if np.isfinite(err).any() else None,
                        "reprojection_median_px_per_view": per_view,
                        "reference_frames": int(np.isfinite(X).all(-1).all(-1).sum()),
                        "flex_vs_reference": flex_vs_reference(o.joints3d, o.view_mask, X, cal, order)})
    shares = identity_check(kps, reps)
    for p, s in zip(persons, shares):
        p["identity_consistent_share_per_view"] = s
    all_err = [p["reprojection_median_px"] for p in persons if p["reprojection_median_px"] is not None]
    return {"calibration": cal.source, "cameras": [cal.names[c] for c in order], "notes": notes,
            "method": "RANSAC triangulation (geometry.triangulate.triangulate_ransac) of the tracked 2D, distortion removed; "
                      "FLEX scored per view in the subject-centred frame with the paper's bone rescale, and PA-MPJPE",
            "reprojection_median_px": round(float(np.mean(all_err)), 1) if all_err else None,
            "identity_gate_body_sizes": IDENTITY_GATE, "people": persons}, refs


def report_md(sec: dict) -> str:
    """calibrated.md: the section as a short report."""
    cams = sec["cameras"]
    lines = ["# FLEX against your calibration", "",
             f"Calibration: `{sec['calibration']}`; cameras {', '.join(cams)}. {sec['method']}.", ""]
    lines += [f"- {n}" for n in sec["notes"]]
    if sec["notes"]:
        lines.append("")
    head = "| person | | " + " | ".join(cams) + " | mean |"
    lines += [head, "|" + "---|" * (len(cams) + 3)]

    def cells(vals, fmt):
        return [("-" if v is None else format(v, fmt)) for v in vals]
    for k, p in enumerate(sec["people"]):
        f = p["flex_vs_reference"]
        rp = p["reprojection_median_px_per_view"]
        lines.append(f"| {k} | reference reprojection, median px | " + " | ".join(cells(rp, ".1f")) +
                     f" | {p['reprojection_median_px']} |")
        lines.append(f"| {k} | FLEX vs reference, MPJPE mm | " + " | ".join(cells(f["mpjpe_mm"], ".1f")) +
                     f" | {f['mean_mpjpe_mm']} |")
        lines.append(f"| {k} | FLEX vs reference, PA-MPJPE mm | " + " | ".join(cells(f["pa_mpjpe_mm"], ".1f")) +
                     f" | {f['mean_pa_mpjpe_mm']} |")
        lines.append(f"| {k} | identity consistent, share of frames | " +
                     " | ".join(cells(p["identity_consistent_share_per_view"], ".3f")) + " | |")
    lines += ["", "No ground truth: the reference has its own error (its reprojection error above); read "
              "differences far above it as FLEX's.", ""]
    return "\n".join(lines)
