"""FLEX training-step throughput on this CPU (windows per second per thread): fp32 against
bf16 autocast, for the shipped network and the early-fusion / long-context one.

    python benchmarks/train_step_speed.py [--threads 1] [--steps 24] [--json out.json]

One batch per number of views 1..6 (batch 16, 48 frames: flex.train's defaults) is drawn once
from a small pool (4 sequences, one thread; the data cost is not part of the figure: see
docs/flex.md for the pool's share), then ``flex.step.train_step`` runs ``--steps`` times
cycling over them after 3 warm-up steps. bf16 runs the generator's layers under
``torch.autocast("cpu", dtype=torch.bfloat16)`` (its rotations and FK, the discriminators,
the losses, weights and optimiser stay fp32: ``flex.train --bf16``). The table also gives
how far bf16 moves the network's 3D joints from fp32 on the same weights and batches (mean
per joint over the detected view-frames, mm; the shipped weights for the shipped network,
untrained weights for the other), so a speed-up that changes what the network computes shows.
"""
from __future__ import annotations

import argparse
import json
import time

import torch
from tqdm import tqdm

import flex
from flex.data import Pool
from flex.losses import LossWeights
from flex.model import Flex, FlexConfig, JointDiscriminators
from flex.step import forward_batch, to_torch, train_step

#: name -> (network, whether the shipped weights fit it: the bf16 gap is measured on them)
CONFIGS = {
    "shipped (late fusion, 1 block)": (FlexConfig(dropout=0.1), True),
    "early fusion, 4 blocks": (FlexConfig(dropout=0.1, view_mixing=True, fusion_blocks=4), False),
}


def _batches(batch: int, window: int, seed: int = 0) -> list[dict]:
    pool = Pool(4, n_frames=150, seed=seed, min_frames=window + 8, progress=False)
    return [to_torch(pool.batch(batch, window, nv)) for nv in range(1, 7)]


def _time(cfg: FlexConfig, batches, steps: int, bf16: bool) -> float:
    torch.manual_seed(0)
    model, disc = Flex(cfg), JointDiscriminators(cfg)
    opt_g = torch.optim.Adam(model.parameters(), lr=1e-4)
    opt_d = torch.optim.Adam(disc.parameters(), lr=1e-4)
    w = LossWeights()
    for i in range(3):
        train_step(model, disc, opt_g, opt_d, batches[i % len(batches)], w, bf16)
    t0 = time.perf_counter()
    for i in tqdm(range(steps), desc=f"{'bf16' if bf16 else 'fp32'}", leave=False):
        train_step(model, disc, opt_g, opt_d, batches[i % len(batches)], w, bf16)
    return (time.perf_counter() - t0) / steps


def _forward_gap_mm(cfg: FlexConfig, b: dict, weights=None) -> tuple[float, float]:
    """How far bf16 moves the 3D joints from fp32 on one batch (eval mode, the view-frames
    with a detection): mean and 99th percentile of the per-joint distance, mm."""
    torch.manual_seed(0)
    model = Flex(cfg).eval()
    if weights is not None:
        model.load_state_dict(weights)
    with torch.no_grad():
        ref, nv = forward_batch(model, b)
        low, _ = forward_batch(model, b, bf16=True)
    d = (ref.joints3d - low.joints3d).norm(dim=-1)[nv["view_mask"]] * 1000  # (N, 17)
    return float(d.mean()), float(d.flatten().quantile(0.99))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--steps", type=int, default=24)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--window", type=int, default=48)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    batches = _batches(a.batch, a.window)
    rows = []
    print(f"{'network':32s} {'params':>8s} {'fp32 s/step':>11s} {'bf16 s/step':>11s} {'fp32 win/s':>10s} "
          f"{'bf16 win/s':>10s} {'speed-up':>8s} {'bf16 gap mm':>11s}")
    for name, (cfg, shipped) in CONFIGS.items():
        n = sum(p.numel() for p in Flex(cfg).parameters())
        t32 = _time(cfg, batches, a.steps, False)
        t16 = _time(cfg, batches, a.steps, True)
        trained = flex.load().model.state_dict() if shipped else None
        gaps = [_forward_gap_mm(cfg, b, trained) for b in batches]
        gap = max(g[0] for g in gaps)
        r = dict(network=name, config=cfg.to_dict(), params=n, fp32_s_per_step=t32, bf16_s_per_step=t16,
                 fp32_windows_per_s=a.batch / t32, bf16_windows_per_s=a.batch / t16, speedup=t32 / t16,
                 bf16_forward_gap_mm={"mean": gap, "p99": max(g[1] for g in gaps)}, trained_weights=trained is not None)
        rows.append(r)
        print(f"{name:32s} {n:8d} {t32:11.3f} {t16:11.3f} {a.batch / t32:10.1f} {a.batch / t16:10.1f} "
              f"{t32 / t16:8.2f} {gap:11.2f}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dict(threads=a.threads, batch=a.batch, window=a.window, steps=a.steps, torch=torch.__version__,
                           rows=rows), f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
