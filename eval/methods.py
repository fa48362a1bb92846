"""The reconstruction methods the evaluator compares: one registry entry per method.

:func:`eval.pipeline.evaluate_sequence` runs every entry of :data:`REGISTRY`, in order, on
each reconstructed subject's tracked detections; the report (eval.aggregate,
eval.markdown, eval.plots) reads the methods and their labels from it. Adding a method is
one :class:`Method` entry: a report.json key, the label report.md shows, and a function of
a :class:`MethodInput` returning root-relative joints (C, T, 17, 3) metres in each view's
subject-centred frame (NaN where the method has nothing).

Entries run in registry order and share the subject's perturbation generator
(``MethodInput.rng``), so the order of the entries that draw from it is part of the
results.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from geometry.camera import camera_to_subject

from .baselines import averaged_monocular, triangulated_joints


@dataclass
class MethodInput:
    """What a method sees for one reconstructed subject."""

    model: object               # the FlexReconstructor
    kp: np.ndarray              # (C, T, 17, 3) the tracked, associated detections
    cameras: dict               # the sequence's K, R, t, dist (only camera-based baselines use them)
    R_subj: np.ndarray          # (C, T, 3, 3) camera -> subject-centred frame of the true root
    rng: np.random.Generator    # the sequence's perturbation generator, shared by the methods in order
    flex_output: object = None  # FLEX on all views (FlexOutput), None where no view detected the subject
    fit: object = None          # the flex.fit.FitConfig of "FLEX + fit" (None: its defaults)


@dataclass(frozen=True)
class Method:
    key: str                                        # report.json key
    label: str                                      # how report.md and the plots name it
    run: Callable[[MethodInput], np.ndarray]        # -> (C, T, 17, 3) subject-centred, root-relative


def _missing(x: MethodInput) -> np.ndarray:
    return np.full(x.kp.shape[:2] + (17, 3), np.nan)


def _flex(x: MethodInput) -> np.ndarray:
    return _missing(x) if x.flex_output is None else x.flex_output.joints3d


def _flex_fit(x: MethodInput) -> np.ndarray:
    return _missing(x) if x.flex_output is None else x.model.reconstruct(x.kp, refine=True, fit=x.fit).joints3d


def _triangulation(rel_sigma: float, robust: bool = False) -> Callable[[MethodInput], np.ndarray]:
    def run(x: MethodInput) -> np.ndarray:
        return camera_to_subject(triangulated_joints(x.kp, x.cameras, rel_sigma, x.rng, robust=robust)[0], x.R_subj)
    return run


def _mono_avg(x: MethodInput) -> np.ndarray:
    return averaged_monocular(x.model, x.kp)


REGISTRY: tuple[Method, ...] = (
    Method("flex", "FLEX", _flex),
    Method("flex_fit", "FLEX + multi-view 2D fit", _flex_fit),
    Method("triangulation_exact", "triangulation (exact cameras)", _triangulation(0.0)),
    # not the paper's: the same cameras, robust to one view's gross detection error
    Method("triangulation_exact_ransac", "triangulation (exact cameras, RANSAC)", _triangulation(0.0, robust=True)),
    Method("triangulation_perturbed_3pct", "triangulation (3% perturbed)", _triangulation(0.03)),
    Method("triangulation_perturbed_4pct", "triangulation (4% perturbed)", _triangulation(0.04)),
    # after the paper's entries: they draw their perturbations first, their numbers unchanged
    Method("triangulation_perturbed_3pct_ransac", "triangulation (3% perturbed, RANSAC)", _triangulation(0.03, robust=True)),
    Method("flex_mono_avg", "averaged monocular", _mono_avg),
)

#: report.json method keys -> the labels report.md shows (registry order)
METHODS: dict[str, str] = {m.key: m.label for m in REGISTRY}


def run_methods(x: MethodInput) -> dict[str, np.ndarray]:
    """Every registered method on one subject: {key: (C, T, 17, 3)}, in registry order."""
    return {m.key: m.run(x) for m in REGISTRY}
