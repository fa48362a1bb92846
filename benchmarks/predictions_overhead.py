"""What `eval.run --predictions` costs on top of the built-in methods, on a real dataset.

    python benchmarks/predictions_overhead.py ROOT [--offset-mm 20]

Evaluates every sequence of ROOT once (the default simulated detector, no views ablation,
timed), writes two predictions folders into a temporary directory — the ground truth
exactly, and the ground truth with every non-root joint moved ``--offset-mm`` along world x
— and times the report without and with them (reading and checking the files, attaching
them to every subject, aggregating, writing report.md, report.json, plots and exports).
Prints the overhead as a share of the whole evaluation (goal: < 10% on the 18-sequence
occlusion stress set) and the two folders' scores: MPJPE 0 for the exact one, metric MPJPE
offset x 16/17 for the shifted one (the root does not move, so it carries no error).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def write_predictions(seqs, folder: Path, offset_m: float) -> None:
    """The ground truth (S, T, 17, 3) world metres as a predictions folder, non-root joints
    moved by ``offset_m`` along world x."""
    from synth.io import read_sequence
    folder.mkdir(parents=True)
    for path in seqs:
        X = read_sequence(path).gt["joints3d_world"].copy()
        X[:, :, 1:, 0] += offset_m
        np.savez(folder / f"{path.name}.npz", joints3d_world=X)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("root")
    p.add_argument("--offset-mm", type=float, default=20.0)
    a = p.parse_args(argv)
    import flex
    from eval import pipeline
    from eval import predictions as PR
    from eval.aggregate import aggregate
    from eval.report import write_report
    from eval.run import find_sequences
    from synth.io import read_sequence

    seqs = find_sequences(Path(a.root))
    model = flex.load()
    cfg = pipeline.EvalConfig(views_ablation=False)
    t0 = time.perf_counter()
    data = [read_sequence(s) for s in seqs]
    results = [pipeline.evaluate_sequence(d, model, cfg) for d in data]
    t_eval = time.perf_counter() - t0
    cfg_dict = asdict(cfg) | {"root": str(a.root), "dataset": None, "weights": "bundled", "skipped": {},
                              "sequences": [r.name for r in results], "command": "benchmarks/predictions_overhead.py"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        write_report(aggregate(results, cfg_dict), tmp / "plain", results)
        t_plain = time.perf_counter() - t0
        write_predictions(seqs, tmp / "exact", 0.0)
        write_predictions(seqs, tmp / "shifted", a.offset_mm / 1000)
        t0 = time.perf_counter()
        sets = PR.read_predictions([tmp / "exact", tmp / "shifted"], seqs)
        info = {r.name: PR.attach(r, d, sets) for r, d in zip(results, data)}
        rep = aggregate(results, cfg_dict)
        PR.add_to_report(rep, sets, info)
        write_report(rep, tmp / "with", results)
        t_with = time.perf_counter() - t0
    total_plain = t_eval + t_plain
    overhead = (t_with - t_plain) / total_plain
    print(f"{len(seqs)} sequences: evaluation {t_eval:.1f} s, report {t_plain:.1f} s; "
          f"with two predictions folders the report takes {t_with:.1f} s: +{100 * overhead:.2f}% of the whole (goal < 10%)")
    s = rep["summary"]["methods"]
    print(f"exact predictions: MPJPE {s['pred:exact']['mpjpe_mm']:.6f} mm (expected 0); shifted by {a.offset_mm:g} mm: "
          f"metric MPJPE {s['pred:shifted']['mpjpe_metric_mm']:.4f} mm (expected {a.offset_mm * 16 / 17:.4f})")
    return 0 if overhead < 0.10 else 1


if __name__ == "__main__":
    sys.exit(main())
