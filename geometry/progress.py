"""Progress bars that suit a terminal and a log file alike (tqdm).

On a terminal a bar redraws as usual. When stderr is not a terminal (a log file, CI, a pipe)
every redraw would become part of the log, so the bar redraws at most every
:data:`LOG_INTERVAL_S` seconds; it still ends with its one-line summary (tqdm's final
state: count, elapsed, rate).
"""
from __future__ import annotations

import sys

from tqdm import tqdm

#: the least time between two redraws of a bar written to a log, seconds
LOG_INTERVAL_S = 30.0


def progress_bar(*args, **kwargs) -> tqdm:
    """``tqdm(*args, **kwargs)``, redrawn at most every LOG_INTERVAL_S when stderr is not a
    terminal (the caller's ``mininterval`` wins if it is longer)."""
    stream = kwargs.get("file") or sys.stderr
    if not getattr(stream, "isatty", lambda: False)():
        kwargs["mininterval"] = max(float(kwargs.get("mininterval", 0.1)), LOG_INTERVAL_S)
        kwargs["maxinterval"] = max(float(kwargs.get("maxinterval", 10.0)), LOG_INTERVAL_S)
    return tqdm(*args, **kwargs)
