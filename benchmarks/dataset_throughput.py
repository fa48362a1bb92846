"""Dataset generation throughput (sequences per minute): serial, local workers, Dask.

    python benchmarks/dataset_throughput.py [--rendered] [--workers 2]

Labels only: the issue's spec (specs/occlusion_stress.yaml: 3 scenes x 3 occlusion bands x
2 seeds, 4 cameras, 150 frames, the band search included) generated serially, with
``--workers N`` local processes and on a Dask LocalCluster of N single-threaded workers.
With ``--rendered``: the same 3 scenes x 1 band (medium) x 1 seed rendered with Workbench
at 640x480, 4 cameras x 50 frames, serially and with N workers (each sequence in a fresh
process). Every run writes into a fresh temporary folder; the wall time includes process
and cluster start-up, which is what a user waits for. Also checks that the parallel runs
wrote the same gt.npz bytes as the serial one.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from synth.dataset import generate, load_spec, resolve_spec

REPO = Path(__file__).resolve().parents[1]


def _time(spec, out, **kw):
    t0 = time.perf_counter()
    ds = generate(spec, out, progress=False, **kw)
    dt = time.perf_counter() - t0
    assert ds["status"] == "complete", ds["this_run"]["failed"]
    return dt, ds["n_sequences"]


def _same(a: Path, b: Path) -> bool:
    return all((b / p.parent.name / p.name).read_bytes() == p.read_bytes() for p in a.glob("*/gt.npz"))


def bench(name, spec, modes):
    print(f"\n{name}")
    print(f"{'mode':28s} {'sequences':>9s} {'wall s':>8s} {'seq/min':>8s}  same bytes as serial")
    with tempfile.TemporaryDirectory() as tmp:
        ref = None
        for label, kw in modes:
            out = Path(tmp) / label.replace(" ", "_")
            dt, n = _time(spec, out, **kw)
            same = "-" if ref is None else ("yes" if _same(ref, out) else "NO")
            ref = ref or out
            print(f"{label:28s} {n:9d} {dt:8.1f} {60 * n / dt:8.1f}  {same}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--rendered", action="store_true", help="also time rendered (Workbench) sequences")
    a = p.parse_args()
    w = a.workers
    modes = [("serial", {"workers": 1}), (f"--workers {w}", {"workers": w}),
             (f"--dask local ({w} workers)", {"workers": w, "dask": "local"})]
    if a.rendered:  # first: bpy is imported into this process before Dask's cluster runs in it
        spec = resolve_spec({"name": "render-bench", "scenes": ["boxing", "dance", "crossing"], "seeds": [0], "cams": 4,
                             "occlusion": "medium", "engine": "workbench", "frames": 50})
        bench("rendered: 3 sequences, Workbench 640x480, 4 cameras x 50 frames", spec, modes[:2])
    bench("labels only: specs/occlusion_stress.yaml", load_spec(REPO / "specs" / "occlusion_stress.yaml"), modes)


if __name__ == "__main__":
    main()
