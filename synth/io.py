"""On-disk format of a sequence folder (see docs/format.md) and its atomic writer."""
from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geometry.calibration import from_rig_frame, rig_moves, write_toml
from geometry.files import replace_folder, sha256_file
from geometry.skeleton import BONE_NAMES, H36M_JOINTS, H36M_PARENTS, RIG_JOINTS, RIG_PARENTS

from .coco import write_coco
from .occlusion import band_of, cameras_seeing, occlusion_stats

FORMAT_VERSION = 1
COMPLETE_MARKER = "meta.json"  # written last: a folder without it is not a sequence


class OutputError(OSError):
    """The output location cannot be written."""


def _probe(folder: Path) -> None:
    """Create ``folder`` if needed and write (and remove) a probe file there; OSError if not."""
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
        pass


def is_writable(folder) -> bool:
    """Whether files can be written in ``folder`` (created if needed)."""
    try:
        _probe(Path(folder))
        return True
    except OSError:
        return False


def check_writable(out_root: Path) -> Path:
    """Create ``out_root`` if needed and prove it is writable; OutputError otherwise."""
    out_root = Path(out_root)
    try:
        _probe(out_root)
    except OSError as e:
        raise OutputError(f"cannot write to output folder {str(out_root)!r}: {e.strerror or e}; "
                          "pass a writable directory with --out") from None
    return out_root


def sequence_meta(seq, command: str) -> dict:
    s = seq.scene
    return {
        "format_version": FORMAT_VERSION,
        "scene": s.name,
        "seed": s.seed,
        "fps": s.fps,
        "n_frames": s.n_frames,
        "image_size": [int(v) for v in seq.cameras.image_size],
        "subjects": [
            {"id": k, "name": f"{s.name}_{k}", "height_m": round(float(b.height_m), 4),
             "build": round(float(b.build), 4), "motion": s.clips[k].name,
             "skin_rgb": list(b.skin_rgb), "shirt_rgb": list(b.shirt_rgb), "trousers_rgb": list(b.trousers_rgb),
             "body": b.kind, **_human_meta(b)}
            for k, b in enumerate(s.bodies)
        ],
        "cameras": [{"id": c, "trajectory": kind} for c, kind in enumerate(seq.cameras.kinds)],
        "joint_names": list(H36M_JOINTS),
        "joint_parents": list(H36M_PARENTS),
        "rig_joint_names": list(RIG_JOINTS),
        "rig_joint_parents": list(RIG_PARENTS),
        "bone_names": list(BONE_NAMES),
        "visibility_codes": {"0": "visible", "1": "self-occluded", "2": "occluded by the other person",
                             "3": "outside the image or behind the camera"},
        "scene_info": _jsonable(s.info),
        "occlusion": occlusion_meta(seq),
        "command": command,
    } | ({"rig": _jsonable(seq.rig_info)} if getattr(seq, "rig_info", None) else {})


def _human_meta(body) -> dict:
    """A realistic body's phenotype and outfit (nothing for the capsule mannequin)."""
    if body.mesh is None:
        return {}
    from dataclasses import asdict
    return {"phenotype": {k: round(float(v), 6) for k, v in asdict(body.mesh.phenotype).items()},
            "look": _jsonable(body.look), "mesh": {"vertices": body.mesh.n_vertices,
                                                  "triangles": int(len(body.mesh.faces))}}


def occlusion_meta(seq) -> dict:
    """meta.json's ``occlusion``: the statistics of ``synth.occlusion``, the band they fall
    in, and what the occlusion search asked for and tried (``search``; null without one)."""
    st = occlusion_stats(seq.visibility, seq.scene.fps)
    return {**st, "band": band_of(st), "search": _jsonable(seq.occlusion_search)}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def check_replaceable(final: Path, overwrite: bool, rendering: bool):
    """OutputError (one line) unless ``final`` may be written: it does not exist, or it is a
    sequence of ours (meta.json, or the gt.npz / cameras.npz of an interrupted one),
    ``overwrite`` is set, and a labels-only write
    (``rendering`` False) would not delete rendered views."""
    final = Path(final)
    if not final.exists() and not final.is_symlink():
        return
    ours = final.is_dir() and any((final / f).is_file() for f in (COMPLETE_MARKER, "gt.npz", "cameras.npz"))
    if not ours:  # an incomplete sequence of ours still has gt.npz or cameras.npz
        raise OutputError(f"{str(final)!r} exists and is not a sequence folder of ours (no {COMPLETE_MARKER}, gt.npz "
                          "or cameras.npz); it is not touched: choose another --out or --name")
    if not overwrite:
        raise OutputError(f"{str(final)!r} already holds a sequence; pass --overwrite to replace it, "
                          "or choose another --out or --name")
    if not rendering and (final / "views").exists():
        raise OutputError(f"{str(final)!r} has rendered views that a --labels-only run would delete; not replaced: "
                          "render without --labels-only, or choose another --out or --name")


#: every sequence's cameras as a Pose2Sim / aniposelib calibration file (geometry.calibration)
CALIBRATION_TOML = "calibration.toml"


def write_calibration_toml(cam, path: Path) -> None:
    """The rig's cameras at frame 0 as calibration.toml, for Pose2Sim / anipose users' own
    tools; a moving rig says in its [metadata] that only frame 0 is there (cameras.npz has
    every frame)."""
    T = cam.R.shape[1]
    moving = rig_moves(cam.K, cam.R, cam.t)
    cal = from_rig_frame(cam.K, cam.R, cam.t, cam.dist, cam.image_size, frame=0)
    note = (f"moving rig: the cameras at frame 0 of {T}; cameras.npz holds every frame" if moving
            else f"static rig ({T} frames)")
    write_toml(cal, path, metadata={"flexstudio": note})


def write_sequence(seq, out_root: Path, command: str = "", extra_files=None, overwrite: bool = False) -> Path:
    """Write ``seq`` to ``out_root/<scene>_s<seed>/`` atomically.

    Files are written into a hidden temporary folder beside the destination, meta.json
    last, and the folder is renamed into place only when complete; an existing sequence
    of the same name is replaced only with ``overwrite`` and only after the new one is
    complete (:func:`check_replaceable`: never a folder that is not a sequence, never
    rendered views by a labels-only write).
    ``extra_files``: optional callable(tmp_dir) that adds files (e.g. rendered views)
    before the folder is committed.
    """
    out_root = check_writable(Path(out_root))
    final = out_root / seq.name
    check_replaceable(final, overwrite, rendering=extra_files is not None)
    tmp = Path(tempfile.mkdtemp(prefix=f".{seq.name}.partial-", dir=out_root))
    try:
        np.savez_compressed(
            tmp / "gt.npz",
            joints3d_world=seq.joints3d_world.astype(np.float64),
            joints2d=seq.joints2d.astype(np.float64),
            visibility=seq.visibility.astype(np.uint8),
            rotations=seq.rotations.astype(np.float64),
            root_pos=seq.root_pos.astype(np.float64),
            bone_lengths=seq.bone_lengths.astype(np.float64),
            foot_contact=seq.foot_contact.astype(bool),
            bbox=seq.bbox.astype(np.float64),
            n_cams_visible=cameras_seeing(seq.visibility).astype(np.uint8),
        )
        cam = seq.cameras
        np.savez_compressed(tmp / "cameras.npz", K=cam.K, R=cam.R, t=cam.t, dist=cam.dist,
                            image_size=np.asarray(cam.image_size, dtype=np.int64))
        write_calibration_toml(cam, tmp / CALIBRATION_TOML)
        if extra_files is not None:
            extra_files(tmp)
        write_coco(seq, tmp)  # after the views: its file_name names what was written
        meta = sequence_meta(seq, command)
        meta["files"] = file_manifest(tmp)
        with open(tmp / COMPLETE_MARKER, "w") as f:
            json.dump(meta, f, indent=1)
        if final.exists():
            check_replaceable(final, overwrite, rendering=extra_files is not None)  # still ours after the work
        replace_folder(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def file_manifest(folder: Path) -> dict:
    """{relative path: {"bytes": size, "sha256": hex}} of every file under ``folder``
    except meta.json (which records it), sorted by path."""
    folder = Path(folder)
    out = {}
    for p in sorted(q for q in folder.rglob("*") if q.is_file()):
        rel = p.relative_to(folder).as_posix()
        if rel != COMPLETE_MARKER:
            out[rel] = {"bytes": p.stat().st_size, "sha256": sha256_file(p)}
    return out


def verify_sequence(path) -> str | None:
    """None if the sequence folder is whole, else why not (one line): meta.json missing or
    unreadable, or a file its ``files`` manifest lists missing, of another size or another
    checksum. A folder from before the manifest existed passes when gt.npz and
    cameras.npz open."""
    path = Path(path)
    try:
        meta = json.loads((path / COMPLETE_MARKER).read_text())
    except FileNotFoundError:
        return f"no {COMPLETE_MARKER}"
    except (OSError, ValueError) as e:
        return f"{COMPLETE_MARKER} unreadable ({e})"
    files = meta.get("files") if isinstance(meta, dict) else None
    if not isinstance(files, dict):
        for name in ("gt.npz", "cameras.npz"):
            try:
                with np.load(path / name) as z:
                    z.files  # noqa: B018 (opens the zip directory)
            except (OSError, ValueError, EOFError) as e:
                return f"{name} unreadable ({type(e).__name__})"
        return None
    for rel, rec in files.items():
        p = path / rel
        if not p.is_file():
            return f"{rel} is missing"
        if p.stat().st_size != rec.get("bytes"):
            return f"{rel} has {p.stat().st_size} bytes, meta.json says {rec.get('bytes')}"
        if sha256_file(p) != rec.get("sha256"):
            return f"{rel} does not match its checksum in meta.json"
    return None


@dataclass
class SequenceData:
    """A sequence folder read back: ``meta`` (dict), ``gt`` and ``cameras`` (dicts of arrays)."""

    path: Path
    meta: dict
    gt: dict
    cameras: dict


def check_sequence(d: SequenceData):
    """ValueError (one line) unless a read-back sequence is consistent: the shapes of gt.npz
    agree with each other and with meta.json's n_frames, the 3D joints are finite, and
    cameras.npz has K, R, t (what the evaluator and the benchmarks rely on)."""
    vis = d.gt["visibility"]
    if vis.ndim != 4 or vis.shape[-1] != 17:
        raise ValueError(f"gt.npz visibility has shape {vis.shape}; expected (S, C, T, 17)")
    S, C, T = vis.shape[:3]
    for key, shape in (("joints2d", (S, C, T, 17, 2)), ("joints3d_world", (S, T, 17, 3))):
        if d.gt[key].shape != shape:
            raise ValueError(f"gt.npz {key} has shape {d.gt[key].shape}; expected {shape}")
    if not np.isfinite(d.gt["joints3d_world"]).all():
        raise ValueError("gt.npz joints3d_world has NaN or infinite values")
    try:
        n = int(d.meta["n_frames"])
    except (TypeError, ValueError):
        raise ValueError(f"meta.json n_frames is {d.meta.get('n_frames')!r}; expected an integer") from None
    if n != T:
        raise ValueError(f"meta.json says {n} frames, gt.npz has {T}")
    for key in ("R", "t", "K"):
        if key not in d.cameras:
            raise ValueError(f"cameras.npz has no {key!r}")


def read_sequence(path) -> SequenceData:
    """Read a sequence folder written by :func:`write_sequence` (or the renderer)."""
    path = Path(path)
    if not (path / COMPLETE_MARKER).is_file():
        raise FileNotFoundError(f"{str(path)!r} is not a complete sequence folder (no {COMPLETE_MARKER})")
    meta = json.loads((path / COMPLETE_MARKER).read_text())
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version {meta.get('format_version')} not supported (expected {FORMAT_VERSION})")
    with np.load(path / "gt.npz") as z:
        gt = {k: z[k] for k in z.files}
    with np.load(path / "cameras.npz") as z:
        cams = {k: z[k] for k in z.files}
    return SequenceData(path=path, meta=meta, gt=gt, cameras=cams)
