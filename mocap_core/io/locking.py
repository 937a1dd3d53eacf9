"""An exclusive lock on an output folder, so two fill jobs (CLI or bulk flow) never write
into the same folder at once, and the leftovers of a killed one can be removed safely.

The lock is ``filelock``'s native lock (``flock`` on Unix) on a file in the folder: the kernel
drops it when the holder exits or crashes, so a dead job never blocks the next one; and it
lives in the folder itself, so it excludes any job writing there, whichever user runs it.
The holder removes the file before it lets go, so no lock file is left behind. A waiter that
then locks the removed file sees that it is no longer the folder's and tries again on a new one.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from filelock import FileLock, Timeout

LOCK_NAME = ".mocap-fill.lock"


class FolderBusy(RuntimeError):
    """Another job holds the folder's lock."""


class _Replaced(OSError):
    """The file locked is no longer the one at the lock's path (its holder removed it)."""


def _claim(path: Path):
    """``on_acquired`` hook: refuse a removed or replaced file, else write who holds it."""

    def check_and_sign(fd: int) -> None:
        try:
            current = os.stat(path)
        except FileNotFoundError:
            raise _Replaced(path) from None
        if not os.path.samestat(current, os.fstat(fd)):
            raise _Replaced(path)
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"pid {os.getpid()} since {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}".encode())

    return check_and_sign


def _holder(path: Path) -> str:
    with suppress(OSError):
        return path.read_text().strip() or "another process"
    return "another process"


@contextmanager
def folder_lock(folder: Path, timeout_s: float = 0.0, poll_s: float = 0.5) -> Iterator[None]:
    """Hold ``folder``'s lock (waiting up to ``timeout_s``) or raise ``FolderBusy``."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    lock = FileLock(path, on_acquired=_claim(path))
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            lock.acquire(timeout=max(0.0, deadline - time.monotonic()), poll_interval=poll_s)
            break
        except Timeout:
            raise FolderBusy(f"{folder}: another fill job is writing here ({_holder(path)})") from None
        except _Replaced:
            continue  # the holder before us removed the file as it let go: lock the new one
    try:
        yield
    finally:
        with suppress(OSError):
            path.unlink()  # while still held: a waiter that locks the removed file tries again
        lock.release()


def remove_stale_parts(folder: Path) -> list[Path]:
    """Temporary files left by a killed writer (``.name.XXXX.part.ext``, in the folder's
    whole tree); safe under the lock."""
    stale = [p for p in folder.rglob(".*.part*") if p.is_file()]
    for path in stale:
        path.unlink(missing_ok=True)
    return stale
