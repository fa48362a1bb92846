"""Scoring at dataset scale: `eval.run --workers/--dask` against the serial run, a killed run
resumed, and the cost of 1,000 sequences extrapolated from a measured run.

    python benchmarks/eval_scale.py parity ROOT [--workers 2]        # e.g. datasets/occlusion_stress
    python benchmarks/eval_scale.py extrapolate ROOT [--workers 2]   # e.g. datasets/eval_scale (51 sequences)

``parity`` runs ``python -m eval.run ROOT`` (default settings, the simulated detector) four
times, each into a fresh report folder: serial (``--workers 1``), ``--workers N``,
``--dask local --workers N``, and ``--workers N`` killed (SIGKILL of the main process) once
half of the sequences have their score file, then rerun. It prints each run's wall time,
the parallel runs' share of the serial wall time (goal <= 60% for N = 2 on 2 cores), whether
every number of report.json (everything but ``config``) is identical to the serial run's,
and the resumed run's scored / reused counts.

``extrapolate`` scores ROOT once with ``--workers N`` and fits the back-of-the-envelope
``wall(M) = start + M x cost / N`` to it: ``cost`` the mean per-sequence task time measured
in that run (``config.run.task_s``), ``start`` the rest of the wall time. It checks that
model against a second measurement (the first half of ROOT scored on its own: the predicted
and measured wall times), then predicts 1,000 sequences. The aggregation of 1,000 scores
(report.json, report.md and the plots; the per-sequence files are written by the tasks) is
measured, not extrapolated: ROOT's scores replicated to 1,000, with the peak memory.

Writes the figures as JSON to ``--json`` (default: print only).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def eval_run(root: Path, out: Path, *extra: str, kill_after: int | None = None) -> dict:
    """``python -m eval.run root --out out *extra``; its wall time, exit code and report.
    ``kill_after``: SIGKILL the main process once that many score files exist."""
    cmd = [sys.executable, "-m", "eval.run", str(root), "--out", str(out), *extra]
    t0 = time.perf_counter()
    log = open(out.parent / f"{out.name}.log", "w")
    p = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    killed = False
    if kill_after is not None:
        scores = out / "sequences"
        while p.poll() is None:
            if scores.is_dir() and len(list(scores.glob("*.pkl"))) >= kill_after:
                p.send_signal(signal.SIGKILL)
                killed = True
                break
            time.sleep(0.5)
    rc = p.wait()
    wall = time.perf_counter() - t0
    log.close()
    rep = json.loads((out / "report.json").read_text()) if (out / "report.json").is_file() and not killed else None
    n_scores = len(list((out / "sequences").glob("*.pkl"))) if (out / "sequences").is_dir() else 0
    return {"cmd": " ".join(cmd[1:]), "rc": rc, "wall_s": round(wall, 1), "killed": killed, "report": rep,
            "n_score_files": n_scores}


def numbers(rep: dict) -> dict:
    """Every number of a report: all of it but the run's configuration."""
    return {k: v for k, v in rep.items() if k != "config"}


def first_difference(a, b, path="") -> str | None:
    if type(a) is not type(b):
        return f"{path}: {a!r} vs {b!r}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                return f"{path}.{k}: only in one"
            d = first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: lengths {len(a)} vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r} vs {b!r}"


def parity(root: Path, workers: int, tmp: Path) -> dict:
    from eval.run import find_sequences
    n = len(find_sequences(root))
    runs = {"serial": eval_run(root, tmp / "serial", "--workers", "1")}
    runs[f"workers_{workers}"] = eval_run(root, tmp / "workers", "--workers", str(workers))
    runs[f"dask_local_{workers}"] = eval_run(root, tmp / "dask", "--dask", "local", "--workers", str(workers))
    killed = eval_run(root, tmp / "resumed", "--workers", str(workers), kill_after=n // 2)
    runs["resumed"] = eval_run(root, tmp / "resumed", "--workers", str(workers))
    runs["resumed"]["killed_run"] = {k: killed[k] for k in ("wall_s", "killed", "n_score_files")}
    base = numbers(runs["serial"]["report"])
    out = {"sequences": n, "workers": workers, "runs": {}}
    for name, r in runs.items():
        rep = r.pop("report")
        row = {**r, "identical_to_serial": rep is not None and numbers(rep) == base,
               "first_difference": None if rep is None else first_difference(numbers(rep), base),
               "share_of_serial_wall": round(r["wall_s"] / runs["serial"]["wall_s"], 3)}
        if rep is not None:
            run = rep["config"].get("run", {})
            row |= {"scored": run.get("scored"), "reused": run.get("reused"),
                    "mean_task_s": round(sum(run.get("task_s", {}).values()) / max(len(run.get("task_s", {})), 1), 2)}
        out["runs"][name] = row
    return out


def replicated_aggregation(out_dir: Path, n_target: int, tmp: Path) -> dict:
    """Aggregate and write the report of ``n_target`` scores made by replicating the scores
    in ``out_dir``/sequences (renamed copies): seconds and peak memory (MB)."""
    from dataclasses import replace

    from eval import batch
    from eval.aggregate import aggregate
    from eval.report import write_report
    scores = [batch.read_score(out_dir, f.stem) for f in sorted((out_dir / "sequences").glob("*.pkl"))]
    scores = [s for s in scores if s is not None]
    size = sum(f.stat().st_size for f in (out_dir / "sequences").glob("*.pkl"))
    many = [replace(s, name=f"{s.name}_r{i // len(scores)}", files=[]) for i, s in
            zip(range(n_target), (scores * (n_target // len(scores) + 1)))]
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    rep = aggregate(many, {"detector": "sim", "association": "flex", "sequences": [s.name for s in many]})
    t1 = time.perf_counter()
    write_report(rep, tmp / "agg1000", many)
    t2 = time.perf_counter()
    return {"scores": len(many), "aggregate_s": round(t1 - t0, 2), "write_report_s": round(t2 - t1, 2),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "rss_before_mb": round(rss0, 1), "score_file_kb_mean": round(size / max(len(scores), 1) / 1024, 1)}


def extrapolate(root: Path, workers: int, tmp: Path, target: int = 1000) -> dict:
    from eval.run import find_sequences
    seqs = find_sequences(root)
    n = len(seqs)
    full = eval_run(root, tmp / "full", "--workers", str(workers))
    task_s = full["report"]["config"]["run"]["task_s"]
    cost = sum(task_s.values()) / len(task_s)
    start = full["wall_s"] - n * cost / workers

    def predict(m):
        return start + m * cost / workers

    half = tmp / "half_root"
    half.mkdir()
    for p in seqs[: n // 2]:
        (half / p.name).symlink_to(p.resolve())
    half_run = eval_run(half, tmp / "half", "--workers", str(workers))
    agg = replicated_aggregation(tmp / "full", target, tmp)
    return {"sequences": n, "workers": workers, "wall_s": full["wall_s"], "mean_task_s": round(cost, 2),
            "start_s": round(start, 1),
            "check_half": {"sequences": n // 2, "predicted_wall_s": round(predict(n // 2), 1),
                           "measured_wall_s": half_run["wall_s"],
                           "error_share": round(half_run["wall_s"] / predict(n // 2) - 1, 3)},
            f"predicted_{target}_wall_s": round(predict(target) + agg["aggregate_s"] + agg["write_report_s"], 1),
            f"predicted_{target}_wall_h": round((predict(target) + agg["aggregate_s"] + agg["write_report_s"]) / 3600, 2),
            f"aggregation_of_{target}": agg}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("part", choices=("parity", "extrapolate"))
    p.add_argument("root", type=Path)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--keep", type=Path, default=None, help="keep the report folders here (default: a temporary folder)")
    a = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="eval_scale_")) if a.keep is None else a.keep
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        res = parity(a.root, a.workers, tmp) if a.part == "parity" else extrapolate(a.root, a.workers, tmp)
    finally:
        if a.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    res = {"part": a.part, "root": str(a.root), "cpus": os.cpu_count(), **res}
    print(json.dumps(res, indent=1))
    if a.part == "parity":
        w = res["runs"][f"workers_{a.workers}"]
        print(f"--workers {a.workers}: {w['share_of_serial_wall']:.0%} of the serial wall time (goal <= 60%); "
              f"identical numbers: " + ", ".join(f"{k} {v['identical_to_serial']}" for k, v in res["runs"].items()))
        r = res["runs"]["resumed"]
        print(f"killed after {r['killed_run']['n_score_files']} score files; the rerun scored {r['scored']} and reused {r['reused']}")
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
