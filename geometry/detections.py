"""What counts as detected in 2D keypoints (x px, y px, confidence): one definition for the
detector loop, the tracker, the evaluator and FLEX's inference."""
from __future__ import annotations

import numpy as np

#: a person is detected (a tracked detection, a usable view-frame for FLEX) when at least
#: this many of its joints are
MIN_JOINTS = 4


def detected_joints(kp, min_conf: float = 0.0) -> np.ndarray:
    """(...) bool: the joints of ``kp`` (..., 17, 3) whose confidence is above ``min_conf``
    (NaN confidence counts as 0)."""
    return np.nan_to_num(np.asarray(kp, float)[..., 2]) > min_conf


def detected_person(kp, min_conf: float = 0.0) -> np.ndarray:
    """(...) bool over the leading axes of ``kp`` (..., 17, 3): at least :data:`MIN_JOINTS`
    detected joints."""
    return detected_joints(kp, min_conf).sum(-1) >= MIN_JOINTS
