"""``python -m synth.overlay SEQ_DIR``: draw the 2D ground truth over the rendered views.

Writes ``SEQ_DIR/overlay/cam{c}.mp4`` (every frame, skeletons drawn over the video) and
``SEQ_DIR/overlay/check.png`` (a grid: one row per camera, the first frame and the frame
with the most inter-person occlusion), so anyone can see that labels land on the joints.
Joint markers: filled dot visible, ring self-occluded, cross occluded by the other person.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from geometry.cli import run_reporting
from geometry.files import atomic_folder
from geometry.skeleton import H36M_PARENTS

from .io import read_sequence


def draw_skeletons(img, poses, colour, thickness=(1,), ok=None):
    """Draw the H36M bones of one person's 2D poses on ``img`` (BGR, in place), bone by bone
    (every pose's line of a bone before the next bone). ``poses``: (17, 2) px each, e.g. a
    detection and a reprojection; ``thickness``: one line width per pose; ``ok``: per pose,
    the (17,) joints that may be drawn (default: the finite ones). A bone is drawn where
    both of its joints are ok. Returns ``img``."""
    import cv2
    if ok is None:
        ok = [np.isfinite(pts).all(-1) for pts in poses]
    for a, p in enumerate(H36M_PARENTS):
        if p < 0:
            continue
        for pts, th, m in zip(poses, thickness, ok):
            if m[a] and m[p]:
                cv2.line(img, tuple(np.round(pts[a]).astype(int)), tuple(np.round(pts[p]).astype(int)), colour, th,
                         cv2.LINE_AA)
    return img


def _draw(img, j2, vis, colour):
    import cv2
    draw_skeletons(img, [j2], colour, (1,), ok=[vis < 3])
    for a in range(len(j2)):
        if vis[a] >= 3 or not np.all(np.isfinite(j2[a])):
            continue
        c = tuple(np.round(j2[a]).astype(int))
        if vis[a] == 0:
            cv2.circle(img, c, 3, colour, -1, cv2.LINE_AA)
        elif vis[a] == 1:
            cv2.circle(img, c, 4, colour, 1, cv2.LINE_AA)
        else:
            cv2.drawMarker(img, c, colour, cv2.MARKER_TILTED_CROSS, 8, 2)
    return img


def overlay_sequence(seq_dir: Path) -> Path:
    d = read_sequence(seq_dir)
    seq_dir = Path(seq_dir)
    j2, vis = d.gt["joints2d"], d.gt["visibility"]
    S, C, T = vis.shape[:3]
    W, H = d.meta["image_size"]
    if not (seq_dir / "views" / "cam0.mp4").is_file():
        raise FileNotFoundError(f"{seq_dir} has no rendered views (views/cam0.mp4); render without --labels-only")
    final = seq_dir / "overlay"
    with atomic_folder(final) as out:  # renamed into place when whole
        _write_overlays(d, seq_dir, out, j2, vis, S, C, T, W, H)
    return final


def _write_overlays(d, seq_dir, out, j2, vis, S, C, T, W, H) -> None:
    """overlay/cam{c}.mp4 for every camera and check.png, into ``out``."""
    import cv2
    # draw in a colour far from each subject's shirt: white/black by shirt brightness, tinted
    colours = []
    for s in d.meta["subjects"]:
        rgb = np.array(s["shirt_rgb"])
        colours.append((255, 255, 0) if rgb.mean() < 0.5 else (200, 0, 200))
    if S == 2 and colours[0] == colours[1]:
        colours[1] = (0, 255, 255) if colours[0] == (255, 255, 0) else (0, 128, 255)
    busiest = int(np.argmax((vis == 2).sum(axis=(0, 1, 3))))
    picks = sorted({0, busiest})
    tiles = []
    for c in range(C):
        cap = cv2.VideoCapture(str(seq_dir / "views" / f"cam{c}.mp4"))
        wr = cv2.VideoWriter(str(out / f"cam{c}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), float(d.meta["fps"]), (W, H))
        row = []
        for t in range(T):
            ok, img = cap.read()
            if not ok:
                raise ValueError(f"{seq_dir}/views/cam{c}.mp4 has fewer frames ({t}) than the labels ({T})")
            for s in range(S):
                _draw(img, j2[s, c, t], vis[s, c, t], colours[s])
            cv2.putText(img, f"cam {c} frame {t}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
            wr.write(img)
            if t in picks:
                row.append(img.copy())
        cap.release()
        wr.release()
        tiles.append(np.concatenate(row, axis=1))
    grid = np.concatenate(tiles, axis=0)
    scale = min(1.0, 1600.0 / grid.shape[1])
    if scale < 1.0:
        grid = cv2.resize(grid, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(out / "check.png"), grid)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m synth.overlay", description=__doc__.split("\n")[0])
    p.add_argument("seq_dir", help="a rendered sequence folder")
    a = p.parse_args(argv)
    return run_reporting(lambda: overlay_sequence(Path(a.seq_dir)), lambda out: f"wrote {out}/cam*.mp4 and {out}/check.png")


if __name__ == "__main__":
    sys.exit(main())
