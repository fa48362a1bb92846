"""Contact sheets of rendered sequences: the views of one frame side by side, the 2D
ground truth drawn over (dot visible, ring self-occluded, cross hidden by the other
person; one colour per subject), to look at before trusting any number.

    python benchmarks/contact_sheets.py SEQ_DIR [SEQ_DIR ...] --out docs/img [--frame T]

Writes ``OUT/bodies_<scene>.jpg`` per sequence: a 2-column grid of every camera at frame T
(default: the frame where the most joints of both subjects are in view).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from synth.io import read_sequence
from synth.overlay import _draw

COLOURS = ((60, 220, 60), (60, 200, 255))   # BGR per subject


def sheet(seq_dir: Path, frame: int | None = None) -> np.ndarray:
    import cv2
    d = read_sequence(seq_dir)
    vis, j2 = d.gt["visibility"], d.gt["joints2d"]          # (S, C, T, 17)
    S, C, T, _ = vis.shape
    t = int(np.argmax((vis < 3).sum((0, 1, 3)))) if frame is None else int(frame)
    tiles = []
    for c in range(C):
        cap = cv2.VideoCapture(str(seq_dir / "views" / f"cam{c}.mp4"))
        cap.set(cv2.CAP_PROP_POS_FRAMES, t)
        ok, img = cap.read()
        if not ok:
            raise RuntimeError(f"{seq_dir}: cannot read frame {t} of cam{c}.mp4")
        for s in range(S):
            _draw(img, j2[s, c, t], vis[s, c, t], COLOURS[s % 2])
        cv2.putText(img, f"cam{c}  frame {t}", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    if len(tiles) % 2:
        tiles.append(np.zeros_like(tiles[0]))
    return np.vstack([np.hstack(tiles[i:i + 2]) for i in range(0, len(tiles), 2)])


def main():
    import cv2
    p = argparse.ArgumentParser()
    p.add_argument("seqs", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=Path("docs/img"))
    p.add_argument("--frame", type=int, default=None)
    p.add_argument("--width", type=int, default=1280, help="width of the written sheet in pixels")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    for seq in a.seqs:
        img = sheet(seq, a.frame)
        h = int(round(img.shape[0] * a.width / img.shape[1]))
        img = cv2.resize(img, (a.width, h), interpolation=cv2.INTER_AREA)
        scene = read_sequence(seq).meta["scene"]
        path = a.out / f"bodies_{scene}.jpg"
        cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
