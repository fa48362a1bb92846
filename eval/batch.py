"""Scoring at dataset scale: one task per sequence on local workers or Dask
(geometry.parallel, the engine of ``synth.dataset``), each sequence's score written to
``OUT/sequences/<name>.pkl`` as it completes, reused by a rerun while it is fresh.

A task reads its sequence, runs the pipeline (eval.pipeline.evaluate_sequence), adds the
user's predictions (eval.predictions.attach), writes the sequence's own files (npz, BVH,
overlays, its figures: eval.report.write_sequence_files) and its
:class:`eval.aggregate.SequenceScore`. The report is then aggregated from those scores, in
the order of the sequences, whichever process scored them and in whatever order they
finished: the numbers do not depend on the workers or the engine.

* **Deterministic.** Every random stream of a sequence is seeded by its name and
  ``--seed`` (eval.pipeline._seq_rng), and every task runs torch and the BLAS libraries
  on one thread: FLEX's fit is iterative, and measured on an occlusion-stress sequence
  the same run on 1 and 2 torch threads differs by 0.26 mm MPJPE (FLEX + fit, 33.07 vs
  33.33 mm) from the float summation order alone. One thread per task is also the fast
  choice: that sequence took 29.6 s on 1 thread and 29.5 s on 2.
* **Fresh or stale.** A score is reused when its key is unchanged: the sequence's
  ``meta.json`` (which carries the checksum of every file of the sequence), the
  evaluation settings, the FLEX weights (SHA-256), each predictions file (SHA-256), the
  evaluator's code (:func:`code_sha256`: a changed or upgraded evaluator scores again) and
  :data:`RESULT_FORMAT`; and when the files it lists still exist. ``--fresh`` scores
  every sequence again regardless.
* **Failures.** A sequence that cannot be read or scored is a result with its reason
  (no score file is written, so the next run tries it again); the others go on.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import pickle
import time
from dataclasses import asdict, replace
from pathlib import Path

from geometry import parallel as PAR
from geometry.files import atomic_file, sha256_file
from geometry.progress import progress_bar

import flex
from flex.api import DEFAULT_WEIGHTS, RECEPTIVE_FIELD
from synth.io import check_sequence, read_sequence

from . import mediapipe_detector as MD
from . import pipeline
from . import predictions as PR
from .aggregate import SequenceScore, score_sequence
from .report import write_sequence_files

#: bump when a SequenceScore computed by older code must not be reused
RESULT_FORMAT = 1
#: the packages whose code a score depends on (:func:`code_sha256`)
SCORE_CODE = ("eval", "flex", "geometry", "synth")
#: the folder of the per-sequence scores, inside the report folder
SCORES_DIR = "sequences"
#: the methods whose running mean the progress bar shows
PROGRESS_METHODS = {"flex": "FLEX", "flex_fit": "fit", "triangulation_exact_ransac": "RANSAC"}


#: why a labels-only sequence is not scored by mediapipe
NO_VIEWS = ("no rendered views (labels only): --detector mediapipe needs views/cam*.mp4 and masks/cam*.npz; "
            "render without --labels-only")


class Busy(ValueError):
    """Another eval.run is writing the same report folder (one line)."""


class ReportLock(PAR.FolderLock):
    """One eval.run per report folder: ``OUT/.eval-run.lock`` (two runs would score into the
    same OUT/sequences/ and write one report over the other)."""

    NAME = ".eval-run.lock"
    WHAT = "eval.run"
    ERROR = Busy


class Unscorable(Exception):
    """A sequence this evaluation cannot score (the message says why, in one line)."""


def why_failed(e: BaseException) -> str:
    """One line saying what went wrong."""
    first = (str(e).strip().splitlines() or [""])[0][:200]
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


def load_sequence(path: Path, detector: str):
    """The sequence at ``path`` read and checked for this evaluation (SequenceData), or
    :class:`Unscorable` with the reason: a broken folder (truncated npz, missing key, bad
    meta), fewer frames than FLEX's receptive field, or no rendered views for mediapipe."""
    try:
        d = read_sequence(path)
        check_sequence(d)
    except Exception as e:  # a broken folder is reported and skipped
        raise Unscorable(why_failed(e)) from None
    if int(d.meta["n_frames"]) < RECEPTIVE_FIELD:
        raise Unscorable(f"{d.meta['n_frames']} frames; FLEX needs at least {RECEPTIVE_FIELD} (its receptive field)")
    if detector == "mediapipe" and not MD.has_views(path, d.gt["visibility"].shape[1]):
        raise Unscorable(NO_VIEWS)
    return d


def weights_file(weights) -> Path:
    """The weights file ``flex.load(weights)`` reads."""
    return Path(weights) if weights is not None else DEFAULT_WEIGHTS


@functools.cache
def code_sha256(root: Path | None = None) -> str:
    """SHA-256 over the Python source of the packages a score depends on (:data:`SCORE_CODE`
    under ``root``, default the folder holding them; ``synth/blender`` aside: it renders,
    nothing here runs it): each file's path and SHA-256, in path order."""
    root = Path(__file__).resolve().parent.parent if root is None else Path(root)
    h = hashlib.sha256()
    for pkg in SCORE_CODE:
        for f in sorted((root / pkg).rglob("*.py")):
            rel = f.relative_to(root)
            if rel.parts[:2] == ("synth", "blender"):
                continue
            h.update(f"{rel.as_posix()}\0{sha256_file(f)}\n".encode())
    return h.hexdigest()


def score_key(seq_path: Path, cfg: dict, weights_sha: str, predictions: list) -> dict:
    """What a sequence's score depends on (see the module docstring); equal keys, equal scores."""
    return {"format": RESULT_FORMAT, "code_sha256": code_sha256(), "sequence": Path(seq_path).name,
            "meta_sha256": sha256_file(Path(seq_path) / "meta.json"),
            "config": {k: v for k, v in cfg.items() if k != "cache_dir"}, "weights_sha256": weights_sha,
            "predictions": {ps.key: (sha256_file(ps.files[Path(seq_path).name].path)
                                     if Path(seq_path).name in ps.files else None) for ps in predictions}}


def score_path(out: Path, name: str) -> Path:
    return Path(out) / SCORES_DIR / f"{name}.pkl"


def read_score(out: Path, name: str, key: dict | None = None) -> SequenceScore | None:
    """The score of sequence ``name`` in report folder ``out``; None where there is none,
    it is unreadable, its key differs from ``key`` (when given) or a file it lists is gone."""
    f = score_path(out, name)
    try:
        with open(f, "rb") as fh:
            rec = pickle.load(fh)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError, ValueError):
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("score"), SequenceScore):
        return None
    if key is not None and rec.get("key") != key:
        return None
    if not all((Path(out) / p).is_file() for p in rec["score"].files):
        return None
    return rec["score"]


def _write_score(out: Path, sc: SequenceScore, key: dict) -> None:
    f = score_path(out, sc.name)
    f.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(f, "wb") as fh:  # a killed task leaves no half-written score
        pickle.dump({"key": key, "score": sc}, fh, protocol=pickle.HIGHEST_PROTOCOL)


@contextlib.contextmanager
def one_thread():
    """torch and the BLAS libraries on one thread for the duration (the module docstring
    says why), restored after."""
    import torch
    from threadpoolctl import threadpool_limits
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(before)


_MODELS: dict = {}


def _model(weights):
    """FLEX loaded once per worker process."""
    if weights not in _MODELS:
        _MODELS[weights] = flex.load(weights)
    return _MODELS[weights]


def score_task(task: dict, model=None) -> dict:
    """Score one sequence (runs in a worker, or in the main process with ``model``): the
    result dict {"name", "ok", "seconds", and "why" or "mpjpe" / "detector_info"}; the
    score itself goes to ``OUT/sequences/<name>.pkl``. Never raises for a bad sequence."""
    t0 = time.perf_counter()
    name = Path(task["path"]).name
    try:
        with one_thread():
            d = load_sequence(Path(task["path"]), task["cfg"]["detector"])
            res = pipeline.evaluate_sequence(d, model if model is not None else _model(task["weights"]),
                                             pipeline.EvalConfig(**task["cfg"]))  # looked up on the module: tests patch it
            pred_info = PR.attach(res, d, task["predictions"]) if task["predictions"] else {}
            out = Path(task["out"])
            files = write_sequence_files(res, out)
            # relative to the report folder: a rerun from another working directory still finds them
            sc = replace(score_sequence(res), files=[os.path.relpath(f, out) for f in files], predictions=pred_info)
            _write_score(out, sc, task["key"])
    except Unscorable as e:
        return {"name": name, "ok": False, "why": str(e), "seconds": time.perf_counter() - t0}
    except Exception as e:  # detection, tracking, reconstruction or scoring: this sequence only
        return {"name": name, "ok": False, "why": why_failed(e), "seconds": time.perf_counter() - t0}
    return {"name": name, "ok": True, "seconds": time.perf_counter() - t0, "detector_info": res.detector_info,
            "mpjpe": {m: sc.entry["methods"][m].get("mpjpe_mm") for m in PROGRESS_METHODS if m in sc.entry["methods"]}}


def score_all(seqs: list[Path], cfg, *, weights, out: Path, model=None, workers: int = 1, dask: str | None = None,
              fresh: bool = False, prediction_sets=(), desc: str = "scoring", on_result=None):
    """Score every sequence of ``seqs``: reuse the fresh scores in ``out`` (unless
    ``fresh``), run the rest one task per sequence (in this process for ``workers`` 1 or a
    single task, else on ``workers`` local processes or on Dask ``dask``). Returns
    ``(scores in the order of seqs, [(path, why) skipped], run facts)``; ``on_result(r)``
    sees each task's result dict as it completes. Raises PAR.DaskMissing /
    PAR.SchedulerUnreachable for a bad ``--dask``."""
    from tqdm import tqdm
    out = Path(out)
    cfg_dict = asdict(cfg)
    wsha = sha256_file(weights_file(weights))
    for f in (out / SCORES_DIR).glob(".*.tmp"):  # a killed task's half-written score
        f.unlink(missing_ok=True)
    tasks, scores = [], {}
    for path in seqs:
        key = score_key(path, cfg_dict, wsha, list(prediction_sets))
        sc = None if fresh else read_score(out, path.name, key)
        if sc is not None:
            scores[path.name] = sc
            continue
        preds = [replace(ps, files={path.name: ps.files[path.name]} if path.name in ps.files else {})
                 for ps in prediction_sets]
        tasks.append({"path": str(path), "cfg": cfg_dict, "weights": weights, "out": str(out), "key": key,
                      "predictions": preds})
    reused = len(scores)
    skipped = {}
    if reused:
        tqdm.write(f"reused {reused} of {len(seqs)} sequence score(s) from {out / SCORES_DIR}/ "
                   f"(unchanged sequence, settings and weights; --fresh scores them again)")
    bar = progress_bar(total=len(seqs), initial=reused, desc=desc, unit="seq")
    t0 = time.perf_counter()

    def running_mean():
        post = {}
        for m, short in PROGRESS_METHODS.items():
            v = [s.entry["methods"][m].get("mpjpe_mm") for s in scores.values() if m in s.entry["methods"]]
            v = [x for x in v if x is not None and x == x]
            if v:
                post[short] = f"{sum(v) / len(v):.1f}"
        return post

    if reused:
        bar.set_postfix(running_mean())

    task_s = {}

    def done(r):
        task_s[r["name"]] = r["seconds"]
        if r["ok"]:
            sc = read_score(out, r["name"])
            if sc is None:
                r = {**r, "ok": False, "why": f"its score {score_path(out, r['name'])} could not be read back"}
            else:
                scores[r["name"]] = sc
        if not r["ok"]:
            skipped[r["name"]] = r["why"]
            tqdm.write(f"skipped {r['name']} ({cfg.detector}): {r['why']}")
        if on_result is not None:
            on_result(r)
        bar.update(1)
        bar.set_postfix(running_mean())

    try:
        if dask:
            PAR.run_dask(score_task, tasks, [f"eval-{cfg.detector}-{Path(t['path']).name}" for t in tasks],
                         dask, workers, done)
        elif workers <= 1 or len(tasks) <= 1:
            for t in tasks:
                done(score_task(t, model=model))
        else:
            PAR.run_local(score_task, tasks, workers, done)
    finally:
        bar.close()
    facts = {"scored": len(tasks) - len(skipped), "reused": reused, "failed": len(skipped), "workers": workers,
             "dask": dask, "wall_s": round(time.perf_counter() - t0, 2),
             "task_s": {n: round(s, 2) for n, s in sorted(task_s.items())}}
    return ([scores[p.name] for p in seqs if p.name in scores],
            [(p, skipped[p.name]) for p in seqs if p.name in skipped], facts)
