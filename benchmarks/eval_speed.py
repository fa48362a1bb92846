"""Speed of the evaluator on the issue's reference case.

    python benchmarks/eval_speed.py [--weights PATH]

A 250-frame, 4-camera boxing sequence (labels only), the simulated detector, tracking,
the per-frame associations (camera-free: FLEX consistency over 2^3 hypotheses and the
self-calibrated epipolar cue; calibrated: one per camera set), FLEX, FLEX + the multi-view
2D fit, the triangulation baselines, averaged monocular, the views ablation, every method
again with the true identities, and the report; then the same without the true-identity
reruns (``eval.run --no-true-identity``). Goal (issue 5): under 30 s on the 2-core machine.
Prints the wall time of each stage.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--weights", default=None)
    a = p.parse_args()
    import flex
    from eval.pipeline import EvalConfig, evaluate_sequence
    from eval.report import aggregate, write_report
    from synth.io import read_sequence
    from synth.generate import RenderConfig, generate
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = generate(RenderConfig(scene="boxing", cams=4, frames=250, out=tmp, labels_only=True))
        t1 = time.perf_counter()
        model = flex.load(a.weights)
        d = read_sequence(path)
        t2 = time.perf_counter()
        res = evaluate_sequence(d, model, EvalConfig())
        t3 = time.perf_counter()
        write_report(aggregate([res], {"detector": "sim", "association": "flex"}), Path(tmp) / "report", [res])
        t4 = time.perf_counter()
        evaluate_sequence(d, model, EvalConfig(true_identity=False))
        t5 = time.perf_counter()
    print(f"generate (labels only) {t1 - t0:5.1f} s")
    print(f"load model + sequence  {t2 - t1:5.1f} s")
    print(f"evaluate (all methods) {t3 - t2:5.1f} s")
    print(f"report + plots + files {t4 - t3:5.1f} s")
    print(f"scoring total          {t4 - t1:5.1f} s  (goal < 30 s)")
    print(f"evaluate without the true-identity reruns {t5 - t4:5.1f} s (scoring total {t5 - t4 + t4 - t3 + t2 - t1:5.1f} s)")


if __name__ == "__main__":
    main()
