"""``python -m synth.dataset SPEC.yaml --out DIR``: generate a dataset of sequences from a spec.

    python -m synth.dataset specs/occlusion_stress.yaml --out datasets/occ --workers 2
    python -m synth.dataset specs/occlusion_stress.yaml --out /shared/occ --dask tcp://scheduler:8786

A spec (YAML) is the cross product of its list-valued axes; every entry becomes one
``synth.render`` job, named ``<scene>_s<seed>_c<cams>[_<occlusion>][_<engine>]``::

    name: occlusion-stress        # free text
    scenes: [boxing, dance, crossing]
    seeds: [0, 1]                 # or {start: 0, count: 2}
    cams: 4                       # int or list
    occlusion: [low, medium, hard]  # band, target share, or null (plain rig); one or a list
    engine: labels                # labels (labels only), workbench or cycles; one or a list
    frames: 150
    fps: 25
    resolution: 640x480
    samples: 4                    # Cycles samples (denoised)
    distortion: false             # labels only
    occlusion_tries: 12
    body: human                   # human (realistic bodies) or capsule (the mannequin)
    rig: Calib.qca.txt            # your calibrated rig (synth.render --rig; relative to the spec's
                                  # folder): it fixes cams and resolution; occlusion searches the
                                  # people's heading
    up: z                         # with rig: the file's up axis (default: from the cameras)
    stage: [0.0, 0.0]             # with rig: where the people stand on the file's floor (m)

The output root gets ``dataset.json`` (the resolved spec, the job list with each job's
exact ``synth.render`` command, per-sequence occlusion statistics, a per-band summary,
versions, the command and ``status``). Reruns are idempotent: a sequence whose folder is
complete (has ``meta.json``), was made by the same command and whose files all match
the sizes and checksums meta.json records is skipped; anything else (a truncated
``gt.npz``, a deleted ``cameras.npz``) is (re)generated and named in
``this_run.redone_damaged``. Sequence folders are written atomically by
``synth.io.write_sequence``, and ``dataset.json`` says ``"status": "running"`` until every
job succeeded (``failed`` with the error when the run itself stopped, e.g. no Dask
scheduler), so an interrupted run never looks complete. One run per root at a time (a
lock file, ``.synth-dataset.lock``); local workers exit when the main process dies. A
spec of more than 10,000 sequences needs ``--yes``.

Parallelism is per sequence. ``--workers N`` (default: CPU count) runs jobs in N local
processes; a job that renders gets a fresh process (bpy is process-global). ``--dask
ADDRESS`` submits the same jobs to a Dask distributed scheduler (``local`` starts a
LocalCluster of N single-threaded worker processes on this machine); workers need this
project installed and the output root on shared storage, and should run one thread each
(``dask worker ADDRESS --nthreads 1``) because bpy is not thread-safe. Dask over Ray:
it is pure Python and pip-installable in seconds, its LocalCluster is the same code path
as a real cluster, and a job is a plain function call, which is all this needs.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from geometry import parallel as PAR
from geometry.calibration import CalibrationError, read_calibration
from geometry.cli import OneLineParser
from geometry.files import atomic_file
from geometry.progress import progress_bar

from .generate import ENGINES, CliError, RenderConfig
from .generate import generate as run  # one sequence; run_job calls it by this name (tests patch it)
from .io import COMPLETE_MARKER, check_writable, verify_sequence
from .limits import MAX_CAMS, MAX_FPS, MAX_RES_PX, MIN_CAMS, MIN_FPS, MIN_FRAMES, MIN_RES_PX
from .motion.library import BODIES, SCENES
from .occlusion import BANDS, Difficulty
from .rig_twin import AXES
from .seeds import USER_SEED_LIMIT

DATASET_FILE = "dataset.json"
DATASET_FORMAT = 1
#: a spec asking for more sequences than this is refused unless --yes (a typo such as
#: seeds: {start: 0, count: 1000000} would otherwise run for days)
MAX_JOBS = 10_000
ENGINE_CHOICES = ("labels",) + ENGINES
SPEC_KEYS = {"name", "scenes", "seeds", "cams", "occlusion", "engine", "frames", "fps", "resolution", "samples",
             "distortion", "occlusion_tries", "body", "rig", "up", "stage"}
DEFAULTS = {"name": "", "cams": 4, "occlusion": None, "engine": "labels", "frames": 150, "fps": 25.0,
            "resolution": "640x480", "samples": 4, "distortion": False, "occlusion_tries": 12, "body": "human"}


class SpecError(ValueError):
    """A spec that cannot be used; the message is the one line the user sees."""


# ----------------------------------------------------------------------------- spec

def _as_list(x):
    return list(x) if isinstance(x, (list, tuple)) else [x]


def _ints(key, x):
    vals = _as_list(x)
    if not vals or not all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        raise SpecError(f"spec {key!r} must be an int or a list of ints, got {x!r}")
    return vals


def load_spec(path) -> dict:
    """Read and check a spec file; returns the resolved spec (defaults filled, axes as lists)."""
    import yaml
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"spec file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise SpecError(f"{path} is not valid YAML: {str(e).splitlines()[0]}") from None
    except UnicodeDecodeError:
        raise SpecError(f"{path} is not a text file (not UTF-8); a spec is YAML, e.g. specs/occlusion_stress.yaml") from None
    return resolve_spec(raw, source=str(path))


def resolve_spec(raw, source: str = "spec") -> dict:
    """Check a spec dict and fill defaults (see the module docstring for the keys)."""
    if not isinstance(raw, dict):
        raise SpecError(f"{source} must be a mapping of keys ({', '.join(sorted(SPEC_KEYS))}), got {type(raw).__name__}")
    unknown = sorted(set(raw) - SPEC_KEYS)
    if unknown:
        raise SpecError(f"{source}: unknown key(s) {', '.join(unknown)}; accepted: {', '.join(sorted(SPEC_KEYS))}")
    if "scenes" not in raw or "seeds" not in raw:
        raise SpecError(f"{source} needs 'scenes' (some of {', '.join(SCENES)}) and 'seeds' (list or {{start, count}})")
    s = {**DEFAULTS, **raw}
    scenes = _as_list(s["scenes"])
    bad = [x for x in scenes if x not in SCENES]
    if bad or not scenes:
        raise SpecError(f"{source}: unknown scene(s) {bad}; choose from {', '.join(SCENES)}")
    seeds = s["seeds"]
    if isinstance(seeds, dict):
        if set(seeds) != {"start", "count"}:
            raise SpecError(f"{source}: seeds as a mapping needs exactly 'start' and 'count', got {sorted(seeds)}")
        start, count = _ints("seeds.start", seeds["start"])[0], _ints("seeds.count", seeds["count"])[0]
        if count < 1:
            raise SpecError(f"{source}: seeds.count must be >= 1, got {count}")
        seeds = list(range(start, start + count))
    seeds = _ints("seeds", seeds)
    if any(not 0 <= x < USER_SEED_LIMIT for x in seeds):
        raise SpecError(f"{source}: seeds must be in 0..{USER_SEED_LIMIT - 1} (larger seeds are the training pool's namespace), "
                        f"got {[x for x in seeds if not 0 <= x < USER_SEED_LIMIT][:3]}")
    cams = _ints("cams", s["cams"])
    if any(not MIN_CAMS <= c <= MAX_CAMS for c in cams):
        raise SpecError(f"{source}: cams must be in {MIN_CAMS}..{MAX_CAMS}, got {cams}")
    occl = []
    for o in _as_list(s["occlusion"]):
        if o is None or o == "none":
            occl.append(None)
            continue
        try:
            occl.append(str(Difficulty.parse(o)))
        except ValueError as e:
            raise SpecError(f"{source}: {e}") from None
    engines = _as_list(s["engine"])
    bad = [e for e in engines if e not in ENGINE_CHOICES]
    if bad:
        raise SpecError(f"{source}: unknown engine(s) {bad}; choose from {', '.join(ENGINE_CHOICES)}")
    for key, vals in (("scenes", scenes), ("seeds", seeds), ("cams", cams), ("occlusion", occl), ("engine", engines)):
        if len(set(vals)) != len(vals):
            raise SpecError(f"{source}: {key} lists a value twice: {vals}")
    for key in ("frames", "samples", "occlusion_tries"):
        v = s[key]
        least = MIN_FRAMES if key == "frames" else 1
        if not isinstance(v, int) or isinstance(v, bool) or v < least:
            raise SpecError(f"{source}: {key} must be an int >= {least}, got {v!r}")
    try:
        fps = float(s["fps"])
    except (TypeError, ValueError):
        raise SpecError(f"{source}: fps must be a number, got {s['fps']!r}") from None
    if not MIN_FPS <= fps <= MAX_FPS:
        raise SpecError(f"{source}: fps must be in {MIN_FPS:g}..{MAX_FPS:g}, got {fps:g}")
    try:
        w, h = (int(v) for v in str(s["resolution"]).lower().split("x"))
    except ValueError:
        raise SpecError(f"{source}: resolution must look like 640x480, got {s['resolution']!r}") from None
    if not (MIN_RES_PX <= w <= MAX_RES_PX and MIN_RES_PX <= h <= MAX_RES_PX):
        raise SpecError(f"{source}: resolution sides must be in {MIN_RES_PX}..{MAX_RES_PX}, got {s['resolution']!r}")
    if s["body"] not in BODIES:
        raise SpecError(f"{source}: body must be one of {', '.join(BODIES)}, got {s['body']!r}")
    if not isinstance(s["distortion"], bool):
        raise SpecError(f"{source}: distortion must be true or false, got {s['distortion']!r}")
    if s["distortion"] and any(e != "labels" for e in engines):
        raise SpecError(f"{source}: distortion cannot be rendered; use engine: labels")
    rig = _resolve_rig(raw, source)
    if rig:
        if "cams" in raw and cams != [rig["n_cams"]]:
            raise SpecError(f"{source}: rig {rig['rig']} has {rig['n_cams']} cameras, cams says {cams}: the rig decides; "
                            "leave cams out")
        if "resolution" in raw and f"{w}x{h}" != rig["resolution"]:
            raise SpecError(f"{source}: rig {rig['rig']} films {rig['resolution']}, resolution says {w}x{h}: the rig "
                            "decides; leave resolution out")
        if s["distortion"]:
            raise SpecError(f"{source}: distortion draws random lenses; with rig the cameras are the file's: leave it out")
        cams, (w, h) = [rig["n_cams"]], (int(v) for v in rig["resolution"].split("x"))
    out = {"name": str(s["name"]), "scenes": scenes, "seeds": seeds, "cams": cams, "occlusion": occl,
           "engine": engines, "frames": s["frames"], "fps": fps, "resolution": f"{w}x{h}", "samples": s["samples"],
           "distortion": s["distortion"], "occlusion_tries": s["occlusion_tries"], "body": s["body"]}
    if rig:
        out |= {k: rig[k] for k in ("rig", "up", "stage")}
    return out


def _resolve_rig(raw: dict, source: str) -> dict | None:
    """The spec's rig (path resolved against the spec's folder, checked) with up / stage;
    None without one."""
    if "rig" not in raw:
        if "up" in raw or "stage" in raw:
            raise SpecError(f"{source}: up and stage need rig")
        return None
    f = Path(str(raw["rig"]))
    if not f.is_absolute() and source != "spec" and (Path(source).parent / f).exists():
        f = Path(source).parent / f
    try:
        cal = read_calibration(f)
    except CalibrationError as e:
        raise SpecError(f"{source}: rig: {e}") from None
    up = str(raw.get("up") or "")
    if up and up not in AXES:
        raise SpecError(f"{source}: up must be one of {', '.join(AXES)}, got {up!r}")
    stage = raw.get("stage") or []
    try:
        stage = [float(v) for v in stage]
    except (TypeError, ValueError):
        stage = None
    if stage is None or len(stage) not in (0, 2):
        raise SpecError(f"{source}: stage must be [X, Y] in metres, got {raw.get('stage')!r}")
    w, h = (int(v) for v in cal.image_size[0])
    return {"rig": str(f.resolve()), "up": up, "stage": stage, "n_cams": cal.n_cams, "resolution": f"{w}x{h}"}


def job_name(scene, seed, cams, occlusion, engine, many_engines: bool) -> str:
    name = f"{scene}_s{seed}_c{cams}" + (f"_{occlusion}" if occlusion else "")
    return name + (f"_{engine}" if many_engines else "")


def n_jobs(spec: dict) -> int:
    """Number of sequences a resolved spec asks for (the product of its axes)."""
    return int(np.prod([len(spec[k]) for k in ("scenes", "seeds", "cams", "occlusion", "engine")], dtype=np.int64))


def _job_config(spec: dict, scene, seed, cams, occl, eng, name, out_root) -> RenderConfig:
    """One job's RenderConfig (checked on creation, like synth.render's command line): the
    spec's Cycles samples only for a cycles job and its occlusion tries only with an
    occlusion target (elsewhere they keep RenderConfig's defaults, so the job's command,
    ``cfg.command()``, names only what the job uses)."""
    extra = {}
    if eng == "cycles":
        extra["samples"] = spec["samples"]
    if occl:
        extra["occlusion"], extra["occlusion_tries"] = occl, spec["occlusion_tries"]
    w, h = (int(v) for v in spec["resolution"].split("x"))
    if spec.get("rig"):
        extra |= {"rig": spec["rig"], "up": spec.get("up", ""), "stage": tuple(spec.get("stage") or ())}
    return RenderConfig(scene=scene, seed=seed, cams=cams, frames=spec["frames"], fps=spec["fps"], res=(w, h),
                        labels_only=eng == "labels", **({} if eng == "labels" else {"engine": eng}),
                        distortion=spec["distortion"], body=spec.get("body", "human"), name=name,
                        out=str(Path(out_root)), **extra)


def expand_jobs(spec: dict, out_root, max_jobs: int | None = MAX_JOBS) -> list[dict]:
    """The spec's jobs in a fixed order: each {name, config (RenderConfig fields), command}.
    SpecError when there are more than ``max_jobs`` (None = no bound; ``--yes``)."""
    n = n_jobs(spec)
    if max_jobs is not None and n > max_jobs:
        raise SpecError(f"the spec asks for {n:,} sequences (more than {max_jobs:,}; "
                        + " x ".join(f"{len(spec[k])} {k}" for k in ("scenes", "seeds", "cams", "occlusion", "engine"))
                        + "); check it for a typo, or pass --yes to generate them all")
    jobs = []
    many = len(spec["engine"]) > 1
    for scene, seed, cams, occl, eng in itertools.product(spec["scenes"], spec["seeds"], spec["cams"],
                                                          spec["occlusion"], spec["engine"]):
        name = job_name(scene, seed, cams, occl, eng, many)
        cfg = _job_config(spec, scene, seed, cams, occl, eng, name, out_root)
        # overwrite: the dataset owns its root and redoes only what its own records call stale
        # (never a folder that is not a sequence, never rendered views by a labels-only job)
        jobs.append({"name": name, "scene": scene, "seed": seed, "cams": cams, "occlusion": occl, "engine": eng,
                     "config": dataclasses.replace(cfg, progress=False, overwrite=True), "command": cfg.command()})
    return jobs


# ----------------------------------------------------------------------------- running

def is_complete(out_root: Path, job: dict, verify: bool = True) -> bool:
    """The job's folder is a finished sequence made by exactly this job's command and,
    with ``verify``, every file its meta.json lists is there with its size and checksum
    (:func:`synth.io.verify_sequence`), so a truncated or deleted file is redone."""
    return job_state(out_root, job, verify) == "complete"


def job_state(out_root: Path, job: dict, verify: bool = True) -> str:
    """"complete", "missing" (no meta.json, or another command's) or "damaged: <why>"."""
    folder = Path(out_root) / job["name"]
    meta = folder / COMPLETE_MARKER
    if not meta.is_file():
        return "missing"
    try:
        if json.loads(meta.read_text()).get("command") != job["command"]:
            return "missing"
    except (OSError, ValueError):
        return "damaged: meta.json unreadable"
    if verify:
        why = verify_sequence(folder)
        if why is not None:
            return f"damaged: {why}"
    return "complete"


def _drop_inherited_bpy_paths() -> None:
    """A process that imported bpy has bpy's own ``.../bpy/<ver>/scripts/modules`` on
    sys.path; spawned children (local workers, Dask workers) inherit that sys.path, and
    there ``import bpy`` would find the pure-Python ``bpy`` package of those scripts instead
    of the compiled module (``No module named '_bpy'``). Drop those entries in a process
    that has not imported bpy yet."""
    if "bpy" in sys.modules:
        return
    sys.path[:] = [p for p in sys.path if not ("bpy" in Path(p).parts and "scripts" in Path(p).parts)]


class DatasetLock(PAR.FolderLock):
    """One run per dataset root: ``OUT/.synth-dataset.lock`` (geometry.parallel.FolderLock)."""

    NAME = ".synth-dataset.lock"
    WHAT = "synth.dataset"
    ERROR = SpecError


def run_job(job: dict) -> dict:
    """Generate one job (in whatever process calls it); never raises for a failed job."""
    _drop_inherited_bpy_paths()
    t0 = time.perf_counter()
    try:
        run(job["config"], job["command"])
        return {"name": job["name"], "ok": True, "seconds": round(time.perf_counter() - t0, 3)}
    except (CliError, ValueError, OSError, RuntimeError, ImportError) as e:
        return {"name": job["name"], "ok": False, "seconds": round(time.perf_counter() - t0, 3),
                "error": f"{type(e).__name__}: {e}"}


def _clean_stale(out_root: Path, jobs: list[dict]) -> int:
    """Remove temporary folders an interrupted run left for these jobs."""
    names = {j["name"] for j in jobs}
    n = 0
    for p in out_root.iterdir():
        if p.is_dir() and p.name.startswith(".") and (".partial-" in p.name or ".old-" in p.name):
            if p.name[1:].rsplit(".", 1)[0] in names:
                shutil.rmtree(p, ignore_errors=True)
                n += 1
    return n


def _write_json_atomic(path: Path, obj) -> None:
    with atomic_file(path, "w") as f:
        json.dump(obj, f, indent=1)


def _versions(needs_bpy: bool) -> dict:
    from importlib import metadata
    v = {"python": sys.version.split()[0], "numpy": np.__version__}
    for pkg in ("flexstudio", "scipy") + (("bpy",) if needs_bpy else ()):
        try:
            v[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            v[pkg] = None
    try:
        import subprocess
        here = Path(__file__).resolve().parent
        v["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                                         timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        v["git_commit"] = None
    return v


def summarize(out_root: Path, jobs: list[dict]) -> tuple[list[dict], dict]:
    """Per-sequence records (from each meta.json) and a summary per requested difficulty."""
    recs = []
    for j in jobs:
        meta_path = Path(out_root) / j["name"] / COMPLETE_MARKER
        rec = {k: j[k] for k in ("name", "scene", "seed", "cams", "occlusion", "engine", "command")}
        if meta_path.is_file():
            occ = json.loads(meta_path.read_text()).get("occlusion", {})
            search = occ.get("search") or {}
            rec |= {"complete": True, "band": occ.get("band"), "landed": search.get("landed"),
                    "tries": len(search.get("tries", [])) or None,
                    "stats": {k: v for k, v in occ.items() if k not in ("search", "band")}}
        else:
            rec["complete"] = False
        recs.append(rec)
    summary = {}
    keys = ("occluded_share", "self_share", "other_share", "out_share", "le1_share", "longest_le1_run_s")
    for want in sorted({r["occlusion"] or "none" for r in recs}, key=lambda x: (x not in BANDS, list(BANDS).index(x) if x in BANDS else 0, x)):
        rs = [r for r in recs if (r["occlusion"] or "none") == want and r["complete"]]
        summary[want] = {"sequences": len(rs), "landed": sum(bool(r["landed"]) for r in rs),
                         **{f"mean_{k}": (round(float(np.mean([r["stats"][k] for r in rs])), 4) if rs else None) for k in keys}}
    return recs, summary


def generate(spec: dict, out_root, workers: int = 1, dask: str | None = None, command: str = "",
             progress: bool = True, max_jobs: int | None = MAX_JOBS) -> dict:
    """Generate every job of ``spec`` under ``out_root`` (skipping complete ones, redoing
    damaged ones) and write dataset.json. Returns the dataset.json dict; its ``status`` is
    ``complete`` only if every job succeeded. One run per root at a time
    (:class:`DatasetLock`)."""
    out_root = check_writable(Path(out_root))
    with DatasetLock(out_root):
        return _generate(spec, out_root, workers, dask, command, progress, max_jobs)


def _generate(spec, out_root, workers, dask, command, progress, max_jobs) -> dict:
    from tqdm import tqdm
    jobs = expand_jobs(spec, out_root, max_jobs=max_jobs)
    names = [j["name"] for j in jobs]
    if len(set(names)) != len(names):
        raise SpecError("two jobs of the spec would write the same folder; make the axes distinct")
    _clean_stale(out_root, jobs)
    states = {j["name"]: job_state(out_root, j) for j in jobs}
    todo = [j for j in jobs if states[j["name"]] != "complete"]
    damaged = {n: st[len("damaged: "):] for n, st in states.items() if st.startswith("damaged")}
    for n, why in damaged.items():
        tqdm.write(f"redoing {n}: {why}")
    base = {"format": "flexstudio-dataset", "format_version": DATASET_FORMAT, "name": spec["name"], "spec": spec,
            "command": command, "versions": _versions(any(j["engine"] != "labels" for j in jobs)),
            "n_sequences": len(jobs), "jobs": [{"name": j["name"], "command": j["command"]} for j in jobs]}
    _write_json_atomic(out_root / DATASET_FILE, {**base, "status": "running"})
    results = []
    bar = progress_bar(total=len(jobs), initial=len(jobs) - len(todo), desc="dataset", unit="seq", disable=not progress)
    t0 = time.perf_counter()

    def done(r):
        results.append(r)
        bar.update(1)
        if not r["ok"]:
            tqdm.write(f"failed {r['name']}: {r['error']}")

    try:
        if dask:
            _run_dask(todo, dask, workers, done)
        elif workers <= 1 or len(todo) <= 1:
            for j in todo:
                done(run_job(j))
        else:
            _run_local(todo, workers, done)
    except Exception as e:  # the run itself failed (e.g. no Dask scheduler): say so in dataset.json
        _write_json_atomic(out_root / DATASET_FILE, {**base, "status": "failed", "error": f"{type(e).__name__}: {e}",
                                                     "sequences": summarize(out_root, jobs)[0]})
        raise
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    recs, summary = summarize(out_root, jobs)
    failed = [r for r in results if not r["ok"]]
    ok = all(r["complete"] for r in recs) and not failed
    ds = {**base, "status": "complete" if ok else "incomplete",
          "this_run": {"generated": sum(r["ok"] for r in results), "skipped_complete": len(jobs) - len(todo),
                       "redone_damaged": damaged,
                       "failed": failed, "wall_s": round(wall, 2), "workers": workers, "dask": dask,
                       "sequences_per_min": round(60 * len(results) / wall, 2) if results and wall > 0 else None},
          "summary_by_occlusion": summary, "sequences": recs}
    _write_json_atomic(out_root / DATASET_FILE, ds)
    return ds


def _run_local(todo, workers, done):
    # rendered jobs: a fresh process each (bpy keeps process-global state); labels only: reuse
    PAR.run_local(run_job, todo, workers, done, fresh_process=any(j["engine"] != "labels" for j in todo))


def _run_dask(todo, address, workers, done):
    try:
        PAR.run_dask(run_job, todo, [f"synth-{j['name']}" for j in todo], address, workers, done)
    except (PAR.DaskMissing, PAR.SchedulerUnreachable) as e:
        raise SpecError(str(e)) from None


# ----------------------------------------------------------------------------- CLI

def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = OneLineParser(prog="python -m synth.dataset", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                      error_class=SpecError)
    p.add_argument("spec", help="dataset spec (YAML): keys in the description above; example specs/occlusion_stress.yaml; output format docs/format.md")
    p.add_argument("--out", required=True, help="dataset root folder (created if missing)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="parallel processes (with --dask local: workers of the local cluster); default: CPU count")
    p.add_argument("--dask", default=None, metavar="local|tcp://HOST:PORT",
                   help="run the jobs on a Dask distributed cluster (local = a LocalCluster on this machine)")
    p.add_argument("--dry-run", action="store_true", help="list the jobs and which are already complete; generate nothing")
    p.add_argument("--yes", action="store_true", help=f"allow a spec of more than {MAX_JOBS:,} sequences")
    try:
        a = p.parse_args(argv)
        if a.workers < 1:
            raise SpecError(f"--workers must be >= 1, got {a.workers}")
        if PAR.check_dask_address(a.dask):
            raise SpecError(PAR.check_dask_address(a.dask))
        spec = load_spec(a.spec)
        max_jobs = None if a.yes else MAX_JOBS
        if a.dry_run:
            jobs = expand_jobs(spec, a.out, max_jobs=max_jobs)
            for j in jobs:
                st = job_state(Path(a.out), j)
                print(("done  " if st == "complete" else "redo  " if st.startswith("damaged") else "todo  ") + j["command"])
            print(f"{len(jobs)} sequences")
            return 0
        command = "python -m synth.dataset " + " ".join(shlex.quote(x) for x in argv)
        ds = generate(spec, a.out, workers=a.workers, dask=a.dask, command=command, max_jobs=max_jobs)
    except KeyboardInterrupt:
        print(f"error: interrupted; finished sequences are kept, {DATASET_FILE} says status running; rerun to resume",
              file=sys.stderr)
        return 130
    except (SpecError, CliError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    r = ds["this_run"]
    print(f"{ds['status']}: {ds['n_sequences']} sequences in {a.out}/ ({r['generated']} generated, "
          f"{r['skipped_complete']} already complete, {len(r['failed'])} failed) in {r['wall_s']:.1f} s")
    for want, s in ds["summary_by_occlusion"].items():
        if s["sequences"]:
            print(f"  occlusion {want:7s}: {s['sequences']} seq, landed {s['landed']}, mean occluded share "
                  f"{s['mean_occluded_share']:.3f}, seen by <= 1 camera {s['mean_le1_share']:.3f}")
    return 0 if ds["status"] == "complete" else 1


if __name__ == "__main__":
    sys.exit(main())
