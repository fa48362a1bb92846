"""The evaluator's real 2D detector on rendered sequences: BlazePose in tracked crops
(:mod:`flex.people.detector`) on every view of a sequence folder, labelled for scoring and cached.

``python -m eval.run ROOT --detector mediapipe [--boxes tracks|oracle]``

The per-frame detection loop is :func:`flex.people.detector.detect_frames`, the one
``flex.video`` runs on your own videos; this module adds what only a rendered sequence has:

Person regions (``boxes``):

``"tracks"`` (default, uses no ground truth): the crops follow each person from frame to
    frame (:func:`flex.people.detector.track_frame`).
``"oracle"``: the box and the other people's pixels come from the renderer's instance masks
    (``masks/cam{c}.npz``); an *oracle-box* mode, labelled as such in the report: it
    measures the pose network alone, with perfect person detection and segmentation.

Output: (S, C, T, 17, 3) x px, y px, confidence, the format of
:func:`synth.detector_sim.simulate_detections` (NaN and confidence 0 where missing; joints
outside the image are missing). Rows are in ground-truth subject order: in oracle mode the
mask id; in tracks mode each frame's detections are labelled with the subject whose true
2D joints (``gt.npz``) the detection matches (:func:`_label_by_pose`), for scoring only (the
evaluator shuffles the rows before its own tracker sees them). Each detection's appearance
descriptor (:mod:`flex.people.appearance`) is kept beside it.

Detections are cached per sequence in ``detections_mediapipe_<boxes>.npz`` beside the
sequence's files when that folder is writable, otherwise in ``<cache_dir>/<sequence>/``;
a cache whose parameters match is reused (re-scoring never re-runs the detector).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from flex.people import appearance as A
from flex.people import detector as PD
from flex.people.detector import BlazePose
from geometry.files import atomic_file
from synth.io import is_writable

BOX_MODES = ("tracks", "oracle")
CACHE_VERSION = 2  # 2: appearance descriptors (flex.people.appearance) stored with the detections


class NoViews(ValueError):
    """The sequence has no rendered views (labels only)."""


def has_views(seq_dir, n_cams: int) -> bool:
    """The sequence was rendered: every camera has its video and its instance masks."""
    seq_dir = Path(seq_dir)
    return all((seq_dir / "views" / f"cam{c}.mp4").is_file() and (seq_dir / "masks" / f"cam{c}.npz").is_file()
               for c in range(n_cams))


def _oracle_frame(model, img, mask, S, margin):
    """One frame of the oracle mode: box and other people's pixels from the instance mask."""
    dets = [None] * S
    for s in range(S):
        own = mask == s + 1
        if not own.any():
            continue
        ys, xs = np.nonzero(own)
        grey = (mask > 0) & ~own
        dets[s] = PD.run_crop(model, img, (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1), grey, margin)
    return dets


def _label_by_pose(kps, joints2d_t, S):
    """Tracks mode: which ground-truth subject each detection is (for scoring only): the
    one whose true 2D joints it matches, one-to-one and greedily (best match first) on the
    median distance of the detected joints (17 H36M joints, ``kps`` per slot or None) to
    each subject's. (The instance mask under the detected pelvis, used before, mislabels a
    detection of the person behind when two people overlap in a view.) ``joints2d_t``
    (S, 17, 2) px. Returns {slot: subject}."""
    slots = [k for k, kp in enumerate(kps) if kp is not None]
    if not slots:
        return {}
    cost = np.full((len(slots), S), 1e9)
    for i, k in enumerate(slots):
        kp = kps[k]
        for s in range(S):
            d = np.linalg.norm(kp[:, :2] - joints2d_t[s], axis=-1)
            d = d[np.isfinite(d)]
            if d.size:
                cost[i, s] = float(np.median(d))
    # greedy, best match first: a detection that fits a subject well takes it before a poor
    # one competes (the Hungarian sum can hand a good detection to the wrong subject to
    # place a ghost)
    out = {}
    while len(out) < min(len(slots), S):
        i, s = np.unravel_index(int(np.argmin(cost)), cost.shape)
        out[slots[i]] = int(s)
        cost[i, :] = np.inf
        cost[:, s] = np.inf
    return out


def _frames(cap, T: int):
    """Up to T frames of an open video; stops at the first unreadable one."""
    for _ in range(T):
        ok, img = cap.read()
        if not ok:
            return
        yield img


def run_sequence(seq_dir, S: int, C: int, T: int, boxes: str = "tracks", margin: float = 0.25,
                 progress=None) -> tuple[np.ndarray, dict]:
    """Run BlazePose on every view of a rendered sequence folder.

    Returns ``kp`` (S, C, T, 17, 3) in ground-truth subject order and an info dict with the
    raw 33 landmarks (``landmarks`` (S, C, T, 33, 3)), the appearance of every detection
    (``appearance`` (S, C, T, flex.people.appearance.N_FEATURES), NaN where not detected)
    and timings."""
    import cv2
    if boxes not in BOX_MODES:
        raise ValueError(f"boxes must be one of {BOX_MODES}, got {boxes!r}")
    seq_dir = Path(seq_dir)
    if not has_views(seq_dir, C):
        raise NoViews(f"{seq_dir.name} has no rendered views (labels only); --detector mediapipe needs views/cam*.mp4 and masks/cam*.npz")
    with np.load(seq_dir / "gt.npz") as z:
        joints2d = z["joints2d"]  # (S, C, T, 17, 2), to label the detections for scoring
    model = BlazePose()
    kp = np.full((S, C, T, 17, 3), np.nan)
    kp[..., 2] = 0.0
    lms = np.full((S, C, T, 33, 3), np.nan)
    app = np.full((S, C, T, A.N_FEATURES), np.nan, np.float32)
    t_start = time.perf_counter()
    n_vf = n_unread = 0
    try:
        for c in range(C):
            cap = cv2.VideoCapture(str(seq_dir / "views" / f"cam{c}.mp4"))
            with np.load(seq_dir / "masks" / f"cam{c}.npz") as z:
                masks = z["mask"]
            find = None if boxes == "tracks" else (lambda model, img, t: _oracle_frame(model, img, masks[t], S, margin))
            n_read = 0
            for t, fr in enumerate(PD.detect_frames(model, _frames(cap, T), S, margin, find=find)):
                if boxes == "oracle":
                    label = {s: s for s in range(S) if fr.landmarks[s] is not None}
                else:
                    label = _label_by_pose(fr.kp, joints2d[:, c, t], S)
                for k, s in label.items():
                    lms[s, c, t] = fr.landmarks[k]
                    kp[s, c, t] = fr.kp[k]
                    app[s, c, t] = fr.appearance[k]
                n_vf += 1
                n_read = t + 1
                if progress is not None:
                    progress(1)
            cap.release()
            if n_read < T:  # a short or damaged video: the remaining frames stay missing
                n_unread += T - n_read
                if progress is not None:
                    progress(T - n_read)
    finally:
        model.close()
    total = time.perf_counter() - t_start
    info = {"boxes": boxes, "margin": margin, "n_view_frames": n_vf, "n_model_calls": model.n_calls,
            "n_model_failures": model.n_failures, "n_unreadable_frames": n_unread,
            "total_s": total, "model_s": model.seconds,
            "ms_per_view_frame": 1000 * total / max(n_vf, 1), "ms_per_crop": 1000 * model.seconds / max(model.n_calls, 1),
            "landmarks": lms, "appearance": app}
    return kp, info


# --- cache ---------------------------------------------------------------------------------------
def cache_name(boxes: str) -> str:
    return f"detections_mediapipe_{boxes}.npz"


def _params(seq_dir: Path, S, C, T, boxes, margin) -> dict:
    vids = [seq_dir / "views" / f"cam{c}.mp4" for c in range(C)]
    return {"cache_version": CACHE_VERSION, "mediapipe": PD.MEDIAPIPE_VERSION, "model_complexity": PD.MODEL_COMPLEXITY,
            "boxes": boxes, "margin": margin, "shape": [S, C, T], "grey": PD.GREY, "shrink": PD.SHRINK,
            "duplicate_tol": PD.DUPLICATE_TOL, "ghost_share": PD.GHOST_SHARE,
            "mapping": {"spine": PD.SPINE_FRAC, "neck": PD.NECK_FRAC, "head": PD.HEAD_RAISE},
            "video_bytes": [v.stat().st_size if v.is_file() else -1 for v in vids]}


def _load(path: Path, params: dict):
    try:
        with np.load(path) as z:
            if json.loads(str(z["params"])) != params:
                return None
            info = json.loads(str(z["info"]))
            info["landmarks"] = z["landmarks"]
            info["appearance"] = z["appearance"]
            return z["kp"], info
    except (OSError, ValueError, KeyError):
        return None


def _save(path: Path, kp, info, params):
    meta = {k: v for k, v in info.items() if k not in ("landmarks", "appearance")}
    with atomic_file(path) as f:
        np.savez_compressed(f, kp=kp, landmarks=info["landmarks"], appearance=info["appearance"],
                            params=json.dumps(params, sort_keys=True), info=json.dumps(meta))


def detect_sequence(seq_dir, S: int, C: int, T: int, boxes: str = "tracks", cache_dir=None,
                    margin: float = 0.25, progress=None) -> tuple[np.ndarray, dict]:
    """Cached :func:`run_sequence`. The cache lives beside the sequence's files when that
    folder is writable, else in ``cache_dir/<sequence name>/``; both places are read.
    ``info`` gains ``cache`` (the file) and ``cached`` (True when nothing was run)."""
    seq_dir = Path(seq_dir)
    if not has_views(seq_dir, C):
        raise NoViews(f"{seq_dir.name} has no rendered views (labels only); --detector mediapipe needs views/cam*.mp4 and masks/cam*.npz")
    params = json.loads(json.dumps(_params(seq_dir, S, C, T, boxes, margin), sort_keys=True))
    places = [seq_dir / cache_name(boxes)]
    if cache_dir is not None:
        places.append(Path(cache_dir) / seq_dir.name / cache_name(boxes))
    for p in places:
        if p.is_file():
            hit = _load(p, params)
            if hit is not None:
                kp, info = hit
                return kp, info | {"cache": str(p), "cached": True}
    kp, info = run_sequence(seq_dir, S, C, T, boxes=boxes, margin=margin, progress=progress)
    target = places[0] if is_writable(seq_dir) else (places[1] if len(places) > 1 else None)
    if target is not None:
        _save(target, kp, info, params)
    return kp, info | {"cache": None if target is None else str(target), "cached": False}
