"""Occlusion statistics of a sequence and the difficulty bands they define.

Everything here is computed from the visibility labels alone, ``visibility`` (S, C, T, 17)
uint8 with the codes of :mod:`synth.visibility` (0 visible, 1 self-occluded, 2 occluded
by the other person, 3 out of frame). Plain numpy; no Blender, no torch.

Difficulty of a multi-view sequence is measured by ``occluded_share``: the share of
joint-views (subject x camera x frame x joint) that are *not* visible, whatever the cause.
It is what a 2D detector fails on and what a multi-view method must fill in from the other
views. The bands (:data:`BANDS`) cut that share; ``hard`` also requires that some joint is
seen by at most one camera for at least :data:`HARD_MIN_RUN_S` seconds in a row (with one
view triangulation is impossible and FLEX falls back to its monocular prior).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .visibility import OTHER_OCCLUDED, OUT_OF_FRAME, SELF_OCCLUDED, VISIBLE

#: difficulty bands on ``occluded_share``: [lo, hi)
BANDS = {"low": (0.0, 0.20), "medium": (0.20, 0.30), "hard": (0.30, 1.0)}
#: where inside each band the search aims
BAND_AIM = {"low": 0.16, "medium": 0.25, "hard": 0.36}
#: ``hard`` also needs a joint seen by <= 1 camera for this long (seconds)
HARD_MIN_RUN_S = 0.5
#: a numeric target share counts as met within this distance
TARGET_TOLERANCE = 0.02


def longest_run(mask: np.ndarray, axis: int = -1) -> np.ndarray:
    """Length of the longest run of True along ``axis`` (int array, the axis removed)."""
    m = np.moveaxis(np.asarray(mask, bool), axis, -1)
    flat = m.reshape(-1, m.shape[-1])
    out = np.zeros(flat.shape[0], np.int64)
    run = np.zeros(flat.shape[0], np.int64)
    for t in range(flat.shape[1]):  # T is small (hundreds); vectorised over everything else
        run = np.where(flat[:, t], run + 1, 0)
        out = np.maximum(out, run)
    return out.reshape(m.shape[:-1])


def cameras_seeing(visibility: np.ndarray) -> np.ndarray:
    """(S, T, 17) int: for each subject, frame and joint, how many cameras see it (code 0)."""
    v = np.asarray(visibility)
    if v.ndim != 4 or v.shape[-1] != 17:
        raise ValueError(f"visibility must be (S, C, T, 17), got {v.shape}")
    return (v == VISIBLE).sum(axis=1).astype(np.int64)


def occlusion_stats(visibility: np.ndarray, fps: float) -> dict:
    """Summary statistics of ``visibility`` (S, C, T, 17); JSON-ready floats and ints.

    Keys: shares of joint-views by cause (``visible_share``, ``self_share``,
    ``other_share``, ``out_share``, ``occluded_share`` = 1 - visible), the distribution
    of the number of cameras that see a joint (``cams_seeing_hist``: share of
    subject-joint-frames seen by exactly k = 0..C cameras), ``le1_share`` (share seen by at
    most one camera), the longest run of frames in which one joint is seen by at most one
    camera (``longest_le1_run_frames`` / ``_s``, and per joint, max over subjects,
    ``longest_le1_run_frames_per_joint``) and per subject ``other_share``.
    """
    v = np.asarray(visibility)
    n = cameras_seeing(v)
    S, C, T, J = v.shape
    total = v.size
    share = {code: float((v == code).sum()) / total for code in (VISIBLE, SELF_OCCLUDED, OTHER_OCCLUDED, OUT_OF_FRAME)}
    hist = np.bincount(n.ravel(), minlength=C + 1)[: C + 1] / n.size
    run = longest_run(n <= 1, axis=1)  # (S, 17) frames
    return {
        "n_subjects": S, "n_cameras": C, "n_frames": T,
        "visible_share": round(share[VISIBLE], 5),
        "self_share": round(share[SELF_OCCLUDED], 5),
        "other_share": round(share[OTHER_OCCLUDED], 5),
        "out_share": round(share[OUT_OF_FRAME], 5),
        "occluded_share": round(1.0 - share[VISIBLE], 5),
        "other_share_per_subject": [round(float((v[s] == OTHER_OCCLUDED).mean()), 5) for s in range(S)],
        "cams_seeing_hist": [round(float(h), 5) for h in hist],
        "le1_share": round(float((n <= 1).mean()), 5),
        "longest_le1_run_frames": int(run.max()),
        "longest_le1_run_s": round(float(run.max()) / float(fps), 3),
        "longest_le1_run_frames_per_joint": [int(x) for x in run.max(axis=0)],
    }


@dataclass(frozen=True)
class Difficulty:
    """A requested difficulty: a named band, or a numeric target ``occluded_share``."""

    band: str | None = None
    target: float | None = None

    @staticmethod
    def parse(text) -> "Difficulty":
        """'low' | 'medium' | 'hard' | a share in (0, 1) such as '0.3'; ValueError otherwise."""
        if isinstance(text, Difficulty):
            return text
        s = str(text).strip().lower()
        if s in BANDS:
            return Difficulty(band=s)
        try:
            x = float(s)
        except ValueError:
            raise ValueError(f"occlusion must be one of {', '.join(BANDS)} or a share in (0, 1) "
                             f"such as 0.3, got {text!r}") from None
        if not 0.0 < x < 1.0:
            raise ValueError(f"occlusion target share must be in (0, 1), got {text!r}")
        return Difficulty(target=x)

    def __str__(self) -> str:
        return self.band if self.band else f"{self.target:g}"

    @property
    def centre(self) -> float:
        """The occluded share aimed at: the target, or a point inside the band that the
        rig knobs can reach in every scene (the bands' outer edges are not reachable)."""
        if self.target is not None:
            return self.target
        return BAND_AIM[self.band]

    def miss(self, stats: dict) -> float:
        """How far ``stats`` is from this difficulty: 0 when it lands, else a positive distance
        (share units; a hard sequence without a long enough <=1-camera run adds 0.05)."""
        x = stats["occluded_share"]
        if self.target is not None:
            return max(abs(x - self.target) - TARGET_TOLERANCE, 0.0)
        lo, hi = BANDS[self.band]
        d = max(lo - x, x - hi, 0.0)
        if self.band == "hard" and stats["n_cameras"] >= 2 and stats["longest_le1_run_s"] < HARD_MIN_RUN_S:
            d += 0.05
        return d


def band_of(stats: dict) -> str:
    """The band ``stats`` falls in (``hard`` only with the <= 1-camera run, else ``medium``)."""
    for name in ("hard", "medium", "low"):
        if Difficulty(band=name).miss(stats) == 0.0:
            return name
    return "medium" if stats["occluded_share"] >= BANDS["hard"][0] else "low"
