"""Calibration files in and out: the rigs of Pose2Sim / aniposelib, Qualisys, EasyMocap and ours.

A :class:`Calibration` is a static rig in this project's convention (geometry.camera): per
camera a name, the image size (width, height) px, ``K`` (3, 3) px, OpenCV distortion
``dist`` (k1, k2, p1, p2, k3), and the world-to-camera ``R`` (3, 3), ``t`` (3,) metres,
``X_cam = R @ X_world + t``. One reader and one writer per format:

* **TOML** (Pose2Sim, aniposelib): a ``[cam_N]`` table per camera with ``name``, ``size``
  [w, h], ``matrix`` (3 x 3), ``distortions`` (4 or 5 coefficients; 4 = k3 is 0),
  ``rotation`` (Rodrigues vector), ``translation`` (m), ``fisheye``; an optional
  ``[metadata]`` table. Fisheye cameras are refused (the projection here is OpenCV's
  pinhole model).
* **Qualisys** ``.qca.txt`` (XML): intrinsics in sensor units of 1/64 px (``fx =
  focalLengthU / 64``, ``cx = centerPointU / 64 - fov_video.left``; the distortion
  coefficients / 64 as Pose2Sim reads them), the image size from ``fov_video`` (inclusive
  pixel bounds: ``right - left + 1``), ``transform`` the camera's position (mm) and a
  rotation ``M`` (``r11`` ... ``r33`` row by row) whose OpenCV world-to-camera rotation is
  ``diag(1, -1, -1) @ M``, ``t = -R @ position``.
* **EasyMocap** ``intri.yml`` + ``extri.yml`` (OpenCV FileStorage) in one folder: ``names``,
  ``K_<name>``, ``dist_<name>`` (1 x 5), ``H_<name>`` / ``W_<name>`` (the image size, read
  when present and always written); ``R_<name>`` (Rodrigues), ``Rot_<name>``, ``T_<name>``.
* **ours**: a sequence's ``cameras.npz`` (``K``, ``R``, ``t`` per camera and frame, ``dist``,
  ``image_size``, optional ``names``; without them the cameras are cam0, cam1, ...); a moving rig is read at one frame (``frame``, 0 by default), and the
  writer repeats the static rig over ``n_frames``.

:func:`check` refuses what no camera model can mean, one line naming the file and the
camera: a rotation that is not orthonormal with determinant +1, a focal length that is not
positive, a missing or non-positive image size, non-finite numbers, and a camera that does
not see the volume the others share (the point closest to every optical axis must be in
front of it and inside its image).
"""
from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .camera import camera_centre, look_at, project_points
from .files import atomic_file

#: the formats :func:`read_calibration` recognises, by how the path ends
FORMATS = {"toml": "Pose2Sim / aniposelib TOML (.toml)", "qca": "Qualisys (.qca.txt)",
           "easymocap": "EasyMocap intri.yml + extri.yml (their folder, or either file)", "npz": "ours (cameras.npz)"}
#: R R^T within this of the identity counts as orthonormal (files store ~16 digits; 1e-6
#: leaves room for a rotation printed with 7)
ORTHONORMAL_TOL = 1e-6
#: OpenCV's diag(1, -1, -1): Qualisys' camera looks down its -z with y up, OpenCV's down +z with y down
_FLIP_YZ = np.diag([1.0, -1.0, -1.0])


class CalibrationError(ValueError):
    """A calibration file that cannot be read or makes no sense; the message is one line
    naming the file (and the camera)."""


@dataclass
class Calibration:
    """A static rig: C cameras, in this project's OpenCV convention (module docstring)."""

    names: list
    image_size: np.ndarray   # (C, 2) int: width, height px
    K: np.ndarray            # (C, 3, 3) px
    dist: np.ndarray         # (C, 5) k1, k2, p1, p2, k3
    R: np.ndarray            # (C, 3, 3) world -> camera
    t: np.ndarray            # (C, 3) metres
    source: str = ""         # the file it was read from (for messages)
    notes: list = field(default_factory=list)  # what reading it assumed (e.g. the frame of a moving rig)

    def __post_init__(self):
        self.names = [str(n) for n in self.names]
        self.image_size = np.asarray(self.image_size, dtype=np.int64).reshape(-1, 2)
        self.K, self.dist, self.R, self.t = (np.asarray(a, dtype=float) for a in (self.K, self.dist, self.R, self.t))
        C = len(self.names)
        for name, a, shp in (("image_size", self.image_size, (C, 2)), ("K", self.K, (C, 3, 3)),
                             ("dist", self.dist, (C, 5)), ("R", self.R, (C, 3, 3)), ("t", self.t, (C, 3))):
            if a.shape != shp:
                raise CalibrationError(f"{self.source or 'calibration'}: {name} must be {shp} for {C} cameras, got {a.shape}")

    @property
    def n_cams(self) -> int:
        return len(self.names)

    def centres(self) -> np.ndarray:
        """(C, 3) camera centres, world metres."""
        return camera_centre(self.R, self.t)

    def project(self, points_world) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points -> (C, N, 2) px (with each camera's distortion) and (C, N) depth."""
        P = np.asarray(points_world, float)
        return project_points(P[None], self.K, self.R, self.t, self.dist)

    def transformed(self, R_new_old, t_new_old=(0.0, 0.0, 0.0)) -> "Calibration":
        """The same cameras in a new world frame ``X_new = R_new_old @ X_old + t_new_old``."""
        A = np.asarray(R_new_old, float)
        b = np.asarray(t_new_old, float)
        R = self.R @ A.T
        t = self.t - np.einsum("cij,j->ci", R, b)
        return Calibration(self.names, self.image_size, self.K, self.dist, R, t, self.source, list(self.notes))


# ----------------------------------------------------------------------------- checks

def check(cal: Calibration) -> Calibration:
    """``cal`` if it makes sense, else :class:`CalibrationError` (module docstring)."""
    src = cal.source or "calibration"
    if cal.n_cams < 1:
        raise CalibrationError(f"{src}: no cameras")
    for c, name in enumerate(cal.names):
        where = f"{src}: camera {name!r}"
        for what, a in (("K", cal.K[c]), ("distortion", cal.dist[c]), ("rotation", cal.R[c]), ("translation", cal.t[c])):
            if not np.isfinite(a).all():
                raise CalibrationError(f"{where}: its {what} has non-finite numbers")
        w, h = (int(v) for v in cal.image_size[c])
        if w <= 0 or h <= 0:
            raise CalibrationError(f"{where}: image size {w} x {h} px; a positive width and height are needed")
        fx, fy = cal.K[c, 0, 0], cal.K[c, 1, 1]
        if fx <= 0 or fy <= 0:
            raise CalibrationError(f"{where}: focal length fx={fx:g}, fy={fy:g} px; both must be positive")
        if not np.allclose(cal.K[c, 2], (0.0, 0.0, 1.0)) or abs(cal.K[c, 1, 0]) > 0:
            raise CalibrationError(f"{where}: K's last row must be (0, 0, 1) and K[1, 0] zero, got {cal.K[c].tolist()}")
        dev = float(np.abs(cal.R[c] @ cal.R[c].T - np.eye(3)).max())
        if dev > ORTHONORMAL_TOL or np.linalg.det(cal.R[c]) < 0:
            raise CalibrationError(f"{where}: the rotation is not orthonormal with determinant +1 "
                                   f"(|R R^T - I| = {dev:.2g}, det {np.linalg.det(cal.R[c]):.3f})")
    if cal.n_cams >= 2:
        target = shared_point(cal)
        uv, z = cal.project(target[None])
        for c, name in enumerate(cal.names):
            u, v = uv[c, 0]
            w, h = cal.image_size[c]
            if not (z[c, 0] > 0 and 0 <= u < w and 0 <= v < h):
                where = "behind it" if not z[c, 0] > 0 else f"at ({u:.0f}, {v:.0f}) px, outside its {w} x {h} image"
                raise CalibrationError(f"{src}: camera {name!r} does not see the volume the cameras share (the point "
                                       f"nearest every optical axis, {np.round(target, 2).tolist()} m, is {where})")
    return cal


def shared_point(cal: Calibration) -> np.ndarray:
    """(3,) the world point nearest (least squares) to every camera's optical axis: where a
    rig looks."""
    centres = cal.centres()
    axes = cal.R[:, 2, :]  # each camera's +z in world coordinates
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in zip(centres, axes):
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    return np.linalg.lstsq(A, b, rcond=None)[0]


# ----------------------------------------------------------------------------- dispatch

def format_of(path) -> str:
    """The format of ``path`` (a key of :data:`FORMATS`), or CalibrationError."""
    p = Path(path)
    name = p.name.lower()
    if name.endswith(".toml"):
        return "toml"
    if name.endswith((".qca.txt", ".qca")):
        return "qca"
    if p.is_dir() or not p.suffix or name in ("intri.yml", "extri.yml"):  # a folder: EasyMocap's pair
        return "easymocap"
    if name.endswith(".npz"):
        return "npz"
    raise CalibrationError(f"{path}: unknown calibration format; accepted: " + "; ".join(FORMATS.values()))


def read_calibration(path, frame: int = 0) -> Calibration:
    """Read and :func:`check` a calibration file of any of :data:`FORMATS`."""
    p = Path(path)
    fmt = format_of(p)
    if not p.exists():
        raise CalibrationError(f"{path}: no such file or folder")
    reader = {"toml": read_toml, "qca": read_qca, "easymocap": read_easymocap,
              "npz": lambda q: read_npz(q, frame=frame)}[fmt]
    try:
        cal = reader(p)
    except CalibrationError:
        raise
    except (OSError, ValueError, KeyError, TypeError, IndexError, ET.ParseError, tomllib.TOMLDecodeError) as e:
        first = (str(e).strip().splitlines() or [type(e).__name__])[0][:200]
        raise CalibrationError(f"{path}: not a readable {FORMATS[fmt]} file ({type(e).__name__}: {first})") from None
    return check(cal)


def write_calibration(cal: Calibration, path, fmt: str | None = None, n_frames: int = 1) -> Path:
    """Write ``cal`` as ``fmt`` (default: from the path, :func:`format_of`); returns the path."""
    fmt = fmt or format_of(path)
    {"toml": write_toml, "qca": write_qca, "easymocap": write_easymocap,
     "npz": lambda c, q: write_npz(c, q, n_frames=n_frames)}[fmt](cal, Path(path))
    return Path(path)


def _rodrigues_to_matrix(rvec) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(rvec, float).reshape(3)).as_matrix()


def _matrix_to_rodrigues(R) -> np.ndarray:
    return Rotation.from_matrix(np.asarray(R, float)).as_rotvec()


def _dist5(d, where: str) -> np.ndarray:
    d = np.asarray(d, float).reshape(-1)
    if d.size == 4:
        return np.append(d, 0.0)
    if d.size == 5:
        return d
    if d.size > 5 and not np.any(d[5:]):
        return d[:5]
    raise CalibrationError(f"{where}: {d.size} distortion coefficients; accepted: 4 or 5 (k1, k2, p1, p2[, k3])")


# ----------------------------------------------------------------------------- TOML

def read_toml(path) -> Calibration:
    doc = tomllib.loads(Path(path).read_text())
    cams = [(k, v) for k, v in doc.items() if isinstance(v, dict) and k != "metadata"]
    if not cams:
        raise CalibrationError(f"{path}: no camera tables ([cam_1], ...)")
    names, size, K, dist, R, t = [], [], [], [], [], []
    for key, v in cams:
        where = f"{path}: camera {v.get('name', key)!r}"
        missing = [k for k in ("size", "matrix", "rotation", "translation") if k not in v]
        if missing:
            raise CalibrationError(f"{where}: missing {', '.join(missing)}")
        if v.get("fisheye", False):
            raise CalibrationError(f"{where}: fisheye cameras are not supported (OpenCV's pinhole model with "
                                   "k1, k2, p1, p2, k3 only)")
        names.append(v.get("name", key))
        size.append(np.asarray(v["size"], float).reshape(2).round())
        K.append(np.asarray(v["matrix"], float).reshape(3, 3))
        dist.append(_dist5(v.get("distortions", [0.0] * 4), where))
        R.append(_rodrigues_to_matrix(v["rotation"]))
        t.append(np.asarray(v["translation"], float).reshape(3))
    return Calibration(names, size, K, dist, R, t, source=str(path))


def _toml_list(a) -> str:
    a = np.asarray(a, float)
    if a.ndim == 1:
        return "[ " + ", ".join(repr(float(x)) for x in a) + ",]"
    return "[ " + ", ".join(_toml_list(r) for r in a) + ",]"


def write_toml(cal: Calibration, path, metadata: dict | None = None) -> None:
    """``metadata``: extra string entries of the ``[metadata]`` table (readers ignore it)."""
    lines = []
    for c, name in enumerate(cal.names):
        d = cal.dist[c] if cal.dist[c, 4] != 0 else cal.dist[c, :4]
        lines += [f"[cam_{c + 1}]", f"name = {_toml_str(name)}",
                  f"size = {_toml_list(cal.image_size[c].astype(float))}", f"matrix = {_toml_list(cal.K[c])}",
                  f"distortions = {_toml_list(d)}", f"rotation = {_toml_list(_matrix_to_rodrigues(cal.R[c]))}",
                  f"translation = {_toml_list(cal.t[c])}", "fisheye = false", ""]
    lines += ["[metadata]", "adjusted = false", "error = 0.0"]
    lines += [f"{k} = {_toml_str(v)}" for k, v in (metadata or {}).items()] + [""]
    with atomic_file(path, "w") as f:
        f.write("\n".join(lines))


def _toml_str(s: str) -> str:
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"') + '"'


# ----------------------------------------------------------------------------- Qualisys

QCA_UNITS = 64.0  # Qualisys stores intrinsics in 1/64 px sensor units


def read_qca(path) -> Calibration:
    root = ET.parse(path).getroot()
    cams = root.findall("cameras/camera")
    if not cams:
        raise CalibrationError(f"{path}: no <cameras><camera> elements")
    names, size, K, dist, R, t = [], [], [], [], [], []
    for cam in cams:
        name = cam.get("serial") or f"cam{len(names) + 1}"
        where = f"{path}: camera {name!r}"
        fov, intr, tr = cam.find("fov_video"), cam.find("intrinsic"), cam.find("transform")
        if fov is None or intr is None or tr is None:
            raise CalibrationError(f"{where}: needs <fov_video>, <intrinsic> and <transform>")
        left, top, right, bottom = (float(fov.get(k)) for k in ("left", "top", "right", "bottom"))
        g = lambda k: float(intr.get(k, "0"))  # noqa: E731
        names.append(name)
        size.append((right - left + 1, bottom - top + 1))
        K.append([[g("focalLengthU") / QCA_UNITS, 0.0, g("centerPointU") / QCA_UNITS - left],
                  [0.0, g("focalLengthV") / QCA_UNITS, g("centerPointV") / QCA_UNITS - top], [0.0, 0.0, 1.0]])
        dist.append(np.array([g("radialDistortion1"), g("radialDistortion2"), g("tangentalDistortion1"),
                              g("tangentalDistortion2"), g("radialDistortion3")]) / QCA_UNITS)
        M = np.array([[float(tr.get(f"r{i}{j}")) for j in (1, 2, 3)] for i in (1, 2, 3)])
        pos = np.array([float(tr.get(k)) for k in ("x", "y", "z")]) / 1000.0
        Rc = _FLIP_YZ @ M
        R.append(Rc)
        t.append(-Rc @ pos)
    return Calibration(names, size, K, dist, R, t, source=str(path))


def write_qca(cal: Calibration, path) -> None:
    root = ET.Element("calibration", {"source": "flexstudio", "type": "regular"})
    cams = ET.SubElement(root, "cameras")
    for c, name in enumerate(cal.names):
        w, h = (int(v) for v in cal.image_size[c])
        cam = ET.SubElement(cams, "camera", {"active": "1", "model": "none", "serial": name, "viewrotation": "0"})
        for tag in ("fov_marker", "fov_marker_max", "fov_video", "fov_video_max"):
            ET.SubElement(cam, tag, {"left": "0", "top": "0", "right": str(w - 1), "bottom": str(h - 1)})
        M = _FLIP_YZ @ cal.R[c]
        pos = camera_centre(cal.R[c], cal.t[c]) * 1000.0
        attrs = {f"r{i + 1}{j + 1}": repr(float(M[i, j])) for i in range(3) for j in range(3)}
        attrs |= {k: repr(float(v)) for k, v in zip("xyz", pos)}
        ET.SubElement(cam, "transform", attrs)
        k, d = cal.K[c], cal.dist[c] * QCA_UNITS
        ET.SubElement(cam, "intrinsic", {
            "focalLengthU": repr(float(k[0, 0] * QCA_UNITS)), "focalLengthV": repr(float(k[1, 1] * QCA_UNITS)),
            "centerPointU": repr(float(k[0, 2] * QCA_UNITS)), "centerPointV": repr(float(k[1, 2] * QCA_UNITS)),
            "radialDistortion1": repr(float(d[0])), "radialDistortion2": repr(float(d[1])),
            "radialDistortion3": repr(float(d[4])), "tangentalDistortion1": repr(float(d[2])),
            "tangentalDistortion2": repr(float(d[3])), "skew": "0.0",
            "sensorMinU": "0", "sensorMinV": "0", "sensorMaxU": repr(float(w * QCA_UNITS)),
            "sensorMaxV": repr(float(h * QCA_UNITS))})
    ET.indent(root)
    with atomic_file(path, "wb") as f:
        f.write(ET.tostring(root, encoding="ascii", xml_declaration=True))


# ----------------------------------------------------------------------------- EasyMocap

def _easymocap_files(path) -> tuple[Path, Path]:
    p = Path(path)
    folder = p if p.is_dir() else p.parent
    intri, extri = folder / "intri.yml", folder / "extri.yml"
    for f in (intri, extri):
        if not f.is_file():
            raise CalibrationError(f"{path}: EasyMocap needs intri.yml and extri.yml in {folder}; {f.name} is missing")
    return intri, extri


def _fs_names(fs) -> list[str]:
    node = fs.getNode("names")
    out = []
    for i in range(node.size()):
        v = node.at(i)
        out.append(v.string() if v.isString() else str(int(v.real())))
    return out


def read_easymocap(path) -> Calibration:
    import cv2  # deferred: OpenCV's FileStorage only for this format
    intri_f, extri_f = _easymocap_files(path)
    fi = cv2.FileStorage(str(intri_f), cv2.FILE_STORAGE_READ)
    fe = cv2.FileStorage(str(extri_f), cv2.FILE_STORAGE_READ)
    try:
        names = _fs_names(fi)
        if not names:
            raise CalibrationError(f"{intri_f}: no 'names' list")
        missing_ext = [n for n in names if fe.getNode(f"T_{n}").empty()]
        if missing_ext:
            raise CalibrationError(f"{extri_f}: camera {missing_ext[0]!r} has no T_{missing_ext[0]}")
        size, K, dist, R, t = [], [], [], [], []
        for n in names:
            where = f"{intri_f}: camera {n!r}"
            k = fi.getNode(f"K_{n}").mat()
            if k is None:
                raise CalibrationError(f"{where}: no K_{n}")
            H, W = fi.getNode(f"H_{n}"), fi.getNode(f"W_{n}")
            if H.empty() or W.empty():
                raise CalibrationError(f"{where}: no image size (H_{n}, W_{n}); EasyMocap files from its own tools "
                                       "may lack it: add H_<name> and W_<name> (pixels) to intri.yml")
            size.append((W.real(), H.real()))
            K.append(k)
            d = fi.getNode(f"dist_{n}").mat()
            dist.append(_dist5(np.zeros(5) if d is None else d, where))
            rot = fe.getNode(f"Rot_{n}").mat()
            R.append(rot if rot is not None else _rodrigues_to_matrix(fe.getNode(f"R_{n}").mat()))
            t.append(fe.getNode(f"T_{n}").mat().reshape(3))
    finally:
        fi.release()
        fe.release()
    return Calibration(names, size, K, dist, R, t, source=str(path))


def write_easymocap(cal: Calibration, path) -> None:
    """``path``: the folder that gets intri.yml and extri.yml."""
    import cv2  # deferred: OpenCV's FileStorage only for this format
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    for fname, fill in (("intri.yml", _fill_intri), ("extri.yml", _fill_extri)):
        tmp = folder / f".{fname}.partial.yml"
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for n in cal.names:
            fs.write("", n)
        fs.endWriteStruct()
        fill(fs, cal)
        fs.release()
        tmp.replace(folder / fname)


def _fill_intri(fs, cal):
    for c, n in enumerate(cal.names):
        fs.write(f"K_{n}", cal.K[c])
        fs.write(f"dist_{n}", cal.dist[c].reshape(1, 5))
        fs.write(f"H_{n}", int(cal.image_size[c, 1]))
        fs.write(f"W_{n}", int(cal.image_size[c, 0]))


def _fill_extri(fs, cal):
    for c, n in enumerate(cal.names):
        fs.write(f"R_{n}", _matrix_to_rodrigues(cal.R[c]).reshape(3, 1))
        fs.write(f"Rot_{n}", cal.R[c])
        fs.write(f"T_{n}", cal.t[c].reshape(3, 1))


# ----------------------------------------------------------------------------- ours

def read_npz(path, frame: int = 0) -> Calibration:
    with np.load(path) as z:
        missing = [k for k in ("K", "R", "t", "image_size") if k not in z.files]
        if missing:
            raise CalibrationError(f"{path}: not a cameras.npz of ours (missing {', '.join(missing)})")
        K, R, t = z["K"], z["R"], z["t"]
        dist = z["dist"] if "dist" in z.files else np.zeros((R.shape[0], 5))
        size = np.asarray(z["image_size"]).reshape(-1)
        names = [str(n) for n in z["names"]] if "names" in z.files else None
    C, T = R.shape[:2]
    if not 0 <= frame < T:
        raise CalibrationError(f"{path}: frame {frame} requested, the rig has {T} frames")
    notes = [f"moving rig: the cameras of frame {frame} of {T}"] if rig_moves(K, R, t) else []
    return Calibration(names or [f"cam{c}" for c in range(C)], np.broadcast_to(size[:2], (C, 2)), K[:, frame], dist,
                       R[:, frame], t[:, frame], source=str(path), notes=notes)


def rig_moves(K, R, t) -> bool:
    """Whether per-frame camera arrays (C, T, ...) change over the frames (any camera)."""
    return bool(np.ptp(R, axis=1).max() > 0 or np.ptp(t, axis=1).max() > 0 or np.ptp(K, axis=1).max() > 0)


def write_npz(cal: Calibration, path, n_frames: int = 1) -> None:
    if len({tuple(s) for s in cal.image_size.tolist()}) > 1:
        raise CalibrationError(f"{path}: cameras.npz holds one image size for every camera; this rig has "
                               f"{sorted({tuple(s) for s in cal.image_size.tolist()})}")
    rep = lambda a: np.repeat(a[:, None], n_frames, axis=1)  # noqa: E731
    with atomic_file(path, "wb") as f:
        np.savez_compressed(f, K=rep(cal.K), R=rep(cal.R), t=rep(cal.t), dist=cal.dist,
                            image_size=cal.image_size[0].astype(np.int64), names=np.array(cal.names))


def from_rig_frame(K, R, t, dist, image_size, frame: int = 0, names=None, source: str = "") -> Calibration:
    """A Calibration of frame ``frame`` of a rig's per-frame arrays (``K`` (C, T, 3, 3), ``R``,
    ``t``, ``dist`` (C, 5), one ``image_size`` (w, h)): what a sequence's calibration.toml holds."""
    C = np.asarray(R).shape[0]
    return Calibration(names or [f"cam{c}" for c in range(C)], np.broadcast_to(np.asarray(image_size)[:2], (C, 2)),
                       np.asarray(K)[:, frame], dist, np.asarray(R)[:, frame], np.asarray(t)[:, frame], source=source)


def ring_rig(n_cams: int = 3, seed: int = 0, radius_m: float = 4.0, size=(1280, 720)) -> Calibration:
    """An example rig: ``n_cams`` cameras on a circle of ``radius_m`` around the origin, each
    at its own height looking at (0, 0, 1), with its own intrinsics and a small distortion
    with all five coefficients non-zero (seeded): what the round-trip tests and
    benchmarks/rig.py write into every format."""
    rng = np.random.default_rng(seed)
    R, t, K, dist = [], [], [], []
    w, h = size
    for c in range(n_cams):
        az = 2 * np.pi * c / n_cams + 0.3
        eye = np.array([radius_m * np.cos(az), radius_m * np.sin(az), 1.5 + 0.3 * c])
        Rc, tc = look_at(eye, np.array([0.0, 0.0, 1.0]))
        R.append(Rc)
        t.append(tc)
        f = 0.7 * w + 0.08 * w * rng.random()
        K.append([[f, 0, w / 2 + rng.normal(0, 5)], [0, f * 1.001, h / 2 + rng.normal(0, 5)], [0, 0, 1]])
        dist.append(rng.normal(0, [0.05, 0.02, 0.001, 0.001, 0.005]))
    return Calibration([f"cam_{c}" for c in range(n_cams)], [list(size)] * n_cams, K, dist, R, t, source="ring rig")


def angle_deg(a, b) -> float:
    """Angle between two vectors, degrees."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(float(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1))))
