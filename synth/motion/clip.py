"""The motion of one subject: per-frame local rig rotations plus a root trajectory."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.kinematics import forward_kinematics, forward_kinematics_global
from geometry.skeleton import N_BONES, N_RIG, RIG_INDEX, rig_to_h36m


@dataclass
class MotionClip:
    """One subject's motion in the world frame (metres, Z up, floor at z = 0).

    Attributes:
        rotations: (T, R, 4) local rig quaternions wxyz (R = 20, see geometry.skeleton);
            entry 0 is the root's global orientation.
        root_pos: (T, 3) world position of the pelvis, metres.
        bone_lengths: (10,) symmetric bone lengths, metres (constant over time).
        foot_contact: (T, 2) bool, [right foot, left foot] planted on the floor.
        fps: frames per second.
        name: what produced it (scene/role or source BVH file).
    """

    rotations: np.ndarray
    root_pos: np.ndarray
    bone_lengths: np.ndarray
    foot_contact: np.ndarray
    fps: float
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        T = self.rotations.shape[0]
        if self.rotations.shape != (T, N_RIG, 4):
            raise ValueError(f"rotations: expected (T, {N_RIG}, 4), got {self.rotations.shape}")
        if self.root_pos.shape != (T, 3):
            raise ValueError(f"root_pos: expected ({T}, 3), got {self.root_pos.shape}")
        if self.bone_lengths.shape != (N_BONES,):
            raise ValueError(f"bone_lengths: expected ({N_BONES},), got {self.bone_lengths.shape}")
        if self.foot_contact.shape != (T, 2):
            raise ValueError(f"foot_contact: expected ({T}, 2), got {self.foot_contact.shape}")

    @property
    def n_frames(self) -> int:
        return self.rotations.shape[0]

    def joints_rig(self) -> np.ndarray:
        """(T, R, 3) world positions of all rig joints, metres."""
        return forward_kinematics(self.rotations, self.bone_lengths, self.root_pos)

    def joints3d(self) -> np.ndarray:
        """(T, 17, 3) world positions of the H36M joints, metres."""
        return rig_to_h36m(self.joints_rig())

    def foot_forward(self) -> np.ndarray:
        """(T, 2, 3) unit horizontal forward direction of the [right, left] foot: the y
        axis of each ankle's global frame (rest: feet point along the body's +Y)."""
        g = self.global_rotations()[:, [RIG_INDEX["r_ankle"], RIG_INDEX["l_ankle"]]][..., :, 1].copy()
        g[..., 2] = 0.0
        n = np.linalg.norm(g, axis=-1, keepdims=True)
        return np.where(n > 1e-6, g / np.maximum(n, 1e-9), np.array([0.0, 1.0, 0.0]))

    def global_rotations(self) -> np.ndarray:
        """(T, R, 3, 3) global rotation of every rig joint's frame."""
        return forward_kinematics_global(self.rotations, self.bone_lengths, self.root_pos)[1]
