"""One BLAS thread for small-matrix work.

The models here work on matrices of a few hundred rows or columns at most (123 x 123
covariances, per-pattern blocks of them), where a multi-threaded BLAS only adds
synchronisation: on a 2-core machine with the other core busy, ``numpy.linalg.eigh`` of a
123 x 123 matrix took 326 ms with two OpenBLAS threads and 6.7 ms with one. Parallelism is
kept at the level of takes, passes and evaluation cells instead.

The limit is process-wide (BLAS libraries have one thread setting). Entries nest and may come
from several threads: the limit is set by the first entry and restored by the last exit, so
inner and concurrent uses cost nothing and no thread restores the limit under another one.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

_lock = threading.Lock()
_depth = 0
_limits: threadpool_limits | None = None


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Context manager (and, as ``@one_blas_thread()``, decorator) running its body with one BLAS thread."""
    global _depth, _limits
    with _lock:
        if _depth == 0:
            _limits = threadpool_limits(limits=1, user_api="blas")
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0 and _limits is not None:
                _limits.restore_original_limits()
                _limits = None
