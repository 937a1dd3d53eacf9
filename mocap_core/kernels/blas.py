"""One BLAS thread for small-matrix work.

The models here work on matrices of a few hundred rows or columns at most (123 x 123
covariances, per-pattern blocks of them), where a multi-threaded BLAS only adds
synchronisation: on a 2-core machine with the other core busy, ``numpy.linalg.eigh`` of a
123 x 123 matrix took 326 ms with two OpenBLAS threads and 6.7 ms with one. Parallelism is
kept at the level of takes, passes and evaluation cells instead.

The limit is process-wide (OpenBLAS has one thread setting). Entries nest: only a thread's
outermost entry sets and restores it, so inner uses cost nothing (a fresh ``threadpool_limits``
inspects the loaded libraries, about 1.6 ms). Across threads, threadpoolctl lets one thread at a
time control OpenBLAS (the first to set a limit, until it restores it); an entry from another
thread meanwhile changes nothing, and the limit already holds for every thread.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

_state = threading.local()


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Context manager (and, as ``@one_blas_thread()``, decorator) running its body with one BLAS thread."""
    if getattr(_state, "depth", 0):
        _state.depth += 1
        try:
            yield
        finally:
            _state.depth -= 1
        return
    _state.depth = 1
    limits = threadpool_limits(limits=1, user_api="blas")
    try:
        yield
    finally:
        _state.depth = 0
        limits.restore_original_limits()
