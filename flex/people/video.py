"""FLEX on your own videos: several uncalibrated videos of one or two people -> 3D motion.

    python -m flex.video cam0.mp4 cam1.mp4 [...] --out motion/ [--people 2] [--offsets 0 12 ...]
                         [--no-refine] [--weights W.pt] [--overwrite] [--calib CALIB]

No ground truth anywhere: BlazePose in tracked crops per video
(:func:`flex.people.detector.detect_frames`, with appearance), the robust per-view tracker
and the camera-free cross-view association (:mod:`flex.people.reconstruct`: one assignment
for the whole clip, :func:`flex.people.tracking.associate_views` on FLEX consistency,
motion and appearance, :func:`flex.people.association.association_cues`), then FLEX per
person (with the multi-view 2D fit unless ``--no-refine``; the fit matches BlazePose's own
keypoints, a measured offset from each joint, as the evaluator does:
:func:`flex.people.detector.blazepose_offsets`). The evaluator runs the same detection loop,
trackers and stages on rendered sequences (``eval.pipeline``; for two people it associates
per frame, :mod:`flex.people.association`).

Videos: 1 to 8 (``flex.api.MAX_VIEWS``), any resolution each. Start times: ``--offsets``
gives, per video, the frames to skip at its start so that frame 0 of every video is the
same instant (in that video's own frames); the common length is the shortest remainder.
Frame rates may differ: each video is detected and tracked at its own rate and its 2D is
resampled to the output rate (``--fps``, default the first video's, :func:`resample_tracks`).
``--offsets auto`` (videos of one rate) finds the offsets
from the 2D motion (:func:`align_offsets`: the lag, up to 3 s, that best correlates each
view's pose speed with view 0's) and reports how sure it is; when it is not sure
(:data:`MIN_ALIGN_CONFIDENCE`) it refuses rather than reconstruct from misaligned views.
Measured: exact 2D of every scene aligns; BlazePose 2D of a boxing test sequence did not
(the refusal case), so give ``--offsets`` for real footage when you can.

Output (``--out``, written to a temporary folder and renamed into place when complete):
``person{k}.bvh`` (our rig, Blender-importable, the motion in view 0's upright frame),
``person{k}.npz`` (joints3d per view (K, T, 17, 3) m, rotations (T, 20, 4), bones (10,),
contacts (T, 2), root_rotations, view_mask, the tracked 2D kp2d (K, T, 17, 3)),
``overlay.mp4`` (the videos side by side, each person's tracked 2D in its own colour) and
``summary.json`` (inputs, offsets, frames, people found per view, timings).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import flex
from flex.api import MAX_VIEWS, RECEPTIVE_FIELD
from flex.fit import FitConfig
from geometry.calibration import CalibrationError, read_calibration
from geometry.detections import detected_person, pelvis_distance_median_px
from geometry.files import atomic_folder
from geometry.progress import progress_bar
from geometry.skeleton import H36M_PARENTS

from . import calibrated as CAL
from . import detector as D
from . import reconstruct as PR
from .appearance import N_FEATURES

MAX_PEOPLE = 2
#: colours (BGR) of person 0 and 1 in the overlay
COLOURS = ((0, 200, 255), (255, 80, 200))


class VideoError(ValueError):
    """A bad input video or option; the message names the file and the problem."""


@dataclass
class VideoInfo:
    path: Path
    n_frames: int
    fps: float
    width: int
    height: int


def probe(path) -> VideoInfo:
    """Frames, frame rate and size of a video; VideoError when missing or unreadable."""
    import cv2
    p = Path(path)
    if not p.is_file():
        raise VideoError(f"{p}: no such video file")
    cap = cv2.VideoCapture(str(p))
    try:
        if not cap.isOpened():
            raise VideoError(f"{p}: not a readable video (OpenCV cannot open it)")
        n = 0
        while cap.grab():  # count decodable frames (the header's count can lie)
            n += 1
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    if n < 2:
        raise VideoError(f"{p}: {n} readable frame(s); at least 2 are needed")
    if not fps > 0:
        raise VideoError(f"{p}: the video does not say its frame rate")
    return VideoInfo(p, n, fps, w, h)


def detect_video(info: VideoInfo, n_people: int, offset: int, n_frames: int, margin: float = 0.25,
                 progress=None) -> tuple[list, list, dict]:
    """BlazePose in tracked crops on frames ``offset .. offset + n_frames - 1`` of one video.

    Returns per frame the (N_t, 17, 3) detections (x px, y px, confidence; people with >= 4
    joints), their (N_t, F) appearance descriptors, and timings."""
    import cv2
    model = D.BlazePose()
    dets, feats = [], []
    t0 = time.perf_counter()
    cap = cv2.VideoCapture(str(info.path))

    def frames():
        for _ in range(offset):
            cap.grab()
        for t in range(n_frames):
            ok, img = cap.read()
            if not ok:
                raise VideoError(f"{info.path}: frame {offset + t} cannot be read")
            yield img

    try:
        for fr in D.detect_frames(model, frames(), n_people, margin):
            rows = [k for k, kp in enumerate(fr.kp) if kp is not None and detected_person(kp)]
            dets.append(np.array([fr.kp[k] for k in rows], float).reshape(-1, 17, 3))
            feats.append(np.array([fr.appearance[k] for k in rows], float).reshape(len(rows), N_FEATURES))
            if progress is not None:
                progress(1)
    finally:
        cap.release()
        model.close()
    return dets, feats, {"seconds": time.perf_counter() - t0, "model_calls": model.n_calls}


#: automatic alignment searches lags up to this many seconds (and a third of the shortest video)
MAX_LAG_S = 3.0
#: --offsets auto refuses (asks for --offsets) when a view's correlation margin is below
#: this: on exact 2D of the three scenes the right lags came with margins 0.08-0.60; on
#: BlazePose 2D of a rendered boxing test sequence, with 10 / 4 frames cut from two views,
#: the lags found were wrong and their margins 0.01-0.05
MIN_ALIGN_CONFIDENCE = 0.05


def motion_signal(tracks: np.ndarray) -> np.ndarray:
    """(T,) how fast the 2D poses of one view move: per frame, the mean over tracked people
    and joints of the joint displacement to the next frame over that person's 2D body size
    (root-relative, so camera pans do not count); 0 where nobody is seen in both frames.
    tracks: (P, T, 17, 3) x px, y px, confidence (NaN / 0 missing)."""
    xy = np.where((np.nan_to_num(tracks[..., 2]) > 0)[..., None], tracks[..., :2], np.nan)
    rel = xy - xy[:, :, :1]
    size = pelvis_distance_median_px(xy, axis=(1, 2), include_pelvis=True)     # (P,)
    d = np.linalg.norm(np.diff(rel, axis=1), axis=-1) / np.maximum(size, 1e-6)[:, None, None]
    with np.errstate(all="ignore"):
        sig = np.nanmean(d, axis=(0, 2))                                          # (T-1,)
    sig = np.nan_to_num(np.append(sig, sig[-1:] if len(sig) else 0.0))
    return sig


def align_offsets(signals: list, max_lag: int) -> tuple[list, list]:
    """Frame offsets that start every view at the same instant, from their motion signals.

    For view c > 0 the lag l (|l| <= max_lag) maximising the normalised correlation of
    view 0's signal at t with view c's at t + l; offsets = lags shifted to be >= 0.
    Returns (offsets, confidence per view): view 0's confidence is 1; view c's is the
    margin of its best correlation over the best one more than 3 frames from it (0: no
    clear peak)."""
    def z(x):
        return (x - x.mean()) / max(x.std(), 1e-9)
    ref = z(np.asarray(signals[0], float))
    lags, conf = [0], [1.0]
    for sig in signals[1:]:
        s = z(np.asarray(sig, float))
        cand = range(-max_lag, max_lag + 1)
        corr = []
        for lag in cand:
            a, b = (ref[:len(ref) - lag], s[lag:]) if lag >= 0 else (ref[-lag:], s[:len(s) + lag])
            n = min(len(a), len(b))
            corr.append(float(np.mean(z(a[:n]) * z(b[:n]))) if n >= 8 else -np.inf)
        corr = np.array(corr)
        k = int(np.argmax(corr))
        far = np.abs(np.arange(len(corr)) - k) > 3
        second = corr[far].max() if far.any() else -np.inf
        lags.append(list(cand)[k])
        conf.append(round(float(corr[k] - second), 3) if np.isfinite(second) else 0.0)
    m = min(lags)
    return [lag - m for lag in lags], conf


def resample_tracks(tracks: np.ndarray, feats: np.ndarray, src_fps: float, fps: float, n_out: int):
    """Tracks (P, N, 17, 3) and their features (P, N, F) at ``src_fps`` -> ``n_out`` frames
    at ``fps``: output frame k is source time k * src_fps / fps; x, y linear between the
    two source frames when both have the joint (confidence: the smaller), else the nearer
    one within half a source frame, else missing; features from the nearer frame."""
    x = np.arange(n_out) * (src_fps / fps)
    N = tracks.shape[1]
    i0 = np.clip(np.floor(x + 1e-9).astype(int), 0, N - 1)
    i1 = np.minimum(i0 + 1, N - 1)
    w = np.clip(x - i0, 0.0, 1.0)
    a, b = tracks[:, i0], tracks[:, i1]
    ok_a, ok_b = np.nan_to_num(a[..., 2]) > 0, np.nan_to_num(b[..., 2]) > 0
    ww = w[None, :, None, None]
    both = (1 - ww) * a[..., :2] + ww * b[..., :2]
    near_b = (w >= 0.5)[None, :, None]
    nearest = np.where(near_b[..., None], b, a)
    ok_near = np.where(near_b, ok_b, ok_a)
    out = np.full(tracks.shape[:1] + (n_out, 17, 3), np.nan)
    out[..., 2] = 0.0
    lin = ok_a & ok_b
    out[lin] = np.concatenate([both, np.minimum(a[..., 2:], b[..., 2:])], axis=-1)[lin]
    only = ~lin & ok_near
    out[only] = nearest[only]
    f_near = np.where((w >= 0.5)[None, :, None], feats[:, i1], feats[:, i0])
    return out, f_near


def check_alignment(offsets, conf, paths) -> None:
    """VideoError unless every view's alignment margin reaches MIN_ALIGN_CONFIDENCE."""
    weak = [f"{Path(p).name} (offset {o}, margin {c:.3f})" for p, o, c in zip(paths, offsets, conf)
            if c < MIN_ALIGN_CONFIDENCE]
    if weak:
        raise VideoError(f"--offsets auto is not sure of {', '.join(weak)}: the 2D motion does not fix the lag "
                         f"(margin < {MIN_ALIGN_CONFIDENCE}); give the offsets with --offsets N N ...")


@dataclass
class VideoResult:
    infos: list
    offsets: list
    n_frames: int
    fps: float
    people: list = field(default_factory=list)        # per person: FlexOutput
    kp: list = field(default_factory=list)            # per person: (K, T, 17, 3) tracked 2D
    found_share: list = field(default_factory=list)   # per person: (K,) share of frames detected
    timings: dict = field(default_factory=dict)
    alignment: dict | None = None                     # --offsets auto: offsets found, confidence


def reconstruct_videos(paths, n_people: int = 2, offsets=None, refine: bool = True, weights=None,
                       progress: bool = True, out_fps: float | None = None) -> VideoResult:
    """Detect, track, associate and reconstruct (see the module docstring)."""
    paths = [Path(p) for p in paths]
    if not 1 <= len(paths) <= MAX_VIEWS:
        raise VideoError(f"give 1 to {MAX_VIEWS} videos, got {len(paths)}")
    if not 1 <= n_people <= MAX_PEOPLE:
        raise VideoError(f"--people must be 1 or 2, got {n_people}")
    auto = offsets == "auto" or offsets == ["auto"]
    if auto:
        offsets = [0] * len(paths)
    else:
        try:
            offsets = [0] * len(paths) if offsets is None else [int(o) for o in offsets]
        except (TypeError, ValueError):
            raise VideoError(f"--offsets takes 'auto' or one frame count per video, got {offsets}") from None
    if len(offsets) != len(paths) or any(o < 0 for o in offsets):
        raise VideoError(f"--offsets needs one frame count >= 0 per video ({len(paths)}), got {offsets}")
    infos = [probe(p) for p in paths]
    fps = infos[0].fps if out_fps is None else float(out_fps)
    if not 1.0 <= fps <= 240.0:
        raise VideoError(f"--fps must be in 1..240, got {fps:g}")
    same_rate = all(abs(i.fps / fps - 1) <= 0.001 for i in infos)
    if auto and not same_rate:
        raise VideoError("--offsets auto needs videos of one frame rate (and --fps equal to it); got "
                         + ", ".join(f"{i.path.name} {i.fps:g}" for i in infos) + "; give --offsets per video")
    # the common time span at the output rate; each video is read at its own rate over it
    span_s = min((i.n_frames - o) / i.fps for i, o in zip(infos, offsets))
    T = int(np.floor(span_s * fps + 1e-6)) if not same_rate else min(i.n_frames - o for i, o in zip(infos, offsets))
    if T < RECEPTIVE_FIELD:
        raise VideoError(f"after the offsets the videos share {max(T, 0)} frames; FLEX needs at least {RECEPTIVE_FIELD}")
    model = flex.load(weights)
    t0 = time.perf_counter()
    tracks, feats_t = [], []
    if auto:
        lengths = [i.n_frames for i in infos]
    else:  # native frames of each video covering the T output frames
        lengths = [min(i.n_frames - o, int(np.ceil((T - 1) * i.fps / fps - 1e-9)) + 1) for i, o in zip(infos, offsets)]
    bar = progress_bar(total=sum(lengths), desc="detecting people", unit="frame", disable=not progress)
    det_s = 0.0
    try:
        for info, off, n in zip(infos, offsets, lengths):
            dets, feats, di = detect_video(info, n_people, off, n, progress=bar.update)
            det_s += di["seconds"]
            v = PR.track([dets], [feats], n_people, tracker="robust")  # at the video's own rate
            tr, ft = v.tracks[0], v.features[0]
            if not same_rate:
                tr, ft = resample_tracks(tr, ft, info.fps, fps, T)
            tracks.append(tr)
            feats_t.append(ft)
    finally:
        bar.close()
    align = None
    if auto:
        max_lag = int(min(MAX_LAG_S * fps, min(lengths) // 3))
        offsets, conf = align_offsets([motion_signal(tr) for tr in tracks], max_lag)
        check_alignment(offsets, conf, paths)
        T = min(n - o for n, o in zip(lengths, offsets))
        if T < RECEPTIVE_FIELD:
            raise VideoError(f"the offsets found ({offsets}) leave {T} common frames; FLEX needs {RECEPTIVE_FIELD}")
        tracks = [tr[:, o:o + T] for tr, o in zip(tracks, offsets)]
        feats_t = [f[:, o:o + T] for f, o in zip(feats_t, offsets)]
        align = {"offsets": offsets, "confidence": conf, "max_lag_frames": max_lag}
    res = VideoResult(infos=infos, offsets=offsets, n_frames=T, fps=fps)
    res.alignment = align
    t1 = time.perf_counter()
    # one assignment for the whole clip (this command's association since it was written; the
    # evaluator's per-frame association of two people is per_frame=True)
    subjects = PR.associate(model, tracks, feats_t, per_frame=False).people
    t2 = time.perf_counter()
    # BlazePose's keypoints are not the rig's joints: the fit matches its measured keypoints
    fit = FitConfig(keypoint_offsets=D.blazepose_offsets())
    for k, kp in enumerate(subjects):
        out = PR.reconstruct_person(model, kp, refine=refine, fit=fit)
        if out is None:
            raise VideoError(f"person {k} was never found in any video (asked for --people {n_people}); "
                             "try --people 1")
        res.people.append(out)
        res.kp.append(kp)
        res.found_share.append(detected_person(kp).mean(axis=1))  # (K,)
    res.timings = {"detect_s": round(det_s, 2), "track_s": round(t1 - t0 - det_s, 2),
                   "associate_s": round(t2 - t1, 2), "reconstruct_s": round(time.perf_counter() - t2, 2)}
    return res


def _overlay(res: VideoResult, path: Path, max_width: int = 1920) -> None:
    """The videos side by side (each scaled to a common height), each person's 2D drawn."""
    import cv2
    K = len(res.infos)
    h = min(i.height for i in res.infos)
    widths = [int(round(i.width * h / i.height)) for i in res.infos]
    scale = min(1.0, max_width / sum(widths))
    hh, ws = int(h * scale) // 2 * 2, [int(w * scale) // 2 * 2 for w in widths]
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), res.fps, (sum(ws), hh))
    caps = [cv2.VideoCapture(str(i.path)) for i in res.infos]
    try:
        for cap, off in zip(caps, res.offsets):
            for _ in range(off):
                cap.grab()
        last = [None] * K
        pos = [-1] * K  # native frame index last read, per view
        for t in range(res.n_frames):
            tiles = []
            for c in range(K):
                want = int(round(t * res.infos[c].fps / res.fps))  # the view's own frame at this instant
                while pos[c] < want:
                    ok, frame = caps[c].read()
                    pos[c] += 1
                    if not ok:
                        break
                    last[c] = frame
                img = last[c].copy() if last[c] is not None else np.zeros((res.infos[c].height, res.infos[c].width, 3), np.uint8)
                sx, sy = ws[c] / img.shape[1], hh / img.shape[0]
                img = cv2.resize(img, (ws[c], hh), interpolation=cv2.INTER_AREA)
                for k, kp in enumerate(res.kp):
                    p = kp[c, t]
                    ok_j = np.nan_to_num(p[:, 2]) > 0
                    xy = np.nan_to_num(p[:, :2]) * [sx, sy]
                    for j, par in enumerate(H36M_PARENTS):
                        if par >= 0 and ok_j[j] and ok_j[par]:
                            cv2.line(img, tuple(int(v) for v in xy[j]), tuple(int(v) for v in xy[par]),
                                     COLOURS[k % 2], 2, cv2.LINE_AA)
                cv2.putText(img, f"view {c}  frame {t}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                            cv2.LINE_AA)
                tiles.append(img)
            wr.write(np.concatenate(tiles, axis=1))
    finally:
        for cap in caps:
            cap.release()
        wr.release()


def write_outputs(res: VideoResult, out: Path, command: str = "", calibrated: dict | None = None) -> Path:
    """person{k}.bvh / .npz, overlay.mp4, summary.json into ``out`` (atomically); with
    ``calibrated`` (:func:`flex.people.calibrated.compare`) also its section of summary.json, calibrated.md
    and each person's reference as ``reference{k}.npz`` (joints3d_world (T, 17, 3) m)."""
    out = Path(out)
    with atomic_folder(out) as tmp:
        for k, o in enumerate(res.people):
            o.to_bvh(tmp / f"person{k}.bvh", fps=res.fps)
            np.savez_compressed(tmp / f"person{k}.npz", joints3d=o.joints3d, rotations=o.rotations, bones=o.bones,
                                contacts=o.contacts, root_rotations=o.root_rotations, view_mask=o.view_mask,
                                kp2d=res.kp[k], root_depth_over_focal=o.root_depth_over_focal, fps=res.fps)
        _overlay(res, tmp / "overlay.mp4")
        summary = {"command": command, "videos": [str(i.path) for i in res.infos], "offsets": res.offsets,
                   "alignment": res.alignment,
                   "fps": res.fps, "n_frames": res.n_frames, "refined": bool(res.people[0].refined),
                   "people": [{"found_share_per_view": [round(float(x), 3) for x in s]} for s in res.found_share],
                   "timings_s": res.timings,
                   "sizes": [[i.width, i.height] for i in res.infos]}
        if calibrated is not None:
            sec, refs = calibrated
            summary["calibrated"] = sec
            (tmp / "calibrated.md").write_text(CAL.report_md(sec))
            for k, X in enumerate(refs):
                np.savez_compressed(tmp / f"reference{k}.npz", joints3d_world=X)
        (tmp / "summary.json").write_text(json.dumps(summary, indent=1))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m flex.video", description=__doc__.split("\n")[0])
    p.add_argument("videos", nargs="+", help="1-8 videos of the same people at the same time, one per camera")
    p.add_argument("--out", required=True, help="output folder (created; refused if it exists, unless --overwrite)")
    p.add_argument("--people", type=int, default=2, help="people in the videos: 1 or 2 (default 2)")
    p.add_argument("--offsets", nargs="+", default=None, metavar="N|auto",
                   help="per video, frames to skip at its start so that all start at the same instant (default 0), "
                        "or 'auto': found from the 2D motion (the offsets and how sure are reported)")
    p.add_argument("--fps", type=float, default=None,
                   help="output frame rate (default: the first video's); videos at other rates are resampled")
    p.add_argument("--no-refine", action="store_true", help="the network alone (no multi-view 2D fit)")
    p.add_argument("--weights", default=None, help="FLEX weights (default: the bundled ones)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder written by flex.video")
    p.add_argument("--calib", default=None, metavar="CALIB",
                   help="your cameras' calibration (Pose2Sim/anipose .toml, Qualisys .qca.txt, EasyMocap folder, "
                        "cameras.npz): FLEX stays camera-free; adds a calibrated RANSAC triangulation of the same 2D, "
                        "FLEX vs it per view and an identity check (summary.json, calibrated.md)")
    a = p.parse_args(argv)
    out = Path(a.out)
    try:
        if not str(a.out).strip():
            raise VideoError("--out is empty; name the output folder, e.g. --out motion")
        if out.exists() and not (a.overwrite and (out / "summary.json").is_file()):
            raise VideoError(f"{out} exists; choose another --out" + (
                "" if not (out / "summary.json").is_file() else ", or pass --overwrite to replace it"))
        command = "python -m flex.video " + " ".join(shlex.quote(x) for x in (argv if argv is not None else sys.argv[1:]))
        cal = None
        if a.calib is not None:  # read and checked before any work
            cal = read_calibration(a.calib)
            CAL.match_views([Path(v).stem for v in a.videos], cal)  # one video per camera
        t0 = time.perf_counter()
        res = reconstruct_videos(a.videos, n_people=a.people, offsets=a.offsets, refine=not a.no_refine,
                                 weights=a.weights, out_fps=a.fps)
        calibrated = None
        if cal is not None:
            t1 = time.perf_counter()
            calibrated = CAL.compare(res.people, res.kp, cal, [i.path.stem for i in res.infos],
                                     [(i.width, i.height) for i in res.infos])
            res.timings["calibrated_s"] = round(time.perf_counter() - t1, 2)
        res.timings["total_s"] = round(time.perf_counter() - t0, 2)
        write_outputs(res, out, command, calibrated=calibrated)
    except CalibrationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (VideoError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ValueError as e:  # weights, shapes: one line
        print(f"error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    t = res.timings
    print(f"wrote {out}/: {len(res.people)} person(s), {len(res.infos)} views x {res.n_frames} frames in "
          f"{t['total_s']:.0f} s (detection {t['detect_s']:.0f} s, association {t['associate_s']:.0f} s, "
          f"reconstruction {t['reconstruct_s']:.0f} s)")
    if res.alignment is not None:
        print(f"  offsets found: {res.alignment['offsets']} frames (confidence per view, correlation margin: "
              f"{res.alignment['confidence']})")
    for k, s in enumerate(res.found_share):
        print(f"  person {k}: found in {', '.join(f'{100 * x:.0f}%' for x in s)} of the frames per view")
    if calibrated is not None:
        sec = calibrated[0]
        for k, pr in enumerate(sec["people"]):
            f = pr["flex_vs_reference"]
            print(f"  person {k} against the calibration: reference reprojects at a median {pr['reprojection_median_px']} px; "
                  f"FLEX vs it {f['mean_mpjpe_mm']} mm MPJPE, {f['mean_pa_mpjpe_mm']} mm PA-MPJPE (per view "
                  f"{f['mpjpe_mm']}); {res.timings['calibrated_s']:.1f} s; calibrated.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
