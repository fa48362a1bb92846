"""``python -m eval.run ROOT``: run the paper's pipeline on synthetic sequences and score it.

ROOT is one sequence folder (written by ``synth.render``) or a folder holding many. For
each sequence: 2D detections (``--detector sim`` = the occlusion-aware simulated detector
FLEX trains with, ``gt`` = exact 2D), naive nearest-pose tracking per view, cross-view
association without cameras (``flex`` = keep the view-to-view assignment FLEX explains
best, ``oracle`` for ablation), FLEX reconstruction per subject, and the baselines on the
same detections (DLT triangulation with exact / 3% / 4% perturbed extrinsics, averaged
monocular FLEX). Writes OUT/report.json, OUT/report.md and plots.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict
from pathlib import Path

from .pipeline import EvalConfig

DETECTORS = ("sim", "gt", "mediapipe")
ASSOCIATIONS = ("flex", "oracle")


class EvalError(Exception):
    """Bad input; the message is the one line the user sees."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise EvalError(f"{message} (see --help)")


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


def main(argv=None) -> int:
    p = _Parser(prog="python -m eval.run", description=__doc__.split("\n")[0])
    p.add_argument("root", help="a sequence folder or a folder of sequences")
    p.add_argument("--out", default="eval_out", help="report folder (default eval_out/)")
    p.add_argument("--detector", default="sim", help=f"2D source: {', '.join(DETECTORS)} (default sim)")
    p.add_argument("--association", default="flex", help=f"cross-view identity association: {', '.join(ASSOCIATIONS)} (default flex)")
    p.add_argument("--weights", default=None, help="FLEX weights (default: the bundled assets/flex_default.pt)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated detector and the perturbations")
    p.add_argument("--no-views-ablation", action="store_true", help="skip rerunning FLEX with 1..C views")
    try:
        a = p.parse_args(argv)
        if a.detector not in DETECTORS:
            raise EvalError(f"unknown --detector {a.detector!r}; choose one of: {', '.join(DETECTORS)}")
        if a.detector == "mediapipe":
            raise EvalError("--detector mediapipe is not available yet; use sim or gt")
        if a.association not in ASSOCIATIONS:
            raise EvalError(f"unknown --association {a.association!r}; choose one of: {', '.join(ASSOCIATIONS)}")
        seqs = find_sequences(Path(a.root))
        import flex
        try:
            model = flex.load(a.weights)
        except (FileNotFoundError, ValueError) as e:
            raise EvalError(str(e)) from None
        return _run(a, seqs, model)
    except EvalError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def _run(a, seqs, model) -> int:
    from tqdm import tqdm

    from synth.io import read_sequence

    from .pipeline import evaluate_sequence
    from .report import aggregate, write_report
    cfg = EvalConfig(detector=a.detector, association=a.association, seed=a.seed, views_ablation=not a.no_views_ablation)
    t0 = time.perf_counter()
    results, skipped = [], []
    for path in tqdm(seqs, desc="evaluating", unit="sequence"):
        try:
            d = read_sequence(path)
        except (OSError, ValueError, KeyError) as e:  # a broken folder is reported and skipped
            skipped.append((path, str(e)))
            tqdm.write(f"skipped {path}: {e}")
            continue
        results.append(evaluate_sequence(d, model, cfg))
    if not results:
        raise EvalError(f"no sequence could be scored ({len(skipped)} skipped; first: {skipped[0][1]})")
    cfg_dict = asdict(cfg) | {"root": str(a.root), "weights": a.weights or "bundled", "sequences": [r.name for r in results],
                              "skipped": {str(p): why for p, why in skipped},
                              "command": "python -m eval.run " + " ".join(sys.argv[1:])}
    rep = aggregate(results, cfg_dict)
    files = write_report(rep, Path(a.out), results)
    t1 = rep["table1_mpjpe_mm"]
    from .pipeline import METHODS
    print(f"evaluated {len(results)} sequence(s) in {time.perf_counter() - t0:.1f} s"
          + (f" ({len(skipped)} skipped)" if skipped else "") + "; MPJPE (mm), mean over scenes:")
    for m in t1:
        print(f"  {METHODS[m]:32s} {t1[m]['mean']:7.1f}")
    print(f"wrote {files[1]} and {len(files) - 1} more files in {Path(a.out)}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
