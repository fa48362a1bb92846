"""Appearance of a detected person: colour histograms of its clothing in a rendered frame.

Two people in one scene wear different clothes (``synth.outfit``), so the colours under a
detected body tell them apart where their poses do not (crossing, overlapping, one missed
for a few frames). Used by the robust per-view tracker and as a cue of the camera-free
cross-view association (:mod:`flex.people.tracking`, :mod:`flex.people.association`);
sequences without video have no appearance and those steps fall back to poses alone.

Descriptor (:func:`describe`, ``N_FEATURES`` = 2 x 28 floats): for the *upper* body (torso
quadrilateral and arms) and the *lower* body (hips and legs) of the detection, drawn as
capsules around its 2D landmarks (minus the other people's bodies, which would mix their
colours in), a histogram of the pixels in HSV: 12 hue x 2 saturation bins for coloured
pixels (saturation and value >= 40 of 255), softened over neighbouring hues, plus 4 value
bins for grey/black/white ones; each part sums to 1 (NaN when the part has fewer than
``MIN_PIXELS`` pixels). Distance (:func:`distance`): the Hellinger distance of the parts
both descriptors have, averaged, in [0, 1].
"""
from __future__ import annotations

import numpy as np

from geometry.detections import torso_length_px

HUE_BINS, SAT_BINS, GREY_BINS = 12, 2, 4
PART_BINS = HUE_BINS * SAT_BINS + GREY_BINS
PARTS = ("upper", "lower")
N_FEATURES = len(PARTS) * PART_BINS
MIN_PIXELS = 30
#: a pixel is "coloured" with saturation and value at least this (0..255)
CHROMA_MIN = 40


def part_histogram(hsv_pixels: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 HSV pixels (OpenCV: H 0..179) -> (PART_BINS,) histogram summing to 1
    (NaN if fewer than MIN_PIXELS pixels)."""
    px = np.asarray(hsv_pixels).reshape(-1, 3).astype(np.int32)
    if len(px) < MIN_PIXELS:
        return np.full(PART_BINS, np.nan)
    h, s, v = px[:, 0], px[:, 1], px[:, 2]
    col = (s >= CHROMA_MIN) & (v >= CHROMA_MIN)
    hb = np.minimum(h[col] * HUE_BINS // 180, HUE_BINS - 1)
    sb = np.minimum((s[col] - CHROMA_MIN) * SAT_BINS // (256 - CHROMA_MIN), SAT_BINS - 1)
    chroma = np.bincount(hb * SAT_BINS + sb, minlength=HUE_BINS * SAT_BINS).reshape(HUE_BINS, SAT_BINS).astype(float)
    # soften the hue bins (circular): a colour on a bin edge should not flip bins between views
    chroma = 0.5 * chroma + 0.25 * (np.roll(chroma, 1, 0) + np.roll(chroma, -1, 0))
    grey = np.bincount(np.minimum(v[~col] * GREY_BINS // 256, GREY_BINS - 1), minlength=GREY_BINS).astype(float)
    hist = np.concatenate([chroma.ravel(), grey])
    return hist / hist.sum()


def describe(img_bgr: np.ndarray, parts: dict, exclude=None) -> np.ndarray:
    """(N_FEATURES,) descriptor of one person in one frame.

    Args:
        img_bgr: (H, W, 3) uint8 frame.
        parts: {"upper": (H, W) bool, "lower": (H, W) bool} the person's body parts.
        exclude: optional (H, W) bool, pixels to leave out (the other people's bodies).
    """
    import cv2
    hsv = cv2.cvtColor(img_bgr, cv2.COLOR_BGR2HSV)
    out = []
    for name in PARTS:
        m = parts[name] if exclude is None else parts[name] & ~exclude
        out.append(part_histogram(hsv[m]))
    return np.concatenate(out)


def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hellinger distance between descriptors, broadcast over leading axes:
    (..., N_FEATURES) x (..., N_FEATURES) -> (...), in [0, 1], averaged over the parts both
    have; NaN where they share no part."""
    a = np.asarray(a, float).reshape(np.shape(a)[:-1] + (len(PARTS), PART_BINS))
    b = np.asarray(b, float).reshape(np.shape(b)[:-1] + (len(PARTS), PART_BINS))
    with np.errstate(invalid="ignore"):
        bc = np.sqrt(np.clip(a, 0, None) * np.clip(b, 0, None)).sum(-1)  # Bhattacharyya coefficient per part
        d = np.sqrt(np.clip(1.0 - bc, 0.0, 1.0))
    ok = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
    n = ok.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(ok, d, 0.0).sum(-1) / n, np.nan)


def merge(mean: np.ndarray, new: np.ndarray, rate: float) -> np.ndarray:
    """Running appearance of a track: ``(1 - rate) mean + rate new`` per part; a part missing
    on either side keeps the other side's value."""
    mean, new = np.asarray(mean, float), np.asarray(new, float)
    out = np.where(np.isfinite(mean), np.where(np.isfinite(new), (1 - rate) * mean + rate * new, mean), new)
    return out


def median_descriptor(feats: np.ndarray) -> np.ndarray:
    """(T, N_FEATURES) descriptors over time (NaN rows allowed) -> (N_FEATURES,) their
    per-bin median, renormalised per part (NaN parts where no frame has them)."""
    f = np.asarray(feats, float).reshape(-1, len(PARTS), PART_BINS)
    out = np.full((len(PARTS), PART_BINS), np.nan)
    for p in range(len(PARTS)):
        rows = f[:, p][np.isfinite(f[:, p]).all(-1)]
        if len(rows):
            m = np.median(rows, axis=0)
            out[p] = m / max(m.sum(), 1e-12)
    return out.ravel()


# --- body masks from 2D joints, and the descriptors of everybody in a frame ----------------------
def limb_masks(xy: np.ndarray, ok: np.ndarray, quad, capsules: dict, torso: float, shape) -> dict:
    """{part: (H, W) bool}: for each part of ``capsules`` ({part: ((joint chain, radius /
    torso length), ...)}) the capsules drawn through the chain's joints that ``ok`` marks,
    sized by ``torso`` px; the quadrilateral of the joints ``quad`` filled into "upper".
    Shared by the BlazePose (33 landmarks) and the 17-joint masks."""
    import cv2
    out = {}
    for part, caps in capsules.items():
        m = np.zeros(shape[:2], np.uint8)
        if part == "upper":
            cv2.fillConvexPoly(m, cv2.convexHull(np.round(xy[list(quad)]).astype(np.int32)), 1)
        for chain, r in caps:
            chain = [j for j in chain if ok[j]]
            if len(chain) >= 2:
                cv2.polylines(m, [np.round(xy[chain]).astype(np.int32)], False, 1,
                              thickness=max(1, int(round(2 * r * torso))), lineType=cv2.LINE_8)
        out[part] = m.astype(bool)
    return out


def frame_descriptors(img_bgr: np.ndarray, parts: list) -> list:
    """Descriptors of every person in one frame: ``parts`` lists each person's part masks
    (a dict, "upper" and "lower" described, every entry counted as body) or None; each
    person is described without the other people's bodies. Returns (N_FEATURES,) arrays
    (NaN for None)."""
    whole = [None if p is None else np.logical_or.reduce(list(p.values())) for p in parts]
    out = []
    for k, p in enumerate(parts):
        if p is None:
            out.append(np.full(N_FEATURES, np.nan))
            continue
        others = np.zeros(img_bgr.shape[:2], bool)
        for j, w in enumerate(whole):
            if j != k and w is not None:
                others |= w
        out.append(describe(img_bgr, p, exclude=others))
    return out


# --- appearance for detectors that give 17 H36M joints only (simulated, exact 2D) ------------
#: (H36M joint chain, capsule radius / torso length) for the 17-joint body masks
_H36M_CAPSULES = {
    "upper": (((11, 12, 13), 0.11), ((14, 15, 16), 0.11), ((11, 14), 0.12)),
    "lower": (((4, 5, 6), 0.16), ((1, 2, 3), 0.16), ((1, 4), 0.2)),
}


def h36m_part_masks(kp: np.ndarray, shape) -> dict | None:
    """{"upper", "lower"} boolean (H, W) masks of a person from 17 H36M joints (x px, y px,
    conf): the torso quadrilateral and capsules along the limbs, sized by the
    pelvis-thorax length (as :func:`flex.people.detector.body_part_masks` does from
    BlazePose's 33 landmarks). None if the hips and shoulders are not all detected."""
    ok = (np.nan_to_num(kp[:, 2]) > 0) & np.isfinite(kp[:, :2]).all(-1)
    if not ok[[1, 4, 11, 14]].all():
        return None
    xy = kp[:, :2]
    torso = max(torso_length_px(xy, (11, 14), (1, 4)), 4.0)
    return limb_masks(xy, ok, (11, 14, 1, 4), _H36M_CAPSULES, torso, shape)


def sequence_appearance(seq_dir, kp, progress=None) -> np.ndarray:
    """Appearance descriptors (S, C, T, N_FEATURES) of 17-joint detections ``kp``
    (S, C, T, 17, 3, in the caller's person order; the evaluator's: the true identities) from
    a rendered sequence's views (``views/cam{c}.mp4``); NaN where a person is not detected or
    a frame is unreadable.
    The other people's bodies are left out of each person's pixels."""
    import cv2
    from pathlib import Path
    kp = np.asarray(kp, float)
    S, C, T = kp.shape[:3]
    out = np.full((S, C, T, N_FEATURES), np.nan, np.float32)
    for c in range(C):
        cap = cv2.VideoCapture(str(Path(seq_dir) / "views" / f"cam{c}.mp4"))
        for t in range(T):
            ok, img = cap.read()
            if progress is not None:
                progress(1)
            if not ok:
                continue
            out[:, c, t] = frame_descriptors(img, [h36m_part_masks(kp[s, c, t], img.shape) for s in range(S)])
        cap.release()
    return out
