"""One exit-code rule for ``fill`` and ``pipeline fill``: 0 when every input was filled (or
skipped, already done), 1 when any input was rejected or the command could not run, 2 for a
usage error. Two ``pipeline fill`` started together on a fresh home print no traceback."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from mocap_fill.cli import main
from tests.conftest import ROOT, SAMPLES, SHARED

DRIBBLE = SHARED / "cmu41" / "cmu_dribble_shoot_basketball.c3d"


def _inbox(tmp_path, bad: bool):
    inbox = tmp_path / "inbox"
    inbox.mkdir(exist_ok=True)
    shutil.copy(SAMPLES / "02_05.c3d", inbox / "good.c3d")
    if bad:
        data = bytearray(SAMPLES.joinpath("cmu_dribble_shoot_basketball.c3d").read_bytes())
        data[16:18] = b"\x01\x00"  # the data start moved: refused
        (inbox / "bad.c3d").write_bytes(bytes(data))
    return inbox


def test_fill_exits_0_when_all_filled_1_when_any_rejected_2_on_usage(tmp_path, capsys):
    inbox = _inbox(tmp_path, bad=False)
    assert main(["fill", str(inbox), "--method", "spline", "--out", str(tmp_path / "a")]) == 0
    inbox = _inbox(tmp_path, bad=True)
    assert main(["fill", str(inbox), "--method", "spline", "--out", str(tmp_path / "b")]) == 1
    assert (tmp_path / "b" / "good.c3d").is_file()  # the batch went on past the bad file
    capsys.readouterr()
    with pytest.raises(SystemExit) as usage:
        main(["fill", str(inbox), "--method", "no-such-method", "--out", str(tmp_path / "c")])
    assert usage.value.code == 2


def _pipeline_fill(home, inbox, outbox, model) -> list[str]:
    command = [sys.executable, "-m", "mocap_fill.cli", "pipeline", "fill", "--home", str(home)]
    return [*command, "--inbox", str(inbox), "--outbox", str(outbox), "--model", str(model)]


def _environment() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "MLFLOW_", "MOCAP_FILL_"))}
    return env | {"PYTHONPATH": str(ROOT)}


@pytest.fixture
def model(tmp_path):
    path = tmp_path / "model"
    assert main(["train", str(SAMPLES / "85_02.c3d"), "--out", str(path)]) == 0
    return path


@pytest.mark.slow
def test_pipeline_fill_exits_1_when_a_take_is_rejected_and_0_when_all_are_filled(tmp_path, model):
    inbox = _inbox(tmp_path, bad=True)
    env = _environment()
    run = subprocess.run(
        _pipeline_fill(tmp_path / "home", inbox, tmp_path / "out", model), capture_output=True, text=True, env=env
    )
    summary = json.loads(run.stdout)
    assert run.returncode == 1 and summary["filled"] == 1 and len(summary["rejected"]) == 1, run.stderr
    (inbox / "bad.c3d").unlink()
    run = subprocess.run(
        _pipeline_fill(tmp_path / "home", inbox, tmp_path / "out", model), capture_output=True, text=True, env=env
    )
    assert run.returncode == 0 and json.loads(run.stdout)["skipped_done"] == 1, run.stderr


@pytest.mark.slow
def test_two_pipeline_fills_on_a_fresh_home_print_no_traceback(tmp_path, model):
    inbox = _inbox(tmp_path, bad=False)
    env = _environment()
    jobs = [
        subprocess.Popen(
            _pipeline_fill(tmp_path / "home", inbox, tmp_path / f"out{i}", model),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for i in range(2)
    ]
    results = [(job.wait(timeout=900), *job.communicate()) for job in jobs]
    for code, out, err in results:
        assert "Traceback" not in err and len(err.strip().splitlines()) <= 1, err[:2000]
        assert code == 0, err
        assert json.loads(out)["filled"] == 1
