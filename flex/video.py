"""``python -m flex.video cam0.mp4 cam1.mp4 [...] --out motion/``: FLEX on your own videos.

The command's documented name; the work is :mod:`flex.people.video` (BlazePose in tracked
crops, the per-view trackers, the camera-free cross-view association and FLEX per person,
all in :mod:`flex.people`, which reads no ground truth).
"""
from __future__ import annotations

import sys

from flex.people.video import main

if __name__ == "__main__":
    sys.exit(main())
