"""Throughput of the labels-only generator (no images).

    python benchmarks/labels_only.py [--repeats 3] [--body human|capsule|both]

Times the full command path in-process (scene generation, camera rig, visibility, bboxes,
writing the folder) for each scene at the reference size (4 cameras x 250 frames) and a
larger rig, and prints seconds per sequence and view-frames per second. One warm-up run
first loads what a process loads once (the anny model, numba's compiled kernels). With
realistic bodies (``--body human``, the default of ``synth.render``) visibility is ray
cast against the skinned meshes; "cached" is a rerun whose bodies are in the body cache
(``~/.cache/flexstudio/bodies``), "new bodies" builds the seed's two bodies with anny first.
Goals: issue 2, boxing 4 cameras x 250 frames < 10 s; issue 12, the same with mesh
visibility <= 4 s in-process.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time

from synth.generate import RenderConfig, generate

CASES = [("boxing", 4, 250), ("dance", 4, 250), ("crossing", 4, 250), ("boxing", 8, 1000)]


def _time(cfg) -> float:
    t0 = time.perf_counter()
    generate(cfg)
    return time.perf_counter() - t0


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--body", default="both", choices=["human", "capsule", "both"])
    p.add_argument("--seed0", type=int, default=0, help="first seed (new bodies are built for unseen seeds)")
    a = p.parse_args()
    bodies = ["human", "capsule"] if a.body == "both" else [a.body]
    print(f"{'body':8s} {'scene':10s} {'cams':>4s} {'frames':>6s} {'new bodies s':>12s} {'cached s':>9s} "
          f"{'view-frames/s':>14s}")
    with tempfile.TemporaryDirectory() as tmp:
        for body in bodies:
            generate(RenderConfig(scene="boxing", cams=2, frames=20, seed=99999, out=tmp, labels_only=True, body=body,
                                  progress=False))   # warm-up: anny model, numba kernels
            for scene, cams, frames in CASES:
                first, cached = [], []
                for r in range(a.repeats):
                    cfg = RenderConfig(scene=scene, cams=cams, frames=frames, seed=a.seed0 + r, out=tmp,
                                       labels_only=True, body=body, progress=False)
                    first.append(_time(cfg))
                    shutil.rmtree(f"{tmp}/{scene}_s{a.seed0 + r}")
                    cached.append(_time(cfg))
                    shutil.rmtree(f"{tmp}/{scene}_s{a.seed0 + r}")
                best = min(cached)
                print(f"{body:8s} {scene:10s} {cams:4d} {frames:6d} {min(first):12.2f} {best:9.2f} "
                      f"{cams * frames / best:14.0f}")


if __name__ == "__main__":
    main()
