"""Seed namespaces: training, validation and test sequences can never be the same sequence.

Every sequence is a deterministic function of ``(scene, seed)`` (``synth.motion.library.scene_rng``).
Three namespaces keep the roles apart:

* **user / test seeds** ``0 <= seed < USER_SEED_LIMIT`` (2**31): what ``synth.render --seed``,
  ``synth.dataset`` specs and the benchmarks accept. Within them, reported numbers come from
  the **test** range ``TEST`` (30,000-39,999) and every tuned setting (the fit, association
  and tracking weights, the calibrated detector profile) is chosen on the **validation**
  range ``VALIDATION`` (20,000-29,999) only.
* **training seeds** ``TRAIN_BASE + i`` (2**40 + i): the FLEX training pool
  (:class:`flex.data.Pool`) draws here. No user seed can reach them: the command-line
  tools refuse seeds of 2**31 and more (:func:`check_user_seed`).

History (kept honest in the model card): the weights shipped up to this change were trained
on seeds 0-9,999 of the old single namespace, so the README demo (seed 0) and the occlusion
specs (seeds 0, 1) share their motion with that training pool; the test range 30,000+ was
never trained on, and the reported numbers are test numbers.
"""
from __future__ import annotations

#: exclusive upper bound of the seeds a user can pass (``synth.render --seed``, specs)
USER_SEED_LIMIT = 2 ** 31
#: the training pool's seeds are TRAIN_BASE + i, i >= 0: beyond every user seed
TRAIN_BASE = 2 ** 40
#: the range on which settings are chosen (fit, tracking, association, detector calibration)
VALIDATION = range(20_000, 30_000)
#: the range reported numbers come from (README, model card, benchmarks)
TEST = range(30_000, 40_000)
#: the detector calibration set (benchmarks/calibrate_detector.py): validation seeds
CALIBRATION = range(21_000, 21_100)


def train_seed(i: int) -> int:
    """The i-th seed of the training namespace (i >= 0)."""
    i = int(i)
    if i < 0:
        raise ValueError(f"train_seed: expected i >= 0, got {i}")
    return TRAIN_BASE + i


def check_user_seed(seed: int) -> int:
    """``seed`` if it is a user seed (0 <= seed < 2**31), else ValueError with one line."""
    seed = int(seed)
    if not 0 <= seed < USER_SEED_LIMIT:
        raise ValueError(f"seed must be in 0..{USER_SEED_LIMIT - 1} (seeds from 2**40 are the training pool's), got {seed}")
    return seed


def namespace(seed: int) -> str:
    """'train', 'validation', 'test' or 'user' (any other user seed)."""
    seed = int(seed)
    if seed >= TRAIN_BASE:
        return "train"
    if seed in VALIDATION:
        return "validation"
    if seed in TEST:
        return "test"
    return "user"
