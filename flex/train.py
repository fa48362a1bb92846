"""``python -m flex.train``: train FLEX on data drawn on the fly from our generator.

    python -m flex.train --steps 6000 --bvh-dir ../shared/mocap --out runs/flex --export assets/flex_default.pt

Data: a pool of labels-only sequences (every motion-library scene with fresh seeds, and
BVH clips from --bvh-dir retarget onto random bodies), refreshed as training goes; each
batch takes windows of one subject seen by a random subset of 1-6 moving cameras in random
order, with simulated-detector 2D (synth.detector_sim) or exact 2D. Validation: a fixed
held-out set (seeds >= 10,000, never used for training; held-out BVH files), MPJPE logged
at every checkpoint. Checkpoints are resumable (--resume). This entry point and
flex.prepare_gpu (the same data drawn ahead for flex.train_gpu) are the places in flex/ that
import synth/ (they need the generator); the model and flex.step's training step do not.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from geometry.progress import progress_bar
from synth.motion.library import SCENES

from .losses import LossWeights
from .model import Flex, FlexConfig, JointDiscriminators
from .data import Pool, generate, sample_window, split_real_clips
from .step import (check_device, export_weights, forward_batch, init_from, lr_factor,
                   mpjpe_scaled_mm, save_checkpoint, set_lr, to_torch, train_step)
from .weights import WeightsError, first_line, read

VAL_SEED0 = 10_000


def build_val_set(window: int, bvh_held=(), n_views=(1, 4)):
    """Fixed held-out windows: every scene x 2 seeds >= VAL_SEED0 (+ held-out BVH clips),
    4 cameras, first window, views fixed, for exact and simulated-detector 2D."""
    items = []
    seqs = [generate(s, VAL_SEED0 + k, window, 4) for s in sorted(SCENES) for k in range(2)]
    seqs += [generate("crossing", VAL_SEED0 + 7 + k, window, 4, bvh=f) for k, f in enumerate(bvh_held)]
    for i, ps in enumerate(seqs):
        for det in ("gt", "sim"):
            for nv in n_views:
                rng = np.random.default_rng(1000 + i)
                items.append((det, nv, sample_window(ps, rng, window, nv, detector=det, subject=0,
                                                     start=0, views=list(range(nv)))))
    return items


@torch.no_grad()
def validation_clips(files, n: int = 2) -> list:
    """The real clips the training validation set uses: the first CMU and the first other
    validation clip (e.g. salsa 60_07 and a Bandai-Namco take 005), else the first ``n``."""
    cmu = [f for f in files if "cmu" in Path(f).parts]
    rest = [f for f in files if "cmu" not in Path(f).parts]
    picked = cmu[:1] + rest[:1]
    return picked if len(picked) == n else list(files[:n])


@torch.no_grad()
def validate(model, val_items, device="cpu") -> dict:
    model.eval()
    res = {}
    for det, nv, item in val_items:
        b = to_torch({k: v[None] for k, v in item.items()}, device)
        out, n = forward_batch(model, b)
        s, r = mpjpe_scaled_mm(out.joints3d, b["joints_subj"], n["view_mask"])
        res.setdefault(f"{det}_{nv}v", []).append(s)
        res.setdefault(f"{det}_{nv}v_metric", []).append(r)
    model.train()
    return {k: float(np.mean(v)) for k, v in res.items()}


def add_data_args(p: argparse.ArgumentParser):
    """The flags that say what training data is drawn (shared with flex.prepare_gpu)."""
    p.add_argument("--batch", type=int, default=16, help="windows per batch (default 16)")
    p.add_argument("--window", type=int, default=48, help="frames per window (default 48)")
    p.add_argument("--pool", type=int, default=120, help="sequences in the data pool (default 120)")
    p.add_argument("--refresh-every", type=int, default=10, help="replace one pool sequence every N steps")
    p.add_argument("--bvh-dir", default=None,
                   help="folder of BVH files mixed into the data (e.g. ../shared/mocap); split into train / "
                        "validation / test clips by flex.data.split_real_clips")
    p.add_argument("--real-share", type=float, default=0.35,
                   help="share of pool sequences whose subject 0 performs a real clip (default 0.35)")
    p.add_argument("--second-clip", type=float, default=0.0,
                   help="of those, the share whose subject 1 performs another real clip too (captured pairs "
                        "always come as pairs; default 0)")
    p.add_argument("--rig-knobs", action="store_true",
                   help="half the pool sequences get random occlusion knobs of the camera rig (high/loose to "
                        "eye-level/tight framing, on or off the pair axis), as the occlusion bands use")
    p.add_argument("--studio-share", type=float, default=0.0,
                   help="share of the pool filmed by a lab's static rig (high cameras looking down, landscape or "
                        "portrait frames; synth.cameras.studio_rig), default 0")
    p.add_argument("--human-share", type=float, default=0.0,
                   help="share of pool sequences with realistic bodies (synth.human) instead of capsule mannequins (default 0)")
    p.add_argument("--noise-profile", default="ideal",
                   help="simulated detector profile of the training 2D: ideal (the shipped weights') or calibrated (fitted to BlazePose)")
    p.add_argument("--seed", type=int, default=0)


def check_data_args(args) -> str | None:
    """The first problem with the data flags (one line), or None."""
    for name in ("studio_share", "human_share", "real_share", "second_clip"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            return f"--{name.replace('_', '-')} must be in [0, 1], got {getattr(args, name)}"
    return None


def make_pool(args, bvh_files, step: int = 0, progress: bool = True, **kw) -> Pool:
    """The data pool of a run with these data flags, as it is at ``step`` (its seed)."""
    return Pool(args.pool, n_frames=max(150, args.window * 3), seed=args.seed + step, bvh_files=bvh_files,
                p_bvh=args.real_share, p_second=args.second_clip, min_frames=args.window + 8,
                rig_knobs=args.rig_knobs, human_share=args.human_share, noise_profile=args.noise_profile,
                studio_share=args.studio_share, progress=progress, **kw)


def draw_batch(pool: Pool, rng: np.random.Generator, batch: int, window: int) -> dict:
    """One training batch (numpy): ``batch`` windows seen by one random number of views, 1-6."""
    n_views = int(rng.integers(1, 7))
    return pool.batch(batch, window, n_views)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m flex.train", description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=6000, help="generator updates (default 6000)")
    add_data_args(p)
    p.add_argument("--width", type=int, default=FlexConfig.width, help="network width W (default 128)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3, cosine decay)")
    p.add_argument("--dropout", type=float, default=FlexConfig.dropout, help="dropout after temporal convolutions (default 0.25, the paper's)")
    p.add_argument("--view-mixing", action="store_true",
                   help="early fusion: F_Q / F_S convolutions also see the mean of all views (see flex.model.FlexConfig)")
    p.add_argument("--fusion-blocks", type=int, default=FlexConfig.fusion_blocks,
                   help="temporal blocks in F_Q / F_S before the attention over views (default 1)")
    p.add_argument("--init-from", default=None,
                   help="start from these weights (exported file or checkpoint; layers this network adds start as "
                        "the identity), with fresh optimisers and step 0")
    p.add_argument("--device", default="cpu", help="torch device: cpu (default) or cuda")
    p.add_argument("--val-every", type=int, default=500, help="validate + checkpoint every N steps")
    p.add_argument("--out", default="runs/flex", help="checkpoint folder (default runs/flex)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--restart-lr", action="store_true",
                   help="with --resume: run a fresh cosine schedule from the resumed step to --steps (fine-tuning)")
    p.add_argument("--export", default=None, help="write the final generator weights here (e.g. assets/flex_default.pt)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0 = default)")
    p.add_argument("--bf16", action="store_true",
                   help="the generator's layers under a bfloat16 autocast (rotations, FK, losses and weights stay "
                        "fp32): 1.3x faster for the early-fusion network on a CPU with AMX/AVX-512 BF16 "
                        "(benchmarks/train_step_speed.py); validation stays fp32")
    args = p.parse_args(argv)
    problem = check_data_args(args) or check_device(args.device)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.steps < 1 or args.batch < 1 or args.window < 16:
        print("error: --steps and --batch must be >= 1 and --window >= 16", file=sys.stderr)
        return 2
    if not 1 <= args.fusion_blocks <= 4:
        print(f"error: --fusion-blocks must be in 1..4, got {args.fusion_blocks}", file=sys.stderr)
        return 2
    if args.init_from and args.resume and (Path(args.out) / "last.pt").is_file():
        print("error: --init-from starts a new run but --resume found OUT/last.pt; pass one of them", file=sys.stderr)
        return 2

    torch.manual_seed(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)
    out_dir = Path(args.out)
    bvh_train, bvh_val, bvh_test = [], [], []
    if args.bvh_dir:
        try:
            split = split_real_clips(args.bvh_dir)
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        bvh_train, bvh_val, bvh_test = split.train, split.validation, split.test
    dev = torch.device(args.device)
    cfg = FlexConfig(width=args.width, dropout=args.dropout, view_mixing=args.view_mixing,
                     fusion_blocks=args.fusion_blocks)
    weights = LossWeights()
    model, disc = Flex(cfg).to(dev), JointDiscriminators(cfg).to(dev)
    if args.init_from:
        try:
            init_from(model, disc, args.init_from)
        except WeightsError as e:
            print(f"error: --init-from: {e}", file=sys.stderr)
            return 2
        print(f"started from the weights in {args.init_from}")
    opt_g = torch.optim.Adam(model.parameters(), lr=args.lr)
    opt_d = torch.optim.Adam(disc.parameters(), lr=args.lr)
    step, history, sched_start = 0, [], 0
    ckpt = out_dir / "last.pt"
    if args.resume and ckpt.is_file():
        try:
            st = read(ckpt, "checkpoint")
        except WeightsError as e:
            print(f"error: cannot resume: {e}", file=sys.stderr)
            return 2
        try:
            model.load_state_dict(st["model"])
        except RuntimeError as e:
            print(f"error: cannot resume: {ckpt} was trained with other layers than these flags ask for "
                  f"(its config: {st['config']}): {first_line(e)}", file=sys.stderr)
            return 2
        disc.load_state_dict(st["disc"])
        opt_g.load_state_dict(st["opt_g"])
        opt_d.load_state_dict(st["opt_d"])
        step, history = st["step"], st["history"]
        sched_start = st.get("sched_start", 0)  # an interrupted fine-tune keeps its schedule
        args.init_from = st.get("args", {}).get("init_from")  # where the resumed run began (recorded)
        print(f"resumed from {ckpt} at step {step}")
    s0 = step if args.restart_lr else sched_start  # where the cosine schedule starts

    def sched(s: int) -> float:
        return lr_factor(min(max(s - s0, 0), args.steps - s0) / max(args.steps - s0, 1))

    pool = make_pool(args, bvh_train, step)
    val = build_val_set(args.window * 2, bvh_held=validation_clips(bvh_val))
    timing = {"data": 0.0, "model": 0.0, "refresh": 0.0, "steps": 0}
    t0 = time.time()
    bar = progress_bar(total=args.steps, initial=step, desc="training FLEX", unit="step")
    rng = np.random.default_rng(args.seed + 17 + step)
    out_dir.mkdir(parents=True, exist_ok=True)  # only once the run can start
    log = open(out_dir / "log.jsonl", "a")
    while step < args.steps:
        set_lr((opt_g, opt_d), args.lr * sched(step))
        t_a = time.perf_counter()
        b = to_torch(draw_batch(pool, rng, args.batch, args.window), dev)
        t_b = time.perf_counter()
        terms, loss_d = train_step(model, disc, opt_g, opt_d, b, weights, args.bf16)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t_c = time.perf_counter()
        step += 1
        bar.update(1)
        if step % 10 == 0:
            bar.set_postfix(P=f"{terms['P'].item() * 100:.0f}mm", D=f"{loss_d.item():.2f}")
        if step % args.refresh_every == 0:
            pool.refresh(1)
        timing["data"] += t_b - t_a
        timing["model"] += t_c - t_b
        timing["refresh"] += time.perf_counter() - t_c
        timing["steps"] += 1
        if step % args.val_every == 0 or step == args.steps:
            v = validate(model, val, dev)
            n_t = max(timing["steps"], 1)
            rec = {"step": step, "wall_s": round(time.time() - t0, 1), "loss": {k: round(float(x.detach()), 4) for k, x in terms.items()},
                   "loss_D": round(float(loss_d.detach()), 4), "val_mpjpe_mm": {k: round(x, 1) for k, x in v.items()},
                   "step_time_s": {k: round(timing[k] / n_t, 4) for k in ("data", "model", "refresh")},
                   "device": str(dev), "bf16": bool(args.bf16)}
            timing = {"data": 0.0, "model": 0.0, "refresh": 0.0, "steps": 0}
            history.append(rec)
            log.write(json.dumps(rec) + "\n")
            log.flush()
            save_checkpoint(ckpt, model, disc, opt_g, opt_d, step, cfg, weights, history, args, s0)
            tqdm.write(f"step {step}: val MPJPE (mm) " + ", ".join(f"{k} {x:.1f}" for k, x in v.items() if "metric" not in k))
    bar.close()
    if args.export:
        facts = {"steps": step, "batch": args.batch, "window": args.window, "lr": args.lr,
                 "pool": args.pool, "human_share": args.human_share, "studio_share": args.studio_share, "noise_profile": args.noise_profile, "real_share": args.real_share, "second_clip": args.second_clip,
                 "init_from": args.init_from,
                 "bvh_train": [str(f) for f in bvh_train], "bvh_validation": [str(f) for f in bvh_val],
                 "bvh_test": [str(f) for f in bvh_test],
                 "wall_s_this_run": round(time.time() - t0, 1), "history": history, "loss_weights": asdict(weights)}
        export_weights(args.export, model, cfg, facts)
        print(f"wrote {args.export}")
    print(f"checkpoint {ckpt}; last validation: {history[-1]['val_mpjpe_mm'] if history else 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
