"""One task per item on local processes or a Dask cluster: the engine of ``synth.dataset
--workers/--dask`` and ``eval.run --workers/--dask``.

No scheduler of our own: local workers are a ``concurrent.futures.ProcessPoolExecutor``
(spawned, so nothing of the parent's state leaks in; each exits when the main process
dies, even by SIGKILL), ``--dask local`` a ``distributed.LocalCluster`` of single-threaded
worker processes, ``--dask tcp://HOST:PORT`` an existing scheduler. Results reach the
caller through ``done(result)`` in completion order; what a task returns is the caller's
business (it should not raise: a failed item is a result that says so).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Callable, Iterable


class FolderLock:
    """One run per output folder: ``FOLDER/<NAME>`` holds the pid and host of the run that
    writes there. A second run refuses with one line (``ERROR``, a ValueError subclass by
    default) while that process lives; a lock left by a dead process on this host is taken
    over. Subclasses set NAME, WHAT (the command's name, for the message) and ERROR."""

    NAME = ".lock"
    WHAT = "another run"
    ERROR = ValueError

    def __init__(self, folder):
        self.path = Path(folder) / self.NAME
        self.held = False

    def __enter__(self):
        import socket
        me = {"pid": os.getpid(), "host": socket.gethostname()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    other = json.loads(self.path.read_text())
                except (OSError, ValueError):
                    other = {}
                if other.get("host") == me["host"] and not process_alive(other.get("pid")):
                    self.path.unlink(missing_ok=True)  # stale: its process is gone
                    continue
                raise self.ERROR(f"another {self.WHAT} run (pid {other.get('pid')} on {other.get('host')}) is "
                                 f"writing to {str(self.path.parent)!r}; wait for it to finish, or remove "
                                 f"{self.path} if it is not running") from None
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self.held = True
            return self
        raise self.ERROR(f"cannot take the lock {self.path}")

    def __exit__(self, *exc):
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False


def process_alive(pid) -> bool:
    """Whether process ``pid`` exists on this host."""
    try:
        os.kill(int(pid), 0)
    except (TypeError, ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


class SchedulerUnreachable(Exception):
    """``--dask ADDRESS`` names no reachable scheduler (the message says which)."""


class DaskMissing(Exception):
    """``--dask`` without Dask distributed installed."""


def check_dask_address(address: str | None) -> str | None:
    """The error line for a ``--dask`` value that is neither ``local`` nor a scheduler
    address (``tcp://`` / ``tls://``), else None."""
    if address is not None and address != "local" and not address.startswith(("tcp://", "tls://")):
        return f"--dask must be local or a scheduler address tcp://HOST:PORT, got {address!r}"
    return None


def exit_with_parent(parent_pid: int) -> None:
    """Worker initialiser: exit when the main process dies (even by SIGKILL). Linux: the
    kernel's parent-death signal; elsewhere a watcher thread polls the parent pid."""
    import signal
    import threading
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)

    def watch():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def run_local(fn: Callable, tasks: Iterable, workers: int, done: Callable, fresh_process: bool = False) -> None:
    """``fn(task)`` for every task on ``workers`` spawned local processes, ``done(result)``
    as each completes. ``fresh_process``: one process per task (for libraries with
    process-global state, e.g. bpy). Ctrl-C cancels what has not started."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    kw = {"max_tasks_per_child": 1} if fresh_process else {}
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=exit_with_parent,
                             initargs=(os.getpid(),), **kw) as ex:
        futs = [ex.submit(fn, t) for t in tasks]
        try:
            for f in as_completed(futs):
                done(f.result())
        except KeyboardInterrupt:
            for f in futs:
                f.cancel()
            raise


def run_dask(fn: Callable, tasks: list, keys: list[str], address: str, workers: int, done: Callable) -> None:
    """``fn(task)`` for every task on Dask: ``address`` ``local`` starts a LocalCluster of
    ``workers`` single-threaded processes here, else the scheduler at ``address`` is used
    (its workers must import this project). ``keys``: one unique Dask key per task.
    Raises :class:`DaskMissing` or :class:`SchedulerUnreachable` (one line each)."""
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise DaskMissing("--dask needs Dask distributed: pip install 'dask[distributed]'") from None
    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=max(workers, 1), threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as e:
            raise SchedulerUnreachable(f"cannot reach the Dask scheduler at {address}: {e}") from None
    try:
        futs = client.map(fn, tasks, key=keys, pure=False)
        for f in as_completed(futs):
            done(f.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
