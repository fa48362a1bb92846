"""Throughput of the labels-only generator (no images).

    python benchmarks/labels_only.py [--repeats 3]

Times the full command path (scene generation, camera rig, visibility, bboxes, writing
the folder) for each scene at the issue's reference size (4 cameras x 250 frames) and a
larger rig, and prints seconds per sequence and view-frames per second.
Goal (issue 2): boxing, 4 cameras, 250 frames in under 10 s on the 2-core machine.
"""
from __future__ import annotations

import argparse
import tempfile
import time

from synth.render import RenderConfig, run

CASES = [("boxing", 4, 250), ("dance", 4, 250), ("crossing", 4, 250), ("boxing", 8, 1000)]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    print(f"{'scene':10s} {'cams':>4s} {'frames':>6s} {'best s':>7s} {'view-frames/s':>14s}")
    with tempfile.TemporaryDirectory() as tmp:
        for scene, cams, frames in CASES:
            best = float("inf")
            for r in range(a.repeats):
                cfg = RenderConfig(scene=scene, cams=cams, frames=frames, seed=r, out=tmp, labels_only=True)
                t0 = time.perf_counter()
                run(cfg)
                best = min(best, time.perf_counter() - t0)
            print(f"{scene:10s} {cams:4d} {frames:6d} {best:7.2f} {cams * frames / best:14.0f}")


if __name__ == "__main__":
    main()
