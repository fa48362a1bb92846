"""Identities on a stress-test dataset: is each method's association right, is the warning honest?

    python benchmarks/association.py ROOT [--out DIR] [--report DIR/report.json] [--json FILE]

Runs ``python -m eval.run ROOT --out DIR --no-views-ablation`` (labels-only sequences: no
appearance cue; the default simulated detector), or reads a report it wrote (``--report``),
and prints one row per sequence: the camera-free association (FLEX, FLEX + fit) — share of
person-view-frames given to the right person, views right (>= 95% of their frames), its
confidence and warning — the calibrated association of the exact-camera and 3%-perturbed
triangulations, and RANSAC triangulation with exact cameras on its own association beside
the same method with true identities. Then the goals of the identity issue:

* camera-free association right (every view >= 95% right) on all but one sequence in 30;
* never wrong without the low-confidence warning;
* exact-camera RANSAC triangulation with its own association within 10% of true identities
  (mean over the sequences);
* FLEX + fit's identity cost (pipeline minus true identities), for the record.

Settings are chosen on validation seeds (specs/association_validation.yaml,
specs/occlusion_stress_validation.yaml); report numbers from the test twins
(specs/association_test.yaml, specs/occlusion_stress.yaml).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rows_of(rep: dict) -> list[dict]:
    """One row per sequence from an eval.run report.json."""
    out = []
    for name, e in rep["sequences"].items():
        ident = e["identity"]
        free = ident.get("camera_free", {})
        cal = ident.get("calibrated", {})
        m, mt = e["methods"], e.get("methods_true_identity", {})
        out.append({
            "sequence": name, "scene": e["scene"], "band": (e.get("occlusion") or {}).get("band"),
            "free_frame_acc": free.get("frame_accuracy"), "free_views_right": free.get("cross_view_accuracy"),
            "free_confidence": free.get("confidence"), "free_low_confidence": bool(free.get("low_confidence")),
            "exact_frame_acc": cal.get("exact", {}).get("frame_accuracy"),
            "p3_frame_acc": cal.get("perturbed_3pct", {}).get("frame_accuracy"),
            "ransac_mm": m["triangulation_exact_ransac"].get("mpjpe_mm"),
            "ransac_true_mm": mt.get("triangulation_exact_ransac", {}).get("mpjpe_mm"),
            "fit_mm": m["flex_fit"].get("mpjpe_mm"), "fit_true_mm": mt.get("flex_fit", {}).get("mpjpe_mm"),
        })
    return out


def _f(v, fmt="{:.3f}"):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("root", nargs="?", help="dataset folder (labels only is enough)")
    p.add_argument("--out", default="eval_out/association_benchmark", help="eval.run's report folder")
    p.add_argument("--report", help="read this report.json instead of running eval.run")
    p.add_argument("--json", help="write the rows and the goal checks here")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    if a.report:
        rep_file = Path(a.report)
    else:
        if not a.root:
            p.error("give ROOT or --report")
        from eval.run import main as eval_main
        code = eval_main([a.root, "--out", a.out, "--no-views-ablation"])
        if code not in (0, 1):
            return code
        rep_file = Path(a.out) / "report.json"
    wall = time.perf_counter() - t0
    rows = rows_of(json.loads(rep_file.read_text()))
    print(f"{'sequence':28s} {'band':6s} | camera-free: frames views conf warn | calibrated frames: exact 3% |"
          " RANSAC exact mm: own / true ids | FLEX+fit mm: own / true ids")
    for r in rows:
        print(f"{r['sequence']:28s} {str(r['band'] or '-'):6s} | {_f(r['free_frame_acc'])} {_f(r['free_views_right'], '{:.2f}')} "
              f"{_f(r['free_confidence'], '{:6.0f}')} {'WARN' if r['free_low_confidence'] else '    '} | "
              f"{_f(r['exact_frame_acc'])} {_f(r['p3_frame_acc'])} | {_f(r['ransac_mm'], '{:6.1f}')} / {_f(r['ransac_true_mm'], '{:6.1f}')}"
              f" | {_f(r['fit_mm'], '{:6.1f}')} / {_f(r['fit_true_mm'], '{:6.1f}')}")
    n = len(rows)
    right = [r for r in rows if r["free_views_right"] == 1.0]
    silent_wrong = [r["sequence"] for r in rows if r["free_views_right"] != 1.0 and not r["free_low_confidence"]]
    warned = [r["sequence"] for r in rows if r["free_low_confidence"]]
    ransac = np.nanmean([r["ransac_mm"] for r in rows if r["ransac_mm"] is not None])
    ransac_true = np.nanmean([r["ransac_true_mm"] for r in rows if r["ransac_true_mm"] is not None])
    fit = np.nanmean([r["fit_mm"] for r in rows if r["fit_mm"] is not None])
    fit_true = np.nanmean([r["fit_true_mm"] for r in rows if r["fit_true_mm"] is not None])
    need = n - max(1, n // 30) if n >= 2 else n
    goals = {
        "camera_free_right": {"value": len(right), "of": n, "goal": f">= {need}", "met": len(right) >= need},
        "wrong_without_warning": {"value": silent_wrong, "goal": "none", "met": not silent_wrong},
        "ransac_exact_vs_true_identities": {"value": float(ransac / ransac_true - 1) if ransac_true else None,
                                             "own_mm": float(ransac), "true_mm": float(ransac_true), "goal": "<= 0.10",
                                             "met": bool(ransac_true and ransac / ransac_true - 1 <= 0.10)},
        "flex_fit_identity_cost_mm": {"value": float(fit - fit_true), "own_mm": float(fit), "true_mm": float(fit_true)},
    }
    print(f"\ncamera-free association right on {len(right)} of {n} (goal {goals['camera_free_right']['goal']}): "
          f"{'met' if goals['camera_free_right']['met'] else 'NOT met'}; low-confidence warning on {len(warned)}; "
          f"wrong without the warning: {len(silent_wrong)} {silent_wrong if silent_wrong else ''}")
    print(f"RANSAC triangulation, exact cameras: own association {ransac:.1f} mm vs true identities {ransac_true:.1f} mm "
          f"({100 * (ransac / ransac_true - 1):+.1f}%, goal <= +10%): {'met' if goals['ransac_exact_vs_true_identities']['met'] else 'NOT met'}")
    print(f"FLEX + fit: {fit:.1f} mm vs true identities {fit_true:.1f} mm (identity cost {fit - fit_true:+.1f} mm)")
    if not a.report:
        print(f"eval.run wall time {wall:.0f} s for {n} sequences")
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "goals": goals, "report": str(rep_file)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
