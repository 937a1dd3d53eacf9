"""The Prefect API server a ``pipeline`` command runs its flows against.

Prefect would start a temporary server of its own for a flow called without ``PREFECT_API_URL``,
but that server outlives a command killed with ``kill -9``, and two commands started together
on a fresh home both migrate its database at once and fail. Here the command starts the same
server (Prefect's app under uvicorn) itself: the kernel kills it when the command ends, however
it ends (Linux's parent-death signal), and it is started under a lock on the home, so the
database is prepared by one command while another waits. Its output goes to
``HOME/prefect/server.log``, not to the terminal. With ``PREFECT_API_URL`` already set, that
server is used and nothing is started.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock, Timeout

from mocap_core.io.isolated_process import die_with_parent

# Preparing a fresh database takes ~13 s here and over 120 s on a busy machine.
STARTUP_TIMEOUT_S = 300.0
_PORT_TAKEN = 3  # uvicorn's exit code when it cannot bind


class ServerError(RuntimeError):
    """The Prefect server could not be started; the message is one line."""


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _healthy(url: str) -> bool:
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=2) as answer:
            return answer.status == 200
    except OSError:
        return False


def _launch(port: int, log: Path) -> subprocess.Popen:
    # Prefect's location without importing it: Prefect reads its settings when first imported,
    # which must happen after PREFECT_API_URL is set
    package = Path(importlib.util.find_spec("prefect").origin).parent
    command = [
        sys.executable,
        "-m",
        "uvicorn",
        "--app-dir",
        str(package.parent),
        "--factory",
        "prefect.server.api.server:create_app",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        "--log-level",
        "error",
        "--lifespan",
        "on",
    ]
    # what Prefect's own temporary server sets: no UI, the ephemeral server's profile
    env = os.environ | {"PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1", "PREFECT__SERVER_FINAL": "1"}
    env.pop("PREFECT_API_URL", None)
    parent = os.getpid()
    with open(log, "ab") as out:
        return subprocess.Popen(
            command,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=out,
            preexec_fn=lambda: die_with_parent(parent),
        )


def _start(home: Path, timeout_s: float) -> tuple[str, subprocess.Popen]:
    log = home / "server.log"
    deadline = time.monotonic() + timeout_s
    while True:
        port = _free_port()
        url = f"http://127.0.0.1:{port}/api"
        process = _launch(port, log)
        while time.monotonic() < deadline:
            if _healthy(url):
                return url, process
            code = process.poll()
            if code is not None:
                break
            time.sleep(0.2)
        else:
            _stop(process)
            raise ServerError(f"the Prefect server did not answer within {timeout_s:.0f} s (see {log})")
        if code != _PORT_TAKEN:
            raise ServerError(f"the Prefect server exited with code {code} while starting (see {log})")


def _stop(process: subprocess.Popen) -> None:
    process.terminate()
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


@contextmanager
def prefect_server(prefect_home: str | Path, timeout_s: float = STARTUP_TIMEOUT_S) -> Iterator[str]:
    """Run a Prefect server for the duration of the block and point ``PREFECT_API_URL`` at it
    (yields the URL). Call before Prefect is first used in this process."""
    if os.environ.get("PREFECT_API_URL"):
        yield os.environ["PREFECT_API_URL"]
        return
    home = Path(prefect_home)
    home.mkdir(parents=True, exist_ok=True)
    lock = FileLock(home / ".server-start.lock")
    try:
        # one command at a time prepares (migrates) the database and starts its server
        with lock.acquire(timeout=timeout_s):
            url, process = _start(home, timeout_s)
    except Timeout:
        raise ServerError(
            f"{home}: another command has been preparing this Prefect home for {timeout_s:.0f} s; try again later"
        ) from None
    os.environ["PREFECT_API_URL"] = url
    try:
        yield url
    finally:
        _send_pending_logs()  # before the server goes: else Prefect prints that it cannot reach it
        os.environ.pop("PREFECT_API_URL", None)
        _stop(process)


def _send_pending_logs() -> None:
    handlers = sys.modules.get("prefect.logging.handlers")
    if handlers is not None:
        try:
            handlers.APILogWorker.drain_all(timeout=10)
        except Exception:  # the logs are a courtesy; the command's result stands
            pass
