"""What a detector's 2D error costs FLEX, true identities: the code that
``benchmarks/sim_agreement.py`` and ``benchmarks/error_anatomy.py`` share, and that
tests/test_sim_agreement.py and tests/test_error_anatomy.py check.

- :func:`sequence_errors`: FLEX and FLEX + fit MPJPE of a sequence's keypoints;
- :func:`parse_variant`, :func:`summary`: simulated-detector profiles derived from the
  calibrated one, and their agreement with BlazePose (sim_agreement);
- :data:`VARIANTS`, :func:`series_means`, :func:`rearrange`: a detector's error split into
  per-series means and the rest, and rearranged (error_anatomy).
"""
from __future__ import annotations

import warnings
from dataclasses import fields, replace

import numpy as np


def parse_variant(text: str, base):
    """``NAME=FIELD*K,FIELD=V`` -> (name, DetectorNoise). One clear error for a bad one."""
    name, sep, changes = text.partition("=")
    if not sep or not name or not changes:
        raise ValueError(f"--variant {text!r}: expected NAME=FIELD*K or NAME=FIELD=V (comma-separated changes)")
    known = {f.name for f in fields(base)}
    prof = base
    for change in changes.split(","):
        op = "*" if "*" in change and ("=" not in change or change.index("*") < change.index("=")) else "="
        field, _, value = change.partition(op)
        if field not in known:
            raise ValueError(f"--variant {text!r}: unknown profile field {field!r}; fields: {', '.join(sorted(known))}")
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"--variant {text!r}: {value!r} is not a number") from None
        cur = getattr(prof, field)
        if op == "*":
            new = tuple(float(x) * v for x in cur) if isinstance(cur, tuple) else float(cur) * v
        else:
            new = v
        prof = replace(prof, **{field: new})
    return name, prof


def sequence_errors(model, d, kp, fit) -> tuple[float, float]:
    """Mean over subjects of FLEX and FLEX + fit MPJPE (mm, bone-rescaled), true identities."""
    from geometry import metrics as M
    from geometry.camera import subject_truth
    out = []
    for s in range(kp.shape[0]):
        g, _ = subject_truth(d.gt["joints3d_world"][s], d.cameras["R"], d.cameras["t"])
        out.append([M.mpjpe(model.reconstruct(kp[s]).joints3d, g),
                    M.mpjpe(model.reconstruct(kp[s], refine=True, fit=fit).joints3d, g)])
    return tuple(float(v) for v in np.mean(out, 0))


def summary(per_seq: dict, name: str) -> dict:
    """Median |sim / mediapipe - 1| and the count within 15%, FLEX and FLEX + fit."""
    rat = np.array([np.array(per_seq[name][q]) / np.array(per_seq["mediapipe"][q]) for q in per_seq["mediapipe"]])
    dev = np.abs(rat - 1)
    return {"median_dev": np.median(dev, 0).tolist(), "within_15pct": (dev <= 0.15).sum(0).tolist(),
            "n": len(dev), "mean_ratio": rat.mean(0).tolist()}


#: the rearrangements :func:`rearrange` makes, in the order error_anatomy reports them
VARIANTS = ("as-is", "no-mean", "mean-only", "mean-clip", "mean-sign", "shift")


def series_means(err) -> np.ndarray:
    """(S, C, 1, J, 2): the mean of ``err`` (S, C, T, J, 2; NaN where missed) over time, 0
    for a series with no detection."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a series with no detection
        m = np.nanmean(err, axis=2, keepdims=True)
    return np.nan_to_num(m)


def rearrange(err, conf, how: str, rng, clip: float = 0.03):
    """A rearranged copy of the error ``err`` (S, C, T, J, 2, body sizes, NaN where missed) and
    of the confidences ``conf`` (S, C, T, J); missed detections stay missed, confidences
    travel with their errors. ``how``, one of :data:`VARIANTS`:

    - ``as-is``: the detector's output itself (rebuilt: identical up to rounding);
    - ``no-mean``: the per-series means removed, the residual kept;
    - ``mean-only``: every detection replaced by its series' mean error (time-varying part gone);
    - ``mean-clip``: the per-series means longer than ``clip`` body sizes shortened to it
      (the tail of the means gone, the bulk and the residual kept);
    - ``mean-sign``: each series mean given a random sign (magnitudes kept, the coherence of
      neighbouring joints' means gone);
    - ``shift``: every view's error moved half the sequence in time (the errors keep their
      statistics and their agreement across views, but no longer belong to the pose shown).
    """
    if how not in VARIANTS:
        raise ValueError(f"unknown variant {how!r}; known: {', '.join(VARIANTS)}")
    m = series_means(err)
    missed = ~np.isfinite(err).all(-1, keepdims=True)
    if how == "as-is":
        return err.copy(), conf.copy()
    if how == "no-mean":
        return err - m, conf.copy()
    if how == "mean-only":
        return np.where(missed, np.nan, np.broadcast_to(m, err.shape)), conf.copy()
    if how == "mean-clip":
        norm = np.linalg.norm(m, axis=-1, keepdims=True)
        return err - m + m * np.minimum(1.0, clip / np.maximum(norm, 1e-12)), conf.copy()
    if how == "mean-sign":
        sign = rng.choice([-1.0, 1.0], size=m.shape[:-1] + (1,))
        return err - m + m * sign, conf.copy()
    T = err.shape[2]
    return np.roll(err, T // 2, axis=2), np.roll(conf, T // 2, axis=2)
