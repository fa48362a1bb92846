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

import os
import time
from typing import Callable, Iterable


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
