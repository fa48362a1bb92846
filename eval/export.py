"""The report's per-sequence files: each method's reconstruction as npz, FLEX's BVH, and
overlay videos (detections and FLEX reprojected) for sequences with rendered views."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from geometry import metrics as M
from geometry.camera import project_points, subject_to_camera, world_to_cam
from synth.overlay import draw_skeletons

from .predictions import method_folder, scored_frames


def write_arrays(results, out_dir: Path) -> list[Path]:
    """Per sequence, method and ground-truth subject: the reconstruction as npz (NaN where
    missing), FLEX's BVH, and overlay videos when the sequence has rendered views."""
    files = []
    for r in results:
        for sr in r.subjects:
            for m, pred in sr.preds.items():
                d = out_dir / r.name / method_folder(m)  # a user's method: pred-<name>, never a path from its name
                d.mkdir(parents=True, exist_ok=True)
                ok = scored_frames(sr, m) & np.isfinite(pred).all(axis=(-1, -2))
                f = d / f"subject{sr.true_subject}.npz"
                pred = np.where(ok[..., None, None], pred, np.nan)
                np.savez_compressed(f, joints3d_subj=pred, joints3d_cam=subject_to_camera(pred, sr.R_subj),
                                    R_subj=sr.R_subj)
                files.append(f)
            f = out_dir / r.name / "flex" / f"subject{sr.true_subject}.bvh"
            if sr.flex_output is not None:
                sr.flex_output.to_bvh(f, fps=r.fps)
                files.append(f)
        files += overlay_videos(r, out_dir / r.name / "overlay")
    return files


def overlay_videos(r, out: Path) -> list[Path]:
    """Each view's video with the detected 2D (thin) and FLEX's skeleton reprojected with
    the ground-truth camera (thick): FLEX's root-relative pose, rescaled once per sequence
    to the true bone length and placed at the true root, for display only. Drawn by
    :func:`synth.overlay.draw_skeletons`; [] for a sequence without rendered views."""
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
        proj = [reprojected_flex(sr, cams, c) for sr in r.subjects]
        t = 0
        while True:
            ok, img = cap.read()
            if not ok or t >= len(proj[0]):
                break
            for i, sr in enumerate(r.subjects):
                draw_skeletons(img, [sr.kp[c, t, :, :2], proj[i][t]], colours[i % 3], thickness=(1, 2))
            wr.write(img)
            t += 1
        cap.release()
        wr.release()
        files.append(f)
    return files


def reprojected_flex(sr, cams: dict, c: int) -> np.ndarray:
    """FLEX's pose of one subject in view ``c`` as pixels (T, 17, 2): rescaled to the true
    bone lengths, turned into the camera frame, placed at the true root and projected with
    the true intrinsics (no distortion)."""
    P = subject_to_camera(M.scale_to_gt_bones(sr.preds["flex"], sr.gt, sr.present), sr.R_subj)[c]  # (T, 17, 3) root-relative
    root = world_to_cam(sr.gt_root_world[:, None], cams["R"][c], cams["t"][c])  # (T, 1, 3) camera frame
    return project_points(P + root, cams["K"][c], np.eye(3), np.zeros(3))[0]
