"""``python -m eval.run ROOT``: run the paper's pipeline on synthetic sequences and score it.

ROOT is one sequence folder (written by ``synth.render``) or a folder holding many. For
each sequence: 2D detections (``--detector sim`` = the occlusion-aware simulated detector
FLEX trains with, ``gt`` = exact 2D, ``mediapipe`` = MediaPipe BlazePose on the rendered
views, optional extra, person boxes ``--boxes tracks`` or ``oracle`` from the renderer's
masks), per-view tracking (``--tracker robust``: motion, gates and re-identification by
appearance; ``naive``: the paper's nearest-pose rule; both are scored), cross-view
association decided per frame (flex.people.association; ``flex``: without cameras for FLEX, from
FLEX's consistency and a self-calibrated epipolar cue, with a confidence and a warning;
``oracle``: the true identities, for ablation), FLEX reconstruction per subject (the network
alone, and followed by the multi-view 2D fit of flex.fit), and the baselines on the same
detections (DLT triangulation with exact / 3% / 4% perturbed extrinsics, each associating
the people with its own cameras; averaged monocular FLEX), every method also on the
detections with their true identities, all scored in each view's subject-centred frame
(geometry.camera.subject_frame_rotation). Writes OUT/report.json, OUT/report.md and plots,
with a 2D error table of the detector.

``--detector sim,gt,mediapipe`` runs the whole evaluation once per detector (each full
report in OUT/<detector>/) and writes OUT/report.md with one Table-1 block per detector and
one 2D error table comparing them.

``--predictions DIR`` (repeatable) scores a user's own method from files, DIR/<sequence>.npz
(eval.predictions, docs/format.md), next to the built-in ones as ``pred:<name>``; every file
is checked before any evaluation.

``--workers N`` / ``--dask local|tcp://HOST:PORT`` score one sequence per task in parallel
(eval.batch, the same engine and options as ``synth.dataset``); each sequence's score goes
to OUT/sequences/<name>.pkl as it completes, and a rerun with the same settings scores only
the sequences whose score is missing or stale (``--fresh``: all of them). The numbers do not
depend on the workers or the engine.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from geometry import parallel as PAR
from geometry.cli import OneLineParser

import flex
from flex.people import detector as PD
from flex.people.reconstruct import TRACKERS
from synth.detector_sim import PROFILE_NAMES
from synth.io import OutputError, check_writable

from . import batch
from . import mediapipe_detector as MD
from . import predictions as PR
from .pipeline import DETECTORS, EvalConfig
from .report import aggregate, write_combined_report, write_report

BOXES = ("tracks", "oracle")
ASSOCIATIONS = ("flex", "oracle")


class EvalError(Exception):
    """Bad input; the message is the one line the user sees."""


class _Parser(OneLineParser):
    error_class = EvalError


def find_sequences(root: Path) -> list[Path]:
    """The complete sequence folders at or directly below ``root`` (sorted by name)."""
    root = Path(root)
    if not root.exists():
        raise EvalError(f"{root} does not exist; pass a sequence folder or a folder of sequences from synth.render")
    if (root / "meta.json").is_file():
        return [root]
    seqs = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".") and (p / "meta.json").is_file())
    if not seqs:
        raise EvalError(f"no sequence folders (with meta.json) in {root}; generate some with "
                        "`python -m synth.render --scene boxing --cams 4`")
    return seqs


def dataset_info(root: Path) -> dict | None:
    """name/status/size of a dataset root written by ``synth.dataset`` (None otherwise);
    warns when the dataset is not complete (an interrupted or failed generation)."""
    f = Path(root) / "dataset.json"
    if not f.is_file():
        return None
    try:
        ds = json.loads(f.read_text())
    except ValueError as e:
        raise EvalError(f"{f} is not valid JSON ({e}); regenerate it with python -m synth.dataset") from None
    info = {"name": ds.get("name"), "status": ds.get("status"), "n_sequences": ds.get("n_sequences"),
            "command": ds.get("command")}
    if info["status"] != "complete":
        print(f"warning: dataset {root} has status {info['status']!r} (generation interrupted or failed); "
              "evaluating the sequences that are complete. Rerun its synth.dataset command to finish it.", file=sys.stderr)
    return info


def main(argv=None) -> int:
    p = _Parser(prog="python -m eval.run", description=__doc__.split("\n")[0])
    p.add_argument("root", help="a sequence folder or a folder of sequences")
    p.add_argument("--out", default="eval_out", help="report folder (default eval_out/)")
    p.add_argument("--detector", default="sim",
                   help=f"2D source: {', '.join(DETECTORS)}, or a comma list to compare them, e.g. sim,gt,mediapipe (default sim)")
    p.add_argument("--boxes", default="tracks",
                   help="mediapipe person boxes: tracks (previous frame's detections) or oracle (the renderer's masks) (default tracks)")
    p.add_argument("--association", default="flex", help=f"cross-view identity association of the camera-free methods: {', '.join(ASSOCIATIONS)} "
                        "(flex: FLEX consistency + self-calibrated epipolar, per frame; oracle: true identities) (default flex)")
    p.add_argument("--tracker", default="robust",
                   help=f"per-view tracker whose tracks are used: {', '.join(TRACKERS)} (the paper's nearest-pose rule); "
                        "both are scored in the identity table (default robust)")
    p.add_argument("--no-appearance", action="store_true",
                   help="ablation: ignore the detector's appearance descriptors (clothing colours) in tracking and association")
    p.add_argument("--sim-profile", default="calibrated",
                   help=f"--detector sim profile: {', '.join(PROFILE_NAMES)} (calibrated: fitted to BlazePose by "
                        "benchmarks/calibrate_detector.py; ideal: the kinder hand-set one FLEX trained with) (default calibrated)")
    p.add_argument("--no-keypoint-offsets", action="store_true",
                   help="ablation: the fit takes the detector's keypoints for the rig's joints (default: mediapipe and the "
                        "calibrated sim are fitted with BlazePose's measured keypoint offsets, geometry.keypoints)")
    p.add_argument("--weights", default=None, help="FLEX weights (default: the bundled assets/flex_default.pt)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated detector and the perturbations")
    p.add_argument("--no-views-ablation", action="store_true", help="skip rerunning FLEX with 1..C views")
    p.add_argument("--no-true-identity", action="store_true",
                   help="skip rerunning every method with the true identities (faster; the report then has no "
                        "true-identity and identity-cost columns)")
    p.add_argument("--predictions", action="append", default=[], metavar="DIR",
                   help="score your own method from DIR/<sequence>.npz (joints3d_world (S, T, 17, 3) m, or joints3d_cam; "
                        "docs/format.md); repeat to compare several, each reported as pred:<name>")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="sequences scored in parallel, one process each (with --dask local: workers of the local "
                        "cluster); default: CPU count")
    p.add_argument("--dask", default=None, metavar="local|tcp://HOST:PORT",
                   help="score on Dask: a LocalCluster here, or the scheduler at that address (its workers need this "
                        "project and the dataset at the same path, and write to --out)")
    p.add_argument("--fresh", action="store_true",
                   help="score every sequence again (default: reuse OUT/sequences/<name>.pkl where the sequence, the "
                        "settings and the weights are unchanged)")
    try:
        a = p.parse_args(argv)
        if a.workers < 1:
            raise EvalError(f"--workers must be >= 1, got {a.workers}")
        if PAR.check_dask_address(a.dask):
            raise EvalError(PAR.check_dask_address(a.dask))
        a.detectors = [x.strip() for x in a.detector.split(",") if x.strip()]
        for det in a.detectors or [a.detector]:
            if det not in DETECTORS:
                raise EvalError(f"unknown --detector {det!r}; choose one of: {', '.join(DETECTORS)}")
        if len(set(a.detectors)) != len(a.detectors):
            raise EvalError(f"--detector lists a detector twice: {a.detector}")
        if a.boxes not in BOXES:
            raise EvalError(f"unknown --boxes {a.boxes!r}; choose one of: {', '.join(BOXES)}")
        if a.sim_profile not in PROFILE_NAMES:
            raise EvalError(f"unknown --sim-profile {a.sim_profile!r}; choose one of: {', '.join(PROFILE_NAMES)}")
        if a.tracker not in TRACKERS:
            raise EvalError(f"unknown --tracker {a.tracker!r}; choose one of: {', '.join(TRACKERS)}")
        if a.association not in ASSOCIATIONS:
            raise EvalError(f"unknown --association {a.association!r}; choose one of: {', '.join(ASSOCIATIONS)}")
        if "mediapipe" in a.detectors:
            try:
                PD.check_available()
            except PD.DetectorUnavailable as e:
                raise EvalError(str(e)) from None
        if not str(a.out).strip():
            raise EvalError("--out is empty; name the report folder, e.g. --out eval_out")
        seqs = find_sequences(Path(a.root))
        a.prediction_sets = _check_predictions(a, seqs)  # every file, before --out is created and any work
        try:  # before any work: a report that cannot be written is known now, not after an hour
            check_writable(Path(a.out))
        except OutputError as e:
            raise EvalError(str(e)) from None
        a.dataset = dataset_info(Path(a.root))
        try:
            model = flex.load(a.weights)
        except (FileNotFoundError, ValueError) as e:
            raise EvalError(str(e)) from None
        if len(a.detectors) == 1:
            return _run(a, seqs, model, a.detectors[0], Path(a.out))
        return _run_many(a, seqs, model)
    except EvalError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def _check_predictions(a, seqs) -> list:
    """Every --predictions folder read and checked against ROOT's sequences before any
    evaluation (a bad file is one line, exit 2); a folder covering only some sequences is a
    warning. The report is never written into a predictions folder."""
    out = Path(a.out).resolve()
    for folder in a.predictions:
        f = Path(folder).resolve()
        if out == f or f in out.parents:
            raise EvalError(f"--out {a.out} is inside --predictions {folder}; predictions folders are only read, "
                            "pass another --out")
    try:
        sets = PR.read_predictions(a.predictions, seqs)
    except PR.PredictionError as e:
        raise EvalError(str(e)) from None
    for ps in sets:
        w = PR.missing_warning(ps, len(seqs))
        if w:
            print(w, file=sys.stderr)
    return sets


def _run_many(a, seqs, model) -> int:
    """One full evaluation per detector (OUT/<detector>/), then the comparison report."""
    pre_skipped = []
    if "mediapipe" in a.detectors:  # the same sequences for every detector: those mediapipe can score
        pre_skipped = [(s, batch.NO_VIEWS) for s in seqs if not _has_views(s)]
        for s, why in pre_skipped:
            tqdm.write(f"skipped {s}: {why}")
        seqs = [s for s in seqs if _has_views(s)]
    reps = {}
    for det in a.detectors:
        print(f"== detector {det}")
        reps[det] = _run(a, seqs, model, det, Path(a.out) / det, many=True, pre_skipped=pre_skipped)
    files = write_combined_report(reps, Path(a.out))
    print(f"wrote {files[1]} (one Table-1 block per detector and the 2D error table) in {Path(a.out)}/")
    n_skipped = max(len(r["config"]["skipped"]) for r in reps.values())
    if n_skipped:
        print(f"up to {n_skipped} sequence(s) skipped per detector, reasons in each OUT/<detector>/report.json "
              "(config.skipped); exit code 1", file=sys.stderr)
    return 1 if n_skipped else 0


def _has_views(path: Path) -> bool:
    try:
        n_cams = len(json.loads((path / "meta.json").read_text())["cameras"])
    except (OSError, ValueError, KeyError, TypeError):
        return True  # unreadable: eval.batch says why when it scores it
    return MD.has_views(path, n_cams)


def _run(a, seqs, model, detector: str, out: Path, many: bool = False, pre_skipped=()):
    """Evaluate ``seqs`` with one detector and write its report to ``out``. Returns 0 or 1
    (sequences skipped), or the report dict when called by _run_many (``many``);
    ``pre_skipped``: [(path, why)] left out before (listed with the skipped ones)."""
    cfg = EvalConfig(detector=detector, association=a.association, seed=a.seed, views_ablation=not a.no_views_ablation,
                     boxes=a.boxes, cache_dir=str(Path(a.out)), tracker=a.tracker,
                     sim_profile=a.sim_profile, appearance=not a.no_appearance,
                     keypoint_offsets=not a.no_keypoint_offsets, true_identity=not a.no_true_identity)
    t0 = time.perf_counter()

    def said(r):
        info = r.get("detector_info") or {}
        if r["ok"] and detector == "mediapipe" and info:
            tqdm.write(f"{r['name']}: mediapipe ({a.boxes} boxes) "
                       + (f"detections read from {info['cache']}" if info.get("cached") else
                          f"ran on {info['n_view_frames']} view-frames, {info['ms_per_view_frame']:.0f} ms each, "
                          f"{info['ms_per_crop']:.1f} ms per crop; cached in {info['cache']}"))

    try:
        with batch.ReportLock(out):
            return _score_and_report(a, seqs, model, detector, out, many, pre_skipped, cfg, said, t0)
    except (PAR.DaskMissing, PAR.SchedulerUnreachable, batch.Busy) as e:
        raise EvalError(str(e)) from None


def _score_and_report(a, seqs, model, detector, out, many, pre_skipped, cfg, said, t0):
    """_run's work under the report folder's lock."""
    pred_sets = getattr(a, "prediction_sets", [])
    results, skipped, facts = batch.score_all(seqs, cfg, weights=a.weights, out=out, model=model, workers=a.workers,
                                              dask=a.dask, fresh=a.fresh, prediction_sets=pred_sets,
                                              desc=f"evaluating ({detector})", on_result=said)
    skipped = list(pre_skipped) + skipped
    pred_info = {r.name: r.predictions for r in results}
    if not results:
        raise EvalError(f"no sequence could be scored ({len(skipped)} skipped; first: {skipped[0][1]})")
    cfg_dict = asdict(cfg) | {"root": str(a.root), "dataset": getattr(a, "dataset", None), "weights": a.weights or "bundled", "sequences": [r.name for r in results],
                              "skipped": {str(p): why for p, why in skipped},
                              "command": "python -m eval.run " + " ".join(sys.argv[1:]), "run": facts}
    if detector != "mediapipe":
        cfg_dict.pop("boxes")
    if detector != "sim":
        cfg_dict.pop("sim_profile")
    if pred_sets:
        cfg_dict["predictions"] = [str(ps.folder) for ps in pred_sets]
    rep = aggregate(results, cfg_dict)
    if pred_sets:
        PR.add_to_report(rep, pred_sets, pred_info)
    files = write_report(rep, out, results)
    t1 = rep["table1_mpjpe_mm"]
    print(f"evaluated {len(results)} sequence(s) in {time.perf_counter() - t0:.1f} s "
          f"({facts['scored']} scored, {facts['reused']} reused from {out / batch.SCORES_DIR}/)"
          + (f" ({len(skipped)} skipped)" if skipped else "") + f"; detector {rep['detector']['label']}; MPJPE (mm), mean over scenes:")
    labels = rep["summary"]["method_labels"]
    width = max(len(labels[m]) for m in t1) if t1 else 0
    for m in t1:
        print(f"  {labels[m]:{width}s} {t1[m]['mean']:7.1f}")
    low = rep["summary"]["identity"].get("low_confidence_sequences") or []
    if low:  # a warning only: the exit code stays what the skipped sequences make it
        print(f"warning: camera-free association has low confidence on {len(low)} sequence(s): {', '.join(low)} "
              "(identities may be wrong there; see report.md)", file=sys.stderr)
    print(f"wrote {files[1]} and {len(files) - 1} more files in {out}/")
    if skipped and not many:
        print(f"{len(skipped)} sequence(s) skipped, their reasons are in report.json (config.skipped) and above; "
              "exit code 1", file=sys.stderr)
    return rep if many else (1 if skipped else 0)


if __name__ == "__main__":
    sys.exit(main())
