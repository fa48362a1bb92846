"""Realistic bodies: geometry and label checks on every scene (issue 12's goals).

    python benchmarks/human_bodies.py [--seeds 30000 3] [--frames 250] [--step 5]

For each scene and seed (test seeds by default: 30000..) with the default realistic bodies:

* joints inside their own body: share of frames (every ``--step``-th) at which each H36M
  joint lies inside its mesh (winding number >= 0.5), the worst joint reported; goal >= 0.99;
* interpenetration: share of frames x vertices of one body inside the other; goal <= 0.005;
* the mesh visibility kernel against embree ray casts on meshes rebuilt every frame
  (4 cameras, every 25th frame): share of joint-views with the same code; the test suite
  asserts >= 0.995;
* the visibility classes (visible / self / other person) next to the capsule mannequin's
  for the same scene and seed.

Labels-only speed is ``benchmarks/labels_only.py``; render speed ``benchmarks/render_speed.py``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from synth.mesh_checks import embree_visibility, joints_inside, vertices_inside_other
from synth.motion.library import SCENES, make_scene
from synth.sequence import build_sequence, posed_vertices


def _shares(v):
    return [float((v == k).mean()) for k in range(3)]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, nargs=2, default=(30000, 3), metavar=("FIRST", "COUNT"))
    p.add_argument("--frames", type=int, default=250)
    p.add_argument("--step", type=int, default=5)
    p.add_argument("--no-embree", action="store_true", help="skip the (slow) per-frame embree cross-check")
    a = p.parse_args()
    print("| scene | seed | joints inside (worst joint) | vertices inside the other | kernel = embree | "
          "visible / self / other (human) | (capsule) | s |")
    print("|---|---|---|---|---|---|---|---|")
    for scene in SCENES:
        for seed in range(a.seeds[0], a.seeds[0] + a.seeds[1]):
            t0 = time.perf_counter()
            s = make_scene(scene, seed, a.frames, 25.0)
            seq = build_sequence(s, 4)
            fr = slice(0, a.frames, a.step)
            verts = [posed_vertices(s, k)[fr] for k in range(2)]
            inside = np.concatenate([joints_inside(v, s.bodies[k].mesh.faces, s.clips[k].joints3d()[fr])
                                     for k, v in enumerate(verts)])
            n = vertices_inside_other(verts[0], s.bodies[0].mesh.faces, verts[1], s.bodies[1].mesh.faces)
            pen = n.sum() / (len(n) * (verts[0].shape[1] + verts[1].shape[1]))
            if a.no_embree:
                agree = "-"
            else:
                ref = embree_visibility(seq, range(0, a.frames, 25))
                agree = f"{np.mean([seq.visibility[k] == v for k, v in ref.items()]):.4f}"
            cap = build_sequence(make_scene(scene, seed, a.frames, 25.0, body="capsule"), 4)
            hs, cs = _shares(seq.visibility), _shares(cap.visibility)
            print(f"| {scene} | {seed} | {inside.mean():.4f} ({inside.mean(0).min():.3f}) | {pen:.5f} | {agree} | "
                  f"{hs[0]:.3f} / {hs[1]:.3f} / {hs[2]:.3f} | {cs[0]:.3f} / {cs[1]:.3f} / {cs[2]:.3f} | "
                  f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
