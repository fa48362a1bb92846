"""Write the evaluation report: report.json (eval.aggregate's numbers), report.md
(eval.markdown), the figures (eval.plots) and the per-sequence files (eval.export).

The pieces live in their own modules; ``aggregate`` and ``strict_json`` are re-exported
here for callers that import them from ``eval.report``.
"""
from __future__ import annotations

import json
from pathlib import Path

from .aggregate import aggregate, combine, strict_json  # noqa: F401 (aggregate re-exported)
from .export import write_arrays
from .markdown import combined_md, report_md
from .plots import write_plots


def _write_json(obj: dict, path: Path) -> None:
    with open(path, "w") as f:
        json.dump(strict_json(obj), f, indent=1, allow_nan=False)


def write_report(rep: dict, out_dir: Path, results) -> list[Path]:
    """One detector's report (``rep`` from :func:`eval.aggregate.aggregate`) into ``out_dir``:
    report.json, report.md, the plots and the per-sequence npz / BVH / overlay files."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_json(rep, out_dir / "report.json")
    (out_dir / "report.md").write_text(report_md(rep, results))
    return [out_dir / "report.json", out_dir / "report.md"] + write_plots(rep, out_dir, results) + write_arrays(results, out_dir)


def write_combined_report(reps: dict, out_dir: Path) -> list[Path]:
    """Several detectors (``--detector sim,gt,mediapipe``): OUT/report.json and OUT/report.md
    with one Table-1 block per detector, FLEX and the baselines side by side, and the 2D
    error table of all of them. Each detector's full report is in OUT/<detector>/."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_json(combine(reps), out_dir / "report.json")
    (out_dir / "report.md").write_text(combined_md(reps))
    return [out_dir / "report.json", out_dir / "report.md"]
