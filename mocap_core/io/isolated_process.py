"""A forkserver child that does not re-run the caller's ``__main__``.

multiprocessing prepares every spawn/forkserver child by re-running the parent's main module
(as ``__mp_main__``), so that functions defined there can be unpickled. The isolated reader's
target lives in this package, so that is never needed, and it would cost every file the import
time of whatever the caller's script imports (Prefect: more than a second) and fail for scripts
without an ``if __name__ == "__main__":`` guard. ``IsolatedProcess`` drops the main-module entries
from the preparation data; everything else is multiprocessing's own forkserver launch.

This relies on the launch code of CPython 3.10-3.13; elsewhere ``process_class`` returns the
context's ordinary Process (children then re-run ``__main__`` as multiprocessing normally does).

``die_with_parent`` makes a child end when the process that started it ends, however it ends
(``kill -9`` included): Linux's parent-death signal, set through ``prctl``.
"""

from __future__ import annotations

import ctypes
import io
import os
import signal
import sys

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> None:
    """Have the kernel kill this process (SIGKILL) when its parent ends; exit now if the parent
    (``parent_pid``, when given) has already gone. A no-op where prctl is missing."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            return
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)  # the parent died before the signal was armed


_MAIN_KEYS = ("init_main_from_path", "init_main_from_name")

try:
    from multiprocessing import forkserver, popen_forkserver, reduction, spawn, util
    from multiprocessing.context import ForkServerProcess, set_spawning_popen

    _SUPPORTED = (3, 10) <= sys.version_info < (3, 14) and hasattr(popen_forkserver.Popen, "_launch")
except ImportError:  # no forkserver on this platform
    _SUPPORTED = False

if _SUPPORTED:

    class _Popen(popen_forkserver.Popen):
        def _launch(self, process_obj):
            prep_data = spawn.get_preparation_data(process_obj._name)
            for key in _MAIN_KEYS:
                prep_data.pop(key, None)
            buf = io.BytesIO()
            set_spawning_popen(self)
            try:
                reduction.dump(prep_data, buf)
                reduction.dump(process_obj, buf)
            finally:
                set_spawning_popen(None)
            self.sentinel, w = forkserver.connect_to_new_process(self._fds)
            _parent_w = os.dup(w)
            self.finalizer = util.Finalize(self, util.close_fds, (_parent_w, self.sentinel))
            with open(w, "wb", closefd=True) as f:
                f.write(buf.getbuffer())
            self.pid = forkserver.read_signed(self.sentinel)

    class IsolatedProcess(ForkServerProcess):
        @staticmethod
        def _Popen(process_obj):
            return _Popen(process_obj)


def process_class(ctx):
    """The Process class to start isolated children with in ``ctx``."""
    if _SUPPORTED and ctx.get_start_method() == "forkserver":
        return IsolatedProcess
    return ctx.Process
