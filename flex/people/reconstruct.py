"""Detections -> tracks -> people -> 3D: the stages after the 2D detector, one implementation
for ``python -m flex.video`` (:mod:`flex.people.video`) and the evaluator
(``eval.pipeline.evaluate_sequence``, which adds the ground truth: hiding and scoring the
identities, the oracle association, the baselines).

* :func:`track`: every view tracked alone (the robust tracker or the paper's naive rule,
  :mod:`flex.people.tracking`), with each track's appearance;
* :func:`associate`: which track of each view is which person, without cameras: per frame
  for two people (:mod:`flex.people.association`: FLEX's consistency, a self-calibrated
  epipolar cue and appearance, Viterbi over the keep/exchange bits), else (or with
  ``per_frame=False``) one assignment for the whole sequence
  (:func:`flex.people.tracking.associate_views` on :func:`flex.people.association.association_cues`);
* :func:`associate_with_cameras`: the same per frame from epipolar distances under given
  cameras (the evaluator's triangulation baselines);
* :func:`reconstruct_person`: FLEX (and its multi-view 2D fit) on one associated person.

The number of people is an input: nothing here reads ground truth.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.detections import detected_person

from . import association as AS
from .tracking import RobustTracking, associate_views, track_features, track_views

#: per-view trackers: the robust one (:func:`flex.people.tracking.track_view_robust`) and the
#: paper's naive nearest-pose rule (:func:`flex.people.tracking.track_view`)
TRACKERS = ("robust", "naive")


@dataclass
class Tracks:
    """Every view's tracks (:func:`track`)."""

    tracks: list           # per view (n, T, 17, 3) px + confidence
    assigned: list         # per view (n, T) int, the row of dets[c][t] each track took (-1: none)
    features: list | None  # per view (n, T, F) each track's appearance (None without features)


def track(dets, feats, n_people: int, tracker: str = "robust") -> Tracks:
    """Every view tracked alone into ``n_people`` tracks. ``dets[c][t]`` (N, 17, 3) the people
    detected in view c at frame t in any order, ``feats[c][t]`` (N, F) their appearance
    descriptors or ``feats`` None; ``tracker``: one of :data:`TRACKERS`."""
    if tracker not in TRACKERS:
        raise ValueError(f"unknown tracker {tracker!r}; choose one of: {', '.join(TRACKERS)}")
    views = track_views(dets, feats, n_tracks=n_people, robust=None if tracker == "naive" else RobustTracking())
    assigned = [asg for _, asg in views]
    features = None if feats is None else [track_features(assigned[c], feats[c]) for c in range(len(views))]
    return Tracks(tracks=[tr for tr, _ in views], assigned=assigned, features=features)


@dataclass
class Association:
    """Who is who (:func:`associate`, :func:`associate_with_cameras`)."""

    people: list               # per person (C, T, 17, 3), the tracks it is made of in every view
    assign: np.ndarray         # (T, C, n) the track of view c that is person k at frame t
    decision: dict | None      # the per-frame decision (flex.people.association.associate_over_time), else None


def associate(model, tracks: list, features: list | None = None, per_frame: bool = True) -> Association:
    """Camera-free cross-view association of the tracks (C arrays (n, T, 17, 3)), with the
    tracks' appearance ``features`` (C arrays (n, T, F)) as a cue where given. Two people
    in two or more views are associated per frame (``per_frame``; the evaluator's, so a
    tracker's swap is followed); otherwise one assignment holds for the whole sequence
    (``flex.video``'s for two people too: ``per_frame=False``). One view or one person:
    each track is its own person."""
    C, (n, T) = len(tracks), np.shape(tracks[0])[:2]
    if per_frame and n == 2 and C > 1:
        dec = AS.associate_over_time(tracks, AS.standardise(AS.camera_free_evidence(model, tracks, features)),
                                     AS.CAMERA_FREE)
        return Association(AS.stack_over_time(tracks, dec["assign"]), dec["assign"], dec)
    if C == 1 or n == 1:  # one hypothesis: nothing to decide
        assignment = np.tile(np.arange(n), (C, 1))
    else:
        _, assignment = associate_views(tracks, lambda *hyp: AS.association_cues(model, *hyp), return_assignment=True,
                                        features_per_view=features)
    assign = np.broadcast_to(assignment[None], (T,) + assignment.shape)
    return Association(AS.stack_over_time(tracks, assign), assign, None)


def associate_with_cameras(tracks: list, cams: dict) -> Association:
    """The calibrated association of two people's tracks, per frame: epipolar distances under
    the cameras ``cams`` (K, R, t as cameras.npz; :func:`flex.people.association.epipolar_evidence`)."""
    dec = AS.associate_over_time(tracks, AS.standardise(AS.epipolar_evidence(tracks, cams)), AS.CALIBRATED)
    return Association(AS.stack_over_time(tracks, dec["assign"]), dec["assign"], dec)


def reconstruct_person(model, kp: np.ndarray, refine: bool = False, fit=None):
    """FLEX on one associated person's 2D ``kp`` (C, T, 17, 3): the ``FlexOutput`` of
    ``model.reconstruct`` (``refine``: with the multi-view 2D fit, ``fit`` its
    ``flex.fit.FitConfig``), or None when no view ever detected the person."""
    if not detected_person(kp).any():
        return None
    return model.reconstruct(kp, refine=refine, fit=fit)
