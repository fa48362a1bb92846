"""Inference API: ``flex.load()`` and ``FlexReconstructor.reconstruct(kp2d) -> FlexOutput``."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from geometry.bvh_writer import write_rig_bvh
from geometry.camera import subject_frame_rotation, subject_to_camera
from geometry.rotations import matrix_to_quat, quat_to_matrix

from .fit import FitConfig, fit_to_views
from .model import Flex, FlexConfig
from .normalize import normalize_views
from .weights import WeightsError, first_line, float_state, read

DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "assets" / "flex_default.pt"
#: the shortest input accepted: the window the temporal convolutions of a network with one
#: fusion block see (F_S: 3 blocks of kernel 5; each extra fusion block widens it by 4
#: frames, zero-padded at the ends); shorter inputs give no temporal context and are refused
RECEPTIVE_FIELD = 13
MAX_VIEWS = 8
#: a view-frame whose usable joints all lie within this many pixels of each other (all on
#: one point) holds no pose and is treated as missing
MIN_SPREAD_PX = 2.0


@dataclass
class FlexOutput:
    """A reconstruction (numpy). K views, T frames.

    joints3d: (K, T, 17, 3) metres, root-relative, in each input view's subject-centred
        frame: the view's camera (OpenCV axes: x right, y down, z forward) turned, without
        roll, until its optical axis passes through the subject's root
        (:func:`geometry.camera.subject_frame_rotation`). Without intrinsics that is the
        frame 2D can determine; :meth:`to_camera_frame` turns it into the camera frame
        when the intrinsics are known.
    bones: (10,) metres, the one symmetric skeleton (geometry.skeleton.BONE_NAMES).
    rotations: (T, 20, 4) local rig quaternions wxyz shared by all views; the root entry
        is the root rotation in view 0's subject-centred frame.
    root_rotations: (K, T, 4) root rotation in each view's subject-centred frame.
    root_depth_over_focal: (K, T) root depth divided by the focal length (m / px): with a
        known focal length f (px), depth = f * this.
    contacts: (T, 2) probability that [right, left] foot is planted.
    root_px: (K, T, 2) the root (pelvis) pixel position each view's 2D put it at.
    refined: whether the multi-view 2D fit (:mod:`flex.fit`) refined the network's output.
    view_mask: (K, T) bool, the view-frames whose 2D the network could use (>= 4 joints,
        spread over more than ``MIN_SPREAD_PX``); elsewhere the output is the network's
        guess from the other views and frames, with no evidence of that view-frame behind
        it (a view with no True is only a guess of its root orientation).
    """

    joints3d: np.ndarray
    bones: np.ndarray
    rotations: np.ndarray
    root_rotations: np.ndarray
    root_depth_over_focal: np.ndarray
    contacts: np.ndarray
    root_px: np.ndarray
    refined: bool = False
    view_mask: np.ndarray | None = None

    def to_camera_frame(self, K_intrinsics) -> np.ndarray:
        """joints3d in each view's camera frame (K, T, 17, 3), root-relative, metres, given
        the intrinsics: (3, 3) for all views or (K, 3, 3) / (K, T, 3, 3). Only the ray
        through the root pixel is used (nothing is re-estimated)."""
        Kin = np.asarray(K_intrinsics, dtype=float)
        n_views, n_frames = self.joints3d.shape[:2]
        try:
            Kin = np.broadcast_to(Kin if Kin.ndim != 3 else Kin[:, None], (n_views, n_frames, 3, 3))
        except ValueError:
            raise ValueError(f"K_intrinsics must be (3, 3), ({n_views}, 3, 3) or ({n_views}, {n_frames}, 3, 3); "
                             f"got {np.shape(K_intrinsics)}") from None
        uv1 = np.concatenate([self.root_px, np.ones(self.root_px.shape[:-1] + (1,))], axis=-1)
        ray = np.einsum("ktij,ktj->kti", np.linalg.inv(Kin), uv1)
        return subject_to_camera(self.joints3d, subject_frame_rotation(ray))

    def to_bvh(self, path, fps: float = 25.0, view: int = 0):
        """Export the motion as BVH (our rig; root path at the origin, the root rotation of
        ``view`` turned from the view's (subject-centred, OpenCV) axes to an upright Z-up world)."""
        q = self.rotations.copy()
        # camera frame (y down, z forward) -> an upright world (z up): x_w = x_c, y_w = z_c, z_w = -y_c
        cam_to_world = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
        q[:, 0] = matrix_to_quat(cam_to_world @ quat_to_matrix(self.root_rotations[view]))
        root = np.zeros((q.shape[0], 3))
        root[:, 2] = self.bones[1] + self.bones[2] + 0.08  # pelvis at standing height
        write_rig_bvh(path, q, root, self.bones, fps)


class FlexReconstructor:
    """A loaded FLEX generator in inference mode."""

    def __init__(self, model: Flex, facts: dict | None = None):
        self.model = model.eval()
        self.facts = facts or {}

    def reconstruct(self, kp2d, refine: bool = False, fit: FitConfig | None = None) -> FlexOutput:
        """kp2d: (K, T, 17, 3) pixel x, pixel y, confidence (H36M-17 order). NaN joints
        and confidence 0 are missing; a view may be missing in some frames (or all:
        :attr:`FlexOutput.view_mask` says which view-frames had usable 2D). A view-frame
        whose joints all lie on one point (spread < ``MIN_SPREAD_PX``) is missing too.

        refine: after the network, fit its output to the 2D of every view (:mod:`flex.fit`;
        no camera parameters; about 0.9 s per 100 frames and view on one CPU core).
        Without it the output is the network's alone (the paper's method)."""
        a = np.asarray(kp2d, dtype=np.float32)
        if a.ndim != 4 or a.shape[2:] != (17, 3):
            raise ValueError(f"kp2d must be (K, T, 17, 3) = views, frames, H36M joints, (x px, y px, confidence); got {a.shape}")
        K, T = a.shape[:2]
        if not 1 <= K <= MAX_VIEWS:
            raise ValueError(f"kp2d must have 1 to {MAX_VIEWS} views, got K = {K}")
        if T < RECEPTIVE_FIELD:
            raise ValueError(f"kp2d has {T} frames; FLEX needs at least {RECEPTIVE_FIELD} (its receptive field)")
        a = a.copy()
        bad = ~np.isfinite(a).all(-1)
        a[bad] = 0.0  # NaN joints are missing: confidence 0, never propagated
        a[..., 2] = np.clip(a[..., 2], 0.0, 1.0)
        if not (a[..., 2] > 0).any():
            raise ValueError("kp2d has no joint with confidence > 0")
        used = a[..., 2] > 0
        lo = np.where(used[..., None], a[..., :2], np.inf).min(axis=2)
        hi = np.where(used[..., None], a[..., :2], -np.inf).max(axis=2)
        point = used.any(-1) & ((hi - lo).max(-1) < MIN_SPREAD_PX)  # (K, T): all joints on one point
        a[point] = 0.0
        kp = torch.from_numpy(a)[None]
        nv = normalize_views(kp)
        if not bool(nv["view_mask"].any()):
            raise ValueError("kp2d has no view-frame with >= 4 usable joints spread over more than "
                             f"{MIN_SPREAD_PX:g} px; nothing to reconstruct from")
        with torch.no_grad():
            out = self.model(nv["x"], nv["log_size"], nv["view_mask"])
        if refine:
            out = fit_to_views(out, nv["x"], nv["log_scale"], fit or FitConfig())
        log_zf = (out.log_depth - nv["log_scale"][..., None])[0]
        root_q = matrix_to_quat(out.root_rot[0].numpy().astype(np.float64))  # (K, T, 4)
        rot = out.local_quats[0].numpy().astype(np.float64)
        rot[:, 0] = root_q[0]
        return FlexOutput(joints3d=out.joints3d[0].numpy().astype(np.float64),
                          bones=out.bones[0].numpy().astype(np.float64),
                          rotations=rot,
                          root_rotations=root_q,
                          root_depth_over_focal=np.exp(log_zf.numpy()).astype(np.float64),
                          contacts=torch.sigmoid(out.contact_logits[0]).numpy().astype(np.float64),
                          root_px=nv["centre"][0].numpy().astype(np.float64), refined=bool(refine),
                          view_mask=nv["view_mask"][0].numpy().copy())


def load(path=None) -> FlexReconstructor:
    """Load FLEX weights: the bundled ``assets/flex_default.pt`` by default, else ``path``
    (an exported file or a training checkpoint ``last.pt``)."""
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    st = read(path, "weights")  # weights_only: a crafted file cannot run code (flex/weights.py)
    # an exported file carries training facts; a training checkpoint only its step
    facts = st.get("facts", {}) if "state_dict" in st else {"step": st.get("step")}
    try:
        cfg = FlexConfig(**st["config"])
        model = Flex(cfg)
        model.load_state_dict(float_state(st))
    except (TypeError, ValueError, RuntimeError) as e:
        raise WeightsError(f"{path} does not fit this FLEX model: {first_line(e)}") from None
    return FlexReconstructor(model, facts)
