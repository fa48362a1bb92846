"""COCO-keypoints export of the 2D ground truth, one JSON file per camera.

The 17 Human3.6M joints fill COCO's keypoint fields (``categories[0].keypoints`` lists
their names, ``skeleton`` their bones, 1-based as COCO does); a COCO tool that reads
``keypoints`` / ``num_keypoints`` / ``bbox`` works unchanged, only the joint set differs
from COCO's own 17. Visibility flags: 2 visible, 1 occluded (self or other person, the
point is still labelled), 0 outside the image or behind the camera (x = y = 0).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from geometry.skeleton import H36M_JOINTS, H36M_PARENTS

COCO_FLAG = np.array([2, 1, 1, 0], dtype=np.int64)  # indexed by our visibility code 0..3


def coco_for_camera(seq, cam: int, images_as: str | None = "png") -> dict:
    """The COCO dict of one camera of a :class:`synth.sequence.Sequence`.

    images_as: what the sequence folder holds for this camera, so that ``file_name``
    names a file that exists: "png" (``views/cam{c}/NNNNNN.png``), "video"
    (``views/cam{c}.mp4``, the frame in ``frame_index``), or None (labels only: no image
    file; ``file_name`` and ``video`` are null)."""
    if images_as not in ("png", "video", None):
        raise ValueError(f"images_as must be 'png', 'video' or None, got {images_as!r}")
    S, C, T = seq.visibility.shape[:3]
    W, H = seq.cameras.image_size
    images, anns = [], []
    video = f"views/cam{cam}.mp4" if images_as else None
    for t in range(T):
        image_id = t + 1
        name = f"views/cam{cam}/{t:06d}.png" if images_as == "png" else video
        images.append({"id": image_id, "width": int(W), "height": int(H), "frame_index": t,
                       "file_name": name, "video": video})
        for s in range(S):
            flag = COCO_FLAG[seq.visibility[s, cam, t]]
            xy = np.where(flag[:, None] > 0, seq.joints2d[s, cam, t], 0.0)
            kp = np.concatenate([np.round(xy, 3), flag[:, None]], axis=1)
            box = seq.bbox[s, cam, t]
            if not np.all(np.isfinite(box)):
                continue  # subject entirely out of view: no annotation (COCO has no "absent" box)
            x0, y0, x1, y1 = (float(v) for v in box)
            anns.append({"id": len(anns) + 1, "image_id": image_id, "category_id": 1, "iscrowd": 0,
                         "track_id": s, "keypoints": kp.ravel().tolist(), "num_keypoints": int((flag > 0).sum()),
                         "bbox": [round(x0, 2), round(y0, 2), round(x1 - x0, 2), round(y1 - y0, 2)],
                         "area": round((x1 - x0) * (y1 - y0), 2)})
    return {
        "info": {"description": f"{seq.name} camera {cam}: H36M-17 2D ground truth in COCO keypoint format",
                 "visibility_flags": "2 visible, 1 occluded (self or other person), 0 outside the image"},
        "images": images,
        "annotations": anns,
        "categories": [{"id": 1, "name": "person", "supercategory": "person", "keypoints": list(H36M_JOINTS),
                        "skeleton": [[j + 1, p + 1] for j, p in enumerate(H36M_PARENTS) if p >= 0]}],
    }


def write_coco(seq, folder: Path) -> None:
    """Write ``folder/coco/cam{c}.json`` for every camera; ``file_name`` names the PNG
    frames if ``folder`` has them, else the camera's video if it has one, else null."""
    folder = Path(folder)
    out = folder / "coco"
    out.mkdir(parents=True, exist_ok=True)
    for c in range(seq.cameras.n_cams):
        images_as = ("png" if (folder / "views" / f"cam{c}" / f"{0:06d}.png").is_file()
                     else "video" if (folder / "views" / f"cam{c}.mp4").is_file() else None)
        with open(out / f"cam{c}.json", "w") as f:
            json.dump(coco_for_camera(seq, c, images_as), f, separators=(",", ":"))
