"""A synthetic twin of a real capture rig: ``synth.render --rig CALIB``.

The cameras are static and exactly the file's (geometry.calibration: image size,
intrinsics, distortion), expressed in this project's world (Z up, floor at z = 0, the scene
around the origin) by one rigid transform that is recorded in meta.json (``rig``):

    X_ours = R_ours_file @ X_file + t_ours_file

* **Up.** ``--up x|y|z|-x|-y|-z`` names the file's up axis. Without it, up is the mean of the
  cameras' image-up directions (an upright camera's -y axis; portrait videos of a rotated
  camera are upright too), snapped to the nearest file axis when within
  :data:`SNAP_DEG` (Qualisys and EasyMocap rigs are Z up; a board-calibrated anipose rig is
  often -Y up).
* **Floor.** The file's origin is taken to lie on the floor (where a calibration board or a
  Qualisys L-frame lies): the floor is the plane through it perpendicular to up.
* **Stage.** The scene's centre (its people's mean root position) is placed where the cameras
  look: below the point nearest every
  optical axis (geometry.calibration.shared_point), or at ``--stage X Y`` (metres, on the
  file's floor, in the file's axes turned so that up is +Z; for a Z-up file the file's own
  X and Y).

* **Heading.** ``--occlusion`` with a fixed rig searches the people's heading instead of the
  cameras: the rig is turned about the vertical through the stage (``heading_deg``, part of
  the recorded transform) until the sequence lands in the band (synth.difficulty).

The ground truth is then the file's rig filming our people: reprojecting ``joints3d_world``
mapped back with the recorded transform through the file's cameras gives ``joints2d``
(benchmarks/rig_twin.py checks it to 1e-6 px).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from geometry.calibration import Calibration, angle_deg, shared_point

from .cameras import CameraRig

#: an estimated up within this many degrees of a file axis is taken to be that axis
SNAP_DEG = 25.0
AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1), "-x": (-1, 0, 0), "-y": (0, -1, 0), "-z": (0, 0, -1)}


class RigError(ValueError):
    """A rig that cannot be twinned (one line)."""


def file_up(cal: Calibration, up: str | None = None) -> tuple[np.ndarray, str]:
    """The file's up direction (3,) and how it was found."""
    if up:
        if up not in AXES:
            raise RigError(f"--up must be one of {', '.join(AXES)}, got {up!r}")
        return np.array(AXES[up], float), f"--up {up}"
    mean = (-cal.R[:, 1, :]).mean(0)  # each camera's image-up in the file's world
    if np.linalg.norm(mean) < 1e-6:
        raise RigError(f"{cal.source}: the cameras' image-up directions cancel out; give the file's up axis with --up")
    mean /= np.linalg.norm(mean)
    name, axis = min(AXES.items(), key=lambda kv: angle_deg(mean, kv[1]))
    off = angle_deg(mean, axis)
    if off <= SNAP_DEG:
        return np.array(axis, float), f"the cameras' mean image-up, {off:.1f} deg from the file's {name} axis"
    return mean, f"the cameras' mean image-up ({off:.1f} deg from the nearest axis, {name}: not snapped)"


def twin_transform(cal: Calibration, up: str | None = None, stage=None, centre_xy=(0.0, 0.0),
                   heading_deg: float = 0.0) -> dict:
    """{"R_ours_file" (3, 3), "t_ours_file" (3,), "up_file", "up_from", "stage_file_xy"}: the
    rigid transform of the module docstring; the stage goes to ``centre_xy`` (the scene's
    centre on our floor), the rig turned by ``heading_deg`` about the vertical through it (the
    same as turning the people the other way: what ``--occlusion`` searches with a fixed rig)."""
    u, how = file_up(cal, up)
    A = Rotation.align_vectors([[0.0, 0.0, 1.0]], [u])[0].as_matrix()  # the smallest turn taking up to +Z
    if stage is None:
        p = A @ shared_point(cal)
        xy = p[:2]
    else:
        xy = np.asarray(stage, float).reshape(2)
    Rz = Rotation.from_euler("z", heading_deg, degrees=True).as_matrix()
    t = np.array([centre_xy[0], centre_xy[1], 0.0]) - Rz @ np.array([xy[0], xy[1], 0.0])
    return {"R_ours_file": Rz @ A, "t_ours_file": t, "up_file": u, "up_from": how, "stage_file_xy": xy,
            "heading_deg": float(heading_deg)}


def twin_rig(cal: Calibration, n_frames: int, up: str | None = None, stage=None, centre_xy=(0.0, 0.0),
             keep_distortion: bool = True, heading_deg: float = 0.0) -> tuple[CameraRig, dict]:
    """The static CameraRig of ``cal`` over ``n_frames`` in our world, and the record for
    meta.json (``rig``). ``centre_xy``: where on our floor the scene is centred (its pair's
    mean root position: the stage goes there). ``keep_distortion`` False: pinhole cameras
    (what Blender renders)."""
    sizes = {tuple(s) for s in cal.image_size.tolist()}
    if len(sizes) > 1:
        raise RigError(f"{cal.source}: the cameras have different image sizes ({sorted(sizes)}); a rig here "
                       "has one image size")
    tr = twin_transform(cal, up, stage, centre_xy, heading_deg)
    ours = cal.transformed(tr["R_ours_file"], tr["t_ours_file"])
    rep = lambda a: np.repeat(a[:, None], n_frames, axis=1)  # noqa: E731
    dist = ours.dist if keep_distortion else np.zeros_like(ours.dist)
    rig = CameraRig(K=rep(ours.K), R=rep(ours.R), t=rep(ours.t), dist=dist, image_size=tuple(int(v) for v in sizes.pop()),
                    kinds=["static"] * ours.n_cams)
    heights = ours.centres()[:, 2]
    notes = list(cal.notes)
    if (heights <= 0).any():
        notes.append(f"cameras {[n for n, h in zip(cal.names, heights) if h <= 0]} are below the floor: check --up")
    if not keep_distortion and np.any(cal.dist):
        notes.append("the file's lens distortion is not rendered (Blender has no OpenCV lens model): the images and "
                     "labels are pinhole; --labels-only keeps the distortion in the labels")
    info = {"file": cal.source, "camera_names": list(cal.names), "up_from": tr["up_from"],
            "up_file": tr["up_file"].round(6).tolist(), "stage_file_xy": [round(float(v), 4) for v in tr["stage_file_xy"]],
            "heading_deg": tr["heading_deg"],
            "R_ours_file": tr["R_ours_file"].tolist(), "t_ours_file": tr["t_ours_file"].tolist(),
            "distortion": bool(keep_distortion and np.any(cal.dist)), "camera_heights_m": heights.round(3).tolist(),
            "notes": notes}
    return rig, info
