"""Training windows drawn ahead (``flex.prepare_gpu``) and read back (``flex.train_gpu``).

A folder holds ``manifest.json`` and two shards, ``train.npz`` and ``val.npz``. Windows are
grouped by their number of views V (1-6; every window of one flex.train batch has the same
V), and each shard holds, per V present, arrays whose first axis is that group's windows
(N), named ``v{V}_{field}``:

==============  =======================  =========  ============================================
field           shape                    dtype      what
==============  =======================  =========  ============================================
kp              (N, V, W, 17, 3)         float16    2D minus ``centre`` (px), confidence
centre          (N, V, W, 2)             int16      a whole-pixel origin of each view-frame's 2D
root_quat       (N, V, W, 4)             float16    root rotation in each view's subject frame
log_zf          (N, V, W)                float32    log(root depth / focal length)
root_cam        (N, V, W, 3)             float32    root in each camera frame (m)
rot             (N, W, 14, 4)            float16    local rotations of the 14 predicted joints
bones           (N, 10)                  float32    bone lengths (m)
contact         (N, W, 2)                uint8      foot contact labels (0 / 1)
group           (N,)                     int32      the flex.train batch the window came from
==============  =======================  =========  ============================================

What is not stored is recomputed exactly on reading (:func:`decode`): ``R_subj`` from
``root_cam`` (``geometry.camera.subject_frame_rotation``), ``joints_subj`` by the model's
own forward kinematics from the rotations, the root rotations and the bones (the generator's
3D joints are that FK: 2e-7 m apart in float32), and the rotations of the rig joints no loss
reads (the root and the leaves) as the identity. ``joints_cam`` and ``K_cam`` (reporting
only) are dropped. float16 keeps ~3 significant digits: 2D offsets to <= 0.25 px within
512 px of the origin, quaternions to 2.4e-4 (target joints within ~0.5 mm).

Nothing here imports ``synth/`` (flex.train_gpu runs where the generator's dependencies may
be missing).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from geometry.files import sha256_file
from geometry.camera import subject_frame_rotation
from geometry.rotations import quat_normalize, quat_to_matrix

from .model import PRED_JOINTS, Flex
from .normalize import MIN_CONF

#: the ``format`` tag of a prepared folder's manifest
FORMAT = "flexstudio-flex-gpu-windows-v1"
MANIFEST = "manifest.json"
SHARDS = ("train", "val")
FIELDS = ("kp", "centre", "root_quat", "log_zf", "root_cam", "rot", "bones", "contact", "group")
MAX_VIEWS = 6
N_RIG = 20


class GpuDataError(ValueError):
    """A prepared folder that cannot be used (the message is one line)."""


def _f16_conf(conf: np.ndarray) -> np.ndarray:
    """Confidence as float16 on the same side of ``flex.normalize.MIN_CONF`` as before (so
    the views' masks do not change)."""
    c = conf.astype(np.float16)
    above = conf > MIN_CONF
    flip = (c.astype(np.float32) > MIN_CONF) != above
    if flip.any():
        lo = np.nextafter(np.float16(MIN_CONF), np.float16(0))
        hi = np.nextafter(np.float16(MIN_CONF), np.float16(1))
        c[flip] = np.where(above[flip], hi, lo)
    return c


def encode(batch: dict, group: int) -> dict:
    """One flex.train batch (numpy, ``flex.data.Pool.batch``) -> the stored fields."""
    kp = np.asarray(batch["kp"], dtype=np.float32)  # (B, V, W, 17, 3)
    xy = kp[..., :2]
    fin = np.isfinite(xy).all(-1)
    n = fin.sum(-1)
    mean = np.where(fin[..., None], xy, 0.0).sum(-2) / np.maximum(n, 1)[..., None]
    centre = np.clip(np.rint(mean), -32768, 32767).astype(np.int16)
    kp16 = np.empty(kp.shape, np.float16)
    kp16[..., :2] = (xy - centre[..., None, :].astype(np.float32)).astype(np.float16)
    kp16[..., 2] = _f16_conf(kp[..., 2])
    contact = np.asarray(batch["contact"])
    if not np.isin(contact, (0.0, 1.0)).all():
        raise GpuDataError("foot contact labels are not all 0 / 1: this format stores them as uint8")
    B = kp.shape[0]
    return {"kp": kp16, "centre": centre, "root_quat": batch["root_quat_subj"].astype(np.float16),
            "log_zf": batch["log_zf"].astype(np.float32), "root_cam": batch["root_cam"].astype(np.float32),
            "rot": batch["rotations"][:, :, list(PRED_JOINTS)].astype(np.float16),
            "bones": batch["bones"].astype(np.float32), "contact": contact.astype(np.uint8),
            "group": np.full(B, group, np.int32)}


class Writer:
    """Collects encoded batches by number of views and writes one shard."""

    def __init__(self):
        self.parts: dict[int, list[dict]] = {}

    def add(self, batch: dict, group: int, keep: int | None = None):
        enc = encode(batch, group)
        if keep is not None:
            enc = {k: v[:keep] for k, v in enc.items()}
        self.parts.setdefault(int(enc["kp"].shape[1]), []).append(enc)

    def counts(self) -> dict:
        return {str(v): int(sum(len(e["group"]) for e in es)) for v, es in sorted(self.parts.items())}

    def write(self, path, compress: bool = True) -> dict:
        arrays = {}
        for v, es in sorted(self.parts.items()):
            for f in FIELDS:
                arrays[f"v{v}_{f}"] = np.concatenate([e[f] for e in es])
        path = Path(path)
        (np.savez_compressed if compress else np.savez)(path, **arrays)
        return {"bytes": path.stat().st_size, "sha256": sha256_file(path), "counts": self.counts()}


def read_manifest(folder) -> dict:
    """The manifest of a prepared folder, checked against its shards (sizes, sha256, window
    counts and lengths). Raises GpuDataError with one line."""
    folder = Path(folder)
    if not folder.is_dir():
        raise GpuDataError(f"no prepared data folder at {folder} (make one with `python -m flex.prepare_gpu --out {folder}`)")
    mpath = folder / MANIFEST
    if not mpath.is_file():
        raise GpuDataError(f"{folder} has no {MANIFEST}: not a folder written by flex.prepare_gpu")
    try:
        man = json.loads(mpath.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise GpuDataError(f"{mpath} is not valid JSON: {str(e).splitlines()[0]}") from None
    if not isinstance(man, dict) or man.get("format") != FORMAT:
        got = man.get("format") if isinstance(man, dict) else type(man).__name__
        raise GpuDataError(f"manifest mismatch: {mpath} has format {got!r}, this code reads {FORMAT!r}")
    for shard in SHARDS:
        info = man.get("files", {}).get(f"{shard}.npz")
        if not isinstance(info, dict):
            raise GpuDataError(f"manifest mismatch: {mpath} lists no {shard}.npz")
        p = folder / f"{shard}.npz"
        if not p.is_file():
            raise GpuDataError(f"manifest mismatch: {p} is missing")
        if p.stat().st_size != info.get("bytes") or sha256_file(p) != info.get("sha256"):
            raise GpuDataError(f"manifest mismatch: {p} is not the file the manifest describes "
                               f"({p.stat().st_size} bytes, the manifest says {info.get('bytes')}; or its sha256 differs)")
    return man


def load_shard(folder, shard: str, man: dict) -> dict:
    """{V: {field: numpy array}} of one shard, checked against the manifest."""
    p = Path(folder) / f"{shard}.npz"
    want = man["files"][f"{shard}.npz"]["counts"]
    W = int(man["window"])
    try:
        with np.load(p) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # zip / pickle / truncation: a file we cannot read
        raise GpuDataError(f"{p} cannot be read: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    out = {}
    views = sorted({int(k.split("_", 1)[0][1:]) for k in arrays})
    if [str(v) for v in views] != sorted(want, key=int):
        raise GpuDataError(f"manifest mismatch: {p} holds windows of {views} views, the manifest says {sorted(want, key=int)}")
    for v in views:
        g = {}
        for f in FIELDS:
            if f"v{v}_{f}" not in arrays:
                raise GpuDataError(f"manifest mismatch: {p} lacks v{v}_{f}")
            g[f] = arrays[f"v{v}_{f}"]
        n = len(g["group"])
        if n != want[str(v)] or any(len(a) != n for a in g.values()):
            raise GpuDataError(f"manifest mismatch: {p} has {n} windows of {v} views, the manifest says {want[str(v)]}")
        if g["kp"].shape[1:] != (v, W, 17, 3) or g["rot"].shape[1:] != (W, len(PRED_JOINTS), 4):
            raise GpuDataError(f"manifest mismatch: {p} windows of {v} views are {g['kp'].shape[1:]}, "
                               f"the manifest says window {W}")
        out[v] = g
    return out


@torch.no_grad()
def decode(g: dict, device="cpu", chunk: int = 4096) -> dict:
    """Stored fields of N windows -> the tensors flex.train's step reads (``kp``,
    ``joints_subj``, ``R_subj``, ``root_quat_subj``, ``log_zf``, ``root_cam``, ``rotations``,
    ``bones``, ``contact``), float32 on ``device``."""
    dev = torch.device(device)
    N = len(g["group"])
    out = {}
    t = {k: torch.from_numpy(np.ascontiguousarray(g[k])) for k in FIELDS}
    kp = t["kp"].float()
    kp[..., :2] += t["centre"].float()[..., None, :]
    out["kp"] = kp.to(dev)
    out["root_quat_subj"] = quat_normalize(t["root_quat"].float()).to(dev)
    out["log_zf"] = t["log_zf"].to(dev)
    out["root_cam"] = t["root_cam"].to(dev)
    rot = torch.zeros(N, kp.shape[2], N_RIG, 4)
    rot[..., 0] = 1.0
    rot[:, :, list(PRED_JOINTS)] = quat_normalize(t["rot"].float())
    out["rotations"] = rot.to(dev)
    out["bones"] = t["bones"].to(dev)
    out["contact"] = t["contact"].float().to(dev)
    R = np.concatenate([subject_frame_rotation(g["root_cam"][i:i + chunk]).astype(np.float32)
                        for i in range(0, N, chunk)]) if N else np.zeros(g["root_cam"].shape + (3,), np.float32)
    out["R_subj"] = torch.from_numpy(R).to(dev)
    out["joints_subj"] = torch.cat([Flex.fk(out["rotations"][i:i + chunk], quat_to_matrix(out["root_quat_subj"][i:i + chunk]),
                                            out["bones"][i:i + chunk]) for i in range(0, N, chunk)]) if N else \
        torch.zeros(kp.shape, device=dev)
    return out


def to_dir_bytes(folder) -> int:
    return sum(p.stat().st_size for p in Path(folder).iterdir() if p.is_file())
