"""Write the evaluation report: report.json (eval.aggregate's numbers), report.md
(eval.markdown), the figures (eval.plots) and the per-sequence files (eval.export).

The pieces live in their own modules; ``aggregate`` and ``strict_json`` are re-exported
here for callers that import them from ``eval.report``.
"""
from __future__ import annotations

import json
from pathlib import Path

from .aggregate import SequenceScore, aggregate, combine, strict_json  # noqa: F401 (aggregate re-exported)
from .export import write_arrays
from .markdown import combined_md, report_md
from .plots import write_plots, write_sequence_plots


def _write_json(obj: dict, path: Path) -> None:
    with open(path, "w") as f:
        json.dump(strict_json(obj), f, indent=1, allow_nan=False)


def write_sequence_files(r, out_dir: Path) -> list[Path]:
    """One sequence's own files (a SequenceResult ``r``) into ``out_dir``: its figures and
    its npz / BVH / overlay files (eval.export); returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return write_sequence_plots(r, out_dir) + write_arrays([r], out_dir)


def write_report(rep: dict, out_dir: Path, results) -> list[Path]:
    """One detector's report (``rep`` from :func:`eval.aggregate.aggregate`) into ``out_dir``:
    report.json, report.md, the plots over all sequences, and each sequence's own files:
    written now for a SequenceResult, listed for a SequenceScore (eval.batch wrote them,
    relative to ``out_dir``, when the sequence was scored)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_json(rep, out_dir / "report.json")
    (out_dir / "report.md").write_text(report_md(rep, results))
    files = [out_dir / "report.json", out_dir / "report.md"] + write_plots(rep, out_dir)
    for r in results:
        files += [out_dir / f for f in r.files] if isinstance(r, SequenceScore) else write_sequence_files(r, out_dir)
    return files


def write_combined_report(reps: dict, out_dir: Path) -> list[Path]:
    """Several detectors (``--detector sim,gt,mediapipe``): OUT/report.json and OUT/report.md
    with one Table-1 block per detector, FLEX and the baselines side by side, and the 2D
    error table of all of them. Each detector's full report is in OUT/<detector>/."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_json(combine(reps), out_dir / "report.json")
    (out_dir / "report.md").write_text(combined_md(reps))
    return [out_dir / "report.json", out_dir / "report.md"]
