"""Which two-person 2D front end: MediaPipe Tasks PoseLandmarker (num_poses=2) or our crops?

    pip install flatbuffers   # only for this script: mediapipe's metadata writer needs it
    python benchmarks/multi_person_2d.py SEQUENCE_DIR [--frames 100]

BlazePose's legacy API finds one person per call, so ``eval.mediapipe_detector`` runs it in a
crop per person (tracked from the previous frame, the other person greyed out). The Tasks API
``PoseLandmarker`` finds several people per call, but its ``.task`` bundle is not in the
wheel. This script builds it from the two ``.tflite`` files that are (the pose detector and
the "full" landmark model, with the image-input metadata they lack added: float input
normalised by mean 0, std 255), runs it on every view of a rendered sequence in IMAGE and
VIDEO mode at two confidence thresholds, and prints in how many frames it finds 0, 1 and 2
people, next to the same count for the crop-tracking detections cached by ``eval.run
--detector mediapipe`` (``detections_mediapipe_tracks.npz``; run that first).

Measured on the README demo (boxing_s0, 4 views, first 100 frames; numbers in the issue
note): PoseLandmarker finds both people in 2-22% of the frames per view (IMAGE, threshold
0.5), 39-49% (IMAGE, 0.3), 0-100% (VIDEO); the crops find both in 97-100%. Kept: crops.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def build_bundle(path: Path):
    """Write a PoseLandmarker .task bundle made of the wheel's tflite files."""
    import mediapipe as mp
    from mediapipe.tasks.python.metadata.metadata_writers import metadata_writer as MW
    from mediapipe.tasks.python.metadata.metadata_writers import model_asset_bundle_utils as MB
    from mediapipe.tasks.python.metadata.metadata_writers import writer_utils
    root = Path(os.path.dirname(mp.__file__)) / "modules"

    def with_metadata(f: Path, name: str) -> bytes:
        buf = bytearray(f.read_bytes())
        w = MW.MetadataWriter.create(buf).add_general_info(name).add_image_input(norm_mean=[0.0], norm_std=[255.0])
        for _ in writer_utils.get_output_tensor_types(buf):
            w.add_feature_output()
        return bytes(w.populate()[0])

    MB.create_model_asset_bundle({
        "pose_detector.tflite": with_metadata(root / "pose_detection" / "pose_detection.tflite", "pose_detector"),
        "pose_landmarks_detector.tflite": with_metadata(root / "pose_landmark" / "pose_landmark_full.tflite",
                                                        "pose_landmarks_detector"),
    }, str(path))


def count_landmarker(bundle: Path, video: Path, frames: int, mode: str, conf: float):
    import cv2
    import mediapipe as mp
    from mediapipe.tasks.python import BaseOptions, vision
    opts = vision.PoseLandmarkerOptions(base_options=BaseOptions(model_asset_path=str(bundle)),
                                        running_mode=getattr(vision.RunningMode, mode), num_poses=2,
                                        min_pose_detection_confidence=conf, min_pose_presence_confidence=conf,
                                        min_tracking_confidence=conf)
    counts, t0 = [], time.perf_counter()
    with vision.PoseLandmarker.create_from_options(opts) as lm:
        cap = cv2.VideoCapture(str(video))
        for t in range(frames):
            ok, img = cap.read()
            if not ok:
                break
            im = mp.Image(image_format=mp.ImageFormat.SRGB, data=cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            res = lm.detect(im) if mode == "IMAGE" else lm.detect_for_video(im, int(t * 40))
            counts.append(min(len(res.pose_landmarks), 2))
        cap.release()
    return np.bincount(counts, minlength=3), 1000 * (time.perf_counter() - t0) / max(len(counts), 1)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("seq", help="a rendered sequence folder (views/cam*.mp4)")
    p.add_argument("--frames", type=int, default=100)
    a = p.parse_args()
    seq = Path(a.seq)
    try:
        import flatbuffers  # noqa: F401
    except ImportError:
        sys.exit("error: this benchmark needs flatbuffers (pip install flatbuffers) for mediapipe's metadata writer")
    views = sorted((seq / "views").glob("cam*.mp4"))
    if not views:
        sys.exit(f"error: {seq} has no views/cam*.mp4 (render without --labels-only)")
    with tempfile.TemporaryDirectory() as tmp:
        bundle = Path(tmp) / "pose_landmarker_full.task"
        build_bundle(bundle)
        print("| front end | view | frames with 0 / 1 / 2 people | ms per frame |\n|---|---|---|---|")
        for mode, conf in (("IMAGE", 0.5), ("IMAGE", 0.3), ("VIDEO", 0.5), ("VIDEO", 0.3)):
            for v in views:
                n, ms = count_landmarker(bundle, v, a.frames, mode, conf)
                print(f"| PoseLandmarker {mode} {conf} | {v.stem} | {' / '.join(map(str, n))} | {ms:.0f} |")
    cache = seq / "detections_mediapipe_tracks.npz"
    if cache.is_file():
        with np.load(cache) as z:
            kp = z["kp"][:, :, :a.frames]
        found = (np.nan_to_num(kp[..., 2]) > 0).any(-1).sum(0)  # (C, T) people found
        for c in range(found.shape[0]):
            print(f"| crops (eval.mediapipe_detector, tracked) | cam{c} | {' / '.join(map(str, np.bincount(found[c], minlength=3)[:3]))} | - |")
    else:
        print(f"(no {cache.name}: run python -m eval.run {seq} --detector mediapipe for the crop numbers)")


if __name__ == "__main__":
    main()
