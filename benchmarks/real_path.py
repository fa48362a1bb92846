"""Headline numbers on the real-detector path, next to the simulated detector and exact 2D.

    python benchmarks/real_path.py ROOT [ROOT ...] [--out eval_out/real_path] [--json FILE]

Each ROOT is a rendered sequence or a folder of them (test seeds: synth.seeds.TEST, e.g.
``python -m synth.dataset specs/real_path_test.yaml``). Runs ``python -m eval.run ROOT
--detector mediapipe,sim,gt`` (mediapipe with tracked boxes: the real path; sim with the
calibrated profile; detections are cached, a second run only rescores) and prints, per
sequence and 2D source: MPJPE (bone-rescaled, the paper's protocol, and metric) of FLEX,
FLEX + fit and exact-camera triangulation (the paper's DLT, and the outlier-robust
RANSAC one with exact and 3%-perturbed cameras), the ID switches of the naive and the robust
tracker (worst view) and the cross-view association accuracy, then checks the issue's
goals: on mediapipe association 1.0, ID switches <= 4 in every view, FLEX + fit <= 60 mm,
FLEX <= 80 mm, triangulation (the paper's DLT) <= 80 mm; calibrated sim FLEX and FLEX + fit within 15% of
mediapipe's.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DETECTORS = ("mediapipe", "sim", "gt")
METHODS = {"flex": "FLEX", "flex_fit": "FLEX + fit", "triangulation_exact": "tri exact",
           "triangulation_exact_ransac": "tri exact RANSAC", "triangulation_perturbed_3pct_ransac": "tri 3% RANSAC"}


def run_eval(root: Path, out: Path, extra) -> dict:
    cmd = [sys.executable, "-m", "eval.run", str(root), "--detector", ",".join(DETECTORS), "--out", str(out),
           "--no-views-ablation"] + list(extra)
    print("$", " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT)
    print(f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return {d: json.loads((out / d / "report.json").read_text()) for d in DETECTORS}


def rows_of(reps: dict) -> list[dict]:
    rows = []
    for name in reps["mediapipe"]["sequences"]:
        for det in DETECTORS:
            e = reps[det]["sequences"][name]
            ident = e["identity"]
            tr = ident.get("trackers", {})
            row = {"sequence": name, "scene": e["scene"], "detector": det,
                   "association": ident["cross_view_accuracy"],
                   "idsw_naive_max_view": tr.get("naive", {}).get("idsw_max_view"),
                   "idsw_robust_max_view": tr.get("robust", {}).get("idsw_max_view")}
            for m in METHODS:
                row[m] = e["methods"][m].get("mpjpe_mm")
                row[m + "_metric"] = e["methods"][m].get("mpjpe_metric_mm")
            rows.append(row)
    return rows


def markdown(rows) -> str:
    head = ["sequence", "2D", "FLEX", "FLEX + fit", "tri exact", "tri exact RANSAC", "tri 3% RANSAC", "FLEX metric", "FLEX + fit metric",
            "ID sw. naive / robust (worst view)", "association"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        out.append(f"| {r['sequence']} | {r['detector']} | {r['flex']:.1f} | {r['flex_fit']:.1f} | {r['triangulation_exact']:.1f} | "
                   f"{r['triangulation_exact_ransac']:.1f} | {r['triangulation_perturbed_3pct_ransac']:.1f} | "
                   f"{r['flex_metric']:.1f} | {r['flex_fit_metric']:.1f} | "
                   f"{r['idsw_naive_max_view']} / {r['idsw_robust_max_view']} | {r['association']:.2f} |")
    return "\n".join(out)


def goals(rows) -> list[str]:
    lines = []
    by = {(r["sequence"], r["detector"]): r for r in rows}
    for name in sorted({r["sequence"] for r in rows}):
        mp, sim = by[(name, "mediapipe")], by[(name, "sim")]
        checks = [("association 1.0", mp["association"] >= 1.0), ("ID switches <= 4 per view", (mp["idsw_robust_max_view"] or 0) <= 4),
                  ("FLEX + fit <= 60", mp["flex_fit"] <= 60), ("FLEX <= 80", mp["flex"] <= 80),
                  ("triangulation <= 80", mp["triangulation_exact"] <= 80)]
        for m in ("flex", "flex_fit"):
            rel = abs(sim[m] - mp[m]) / mp[m]
            checks.append((f"sim {METHODS[m]} within 15% ({100 * rel:.0f}%)", rel <= 0.15))
        lines.append(f"{name}: " + ", ".join(f"{what} {'MET' if ok else 'missed'}" for what, ok in checks))
    return lines


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("roots", nargs="+", help="rendered sequence folders or folders of them")
    p.add_argument("--out", default=str(ROOT / "eval_out" / "real_path"))
    p.add_argument("--json", default=None, help="write the rows here")
    a, extra = p.parse_known_args()
    rows = []
    for i, r in enumerate(a.roots):
        rows += rows_of(run_eval(Path(r).resolve(), Path(a.out) / f"root{i}", extra))
    print()
    print(markdown(rows))
    print()
    print("\n".join(goals(rows)))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
