"""``python -m flex.video cam0.mp4 cam1.mp4 [...] --out motion/``: FLEX on your own videos.

The entry point only; the work is :mod:`eval.video` (it needs the evaluator's real 2D
detector, tracker and cross-view association). Like ``flex.train``, this is a command of
the ``flex`` package that imports outside it; the model itself (``flex.model``,
``flex.api``) does not.
"""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    # here, not at the top: flex sits below eval; this is only the command's documented name
    from eval.video import main as run
    return run(argv)


if __name__ == "__main__":
    sys.exit(main())
