"""``python -m synth.preview SEQ_DIR``: a contact sheet of the 2D ground truth.

One row per camera, a few frames per row: both subjects' skeletons in their own colour,
each joint drawn by its visibility code (filled dot visible, hollow circle self-occluded,
cross occluded by the other person; out-of-frame joints are not drawn), and the body
boxes. Writes ``SEQ_DIR/preview.png``; useful to eyeball a labels-only sequence.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from geometry.cli import run_reporting
from geometry.skeleton import H36M_PARENTS

from .io import read_sequence

_NAMES = {0: "visible", 1: "self-occluded", 2: "other person"}


#: a contact sheet has at most this many columns (frames per camera row)
MAX_SHEET_FRAMES = 24


def contact_sheet(seq_dir: Path, n_frames: int = 5, out: Path | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = read_sequence(seq_dir)
    j2, vis, box = d.gt["joints2d"], d.gt["visibility"], d.gt["bbox"]
    S, C, T = vis.shape[:3]
    w, h = d.meta["image_size"]
    n_frames = max(1, min(int(n_frames), T, MAX_SHEET_FRAMES))  # never more columns than frames
    frames = np.unique(np.linspace(0, T - 1, n_frames).round().astype(int))
    n_frames = len(frames)
    cols = [np.clip(np.array(s["shirt_rgb"]) * 0.9, 0, 1) for s in d.meta["subjects"]]
    fig, axes = plt.subplots(C, n_frames, figsize=(2.6 * n_frames, 2.0 * C + 0.4), squeeze=False)
    for c in range(C):
        for k, t in enumerate(frames):
            ax = axes[c, k]
            ax.set_xlim(0, w)
            ax.set_ylim(h, 0)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            for s in range(S):
                p = j2[s, c, t]
                for a, par in enumerate(H36M_PARENTS):
                    if par >= 0 and vis[s, c, t, a] < 3 and vis[s, c, t, par] < 3:
                        ax.plot(p[[a, par], 0], p[[a, par], 1], color=cols[s], lw=1.2)
                for code in (0, 1, 2):
                    m = vis[s, c, t] == code
                    if code == 0:
                        ax.scatter(p[m, 0], p[m, 1], s=10, color=cols[s])
                    elif code == 1:
                        ax.scatter(p[m, 0], p[m, 1], s=14, facecolors="none", edgecolors=cols[s], linewidths=0.8)
                    else:
                        ax.scatter(p[m, 0], p[m, 1], s=16, marker="x", color=cols[s], linewidths=0.8)
                b = box[s, c, t]
                if np.all(np.isfinite(b)):
                    ax.add_patch(plt.Rectangle(b[:2], b[2] - b[0], b[3] - b[1], fill=False, ls=":", color=cols[s], lw=0.8))
            if c == 0:
                ax.set_title(f"frame {t}", fontsize=8)
            if k == 0:
                ax.set_ylabel(f"cam {c} ({d.meta['cameras'][c]['trajectory']})", fontsize=8)
    occl = {n: f"{(vis == code).mean():.1%}" for code, n in _NAMES.items()}
    fig.suptitle(f"{d.meta['scene']} seed {d.meta['seed']}: joint-views " +
                 ", ".join(f"{k} {v}" for k, v in occl.items()), fontsize=9)
    fig.tight_layout()
    out = Path(out) if out else Path(seq_dir) / "preview.png"
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m synth.preview", description=__doc__.split("\n")[0])
    p.add_argument("seq_dir", help="a sequence folder written by synth.render")
    p.add_argument("--frames", type=int, default=5,
                   help=f"frames per camera row (default 5; 1..{MAX_SHEET_FRAMES}, at most the sequence's length)")
    a = p.parse_args(argv)
    if not 1 <= a.frames <= MAX_SHEET_FRAMES:
        print(f"error: --frames must be in 1..{MAX_SHEET_FRAMES} (a wider sheet is unreadable), got {a.frames}",
              file=sys.stderr)
        return 2
    return run_reporting(lambda: contact_sheet(Path(a.seq_dir), a.frames), lambda out: f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
