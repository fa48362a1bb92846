"""A user's own method scored from files: ``python -m eval.run ROOT --predictions DIR``.

DIR holds one ``<sequence folder name>.npz`` per sequence of ROOT (the format is in
docs/format.md, "Predictions"): the method's 3D joints, H36M-17 order, metres, either in the
sequence's world frame (``joints3d_world`` (P, T, 17, 3)) or in each camera's OpenCV frame
(``joints3d_cam`` (P, C, T, 17, 3)), NaN where the method has nothing; optional ``valid``
(P, T) or (P, C, T), ``identities`` ("ground_truth" | "unknown") and ``name``.

:func:`read_predictions` checks every file of every folder before any evaluation (one
:class:`PredictionError` line naming the file); :func:`attach` adds a folder's prediction to
each reconstructed subject of a :class:`eval.pipeline.SequenceResult` under
``preds["pred:<name>"]``, in the subject-centred frame every method is scored in, so the
report (eval.aggregate, eval.markdown, eval.plots) scores it like the built-in methods;
:func:`add_to_report` writes which files were used and how identities were matched. Nothing
in ROOT or DIR is written.
"""
from __future__ import annotations

import json
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from geometry.camera import camera_to_subject, world_to_camera_root_relative
from geometry.skeleton import H36M_JOINTS


#: report.json key prefix of a user's method: ``pred:<name>``
PREFIX = "pred:"
IDENTITIES = ("ground_truth", "unknown")
FORMS = {"joints3d_world": "world", "joints3d_cam": "cam"}
ACCEPTED_KEYS = ("joints3d_world", "joints3d_cam", "valid", "identities", "name")
N_JOINTS = len(H36M_JOINTS)
_NAME_MAX = 80
_BIG_COST = 1e12  # "never matched": a predicted subject with no frame in common with a person


class PredictionError(ValueError):
    """A predictions folder or file that cannot be scored; the message is one line."""


def is_prediction(key: str) -> bool:
    """Whether a report method key is a user's predictions (``pred:<name>``)."""
    return key.startswith(PREFIX)


def label(key: str) -> str:
    """How the report names a user's method: its name."""
    return key[len(PREFIX):] if is_prediction(key) else key


def method_folder(key: str) -> str:
    """The per-sequence export folder of a method (eval.export): the key itself for the
    built-in ones, ``pred-<name with only [A-Za-z0-9._+-]>`` for a user's."""
    if not is_prediction(key):
        return key
    return "pred-" + (re.sub(r"[^A-Za-z0-9._+-]+", "_", label(key)).strip("._") or "unnamed")


def scored_frames(sr, key: str) -> np.ndarray:
    """(C, T) bool: the view-frames of subject result ``sr`` that method ``key`` is scored on.

    Built-in methods: ``sr.present``, the view-frames our tracks detected the subject in (they
    only ever see our detections). A user's predictions: every view-frame of the ground-truth
    person, i.e. the whole sequence (the synthetic truth has every person in every frame).
    Their method never saw our detections, so restricting it to them would make its score
    depend on --detector, --tracker and --seed, hide its errors exactly where our detector
    also failed (the most occluded frames) and turn its coverage into "share of our
    detections"; this way its coverage is the share of the person's frames it predicted."""
    if is_prediction(key):
        return np.ones(np.shape(sr.present), bool)
    return sr.present


@dataclass
class PredictionFile:
    """One checked ``DIR/<sequence>.npz``: joints (P, T, 17, 3) world metres (form "world")
    or (P, C, T, 17, 3) camera-frame metres (form "cam"), NaN where missing; ``valid``
    (P, T) or (P, C, T) bool, or None (every frame)."""

    path: Path
    sequence: str
    form: str
    joints: np.ndarray
    identities: str
    name: str | None = None
    valid: np.ndarray | None = None

    @property
    def n_subjects(self) -> int:
        return int(self.joints.shape[0])

    def frames_ok(self) -> np.ndarray:
        """(P, T) (world, (P, C, T) with per-view ``valid``) or (P, C, T) (cam) bool: the
        frames with all 17 joints finite and not marked invalid."""
        ok = np.isfinite(self.joints).all(axis=(-1, -2))
        v = self.valid
        if v is None:
            return ok
        if ok.ndim == v.ndim:
            return ok & v
        return ok[:, None] & v if v.ndim > ok.ndim else ok & v[:, None]


@dataclass
class PredictionSet:
    """One ``--predictions DIR``: its method key, label and files by sequence name."""

    folder: Path
    name: str
    files: dict = field(default_factory=dict)      # sequence name -> PredictionFile
    missing: list = field(default_factory=list)    # ROOT's sequences without a file

    @property
    def key(self) -> str:
        return PREFIX + self.name


def sequence_shape(seq_dir: Path) -> dict:
    """What a prediction must match, read cheaply from meta.json: {"S", "C", "T"}, each None
    when meta.json does not say (the sequence is then checked when it is scored; an
    unreadable one is skipped by the evaluator with its reason)."""
    try:
        meta = json.loads((Path(seq_dir) / "meta.json").read_text())
    except (OSError, ValueError):
        return {"S": None, "C": None, "T": None}

    def count(k):
        v = meta.get(k)
        return len(v) if isinstance(v, list) else None
    try:
        T = int(meta.get("n_frames"))
    except (TypeError, ValueError):
        T = None
    return {"S": count("subjects"), "C": count("cameras"), "T": T}


def _scalar_string(z, key: str, where: str) -> str | None:
    if key not in z:
        return None
    v = z[key]
    if v.ndim != 0 or v.dtype.kind not in "US":
        raise PredictionError(f"{where}: {key} is an array of shape {v.shape} dtype {v.dtype}; expected one string "
                              f"(np.savez(..., {key}='...'))")
    s = v.item()
    return (s.decode("utf-8", "replace") if isinstance(s, bytes) else str(s)).strip()


def check_name(name: str, where: str) -> str:
    """A method name fit for report.json keys and report.md tables."""
    if not name or len(name) > _NAME_MAX or any(c in name for c in "|`") or not name.isprintable():
        raise PredictionError(f"{where}: method name {name!r} is not usable; expected 1-{_NAME_MAX} printable "
                              "characters without '|' or '`'")
    return name


def read_file(path: Path, sequence: str, shape: dict) -> PredictionFile:
    """Read and check one predictions file against its sequence's ``shape``
    (:func:`sequence_shape`). PredictionError (one line naming the file) when it is not
    readable or not in the format; np.load is called once."""
    where = f"predictions {path}"
    if not zipfile.is_zipfile(path):
        raise PredictionError(f"{where}: not a readable .npz archive (not a zip file); write it with "
                              "np.savez(path, joints3d_world=...)")
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = list(z.files)
            extra = [k for k in keys if k not in ACCEPTED_KEYS]
            if extra:
                raise PredictionError(f"{where}: unknown key(s) {', '.join(extra)}; accepted: {', '.join(ACCEPTED_KEYS)}")
            given = [k for k in FORMS if k in keys]
            if len(given) != 1:
                raise PredictionError(f"{where}: has {'both' if given else 'neither'} joints3d_world and joints3d_cam; "
                                      "expected exactly one of them")
            form_key = given[0]
            joints = z[form_key]
            valid = z["valid"] if "valid" in keys else None
            identities = _scalar_string(z, "identities", where)
            name = _scalar_string(z, "name", where)
    except PredictionError:
        raise
    except Exception as e:  # a truncated or damaged archive, a pickled object array
        first = (str(e).strip().splitlines() or [""])[0][:160]
        raise PredictionError(f"{where}: not a readable .npz archive ({type(e).__name__}: {first}); "
                              "write it with np.savez(path, joints3d_world=...)") from None
    identities = "ground_truth" if identities is None else identities
    if identities not in IDENTITIES:
        raise PredictionError(f"{where}: identities is {identities!r}; expected one of: {', '.join(IDENTITIES)}")
    if name is not None:
        check_name(name, where)
    form = FORMS[form_key]
    S, C, T = shape["S"], shape["C"], shape["T"]
    want = "(S, T, 17, 3)" if form == "world" else "(S, C, T, 17, 3)"
    ndim = 4 if form == "world" else 5
    if joints.dtype.kind != "f":
        raise PredictionError(f"{where}: {form_key} has dtype {joints.dtype}; expected float metres (NaN where missing)")
    if joints.ndim != ndim or joints.shape[-1] != 3:
        raise PredictionError(f"{where}: {form_key} has shape {joints.shape}; expected {want}")
    if joints.shape[-2] != N_JOINTS:
        raise PredictionError(f"{where}: {form_key} has {joints.shape[-2]} joints; expected the {N_JOINTS} H36M joints "
                              "in geometry.skeleton.H36M_JOINTS order")
    P = joints.shape[0]
    if P == 0:
        raise PredictionError(f"{where}: {form_key} has no subjects; expected {want}")
    if T is not None and joints.shape[-3] != T:
        raise PredictionError(f"{where}: {form_key} has {joints.shape[-3]} frames, sequence {sequence} has {T}; "
                              "expected one pose per frame (NaN where the method has nothing)")
    if form == "cam" and C is not None and joints.shape[1] != C:
        raise PredictionError(f"{where}: joints3d_cam has {joints.shape[1]} cameras, sequence {sequence} has {C}; "
                              f"expected {want}")
    if S is not None and P != S and identities == "ground_truth":
        raise PredictionError(f"{where}: {form_key} has {P} subjects, sequence {sequence} has {S}; with identities "
                              "'ground_truth' subject s is ground-truth subject s (set identities='unknown' to have "
                              "them matched)")
    if np.isinf(joints).any():
        raise PredictionError(f"{where}: {form_key} has infinite values; expected finite metres, NaN where missing")
    joints = joints.astype(float)
    if valid is not None:
        n_views = joints.shape[1] if form == "cam" else C if C is not None else valid.shape[1] if valid.ndim == 3 else None
        ok_shapes = {(P, joints.shape[-3])} | ({(P, n_views, joints.shape[-3])} if n_views is not None else set())
        if valid.shape not in ok_shapes:
            raise PredictionError(f"{where}: valid has shape {valid.shape}; expected (S, T) or (S, C, T) = "
                                  + " or ".join(str(s) for s in sorted(ok_shapes)))
        if valid.dtype.kind not in "bui" or (valid.dtype.kind != "b" and not np.isin(valid, (0, 1)).all()):
            raise PredictionError(f"{where}: valid has dtype {valid.dtype}; expected bool (False: no prediction)")
        valid = valid.astype(bool)
    pf = PredictionFile(path=path, sequence=sequence, form=form, joints=joints, identities=identities, name=name,
                        valid=valid)
    if not pf.frames_ok().any():
        raise PredictionError(f"{where}: nothing predicted (every frame has a NaN joint"
                              + (" or valid False" if valid is not None else "")
                              + "); expected at least one frame with all 17 joints finite")
    return pf


def read_predictions(folders, sequences) -> list[PredictionSet]:
    """Check every ``--predictions`` folder against ROOT's ``sequences`` (paths, the folder
    name is the sequence's name) before any evaluation: a missing folder, a folder without
    .npz files, a file for no sequence of ROOT, a file not in the format (:func:`read_file`)
    or two folders with one name raise PredictionError (one line)."""
    by_name = {Path(p).name: Path(p) for p in sequences}
    sets, seen_dirs, seen_names, seen_folders = [], set(), {}, {}
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            raise PredictionError(f"predictions {folder}: no such folder; expected a folder of <sequence>.npz files")
        real = folder.resolve()
        if real in seen_dirs:
            raise PredictionError(f"predictions {folder}: given twice")
        seen_dirs.add(real)
        paths = sorted(p for p in folder.iterdir() if p.suffix == ".npz" and not p.name.startswith("."))
        if not paths:
            raise PredictionError(f"predictions {folder}: no .npz files; expected one <sequence folder name>.npz per "
                                  f"sequence (e.g. {next(iter(by_name))}.npz)")
        files = {}
        for p in paths:
            if p.stem not in by_name:
                raise PredictionError(f"predictions {p}: unknown sequence {p.stem!r}; the sequences in ROOT are "
                                      + ", ".join(sorted(by_name)))
            if not p.is_file():
                raise PredictionError(f"predictions {p}: not a file; expected an .npz archive")
            files[p.stem] = read_file(p, p.stem, sequence_shape(by_name[p.stem]))
        names = {f.name for f in files.values() if f.name is not None}
        if len(names) > 1:
            first = {n: next(f.path for f in files.values() if f.name == n) for n in sorted(names)}
            raise PredictionError(f"predictions {folder}: the files name the method differently ("
                                  + ", ".join(f"{p.name}: {n!r}" for n, p in first.items())
                                  + "); expected one name per folder")
        name = names.pop() if names else check_name(real.name, f"predictions {folder}")
        if name in seen_names:
            raise PredictionError(f"predictions {folder}: method name {name!r} is also {seen_names[name]}'s; "
                                  "give one of them another name (np.savez(..., name='...'))")
        seen_names[name] = folder
        s = PredictionSet(folder=folder, name=name, files=files, missing=[n for n in sorted(by_name) if n not in files])
        export_dir = method_folder(s.key)
        if export_dir in seen_folders:
            raise PredictionError(f"predictions {folder}: method name {name!r} and {seen_folders[export_dir]!r} write "
                                  f"to the same export folder {export_dir}; rename one")
        seen_folders[export_dir] = name
        sets.append(s)
    return sets


def match_identities(pf: PredictionFile, gt_world: np.ndarray, R: np.ndarray, t: np.ndarray):
    """Predicted subjects matched one-to-one to the ground-truth ones (Hungarian algorithm on
    the root-relative MPJPE, no rescale, over the frames each prediction has, in the file's
    frame). gt_world (S, T, 17, 3) metres; R, t the cameras (C, T, 3, 3), (C, T, 3).
    Returns (matching, cost_mm): matching[s] = the predicted subject scored as ground-truth
    subject s, or None; cost_mm[s] its MPJPE (mm) or None."""
    S = gt_world.shape[0]
    if pf.form == "cam":
        gt = np.stack([world_to_camera_root_relative(g, R, t) for g in gt_world])  # (S, C, T, 17, 3)
    else:
        gt = gt_world - gt_world[..., :1, :]                                       # (S, T, 17, 3)
    pred = pf.joints - pf.joints[..., :1, :]
    ok = pf.frames_ok()
    if ok.ndim == pred.ndim - 1:  # world poses with per-view validity: a frame counts if valid in a view
        ok = ok.any(1)
    P = pred.shape[0]
    pred = pred.reshape(P, -1, N_JOINTS, 3)
    gt = gt.reshape(S, -1, N_JOINTS, 3)
    ok = ok.reshape(P, -1)                                                         # (P, F)
    err = np.linalg.norm(np.nan_to_num(pred)[:, None] - gt[None], axis=-1).mean(-1)  # (P, S, F) metres
    n = ok.sum(-1)                                                                 # (P,)
    cost = np.where(ok[:, None], err, 0.0).sum(-1) / np.maximum(n, 1)[:, None]
    cost = np.where(n[:, None] > 0, cost, _BIG_COST)
    rows, cols = linear_sum_assignment(cost)
    matching, cost_mm = [None] * S, [None] * S
    for p, s in zip(rows, cols):
        if cost[p, s] < _BIG_COST:
            matching[s], cost_mm[s] = int(p), round(1000.0 * float(cost[p, s]), 3)
    return matching, cost_mm


def scoring_frame(pf: PredictionFile, p: int, R: np.ndarray, t: np.ndarray, R_subj: np.ndarray) -> np.ndarray:
    """Predicted subject ``p`` as every method is scored: root-relative joints (C, T, 17, 3)
    metres in each view's subject-centred frame (``R_subj`` (C, T, 3, 3) camera ->
    subject-centred). World joints go through the cameras first (X_cam = R X_world + t);
    frames with ``valid`` False are NaN."""
    if pf.form == "world":
        rel_cam = world_to_camera_root_relative(pf.joints[p], R, t)
    else:
        x = pf.joints[p]
        rel_cam = x - x[:, :, :1]
    if pf.valid is not None:
        v = pf.valid[p]  # (T,) or (C, T)
        rel_cam = np.where(np.broadcast_to(v, rel_cam.shape[:2])[..., None, None], rel_cam, np.nan)
    return camera_to_subject(rel_cam, R_subj)


def attach(res, d, sets: list[PredictionSet]) -> dict:
    """Add each folder's prediction to every reconstructed subject of ``res`` (a
    SequenceResult of sequence data ``d``): ``sr.preds["pred:<name>"]`` (C, T, 17, 3) for
    ground-truth subject ``sr.true_subject``, NaN where it has nothing (all NaN for a
    sequence the folder does not cover, or a person no predicted subject was matched to).
    The subjects reconstructed with the true identities (``res.subjects_true_identity``,
    where the result has them) get the same: the prediction for ground-truth subject s goes
    to the one whose ``true_subject`` is s.
    Returns ``{key: what was used}`` for report.json's ``sequences.<name>.predictions``."""
    X_world, R, t = d.gt["joints3d_world"], d.cameras["R"], d.cameras["t"]
    S, T = X_world.shape[:2]
    C = R.shape[0]
    info = {}
    scored = sorted({int(sr.true_subject) for sr in res.subjects})
    every = list(res.subjects) + list(getattr(res, "subjects_true_identity", None) or [])
    for ps in sets:
        pf = ps.files.get(res.name)
        if pf is None:
            for sr in every:
                sr.preds[ps.key] = np.full((C, T, N_JOINTS, 3), np.nan)
            info[ps.key] = {"file": None, "missing": True}
            continue
        if pf.joints.shape[-3] != T or (pf.form == "cam" and pf.joints.shape[1] != C) or \
                (pf.valid is not None and pf.valid.ndim == 3 and pf.valid.shape[1] != C) or \
                (pf.identities == "ground_truth" and pf.n_subjects != S):
            raise ValueError(f"predictions {pf.path}: shape {pf.joints.shape} does not fit the sequence's "
                             f"{S} subjects, {C} cameras, {T} frames")
        if pf.identities == "unknown":
            matching, cost_mm = match_identities(pf, X_world, R, t)
        else:
            matching, cost_mm = list(range(S)), None
        for sr in every:
            p = matching[int(sr.true_subject)]
            sr.preds[ps.key] = (np.full((C, T, N_JOINTS, 3), np.nan) if p is None
                                else scoring_frame(pf, p, R, t, sr.R_subj))
        entry = {"identities": pf.identities, "matching": matching,
                 "matching_is_given_order": matching == list(range(S)), "file": str(pf.path),
                 "n_predicted_subjects": pf.n_subjects}
        if cost_mm is not None:
            entry["matching_mpjpe_mm"] = cost_mm  # root-relative, no rescale: what the Hungarian minimised
            entry["unmatched_predicted_subjects"] = [p for p in range(pf.n_subjects) if p not in matching]
        # a person the pipeline reconstructed no subject for (its association gave both
        # reconstructed subjects the same person) has no row to score this prediction in
        entry["gt_subjects_not_scored"] = [s for s in range(S) if s not in scored]
        info[ps.key] = entry
    return info


def add_to_report(rep: dict, sets: list[PredictionSet], per_sequence: dict) -> dict:
    """report.json's prediction sections, added to ``rep`` (eval.aggregate.aggregate's dict):
    ``sequences.<name>.predictions.<key>`` (from :func:`attach`) and ``predictions.<key>``:
    the folder, label, sequences scored and ROOT's sequences the folder has no file for."""
    scored = list(rep["sequences"])
    for name, entry in rep["sequences"].items():
        entry["predictions"] = per_sequence.get(name, {})
    rep["predictions"] = {
        ps.key: {"label": ps.name, "folder": str(ps.folder),
                 "sequences_scored": [n for n in scored if n in ps.files],
                 "missing_sequences": [n for n in scored if n not in ps.files],
                 "files_not_scored": sorted(n for n in ps.files if n not in scored),
                 "identities": sorted({ps.files[n].identities for n in scored if n in ps.files}),
                 "frames_scored": "every frame of the ground-truth person (coverage = share predicted), "
                                  "not only the frames the detector found"}
        for ps in sets}
    return rep


def missing_warning(ps: PredictionSet, n_sequences: int) -> str | None:
    """The warning line for a folder covering only some of ROOT's sequences (None if all)."""
    if not ps.missing:
        return None
    shown = ", ".join(ps.missing[:10]) + (f" and {len(ps.missing) - 10} more" if len(ps.missing) > 10 else "")
    return (f"warning: predictions {ps.folder} has files for {len(ps.files)} of {n_sequences} sequence(s); "
            f"missing: {shown} (scored without {ps.name!r} there: coverage 0)")
