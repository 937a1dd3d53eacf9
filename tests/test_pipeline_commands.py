"""The pipeline commands as a user runs them: bad arguments fail in one line before Prefect
starts, ``ui`` takes its MLflow server down with it, ``schedule`` says how to reach its server."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import psutil
import pytest

from pipelines.commands import schedule_hint
from tests.conftest import ROOT


def _run(*args: str, cwd) -> subprocess.CompletedProcess:
    env = os.environ | {"MOCAP_FILL_HOME": str(cwd / "home")}
    return subprocess.run(
        [sys.executable, "-m", "mocap_fill.cli", *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["pipeline", "ingest", "nope.csv"], "nope.csv: no such manifest"),
        (["pipeline", "fill", "--inbox", ".", "--outbox", "out", "--set", "foo=1"], "unknown setting(s) foo"),
        (["pipeline", "fill", "--inbox", "missing", "--outbox", "out"], "missing: the inbox is not a folder"),
        (["pipeline", "train", str(ROOT / "data_manifests" / "samples.csv"), "--param", "nope=1"], "nope"),
    ],
)
@pytest.mark.slow
def test_bad_pipeline_arguments_fail_in_one_line_before_prefect_starts(args, message, tmp_path):
    done = _run(*args, cwd=tmp_path)
    assert done.returncode == 1
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "home" / "prefect").exists() or not any((tmp_path / "home" / "prefect").iterdir())


def test_schedule_hint_reaches_the_server_it_started():
    hint = schedule_hint("http://127.0.0.1:4200/api", ["mocap-fill-bulk-fill/nightly-cleanup"], own_server=True)
    assert (
        "PREFECT_API_URL=http://127.0.0.1:4200/api prefect deployment run 'mocap-fill-bulk-fill/nightly-cleanup'"
        in hint
    )
    assert "UI: http://127.0.0.1:4200" in hint and "Ctrl+C" in hint and "Prefect server it started" in hint


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_ui_stops_its_mlflow_server_on_sigterm_and_sigint(sig, tmp_path):
    port = _free_port()
    env = os.environ | {"MOCAP_FILL_HOME": str(tmp_path / "home")}
    ui = subprocess.Popen(
        [sys.executable, "-m", "mocap_fill.cli", "ui", "--port", str(port)],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2):
                    break
            except OSError:
                assert ui.poll() is None, "ui exited before its server answered"
                time.sleep(1)
        else:
            pytest.fail("the MLflow UI did not answer")
        family = psutil.Process(ui.pid).children(recursive=True)
        assert family, "the MLflow server runs in a child"
        ui.send_signal(sig)
        ui.wait(timeout=60)
        _, alive = psutil.wait_procs(family, timeout=30)
        assert not alive, f"still serving: {alive}"
        with pytest.raises(OSError):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2)
    finally:
        for child in psutil.Process(ui.pid).children(recursive=True) if ui.poll() is None else []:
            child.kill()
        ui.kill()
        ui.wait()


@pytest.mark.slow
def test_pipeline_ingest_that_succeeds_prints_no_traceback(tmp_path):
    """Run twice on one home: the second finds every take unchanged and ends fastest, where a
    server stopped while its task-run recorder still writes logs 'Error flushing 1 events'."""
    manifest = str(ROOT / "data_manifests" / "samples.csv")
    for _ in range(2):
        done = _run("pipeline", "ingest", "--home", str(tmp_path / "home"), manifest, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert '"status"' in done.stdout
        assert done.stderr == "", done.stderr
