"""The motion of one subject: per-frame local rig rotations plus a root trajectory."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.kinematics import forward_kinematics, forward_kinematics_global
from geometry.skeleton import N_BONES, N_RIG, rig_to_h36m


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

    def global_rotations(self) -> np.ndarray:
        """(T, R, 3, 3) global rotation of every rig joint's frame."""
        return forward_kinematics_global(self.rotations, self.bone_lengths, self.root_pos)[1]
