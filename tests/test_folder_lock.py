"""The output folder's lock (``mocap_core.io.locking``) between real processes: one job writes,
a second waits or gives up, and no lock file is left in the folder afterwards."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from pathlib import Path

import pytest

from mocap_core.io.locking import LOCK_NAME, FolderBusy, folder_lock

fork = pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs the fork start method")


def _hold(folder: Path, locked, release) -> None:
    with folder_lock(folder):
        locked.set()
        release.wait(30)


def _wait_for_it(folder: Path, got: Path) -> None:
    with folder_lock(folder, timeout_s=30, poll_s=0.05):
        got.write_text(str(os.getpid()))


def _count(folder: Path, counter: Path, inside: Path, rounds: int) -> None:
    for _ in range(rounds):
        with folder_lock(folder, timeout_s=60, poll_s=0.001):
            os.close(os.open(inside, os.O_CREAT | os.O_EXCL))  # fails if another process is inside too
            counter.write_text(str(int(counter.read_text()) + 1))
            os.unlink(inside)


@fork
def test_a_second_process_waits_for_the_first_or_gives_up_and_no_lock_file_is_left(tmp_path):
    ctx = multiprocessing.get_context("fork")
    folder, got = tmp_path / "out", tmp_path / "got"
    locked, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold, args=(folder, locked, release))
    holder.start()
    assert locked.wait(30)
    with pytest.raises(FolderBusy, match=rf"another fill job is writing here \(pid {holder.pid} since"):
        with folder_lock(folder, timeout_s=0.3, poll_s=0.05):
            pass
    waiter = ctx.Process(target=_wait_for_it, args=(folder, got))
    waiter.start()
    time.sleep(0.5)
    assert not got.exists()  # still waiting
    release.set()
    holder.join(30)
    waiter.join(30)
    assert holder.exitcode == 0 and waiter.exitcode == 0
    assert got.read_text() == str(waiter.pid)
    assert list(folder.iterdir()) == []


@fork
def test_processes_taking_turns_never_hold_it_together(tmp_path):
    """Each release removes the lock file while others wait on it; a waiter that then locks the
    removed file must notice and lock the new one, or two would write at once."""
    ctx = multiprocessing.get_context("fork")
    folder, counter, inside = tmp_path / "out", tmp_path / "counter", tmp_path / "inside"
    folder.mkdir()
    counter.write_text("0")
    workers = [ctx.Process(target=_count, args=(folder, counter, inside, 40)) for _ in range(4)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(120)
    assert [w.exitcode for w in workers] == [0, 0, 0, 0]
    assert counter.read_text() == "160"
    assert list(folder.iterdir()) == []


@fork
def test_a_killed_holder_leaves_a_file_that_the_next_job_locks_and_removes(tmp_path):
    ctx = multiprocessing.get_context("fork")
    folder = tmp_path / "out"
    locked, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold, args=(folder, locked, release))
    holder.start()
    assert locked.wait(30)
    os.kill(holder.pid, signal.SIGKILL)
    holder.join(30)
    assert [p.name for p in folder.iterdir()] == [LOCK_NAME]  # the kernel dropped the lock, not the file
    with folder_lock(folder, timeout_s=0):
        pass
    assert list(folder.iterdir()) == []
