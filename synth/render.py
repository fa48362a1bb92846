"""``python -m synth.render``: generate one multi-camera sequence.

    python -m synth.render --scene boxing --cams 4 --labels-only --frames 250

writes ``synth_out/boxing_s0/`` with meta.json, gt.npz and cameras.npz (docs/format.md).
Without ``--labels-only`` the Blender studio (synth/blender) also renders the views.
The flags are the fields of :class:`synth.generate.RenderConfig`.
"""
from __future__ import annotations

import os
import sys
import time

from .dataset import generate as generate_dataset, resolve_spec
from .generate import CliError, RenderConfig, command_line, generate
from .generate import build_parser as _config_parser
from .generate import parse_config as _parse_config

# the names other code imported from here before synth.generate existed
run = generate
__all__ = ["CliError", "RenderConfig", "build_parser", "main", "parse_config", "run"]


def build_parser():
    return _config_parser(description=__doc__.split("\n")[0])


def parse_config(argv) -> RenderConfig:
    return _parse_config(argv, build_parser())


def _run_many(cfg: RenderConfig) -> int:
    """--sequences N: the same request for N consecutive seeds, through synth.dataset."""
    spec = resolve_spec({"name": f"{cfg.scene} x {cfg.sequences}", "scenes": [cfg.scene],
                         "seeds": {"start": cfg.seed, "count": cfg.sequences}, "cams": cfg.cams,
                         "occlusion": cfg.occlusion or None, "engine": "labels" if cfg.labels_only else cfg.engine,
                         "frames": cfg.frames, "fps": cfg.fps, "resolution": f"{cfg.res[0]}x{cfg.res[1]}",
                         "samples": cfg.samples, "distortion": cfg.distortion, "occlusion_tries": cfg.occlusion_tries,
                         "body": cfg.body})
    ds = generate_dataset(spec, cfg.out, workers=cfg.workers or os.cpu_count() or 1,
                          command=command_line(sys.argv[1:]))
    r = ds["this_run"]
    print(f"{ds['status']}: {ds['n_sequences']} sequences in {cfg.out}/ ({r['generated']} generated, "
          f"{r['skipped_complete']} already complete, {len(r['failed'])} failed) in {r['wall_s']:.1f} s; see dataset.json")
    return 0 if ds["status"] == "complete" else 1


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = command_line(argv)
    t0 = time.perf_counter()
    try:
        cfg = parse_config(argv)
        if cfg.sequences > 1:
            return _run_many(cfg)
        path = generate(cfg, command)
    except KeyboardInterrupt:
        print("error: interrupted; no sequence was written", file=sys.stderr)
        return 130
    except (CliError, ValueError, OSError) as e:  # BvhError, SceneError, OutputError are among these
        print(f"error: {e}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    n = cfg.frames * cfg.cams
    print(f"wrote {path}/ ({cfg.scene}, {cfg.cams} cameras x {cfg.frames} frames, "
          f"{'labels only' if cfg.labels_only else cfg.engine}) in {dt:.2f} s ({n / dt:.0f} view-frames/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
