"""``python -m synth.render``: generate one multi-camera sequence.

    python -m synth.render --scene boxing --cams 4 --labels-only --frames 250

writes ``synth_out/boxing_s0/`` with meta.json, gt.npz and cameras.npz (docs/format.md).
Without ``--labels-only`` the Blender studio (synth/blender) also renders the views.
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .motion.library import BODIES, SCENES
from .seeds import USER_SEED_LIMIT

ENGINES = ("workbench", "cycles")


class CliError(Exception):
    """Bad command-line input; the message is the one line the user sees."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line instead of usage + error
        raise CliError(f"{message} (see --help)")


@dataclass
class RenderConfig:
    """What to generate. Every field is a command-line flag of the same name."""

    scene: str = "boxing"          #: motion library scene
    cams: int = 4                  #: number of moving cameras (1-16)
    frames: int = 250              #: sequence length in frames
    fps: float = 25.0              #: frames per second
    res: tuple = (640, 480)        #: image size (width, height) in pixels
    seed: int = 0                  #: seed of motion, bodies and cameras
    body: str = "human"            #: realistic anny bodies ("human") or the capsule mannequin ("capsule")
    out: str = "synth_out"         #: output root; the sequence goes to OUT/<scene>_s<seed>/
    bvh: tuple = ()                #: up to two BVH files replacing subject 0 (and 1) motion
    bvh_map: str = ""              #: JSON joint map for --bvh ({H36M joint: BVH joint}, units, up); "" = automatic
    labels_only: bool = False      #: write ground truth only, no images
    overwrite: bool = False        #: replace an existing sequence folder (synth.io.check_replaceable)
    engine: str = "workbench"      #: Blender engine when rendering
    samples: int = 4               #: Cycles samples per pixel (denoised; synth.blender.set_dressing)
    distortion: bool = False       #: give cameras small lens distortion (labels only)
    png: bool = False              #: also write every rendered frame as PNG
    overlay: bool = False          #: draw the 2D ground truth over the rendered views
    blend: bool = False            #: save the animated Blender scene as studio.blend
    character: tuple = ()          #: one rigged character file (.glb/.gltf/.fbx) for both subjects, or one per subject
    character_map: str = "mixamo"  #: bone map of --character: mixamo or a JSON file {H36M joint: bone name}
    occlusion: str = ""            #: requested difficulty: low, medium, hard or a target occluded share; "" = plain rig
    occlusion_tries: int = 12      #: bound on the rig search for --occlusion
    name: str = ""                 #: folder name (default <scene>_s<seed>[_<occlusion>])
    progress: bool = True          #: show the renderer's per-frame progress bar
    sequences: int = 1             #: > 1: seeds seed..seed+N-1 as a dataset (synth.dataset), one folder each
    workers: int = 0               #: with --sequences: parallel processes (0 = CPU count)


#: the longest sequence accepted (a typo such as 1e8 would run for days)
MAX_FRAMES = 100_000


def _res(text: str):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--res must look like 640x480, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"--res sides must be in 16..8192 pixels, got {text!r}")
    return (w, h)


def build_parser() -> argparse.ArgumentParser:
    d = RenderConfig()
    p = _Parser(prog="python -m synth.render", description=__doc__.split("\n")[0])
    p.add_argument("--scene", default=d.scene, help=f"scene: {', '.join(SCENES)} (default {d.scene})")
    p.add_argument("--cams", type=int, default=d.cams, help=f"number of cameras, 1-16 (default {d.cams})")
    p.add_argument("--frames", type=int, default=d.frames, help=f"frames, >= 2 (default {d.frames})")
    p.add_argument("--fps", type=float, default=d.fps, help=f"frames per second (default {d.fps:g})")
    p.add_argument("--res", type=_res, default=d.res, help="image size WxH in pixels (default 640x480)")
    p.add_argument("--seed", type=int, default=d.seed, help=f"random seed (default {d.seed})")
    p.add_argument("--body", default=d.body,
                   help=f"body model: {', '.join(BODIES)} (default {d.body}: realistic parametric humans, "
                        "labels from their skinned meshes; capsule = the mannequin of earlier versions)")
    p.add_argument("--out", default=d.out, help=f"output root folder (default {d.out}/)")
    p.add_argument("--bvh", nargs="+", default=[], metavar="FILE.bvh",
                   help="one or two BVH files replacing the motion of subject 0 (and 1); any humanoid skeleton "
                        "(joints found by name and structure; Y or Z up; m, cm, mm or inches)")
    p.add_argument("--bvh-map", default="", metavar="MAP.json",
                   help="joint map for --bvh when the automatic one fails or guesses wrong: a JSON object "
                        "{H36M joint: BVH joint name} (any subset) plus optional \"units\" (m|cm|mm|inch) and \"up\" (y|z)")
    p.add_argument("--labels-only", action="store_true", help="write ground truth only, no images (fast)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing sequence folder of the same name (never a folder that is not a sequence, "
                        "and a --labels-only run never replaces rendered views)")
    p.add_argument("--engine", default=d.engine, help=f"render engine: {', '.join(ENGINES)} (default {d.engine})")
    p.add_argument("--samples", type=int, default=d.samples, help=f"Cycles samples (default {d.samples})")
    p.add_argument("--distortion", action="store_true", help="small random lens distortion per camera (labels only)")
    p.add_argument("--png", action="store_true", help="also write views/cam{c}/NNNNNN.png frames")
    p.add_argument("--overlay", action="store_true", help="write overlay/ videos with the 2D ground truth drawn on")
    p.add_argument("--blend", action="store_true", help="save the animated scene as studio.blend")
    p.add_argument("--character", nargs="+", default=[], metavar="FILE.glb",
                   help="your own rigged character (.glb, .gltf, .fbx) replacing the built-in bodies: "
                        "one file for both subjects, or two (subject 0, subject 1)")
    p.add_argument("--occlusion", default="", metavar="low|medium|hard|SHARE",
                   help="search camera rigs until the sequence lands in this occlusion band (share of joint-views "
                        "not visible: low < 0.20 <= medium < 0.30 <= hard, hard also has a joint seen by <= 1 camera "
                        "for >= 0.5 s) or within 0.02 of a target share such as 0.35; the result is recorded in meta.json")
    p.add_argument("--occlusion-tries", type=int, default=d.occlusion_tries,
                   help=f"at most this many rigs are tried for --occlusion (default {d.occlusion_tries})")
    p.add_argument("--sequences", type=int, default=1, metavar="N",
                   help="generate N sequences (seeds SEED..SEED+N-1) as a dataset: OUT/<scene>_s<seed>_c<cams>[_<occlusion>]/ "
                        "plus OUT/dataset.json (same as python -m synth.dataset with a spec)")
    p.add_argument("--workers", type=int, default=0, help="with --sequences: parallel processes (default: CPU count)")
    p.add_argument("--name", default="", help="output folder name (default <scene>_s<seed>, plus _<occlusion> with --occlusion)")
    p.add_argument("--character-map", default=None, metavar="mixamo|MAP.json",
                   help="bone map of --character: mixamo (default) or a JSON file {H36M joint: bone name}")
    return p


def parse_config(argv) -> RenderConfig:
    a = build_parser().parse_args(argv)
    if a.scene not in SCENES:
        raise CliError(f"unknown scene {a.scene!r}; choose one of: {', '.join(SCENES)}")
    if a.body not in BODIES:
        raise CliError(f"unknown --body {a.body!r}; choose one of: {', '.join(BODIES)}")
    if not 1 <= a.cams <= 16:
        raise CliError(f"--cams must be between 1 and 16, got {a.cams}")
    if not 2 <= a.frames <= MAX_FRAMES:
        raise CliError(f"--frames must be in 2..{MAX_FRAMES} (about an hour at 25 fps), got {a.frames}")
    if not str(a.out).strip():
        raise CliError("--out is empty; name the output folder, e.g. --out synth_out")
    if not (0 <= a.seed and a.seed + max(a.sequences, 1) <= USER_SEED_LIMIT):
        raise CliError(f"--seed must be in 0..{USER_SEED_LIMIT - 1} (larger seeds are the training pool's namespace), got {a.seed}")
    if not 1.0 <= a.fps <= 240.0:
        raise CliError(f"--fps must be between 1 and 240, got {a.fps:g}")
    if a.engine not in ENGINES:
        raise CliError(f"unknown --engine {a.engine!r}; choose one of: {', '.join(ENGINES)}")
    if a.samples < 1:
        raise CliError(f"--samples must be >= 1, got {a.samples}")
    if len(a.bvh) > 2:
        raise CliError(f"--bvh takes one or two files (one per subject), got {len(a.bvh)}")
    for f in a.bvh:
        if not Path(f).is_file():
            raise CliError(f"--bvh file not found: {f}")
    if a.bvh_map:
        if not a.bvh:
            raise CliError("--bvh-map needs --bvh")
        from .motion.bvh import load_bvh_map
        load_bvh_map(a.bvh_map)  # BvhError (a ValueError): one line
    if a.distortion and not a.labels_only:
        raise CliError("--distortion cannot be rendered (Blender has no OpenCV lens model); add --labels-only")
    if a.labels_only and (a.png or a.overlay or a.blend):
        raise CliError("--png, --overlay and --blend need rendered views; drop --labels-only")
    if a.character_map is not None and not a.character:
        raise CliError("--character-map needs --character")
    if a.character and a.labels_only:
        raise CliError("--character needs rendered views; drop --labels-only")
    character_map = "mixamo" if a.character_map is None else a.character_map
    if a.occlusion:
        from .occlusion import Difficulty
        try:
            a.occlusion = str(Difficulty.parse(a.occlusion))
        except ValueError as e:
            raise CliError(f"--{e}") from None
    if a.occlusion_tries < 1:
        raise CliError(f"--occlusion-tries must be >= 1, got {a.occlusion_tries}")
    if a.sequences < 1 or a.workers < 0:
        raise CliError(f"--sequences must be >= 1 and --workers >= 0, got {a.sequences} and {a.workers}")
    if a.sequences > 1:
        clash = [f for f, v in (("--bvh", a.bvh), ("--character", a.character), ("--name", a.name), ("--png", a.png),
                                ("--overlay", a.overlay), ("--blend", a.blend)) if v]
        if clash:
            raise CliError(f"--sequences cannot be combined with {', '.join(clash)}; generate those sequences one by one")
    if a.name and (a.name.startswith(".") or "/" in a.name or "\\" in a.name or a.name != a.name.strip()):
        raise CliError(f"--name must be a plain folder name (no '/', not starting with '.'), got {a.name!r}")
    if a.character:
        from .blender.character_checks import character_spec  # checks only; needs no Blender
        try:
            character_spec(a.character, character_map)
        except ValueError as e:
            raise CliError(str(e)) from None
    return RenderConfig(scene=a.scene, cams=a.cams, frames=a.frames, fps=a.fps, res=a.res, seed=a.seed, body=a.body,
                        out=a.out, bvh=tuple(a.bvh), bvh_map=a.bvh_map, labels_only=a.labels_only, engine=a.engine,
                        samples=a.samples, distortion=a.distortion, png=a.png, overlay=a.overlay, blend=a.blend,
                        character=tuple(a.character), character_map=character_map, occlusion=a.occlusion,
                        occlusion_tries=a.occlusion_tries, name=a.name, sequences=a.sequences, workers=a.workers,
                        overwrite=a.overwrite)


def run(cfg: RenderConfig, command: str = "") -> Path:
    """Generate (and, unless labels_only, render) one sequence; returns its folder."""
    from .io import check_replaceable, check_writable, write_sequence
    from .motion.library import make_scene
    from .sequence import build_sequence

    character = None
    if cfg.character:
        if cfg.labels_only:
            raise CliError("--character needs rendered views; drop --labels-only")
        from .blender.character_checks import character_spec
        character = character_spec(cfg.character, cfg.character_map)  # ValueError: one line
    check_writable(Path(cfg.out))  # fail before any work is done
    expected = cfg.name or f"{cfg.scene}_s{cfg.seed}" + (f"_{cfg.occlusion}" if cfg.occlusion else "")
    check_replaceable(Path(cfg.out) / expected, cfg.overwrite, rendering=not cfg.labels_only)
    bvh_map = None
    if cfg.bvh_map:
        from .motion.bvh import load_bvh_map
        bvh_map = load_bvh_map(cfg.bvh_map)
    scene = make_scene(cfg.scene, cfg.seed, cfg.frames, cfg.fps, bvh=list(cfg.bvh), body=cfg.body, bvh_map=bvh_map)
    if cfg.occlusion:
        from .difficulty import search_sequence
        seq = search_sequence(scene, cfg.cams, cfg.occlusion, image_size=cfg.res, distortion=cfg.distortion,
                              max_tries=cfg.occlusion_tries)
        got = seq.occlusion_search
        tried = got["tries"][got["chosen_try"]]
        if cfg.progress:
            print(f"occlusion {cfg.occlusion}: {'landed' if got['landed'] else 'NOT reached'} after {len(got['tries'])} "
                  f"rig(s), occluded share {tried['occluded_share']:.3f} ({got['band']})", file=sys.stderr)
    else:
        seq = build_sequence(scene, cfg.cams, image_size=cfg.res, distortion=cfg.distortion)
    if cfg.name:
        seq.label, seq.name_override = "", cfg.name
    extra = None
    if not cfg.labels_only:
        try:
            from .blender.studio import render_views
        except ImportError as e:
            raise CliError(f"image rendering is unavailable ({e}); rerun with --labels-only") from None

        def extra(tmp_dir):
            stats = render_views(seq, tmp_dir, engine=cfg.engine, samples=cfg.samples, png=cfg.png, blend=cfg.blend,
                                 character=character, progress=cfg.progress)
            if cfg.progress:
                    print(f"rendered {stats.n_view_frames} view-frames: {stats.total_s / stats.n_view_frames:.3f} s each "
                      f"({stats.overhead_share:.0%} outside the render call)", file=sys.stderr)
    path = write_sequence(seq, Path(cfg.out), command=command, extra_files=extra, overwrite=cfg.overwrite)
    if cfg.overlay:
        from .overlay import overlay_sequence
        overlay_sequence(path)
    return path


def _run_many(cfg: RenderConfig) -> int:
    """--sequences N: the same request for N consecutive seeds, through synth.dataset."""
    import os

    from .dataset import generate, resolve_spec
    spec = resolve_spec({"name": f"{cfg.scene} x {cfg.sequences}", "scenes": [cfg.scene],
                         "seeds": {"start": cfg.seed, "count": cfg.sequences}, "cams": cfg.cams,
                         "occlusion": cfg.occlusion or None, "engine": "labels" if cfg.labels_only else cfg.engine,
                         "frames": cfg.frames, "fps": cfg.fps, "resolution": f"{cfg.res[0]}x{cfg.res[1]}",
                         "samples": cfg.samples, "distortion": cfg.distortion, "occlusion_tries": cfg.occlusion_tries,
                         "body": cfg.body})
    command = "python -m synth.render " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    ds = generate(spec, cfg.out, workers=cfg.workers or os.cpu_count() or 1, command=command)
    r = ds["this_run"]
    print(f"{ds['status']}: {ds['n_sequences']} sequences in {cfg.out}/ ({r['generated']} generated, "
          f"{r['skipped_complete']} already complete, {len(r['failed'])} failed) in {r['wall_s']:.1f} s; see dataset.json")
    return 0 if ds["status"] == "complete" else 1


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = "python -m synth.render " + " ".join(shlex.quote(a) for a in argv)
    t0 = time.perf_counter()
    try:
        cfg = parse_config(argv)
        if cfg.sequences > 1:
            return _run_many(cfg)
        path = run(cfg, command)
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
