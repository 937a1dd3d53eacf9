"""No process started by ``fill`` or ``evaluate`` outlives the command, also when it is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, SAMPLES

TAKE = SAMPLES / "85_02.c3d"  # the model is trained on 02_05, another subject
BUSY_CPU_S = 3.0  # a worker's imports take about 1.5 s of CPU; beyond that it is filling cells


def _session_members(session: int) -> list[str]:
    """Live (non-zombie) processes of ``session``, from /proc, as 'pid cmdline'."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            fields = stat[stat.rfind(")") + 2 :].split()  # state, ppid, pgrp, session, ...
            if int(fields[3]) == session and fields[0] != "Z":
                command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                found.append(f"{entry.name} {command[:120]}")
        except (OSError, ValueError, IndexError):
            continue  # exited while being read
    return found


def _worker_cpu_s(session: int) -> list[float]:
    """CPU seconds of each of the session's loky workers."""
    tick = os.sysconf("SC_CLK_TCK")
    out = []
    for member in _session_members(session):
        if "LokyProcess" in member:
            try:
                stat = Path(f"/proc/{member.split()[0]}/stat").read_text()
            except OSError:
                continue
            utime, stime = stat[stat.rfind(")") + 2 :].split()[11:13]
            out.append((int(utime) + int(stime)) / tick)
    return out


def _left_after(session: int, grace_s: float) -> list[str]:
    """The session's processes still alive ``grace_s`` after its leader ended (children such as
    the forkserver need a moment to see their parent gone)."""
    deadline = time.monotonic() + grace_s
    while (members := _session_members(session)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return members


def _command(*args: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from mocap_fill.cli import main; sys.exit(main())", *map(str, args)]


pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to list processes")


@pytest.mark.slow
def test_fill_and_evaluate_leave_no_process_behind(model_dir, tmp_path):
    for args in (
        ("fill", TAKE, "--model", model_dir, "--out", tmp_path / "filled"),
        ("evaluate", TAKE, "--model", model_dir, "--methods", "linear,global-pca", "--missing", "10", "--seeds", "0"),
    ):
        job = subprocess.Popen(
            [*_command(*args), *(("--report", tmp_path / "report") if args[0] == "evaluate" else ())],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            cwd=ROOT,  # python -c imports this checkout first
            start_new_session=True,
        )
        _, err = job.communicate(timeout=120)
        assert job.returncode == 0, err.decode()
        assert _left_after(job.pid, grace_s=5.0) == [], args[0]


@pytest.mark.slow
def test_evaluate_workers_exit_when_the_command_is_terminated(model_dir, tmp_path):
    """SIGTERM runs no exit handler: the workers must notice on their own that their parent is gone."""
    command = _command(
        "evaluate", TAKE, "--model", model_dir, "--methods", "adaptive", "--missing", "10,15", "--seeds", "0,1"
    )
    job = subprocess.Popen(
        [*command, "--report", tmp_path / "report"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=ROOT,  # python -c imports this checkout first
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while len(busy := _worker_cpu_s(job.pid)) < 2 or min(busy) < BUSY_CPU_S:  # imported, and filling
            assert job.poll() is None, "evaluate ended before it could be stopped"
            assert time.monotonic() < deadline, f"the workers did not get busy: {busy}"
            time.sleep(0.2)
        job.send_signal(signal.SIGTERM)
        job.wait(timeout=30)
        assert _left_after(job.pid, grace_s=15.0) == []
    finally:
        try:  # do not leave them behind if the test failed
            os.killpg(job.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
