"""BlazePose in tracked crops: MediaPipe's one-person pose network on every person of a frame.

BlazePose (``mediapipe.solutions.pose``, ``static_image_mode=True``, ``model_complexity=1``,
the model bundled in the ``mediapipe==0.10.21`` wheel; complexities 0 and 2 would be
downloaded at first use and are never used here) finds *one* person per call. Several
people are handled one crop at a time:

* every person region (a box, see below) is cut out as a square with a margin (pixels
  outside the image are filled with grey),
* pixels of the *other* people inside the crop are greyed out (mid grey, 128) so the model
  locks onto the right person when two people are close,
* BlazePose runs on the crop; its 33 landmarks go back to image pixels and are mapped to
  the 17 H36M joints (:data:`MAPPING`).

Person regions (:func:`track_frame`, no ground truth): the previous frame's detection of the
person in that view (the extent of its 33 landmarks, 2.5-6 torso lengths), expanded; if the
result is lost or its torso shrinks below ``SHRINK`` x the previous one (BlazePose on
these mannequins sometimes takes the raised fists under a head for a small person),
one retry with a crop twice as wide keeps the larger person. A person without a
detection (first frame, or lost) is searched with everybody already found greyed
out: at the first frame a full-frame run finds one person; the second is searched in
windows around the people found (twice their box, one box-width left and right) and
the whole frame, the largest new person winning, then refined in its own crop.
"Other people's pixels" are the other person's detected body drawn as capsules (limb
thickness from the mannequin's proportions, relative to the detected torso length)
minus the person's own capsules. Two crops that converge on one person keep the more
confident detection; the other slot is searched again. A *ghost* (more than
``GHOST_SHARE`` of its landmarks on the other people's detected bodies: BlazePose next
to a person who hides the other completely returns a distorted copy of the one in
front) is dropped, and the hidden person is missed in that frame.

:func:`detect_frames` is the one per-frame loop, used by ``flex.video``
(:func:`flex.people.video.detect_video`) and by the evaluator on rendered sequences
(``eval.mediapipe_detector``, which adds its oracle boxes from the renderer's masks, the
labelling of the detections for scoring and the cache). Per frame and person slot: the 33
landmarks, the 17 H36M joints (x px, y px, confidence; NaN and confidence 0 where missing,
joints outside the image are missing; confidence is the landmark's ``visibility``, a derived
joint takes the minimum of the landmarks it is made from) and an appearance descriptor
(:mod:`flex.people.appearance`: colour histograms of its upper and lower body, the other
people's bodies left out), used by the robust tracker and the cross-view association.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import numpy as np

from geometry.detections import torso_length_px
from geometry.skeleton import H36M_JOINTS
from synth.detector_sim import keypoint_offsets

from . import appearance as A

MEDIAPIPE_VERSION = "0.10.21"
MODEL_COMPLEXITY = 1          # the "full" model shipped in the wheel; 0 and 2 need a download
SHRINK = 0.75  # a detection whose torso shrinks below this x the previous one is retried wider
GREY = 128
#: two detections whose median landmark distance is below this many torso
#: lengths are one person (0.3 was tried: no change on the validation set)
DUPLICATE_TOL = 0.15
#: a detection with more than this share of its 33 landmarks (those inside the
#: image) on the other people's detected bodies is a ghost, not a person: BlazePose run
#: next to a person who hides the other completely returns a second, distorted (often
#: upside-down) copy of the person in front; it is dropped, the hidden person is missed
GHOST_SHARE = 0.8
INSTALL_HINT = (f"install the [detector] extra: pip install --no-deps mediapipe=={MEDIAPIPE_VERSION} "
                "'protobuf>=4.25.3,<5' 'attrs>=19.1.0' (or make install; why --no-deps: pyproject.toml)")

# --- BlazePose landmarks (the person's own left/right, as in H36M) -----------------------
NOSE, L_EAR, R_EAR = 0, 7, 8
L_SHOULDER, R_SHOULDER, L_ELBOW, R_ELBOW, L_WRIST, R_WRIST = 11, 12, 13, 14, 15, 16
L_HIP, R_HIP, L_KNEE, R_KNEE, L_ANKLE, R_ANKLE = 23, 24, 25, 26, 27, 28
L_INDEX, R_INDEX, L_FOOT, R_FOOT = 19, 20, 31, 32

#: fraction of the way from the pelvis (mid-hip) to the thorax (mid-shoulder) at which the
#: H36M spine joint lies: pelvis_spine / (pelvis_spine + spine_thorax) of the mean skeleton
#: (0.233 / 0.490 m, geometry.skeleton.MEAN_BONES_1P75)
SPINE_FRAC = 0.233 / (0.233 + 0.257)
#: neck = thorax + NECK_FRAC * (nose - thorax). Least-squares fit to the ground-truth neck
#: (visible joints, oracle boxes, boxing 3 cameras x 20 frames 640x480: 0.651; the skeleton's
#: proportions with the nose at the head-sphere centre would give 0.70)
NECK_FRAC = 0.65
#: head = mid-ear + HEAD_RAISE * (mid-ear - thorax): the H36M head joint sits near the top
#: of the skull, above the ears along the neck direction. Fitted like NECK_FRAC (0.523)
HEAD_RAISE = 0.50

#: H36M joint -> (how, BlazePose landmarks). "direct": one landmark; "mid": the midpoint;
#: the derived joints are documented by the constants above. Confidence = the minimum
#: visibility of the landmarks used.
MAPPING = {
    "pelvis": ("mid", (L_HIP, R_HIP)),
    "r_hip": ("direct", (R_HIP,)),
    "r_knee": ("direct", (R_KNEE,)),
    "r_ankle": ("direct", (R_ANKLE,)),
    "l_hip": ("direct", (L_HIP,)),
    "l_knee": ("direct", (L_KNEE,)),
    "l_ankle": ("direct", (L_ANKLE,)),
    "spine": (f"pelvis + {SPINE_FRAC:.3f} (thorax - pelvis)", (L_HIP, R_HIP, L_SHOULDER, R_SHOULDER)),
    "thorax": ("mid", (L_SHOULDER, R_SHOULDER)),
    "neck": (f"thorax + {NECK_FRAC:.2f} (nose - thorax)", (L_SHOULDER, R_SHOULDER, NOSE)),
    "head": (f"mid-ear + {HEAD_RAISE:.2f} (mid-ear - thorax)", (L_EAR, R_EAR, L_SHOULDER, R_SHOULDER)),
    "l_shoulder": ("direct", (L_SHOULDER,)),
    "l_elbow": ("direct", (L_ELBOW,)),
    "l_wrist": ("direct", (L_WRIST,)),
    "r_shoulder": ("direct", (R_SHOULDER,)),
    "r_elbow": ("direct", (R_ELBOW,)),
    "r_wrist": ("direct", (R_WRIST,)),
}
assert tuple(MAPPING) == H36M_JOINTS

# capsules drawn to grey out a detected person: (landmark chain, radius / torso length),
# from the mannequin's radii (synth/body.py) over its pelvis->thorax length (0.49 m)
_CAPSULES = {
    "upper": (((L_SHOULDER, L_ELBOW, L_WRIST, L_INDEX), 0.11),
              ((R_SHOULDER, R_ELBOW, R_WRIST, R_INDEX), 0.11),
              ((L_SHOULDER, R_SHOULDER), 0.12)),
    "lower": (((L_HIP, L_KNEE, L_ANKLE, L_FOOT), 0.16),
              ((R_HIP, R_KNEE, R_ANKLE, R_FOOT), 0.16),
              ((L_HIP, R_HIP), 0.2)),
}


class DetectorUnavailable(RuntimeError):
    """mediapipe is not installed (the message is one line)."""


def check_available():
    """Raise DetectorUnavailable (one line) unless mediapipe's legacy pose API imports."""
    try:
        import mediapipe as mp
        mp.solutions.pose  # noqa: B018  (the legacy API, removed after 0.10.21)
    except Exception as e:  # ImportError, AttributeError, broken native module
        why = f"{type(e).__name__}: {str(e).splitlines()[0]}" if str(e) else type(e).__name__
        raise DetectorUnavailable(f"--detector mediapipe needs mediapipe=={MEDIAPIPE_VERSION} ({why}); {INSTALL_HINT}") from None


# --- landmarks -> H36M ---------------------------------------------------------------------
def landmarks_to_h36m(lm: np.ndarray) -> np.ndarray:
    """(..., 33, 3) landmarks (x px, y px, visibility) -> (..., 17, 3) H36M joints (x, y, conf)."""
    lm = np.asarray(lm, dtype=float)
    xy, v = lm[..., :2], lm[..., 2]

    def mid(a, b):
        return 0.5 * (xy[..., a, :] + xy[..., b, :])

    pelvis, thorax = mid(L_HIP, R_HIP), mid(L_SHOULDER, R_SHOULDER)
    ear = mid(L_EAR, R_EAR)
    derived = {
        "pelvis": pelvis, "thorax": thorax,
        "spine": pelvis + SPINE_FRAC * (thorax - pelvis),
        "neck": thorax + NECK_FRAC * (xy[..., NOSE, :] - thorax),
        "head": ear + HEAD_RAISE * (ear - thorax),
    }
    out = np.empty(lm.shape[:-2] + (17, 3))
    for j, (name, (how, ids)) in enumerate(MAPPING.items()):
        out[..., j, :2] = xy[..., ids[0], :] if how == "direct" else derived[name]
        out[..., j, 2] = v[..., list(ids)].min(-1)
    return out


# --- crops -------------------------------------------------------------------------------------
def square_box(x0, y0, x1, y1, margin: float):
    """A square (cx, cy, side) around the box, each side extended by ``margin`` x its longer side."""
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    side = max(x1 - x0, y1 - y0, 8.0) * (1.0 + 2.0 * margin)
    return cx, cy, side


def cut(img: np.ndarray, grey_mask, cx, cy, side):
    """Crop the square (cx, cy, side) out of ``img`` (outside: grey), greying ``grey_mask``
    pixels. Returns the crop and its top-left corner (x, y) in image pixels."""
    H, W = img.shape[:2]
    s = int(np.ceil(side))
    x0, y0 = int(np.floor(cx - s / 2)), int(np.floor(cy - s / 2))
    crop = np.full((s, s, 3), GREY, np.uint8)
    ax0, ay0, ax1, ay1 = max(x0, 0), max(y0, 0), min(x0 + s, W), min(y0 + s, H)
    if ax1 > ax0 and ay1 > ay0:
        patch = img[ay0:ay1, ax0:ax1].copy()
        if grey_mask is not None:
            patch[grey_mask[ay0:ay1, ax0:ax1]] = GREY
        crop[ay0 - y0:ay1 - y0, ax0 - x0:ax1 - x0] = patch
    return crop, (x0, y0)


def body_part_masks(lm: np.ndarray, shape) -> dict:
    """Boolean (H, W) masks of a detected person's body (33 landmarks px), sized by the
    detected torso length: ``upper`` (torso quadrilateral, shoulders, arms), ``lower`` (hips
    and legs) and ``head`` (a disc)."""
    import cv2
    xy = lm[:, :2]
    if not np.isfinite(xy).all():
        empty = np.zeros(shape[:2], bool)
        return {"upper": empty, "lower": empty.copy(), "head": empty.copy()}
    torso = max(torso_length(lm), 4.0)
    parts = A.limb_masks(xy, np.ones(len(xy), bool), (L_SHOULDER, R_SHOULDER, R_HIP, L_HIP), _CAPSULES, torso, shape)
    head = np.zeros(shape[:2], np.uint8)
    centre = 0.5 * (0.5 * (xy[L_EAR] + xy[R_EAR]) + xy[NOSE])
    cv2.circle(head, tuple(int(v) for v in np.round(centre)), max(1, int(round(0.26 * torso))), 1, -1)
    return parts | {"head": head.astype(bool)}


def capsule_mask(lm: np.ndarray, shape) -> np.ndarray:
    """Boolean (H, W): a detected person's whole body (:func:`body_part_masks` united)."""
    p = body_part_masks(lm, shape)
    return p["upper"] | p["lower"] | p["head"]


def torso_length(lm: np.ndarray) -> float:
    """Mid-shoulder to mid-hip distance of a detection (px, :func:`geometry.detections.torso_length_px`)."""
    return torso_length_px(lm[:, :2], (L_SHOULDER, R_SHOULDER), (L_HIP, R_HIP))


def landmark_box(lm: np.ndarray):
    """xyxy box of a detected person for the next crop: the extent of all 33 landmarks
    (BlazePose places occluded ones too; a box of the confident ones only would shrink to
    the visible part and lose the rest of the body over the frames), its longer side
    clamped to 2.5..6 torso lengths about its centre."""
    pts = lm[:, :2][np.isfinite(lm[:, :2]).all(-1)]
    if len(pts) == 0:
        return None
    lo, hi = pts.min(0), pts.max(0)
    torso = torso_length(lm)
    if np.isfinite(torso) and torso > 2:
        c, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        k = np.clip(2 * half.max(), 2.5 * torso, 6 * torso) / max(2 * half.max(), 1e-6)
        lo, hi = c - half * k, c + half * k
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


class BlazePose:
    """One ``mp.solutions.pose.Pose`` (static images, the bundled "full" model) and timers."""

    def __init__(self):
        check_available()
        import mediapipe as mp
        self._pose = mp.solutions.pose.Pose(static_image_mode=True, model_complexity=MODEL_COMPLEXITY,
                                            enable_segmentation=False, min_detection_confidence=0.5)
        self.n_calls = 0
        self.n_failures = 0
        self.seconds = 0.0

    def __call__(self, crop_bgr: np.ndarray, offset=(0, 0)):
        """33 landmarks (x px, y px, visibility) in image pixels, or None if nobody is found."""
        import cv2
        t0 = time.perf_counter()
        try:
            res = self._pose.process(cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2RGB))
        except (RuntimeError, ValueError, cv2.error):  # a crop the graph rejects: nobody found there
            self.n_failures += 1
            res = None
        self.seconds += time.perf_counter() - t0
        self.n_calls += 1
        if res is None or res.pose_landmarks is None:
            return None
        h, w = crop_bgr.shape[:2]
        lm = np.array([[p.x * w + offset[0], p.y * h + offset[1], p.visibility] for p in res.pose_landmarks.landmark])
        return lm

    def close(self):
        self._pose.close()


def run_crop(model, img, box, grey, margin):
    """BlazePose on the square crop around ``box`` (xyxy px, extended by ``margin``), the
    ``grey`` (H, W) bool pixels greyed out: 33 landmarks in image pixels, or None."""
    cx, cy, side = square_box(*box, margin)
    crop, off = cut(img, grey, cx, cy, side)
    return model(crop, off)


def _same_person(a, b, tol=DUPLICATE_TOL) -> bool:
    """Two detections of one person: median landmark distance below ``tol`` torso lengths."""
    da = np.linalg.norm(a[:, :2] - b[:, :2], axis=-1)
    return float(np.median(da)) < tol * max(torso_length(a), 4.0)


def _is_ghost(lm, others_mask) -> bool:
    """More than GHOST_SHARE of the detection's in-image landmarks on ``others_mask``."""
    if lm is None or GHOST_SHARE >= 1.0 or not others_mask.any():
        return False
    H, W = others_mask.shape
    xy = np.round(lm[:, :2]).astype(int)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] < W) & (xy[:, 1] >= 0) & (xy[:, 1] < H)
    if inside.sum() < 5:
        return False
    on = others_mask[xy[inside, 1], xy[inside, 0]]
    return float(on.mean()) > GHOST_SHARE


def track_frame(model, img, prev, margin):
    """One frame of tracked crops: refine each known person in a crop around its previous
    detection (other people greyed out), drop duplicates, then search for the people not
    found (:func:`_search`, everybody found so far greyed out). ``prev``: list of (33, 3) or None."""
    S = len(prev)
    shape = img.shape
    dets = [None] * S
    for k in range(S):
        if prev[k] is None:
            continue
        box = landmark_box(prev[k])
        if box is None:
            continue
        others = [dets[j] if dets[j] is not None else prev[j] for j in range(S) if j != k]
        others_body = np.zeros(shape[:2], bool)
        for o in others:
            if o is not None:
                others_body |= capsule_mask(o, shape)
        grey = others_body & ~capsule_mask(prev[k], shape)
        lm = run_crop(model, img, box, grey, margin)
        if lm is None or torso_length(lm) < SHRINK * torso_length(prev[k]):
            # lost, or collapsed onto a small false "person" (raised fists under the head):
            # one more try with a wider crop; the larger person wins
            alt = run_crop(model, img, box, grey, 2 * margin)
            if alt is not None and (lm is None or torso_length(alt) > torso_length(lm)):
                lm = alt
        dets[k] = None if _is_ghost(lm, others_body) else lm
    # duplicates: two crops locked onto the same person -> keep the more confident one
    for a in range(S):
        for b in range(a + 1, S):
            if dets[a] is not None and dets[b] is not None and _same_person(dets[a], dets[b]):
                drop = a if dets[a][:, 2].mean() < dets[b][:, 2].mean() else b
                dets[drop] = None
    for k in range(S):
        if dets[k] is None:
            lm = _search(model, img, dets, margin)
            if lm is None:
                break  # nobody else found: later slots would not be either
            dets[k] = lm
    return dets


def _search_windows(dets, shape):
    """Where to look for a person not tracked: around each person already found (a window
    of twice its box, then one box-width to its left and right), then the whole frame."""
    H, W = shape[:2]
    out = []
    for o in dets:
        if o is None or landmark_box(o) is None:
            continue
        x0, y0, x1, y1 = landmark_box(o)
        w = x1 - x0
        out += [square_box(x0, y0, x1, y1, 0.5), square_box(x0 - w, y0, x1 - w, y1, 0.4),
                square_box(x0 + w, y0, x1 + w, y1, 0.4)]
    out.append((W / 2, H / 2, float(max(W, H))))
    return out


def _search(model, img, dets, margin):
    """Find a person other than ``dets`` (everybody in ``dets`` greyed out), refined in its
    own crop. None if no window gives a new person."""
    shape = img.shape
    grey = np.zeros(shape[:2], bool)
    for o in dets:
        if o is not None:
            grey |= capsule_mask(o, shape)

    def new(lm):
        return (lm is not None and not any(o is not None and _same_person(lm, o) for o in dets)
                and not _is_ghost(lm, grey))

    best = None
    for cx, cy, side in _search_windows(dets, shape):
        crop, off = cut(img, grey, cx, cy, side)
        lm = model(crop, off)
        if not new(lm):
            continue
        # refine in a crop like the tracked people's (the search window sees the person small)
        ref = run_crop(model, img, landmark_box(lm), grey & ~capsule_mask(lm, shape), margin)
        lm = ref if new(ref) else lm
        # the largest new person wins: the typical false detection is a small "person" made
        # of the raised fists and the head of someone already found
        if best is None or torso_length(lm) > torso_length(best):
            best = lm
    return best


def frame_appearance(img, dets):
    """:mod:`flex.people.appearance` descriptor of each detection (None -> NaN), the other
    detections' bodies left out."""
    return A.frame_descriptors(img, [None if lm is None else body_part_masks(lm, img.shape) for lm in dets])


def to_h36m_image(lm, W, H):
    """33 landmarks -> (17, 3) H36M joints (:func:`landmarks_to_h36m`); joints outside the
    W x H image are missing (NaN, confidence 0)."""
    kp = landmarks_to_h36m(lm)
    out = (kp[..., 0] < 0) | (kp[..., 0] >= W) | (kp[..., 1] < 0) | (kp[..., 1] >= H)
    kp[out, :2] = np.nan
    kp[out, 2] = 0.0
    return kp


@dataclass
class FrameDetections:
    """One frame's people, by slot (0 .. n_people - 1; a slot nobody was found for is None)."""

    landmarks: list   # (33, 3) BlazePose landmarks (x px, y px, visibility) or None
    kp: list          # (17, 3) H36M joints (x px, y px, confidence; outside the image: missing) or None
    appearance: list  # (flex.people.appearance.N_FEATURES,) descriptor, NaN for an empty slot


def detect_frames(model, frames: Iterable[np.ndarray], n_people: int, margin: float = 0.25,
                  find: Callable | None = None) -> Iterator[FrameDetections]:
    """The per-frame detection loop: BlazePose (``model``, :class:`BlazePose`) on each BGR
    frame of ``frames``, yielding its :class:`FrameDetections`. The people are found by
    :func:`track_frame` in crops around their previous detections (slots kept from frame to
    frame); ``find(model, img, t) -> list of n_people (33, 3) or None`` replaces that search
    (the evaluator's oracle boxes)."""
    prev = [None] * n_people
    for t, img in enumerate(frames):
        H, W = img.shape[:2]
        if find is None:
            lms = track_frame(model, img, prev, margin)
            prev = lms
        else:
            lms = find(model, img, t)
        yield FrameDetections(landmarks=lms, kp=[None if lm is None else to_h36m_image(lm, W, H) for lm in lms],
                              appearance=frame_appearance(img, lms))


def blazepose_offsets():
    """Where BlazePose puts its 17 keypoints relative to the rig's joints, (17, 3) metres in
    bone frames (:mod:`geometry.keypoints`): measured on the calibration renders and stored
    with the simulated detector's calibrated profile (``synth.detector_sim``). FLEX + fit
    matches these keypoints rather than the joints (``flex.fit.FitConfig.keypoint_offsets``)."""
    return keypoint_offsets("calibrated")
