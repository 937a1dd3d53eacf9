"""An exclusive lock on an output folder, so two fill jobs (CLI or bulk flow) never write
into the same folder at once, and the leftovers of a killed one can be removed safely.

It is an ``flock`` on a lock file: the kernel drops it when the holder exits or crashes, so
a dead job never blocks the next one.
"""

from __future__ import annotations

import fcntl
import os
import time
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".mocap-fill.lock"


class FolderBusy(RuntimeError):
    """Another job holds the folder's lock."""


@contextmanager
def folder_lock(folder: Path, timeout_s: float = 0.0, poll_s: float = 0.5):
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    handle = open(path, "a+")
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    handle.seek(0)
                    holder = handle.read().strip() or "another process"
                    raise FolderBusy(f"{folder}: another fill job is writing here ({holder})") from None
                time.sleep(poll_s)
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()} since {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}")
        handle.flush()
        yield
    finally:
        handle.close()


def remove_stale_parts(folder: Path) -> list[Path]:
    """Temporary files left by a killed writer (``.name.XXXX.part.ext``, in the folder's
    whole tree); safe under the lock."""
    stale = [p for p in folder.rglob(".*.part*") if p.is_file()]
    for path in stale:
        path.unlink(missing_ok=True)
    return stale
