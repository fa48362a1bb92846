"""The reconstruction methods the evaluator compares: one registry entry per method.

:func:`eval.pipeline.evaluate_sequence` runs every entry of :data:`REGISTRY`, in order, on
each reconstructed subject's tracked detections; the report (eval.aggregate,
eval.markdown, eval.plots) reads the methods and their labels from it. Adding a method is
one :class:`Method` entry: a report.json key, the label report.md shows, and a function of
a :class:`MethodInput` returning root-relative joints (C, T, 17, 3) metres in each view's
subject-centred frame (NaN where the method has nothing).

Identities: FLEX, FLEX + fit and averaged monocular know no cameras and take the
camera-free association (``MethodInput.kp``); each triangulation baseline takes the
association a calibrated pipeline makes with the cameras it is given
(``MethodInput.kp_by_cameras[Method.cameras]``, flex.people.association.epipolar_evidence), and
triangulates with those same cameras (``MethodInput.cameras_by_set``: exact, or perturbed
once per sequence).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from flex.people.reconstruct import reconstruct_person
from geometry.camera import camera_to_subject, world_to_camera_root_relative

from .baselines import averaged_monocular
from .triangulate import triangulation_baseline


@dataclass
class MethodInput:
    """What a method sees for one reconstructed subject."""

    model: object               # the FlexReconstructor
    kp: np.ndarray              # (C, T, 17, 3) the tracked detections, associated without cameras
    cameras_by_set: dict        # camera set name (CAMERA_SETS) -> K, R, t, dist: exact, or extrinsics perturbed
    kp_by_cameras: dict         # camera set name -> (C, T, 17, 3) the detections associated with those cameras
    R_subj: np.ndarray          # (C, T, 3, 3) camera -> subject-centred frame of the true root
    flex_output: object = None  # FLEX on all views (FlexOutput), None where no view detected the subject
    fit: object = None          # the flex.fit.FitConfig of "FLEX + fit" (None: its defaults)


#: the camera sets of the calibrated baselines: name -> relative extrinsic perturbation
#: (eval.triangulate.perturb_extrinsics, drawn once per sequence, in this order)
CAMERA_SETS: dict[str, float] = {"exact": 0.0, "perturbed_3pct": 0.03, "perturbed_4pct": 0.04}


@dataclass(frozen=True)
class Method:
    key: str                                        # report.json key
    label: str                                      # how report.md and the plots name it
    run: Callable[[MethodInput], np.ndarray]        # -> (C, T, 17, 3) subject-centred, root-relative
    cameras: str | None = None                      # the camera set it is given (None: camera-free)

    @property
    def association(self) -> str:
        """Which association the method's identities come from (report.md says it)."""
        if self.cameras is None:
            return "camera-free (FLEX consistency + self-calibrated epipolar, per frame)"
        return "calibrated (epipolar, " + ("exact cameras" if self.cameras == "exact"
                                           else f"{CAMERA_SETS[self.cameras]:.0%} perturbed cameras") + ", per frame)"


def _missing(x: MethodInput) -> np.ndarray:
    return np.full(x.kp.shape[:2] + (17, 3), np.nan)


def _flex(x: MethodInput) -> np.ndarray:
    return _missing(x) if x.flex_output is None else x.flex_output.joints3d


def _flex_fit(x: MethodInput) -> np.ndarray:
    return _missing(x) if x.flex_output is None else reconstruct_person(x.model, x.kp, refine=True, fit=x.fit).joints3d


def _triangulation(cameras: str, robust: bool = False) -> Callable[[MethodInput], np.ndarray]:
    def run(x: MethodInput) -> np.ndarray:
        kp = x.kp_by_cameras[cameras]
        if not (np.nan_to_num(kp[..., 2]) > 0).any():
            return _missing(x)
        X, _ = triangulation_baseline(kp, x.cameras_by_set[cameras], robust=robust)
        # triangulated with the set's (maybe perturbed) cameras, scored in the true camera frames
        exact = x.cameras_by_set["exact"]
        return camera_to_subject(world_to_camera_root_relative(X, exact["R"], exact["t"]), x.R_subj)
    return run


def _mono_avg(x: MethodInput) -> np.ndarray:
    return averaged_monocular(x.model, x.kp)


REGISTRY: tuple[Method, ...] = (
    Method("flex", "FLEX", _flex),
    Method("flex_fit", "FLEX + multi-view 2D fit", _flex_fit),
    Method("triangulation_exact", "triangulation (exact cameras)", _triangulation("exact"), cameras="exact"),
    # not the paper's: the same cameras, robust to one view's gross detection error
    Method("triangulation_exact_ransac", "triangulation (exact cameras, RANSAC)", _triangulation("exact", robust=True),
           cameras="exact"),
    Method("triangulation_perturbed_3pct", "triangulation (3% perturbed)", _triangulation("perturbed_3pct"),
           cameras="perturbed_3pct"),
    Method("triangulation_perturbed_4pct", "triangulation (4% perturbed)", _triangulation("perturbed_4pct"),
           cameras="perturbed_4pct"),
    Method("triangulation_perturbed_3pct_ransac", "triangulation (3% perturbed, RANSAC)",
           _triangulation("perturbed_3pct", robust=True), cameras="perturbed_3pct"),
    Method("flex_mono_avg", "averaged monocular", _mono_avg),
)

#: report.json method keys -> the labels report.md shows (registry order)
METHODS: dict[str, str] = {m.key: m.label for m in REGISTRY}
#: report.json method keys -> the association their identities come from
ASSOCIATION_OF_METHOD: dict[str, str] = {m.key: m.association for m in REGISTRY}


def run_methods(x: MethodInput) -> dict[str, np.ndarray]:
    """Every registered method on one subject: {key: (C, T, 17, 3)}, in registry order."""
    return {m.key: m.run(x) for m in REGISTRY}
