"""Rendering speed of the Blender studio (bpy, headless, CPU).

    python benchmarks/render_speed.py [--frames 10] [--cams 2] [--res 640x480]

For Workbench and Cycles (the denoised preset's 4 samples, and 8) renders a boxing sequence
with the default realistic bodies (``--body capsule`` for the mannequins) and prints
seconds per view-frame: the colour render, the instance-mask render, the whole loop, and
the share of the loop spent outside Blender's render call (posing, PNG/video I/O, masks).
Goals: issue 3, workbench <= 0.5 s per view-frame at 640x480, overhead < 20%; issue 12
(realistic bodies, textures), workbench <= 0.6 s, the Cycles preset <= 2.5 s.
"""
from __future__ import annotations

import argparse
import tempfile

from synth.motion.library import make_scene
from synth.sequence import build_sequence


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--cams", type=int, default=2)
    p.add_argument("--res", default="640x480")
    p.add_argument("--no-cycles", action="store_true")
    p.add_argument("--body", default="human", choices=["human", "capsule"])
    a = p.parse_args()
    w, h = (int(v) for v in a.res.split("x"))
    from synth.blender.set_dressing import DEFAULT_CYCLES_SAMPLES
    from synth.blender.studio import Studio
    seq = build_sequence(make_scene("boxing", 0, a.frames, 25.0, body=a.body), a.cams, image_size=(w, h))
    runs = [("workbench", 0)] + ([] if a.no_cycles else [("cycles", DEFAULT_CYCLES_SAMPLES), ("cycles", 8)])
    print(f"boxing ({a.body} bodies), {a.cams} cameras x {a.frames} frames at {w}x{h}")
    print(f"{'engine':16s} {'colour s/vf':>11s} {'mask s/vf':>9s} {'total s/vf':>10s} {'outside render':>14s} {'build s':>7s}")
    for engine, samples in runs:
        studio = Studio(seq, engine=engine, samples=max(samples, 1))
        with tempfile.TemporaryDirectory() as tmp:
            st = studio.render_views(tmp, progress=False)
        n = st.n_view_frames
        name = engine if not samples else f"{engine} ({samples} spp)"
        print(f"{name:16s} {st.colour_s / n:11.3f} {st.mask_s / n:9.3f} {st.total_s / n:10.3f} "
              f"{st.overhead_share:14.1%} {st.build_s:7.2f}")


if __name__ == "__main__":
    main()
