"""One sequence from one request: :class:`RenderConfig` and :func:`generate`.

:class:`RenderConfig` is the single description of a generation request. Each field is
the ``python -m synth.render`` flag of the same name (its metadata carries the help text
and the argparse settings, :func:`build_parser` makes the parser from them), a config is
checked when it is created (:class:`CliError`, one line, the same messages the command
line gives), and :meth:`RenderConfig.to_argv` turns it back into its command. The bounds
live in :mod:`synth.limits`. ``synth.render`` (one sequence) and ``synth.dataset`` (many)
both run :func:`generate`.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from geometry.calibration import CalibrationError, read_calibration
from geometry.cli import CliError, OneLineParser

from .blender.character_checks import character_spec  # checks only; needs no Blender
from .io import check_replaceable, check_writable, write_sequence
from .limits import MAX_CAMS, MAX_FPS, MAX_FRAMES, MAX_RES_PX, MIN_CAMS, MIN_FPS, MIN_FRAMES, MIN_RES_PX
from .motion.retarget import load_bvh_map
from .motion.library import BODIES, SCENES, make_scene
from .occlusion import Difficulty
from .overlay import overlay_sequence
from .rig_twin import AXES, RigError, twin_rig
from .seeds import USER_SEED_LIMIT

__all__ = ["CliError", "ENGINES", "RenderConfig", "build_parser", "command_line", "generate", "parse_config",
           "parse_res"]

ENGINES = ("workbench", "cycles")
PROG = "python -m synth.render"


def parse_res(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; argparse.ArgumentTypeError (a one-line message) otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--res must look like 640x480, got {text!r}") from None
    if not (MIN_RES_PX <= w <= MAX_RES_PX and MIN_RES_PX <= h <= MAX_RES_PX):
        raise argparse.ArgumentTypeError(f"--res sides must be in {MIN_RES_PX}..{MAX_RES_PX} pixels, got {text!r}")
    return (w, h)


def _flag(default, help: str, **argparse_kw):
    """A field that is the command-line flag ``--<name>``: ``help`` (argparse's ``%(default)s``
    works) and any other ``add_argument`` settings (type, nargs, metavar) in its metadata."""
    return field(default=default, metadata={"help": help, **argparse_kw})


@dataclass
class RenderConfig:
    """What to generate. Every field but ``progress`` is a command-line flag of the same
    name (in this order in ``--help``); creating one checks it (:meth:`__post_init__`)."""

    scene: str = _flag("boxing", f"scene: {', '.join(SCENES)} (default %(default)s)")
    cams: int = _flag(4, f"number of cameras, {MIN_CAMS}-{MAX_CAMS} (default %(default)s)")
    frames: int = _flag(250, f"frames, >= {MIN_FRAMES} (default %(default)s)")
    fps: float = _flag(25.0, "frames per second (default %(default)g)")
    res: tuple = _flag((640, 480), "image size WxH in pixels (default 640x480)", type=parse_res)
    seed: int = _flag(0, "random seed (default %(default)s)")
    body: str = _flag("human", f"body model: {', '.join(BODIES)} (default %(default)s: realistic parametric humans, "
                               "labels from their skinned meshes; capsule = the mannequin of earlier versions)")
    out: str = _flag("synth_out", "output root folder (default %(default)s/)")
    bvh: tuple = _flag((), "one or two BVH files replacing the motion of subject 0 (and 1); any humanoid skeleton "
                           "(joints found by name and structure; Y or Z up; m, cm, mm or inches)",
                       nargs="+", metavar="FILE.bvh")
    bvh_map: str = _flag("", "joint map for --bvh when the automatic one fails or guesses wrong: a JSON object "
                             "{H36M joint: BVH joint name} (any subset) plus optional \"units\" (m|cm|mm|inch) and \"up\" (y|z)",
                         metavar="MAP.json")
    labels_only: bool = _flag(False, "write ground truth only, no images (fast)")
    overwrite: bool = _flag(False, "replace an existing sequence folder of the same name (never a folder that is not a "
                                   "sequence, and a --labels-only run never replaces rendered views)")
    engine: str = _flag("workbench", f"render engine: {', '.join(ENGINES)} (default %(default)s)")
    samples: int = _flag(4, "Cycles samples (default %(default)s)")
    distortion: bool = _flag(False, "small random lens distortion per camera (labels only)")
    png: bool = _flag(False, "also write views/cam{c}/NNNNNN.png frames")
    overlay: bool = _flag(False, "write overlay/ videos with the 2D ground truth drawn on")
    blend: bool = _flag(False, "save the animated scene as studio.blend")
    character: tuple = _flag((), "your own rigged character (.glb, .gltf, .fbx) replacing the built-in bodies: "
                                 "one file for both subjects, or two (subject 0, subject 1)",
                             nargs="+", metavar="FILE.glb")
    occlusion: str = _flag("", "search camera rigs until the sequence lands in this occlusion band (share of joint-views "
                               "not visible: low < 0.20 <= medium < 0.30 <= hard, hard also has a joint seen by <= 1 "
                               "camera for >= 0.5 s) or within 0.02 of a target share such as 0.35; the result is "
                               "recorded in meta.json", metavar="low|medium|hard|SHARE")
    occlusion_tries: int = _flag(12, "at most this many rigs are tried for --occlusion (default %(default)s)")
    sequences: int = _flag(1, "generate N sequences (seeds SEED..SEED+N-1) as a dataset: "
                              "OUT/<scene>_s<seed>_c<cams>[_<occlusion>]/ plus OUT/dataset.json (same as python -m "
                              "synth.dataset with a spec)", metavar="N")
    workers: int = _flag(0, "with --sequences: parallel processes (default: CPU count)")
    name: str = _flag("", "output folder name (default <scene>_s<seed>, plus _<occlusion> with --occlusion)")
    #: None: not given, the "mixamo" bone map
    character_map: str | None = _flag(None, "bone map of --character: mixamo (default) or a JSON file "
                                            "{H36M joint: bone name}", metavar="mixamo|MAP.json")
    rig: str = _flag("", "film with your own calibrated rig instead of moving cameras: a Pose2Sim/anipose .toml, "
                         "Qualisys .qca.txt, EasyMocap folder or cameras.npz; static cameras exactly as the file says "
                         "(they replace --cams and --res; a different value of either is refused; --occlusion then searches the "
                         "people's heading); synth.rig_twin",
                     metavar="CALIB")
    up: str = _flag("", "with --rig: the file's up axis, x|y|z|-x|-y|-z (default: from the cameras' image-up)",
                    metavar="AXIS")
    stage: tuple = _flag((), "with --rig: where the people stand, X Y metres on the file's floor (default: below "
                             "the point the cameras look at)", nargs=2, type=float, metavar=("X", "Y"))
    progress: bool = True  #: show the renderer's per-frame progress bar (not a flag)

    def __post_init__(self):
        self.res, self.bvh, self.character = tuple(self.res), tuple(self.bvh), tuple(self.character)
        self.stage = tuple(float(v) for v in self.stage)
        self._check_request()
        self._check_inputs()
        self._check_outputs()
        self._check_rig()

    def _check_rig(self):
        if not self.rig:
            if self.up or self.stage:
                raise CliError("--up and --stage need --rig")
            return
        cal = self.calibration()
        defaults = RenderConfig.__dataclass_fields__
        if self.cams != cal.n_cams and self.cams != defaults["cams"].default:
            raise CliError(f"--rig {self.rig} has {cal.n_cams} cameras, --cams says {self.cams}: the rig decides; "
                           "leave --cams out")
        size = tuple(int(v) for v in cal.image_size[0])
        if tuple(self.res) != size and tuple(self.res) != defaults["res"].default:
            raise CliError(f"--rig {self.rig} films {size[0]}x{size[1]}, --res says {self.res[0]}x{self.res[1]}: "
                           "the rig decides; leave --res out")
        if self.distortion:
            raise CliError("--distortion draws random lenses; with --rig the file's own distortion is used: drop it")
        if self.up and self.up not in AXES:
            raise CliError(f"--up must be one of {', '.join(AXES)}, got {self.up!r}")
        self.cams, self.res = cal.n_cams, size

    def calibration(self):
        """The checked geometry.calibration.Calibration of ``rig`` (CliError: one line)."""
        try:
            return read_calibration(self.rig)
        except CalibrationError as e:
            raise CliError(str(e)) from None

    def _check_request(self):
        if self.scene not in SCENES:
            raise CliError(f"unknown scene {self.scene!r}; choose one of: {', '.join(SCENES)}")
        if self.body not in BODIES:
            raise CliError(f"unknown --body {self.body!r}; choose one of: {', '.join(BODIES)}")
        if not MIN_CAMS <= self.cams <= MAX_CAMS:
            raise CliError(f"--cams must be between {MIN_CAMS} and {MAX_CAMS}, got {self.cams}")
        if not MIN_FRAMES <= self.frames <= MAX_FRAMES:
            raise CliError(f"--frames must be in {MIN_FRAMES}..{MAX_FRAMES} (about an hour at 25 fps), got {self.frames}")
        if not str(self.out).strip():
            raise CliError("--out is empty; name the output folder, e.g. --out synth_out")
        if not (0 <= self.seed and self.seed + max(self.sequences, 1) <= USER_SEED_LIMIT):
            raise CliError(f"--seed must be in 0..{USER_SEED_LIMIT - 1} (larger seeds are the training pool's "
                           f"namespace), got {self.seed}")
        if not MIN_FPS <= self.fps <= MAX_FPS:
            raise CliError(f"--fps must be between {MIN_FPS:g} and {MAX_FPS:g}, got {self.fps:g}")
        if len(self.res) != 2 or not all(MIN_RES_PX <= v <= MAX_RES_PX for v in self.res):
            raise CliError(f"--res sides must be in {MIN_RES_PX}..{MAX_RES_PX} pixels, got {self.res!r}")
        if self.engine not in ENGINES:
            raise CliError(f"unknown --engine {self.engine!r}; choose one of: {', '.join(ENGINES)}")
        if self.samples < 1:
            raise CliError(f"--samples must be >= 1, got {self.samples}")

    def _check_inputs(self):
        if len(self.bvh) > 2:
            raise CliError(f"--bvh takes one or two files (one per subject), got {len(self.bvh)}")
        for f in self.bvh:
            if not Path(f).is_file():
                raise CliError(f"--bvh file not found: {f}")
        if self.bvh_map:
            if not self.bvh:
                raise CliError("--bvh-map needs --bvh")
            load_bvh_map(self.bvh_map)  # BvhError (a ValueError): one line
        if self.distortion and not self.labels_only:
            raise CliError("--distortion cannot be rendered (Blender has no OpenCV lens model); add --labels-only")
        if self.labels_only and (self.png or self.overlay or self.blend):
            raise CliError("--png, --overlay and --blend need rendered views; drop --labels-only")
        if self.character_map is not None and not self.character:
            raise CliError("--character-map needs --character")
        if self.character and self.labels_only:
            raise CliError("--character needs rendered views; drop --labels-only")

    def _check_outputs(self):
        if self.occlusion:
            try:
                self.occlusion = str(Difficulty.parse(self.occlusion))
            except ValueError as e:
                raise CliError(f"--{e}") from None
        if self.occlusion_tries < 1:
            raise CliError(f"--occlusion-tries must be >= 1, got {self.occlusion_tries}")
        if self.sequences < 1 or self.workers < 0:
            raise CliError(f"--sequences must be >= 1 and --workers >= 0, got {self.sequences} and {self.workers}")
        if self.sequences > 1:
            clash = [f"--{f}" for f in ("bvh", "character", "name", "png", "overlay", "blend") if getattr(self, f)]
            if clash:
                raise CliError(f"--sequences cannot be combined with {', '.join(clash)}; "
                               "generate those sequences one by one")
        n = self.name
        if n and (n.startswith(".") or "/" in n or "\\" in n or n != n.strip()):
            raise CliError(f"--name must be a plain folder name (no '/', not starting with '.'), got {n!r}")
        if self.character:
            self.character_spec()

    def character_spec(self):
        """The checked :class:`~synth.blender.character_checks.CharacterSpec` of ``character``
        (None without one); CliError (one line) when a file or the bone map is wrong."""
        if not self.character:
            return None
        try:
            return character_spec(self.character, self.character_map)  # None: the mixamo map
        except ValueError as e:
            raise CliError(str(e)) from None

    @property
    def folder_name(self) -> str:
        """The sequence folder under ``out``: ``name``, else ``<scene>_s<seed>[_<occlusion>]``."""
        return self.name or f"{self.scene}_s{self.seed}" + (f"_{self.occlusion}" if self.occlusion else "")

    def to_argv(self) -> list[str]:
        """The ``synth.render`` arguments that make this config (``parse_config(cfg.to_argv())
        == cfg`` up to ``progress`` and what the engine ignores: ``samples`` outside Cycles,
        ``occlusion_tries`` without ``occlusion``). Flags come in :data:`_ARGV_ORDER`, the
        always-given ones (:data:`_ARGV_ALWAYS`) first; others only when they matter."""
        defaults = RenderConfig.__dataclass_fields__
        argv = []
        for name in _ARGV_ORDER:
            v = getattr(self, name)
            if name in _ARGV_ALWAYS:
                shown = True
            elif name == "engine":
                shown = not self.labels_only or v != defaults[name].default
            elif name == "samples":
                shown = (not self.labels_only and self.engine == "cycles") or v != defaults[name].default
            elif name == "occlusion_tries":
                shown = bool(self.occlusion) or v != defaults[name].default
            else:
                shown = v != defaults[name].default
            if not shown:
                continue
            flag = "--" + name.replace("_", "-")
            if isinstance(v, bool):
                argv.append(flag)
            elif name == "res":
                argv += [flag, f"{v[0]}x{v[1]}"]
            elif isinstance(v, tuple):
                argv += [flag, *(str(x) for x in v)]
            elif isinstance(v, float):
                argv += [flag, f"{v:g}" if float(f"{v:g}") == v else repr(v)]
            else:
                argv += [flag, str(v)]
        return argv

    def command(self) -> str:
        """The ``python -m synth.render ...`` command of :meth:`to_argv`."""
        return command_line(self.to_argv())


#: to_argv's flag order and its always-given flags: synth.dataset has always recorded its
#: jobs' commands in this form, and a rerun skips a sequence only when the command it
#: recorded is the same, so these must not change
_ARGV_ORDER = ("scene", "seed", "cams", "frames", "fps", "res", "labels_only", "engine", "samples", "distortion", "body",
               "occlusion", "occlusion_tries", "name", "out")
_ARGV_ALWAYS = frozenset({"scene", "seed", "cams", "frames", "fps", "res", "body", "out"})
_ARGV_ORDER += tuple(f.name for f in fields(RenderConfig) if f.name not in _ARGV_ORDER and "help" in f.metadata)


def command_line(argv) -> str:
    """``python -m synth.render`` and ``argv``, shell-quoted (what meta.json records)."""
    return f"{PROG} " + " ".join(shlex.quote(a) for a in argv)


def build_parser(prog: str = PROG, description: str | None = None) -> OneLineParser:
    """The command-line parser of :class:`RenderConfig`: one flag per field, from its metadata."""
    p = OneLineParser(prog=prog, description=description)
    for f in fields(RenderConfig):
        if "help" not in f.metadata:
            continue
        kw = dict(f.metadata)
        if isinstance(f.default, bool):
            kw["action"] = "store_true"
        elif "nargs" in kw:
            kw["default"] = []
        else:
            kw["default"] = f.default
            if f.default is not None and "type" not in kw and not isinstance(f.default, str):
                kw["type"] = type(f.default)
        p.add_argument("--" + f.name.replace("_", "-"), **kw)
    return p


def parse_config(argv, parser: argparse.ArgumentParser | None = None) -> RenderConfig:
    """``synth.render`` arguments -> a checked RenderConfig; CliError (one line) on bad input."""
    a = (parser or build_parser()).parse_args(argv)
    return RenderConfig(**{f.name: getattr(a, f.name) for f in fields(RenderConfig) if hasattr(a, f.name)})


def generate(cfg: RenderConfig, command: str = "") -> Path:
    """Generate (and, unless labels_only, render) one sequence; returns its folder."""
    # imported here, not at the top: synth.sequence pulls numba (mesh_visibility's kernels);
    # at the top they add ~0.5 s (measured, -X importtime) to importing synth.dataset, the
    # __main__ every spawned local worker re-imports before it can arm its parent-death
    # signal, and tests/test_faults.py::test_workers_exit_when_the_main_process_is_killed
    # (workers gone <= 5 s after a SIGKILL) then failed 2 of 2 on a busy 2-core machine
    from .difficulty import search_rig_heading, search_sequence
    from .sequence import build_sequence

    character = cfg.character_spec()
    check_writable(Path(cfg.out))  # fail before any work is done
    check_replaceable(Path(cfg.out) / cfg.folder_name, cfg.overwrite, rendering=not cfg.labels_only)
    bvh_map = load_bvh_map(cfg.bvh_map) if cfg.bvh_map else None
    scene = make_scene(cfg.scene, cfg.seed, cfg.frames, cfg.fps, bvh=list(cfg.bvh), body=cfg.body, bvh_map=bvh_map)
    if cfg.rig:
        roots = np.stack([c.joints3d()[:, 0] for c in scene.clips])  # (S, T, 3) the people's pelvis paths
        cal = cfg.calibration()

        def film(heading_deg=0.0):
            try:
                rig, rig_info = twin_rig(cal, cfg.frames, up=cfg.up or None, stage=cfg.stage or None,
                                         centre_xy=roots[..., :2].mean(axis=(0, 1)), keep_distortion=cfg.labels_only,
                                         heading_deg=heading_deg)
            except RigError as e:
                raise CliError(str(e)) from None
            s = build_sequence(scene, rig.n_cams, image_size=rig.image_size, rig=rig)
            s.rig_info = rig_info
            return s
    if cfg.occlusion:
        if cfg.rig:  # the cameras are fixed: search the people's heading instead
            seq = search_rig_heading(scene, film, cfg.occlusion, max_tries=cfg.occlusion_tries)
        else:
            seq = search_sequence(scene, cfg.cams, cfg.occlusion, image_size=cfg.res, distortion=cfg.distortion,
                                  max_tries=cfg.occlusion_tries)
        got = seq.occlusion_search
        tried = got["tries"][got["chosen_try"]]
        if cfg.progress:
            print(f"occlusion {cfg.occlusion}: {'landed' if got['landed'] else 'NOT reached'} after {len(got['tries'])} "
                  f"{'heading' if cfg.rig else 'rig'}(s), occluded share {tried['occluded_share']:.3f} ({got['band']})",
                  file=sys.stderr)
    elif cfg.rig:
        seq = film()
    else:
        seq = build_sequence(scene, cfg.cams, image_size=cfg.res, distortion=cfg.distortion)
    if cfg.rig and cfg.progress:
        for n in seq.rig_info["notes"]:
            print(f"--rig: {n}", file=sys.stderr)
    if cfg.name:
        seq.label, seq.name_override = "", cfg.name
    extra = None
    if not cfg.labels_only:
        try:  # here, not at the top: bpy (Blender as a module) is needed only to render images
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
        overlay_sequence(path)
    return path
