"""A command killed with ``kill -9`` leaves no process behind: the isolation's forkserver and its
children (``fill``) and the Prefect server (``pipeline fill``) die with it, within seconds."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import CMU41_DIR, ROOT, SAMPLES

LONGEST = CMU41_DIR / "HDM_bd_05-01_01_120.c3d"  # 5,920 frames: a child takes a while over it

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z":
            tree.setdefault(int(fields[1]), []).append(int(entry))
    return tree


def _descendants(pid: int) -> set[int]:
    tree, out, todo = _children(), set(), [pid]
    while todo:
        for child in tree.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                alive.add(pid)
        except OSError:
            pass
    return alive


def _kill_when(
    command: list[str], ready, timeout_s: float, cwd: Path, grace_s: float = 10.0
) -> tuple[dict[int, str], set[int]]:
    """Start ``command``, wait until ``ready(command lines of its descendants)``, kill -9 the
    command alone (not its group: a crash of the command, not of its children); return
    ({descendant seen: its command line}, those still alive ``grace_s`` later)."""
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    job = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seen: dict[int, str] = {}
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline and job.poll() is None:
            now = {pid: _cmdline(pid) for pid in _descendants(job.pid)}
            seen |= {pid: line for pid, line in now.items() if line}
            if ready(list(now.values())):
                break
            time.sleep(0.05)
        assert job.poll() is None, "the command ended before its children were there"
        assert time.monotonic() < deadline, "the children never appeared"
        os.kill(job.pid, signal.SIGKILL)
        job.wait()
        end = time.monotonic() + grace_s
        while _alive(set(seen)) and time.monotonic() < end:
            time.sleep(0.1)
        return seen, _alive(set(seen))
    finally:
        for pid in _alive(set(seen)):  # never leave a process behind, whatever the test says
            os.kill(pid, signal.SIGKILL)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.slow
def test_a_killed_fill_leaves_no_forkserver_or_child(tmp_path):
    source = LONGEST if LONGEST.is_file() else SAMPLES / "02_05.c3d"
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    for i in range(40):
        shutil.copy(source, inbox / f"take{i:02d}.c3d")
    command = [sys.executable, "-m", "mocap_fill.cli", "fill", str(inbox), "--method", "spline"]
    command += ["--out", str(tmp_path / "out")]
    # the forkserver and one of its children (a reader or a writer) at work
    out = tmp_path / "out"

    def child_at_work(lines: list[str]) -> bool:
        return sum("forkserver" in x for x in lines) >= 2

    # a child at work has the forkserver's signal armed: it must go at once, not finish its file
    seen, alive = _kill_when(command, child_at_work, 240, tmp_path, grace_s=1.0)
    written = set(out.glob("*.c3d"))
    assert child_at_work(list(seen.values()))
    assert not alive, [seen[pid] for pid in alive]
    time.sleep(3)
    assert set(out.glob("*.c3d")) == written  # nothing renamed into place after the command died


@pytest.mark.slow
def test_a_killed_pipeline_fill_leaves_no_prefect_server(tmp_path):
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    for i in range(6):
        shutil.copy(SAMPLES / "02_05.c3d", inbox / f"take{i:02d}.c3d")
    model = tmp_path / "model"
    train = [sys.executable, "-m", "mocap_fill.cli", "train", str(SAMPLES / "85_02.c3d"), "--out", str(model)]
    subprocess.run(train, check=True, capture_output=True, env=os.environ | {"PYTHONPATH": str(ROOT)})
    command = [sys.executable, "-m", "mocap_fill.cli", "pipeline", "fill", "--home", str(tmp_path / "home")]
    command += ["--inbox", str(inbox), "--outbox", str(tmp_path / "out"), "--model", str(model)]

    def server_and_reader(lines: list[str]) -> bool:
        return any("uvicorn" in x for x in lines) and any("forkserver" in x for x in lines)

    # 10 s: a forkserver still importing when the command dies arms its signal when done
    seen, alive = _kill_when(command, server_and_reader, 400, tmp_path)
    assert server_and_reader(list(seen.values()))
    assert not alive, [seen[pid] for pid in alive]
