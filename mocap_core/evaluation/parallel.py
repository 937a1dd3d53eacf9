"""Independent jobs on worker processes that never outlive the caller.

joblib's default (loky) pool is reusable: its workers wait for more work after the call returns
and are stopped by the parent's exit handlers. A parent ended by SIGTERM or SIGKILL (a timeout,
a scheduler cancelling a job) runs no exit handler, and the workers were left behind, orphans of
init. Here the pool lives for one call only (shut down when the results are consumed, killed if
the caller stops early), and each worker also exits on its own as soon as its parent is gone.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence

PARENT_POLL_S = 0.5
# thread pools of the numeric libraries in the workers: cores / workers threads each (as joblib sets
# them), unless the caller's environment says otherwise
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: a daemon thread ends this process once ``parent`` has died (the
    worker is then re-parented, so its parent id changes)."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def map_in_processes(function: Callable, arguments: Sequence[tuple], n_jobs: int) -> Iterator:
    """``function(*args)`` for each tuple of ``arguments``, in order, on up to ``n_jobs``
    processes; in this process when one job, one worker, or a daemonic caller (which may not
    have children) leaves nothing to parallelise."""
    n_workers = min(n_jobs, len(arguments))
    if n_workers <= 1 or multiprocessing.current_process().daemon:
        yield from (function(*args) for args in arguments)
        return
    from joblib.externals.loky import ProcessPoolExecutor

    threads = str(max(1, (os.cpu_count() or 1) // n_workers))
    env = {name: os.environ.get(name, threads) for name in THREAD_VARIABLES}
    pool = ProcessPoolExecutor(max_workers=n_workers, initializer=_exit_with_parent, initargs=(os.getpid(),), env=env)
    try:
        yield from pool.map(function, *zip(*arguments, strict=True))
    except BaseException:  # an error, or the caller closed the generator early
        pool.shutdown(wait=True, kill_workers=True)
        raise
    pool.shutdown(wait=True)
