"""The per-file fill shared by ``fill`` and the bulk flow: strict JSON, one line for a file too
large for memory, outputs that never appear without their fill.json, and reruns that repair."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.fill_job import finished_report, lone_outputs, report_path
from mocap_core.io.c3d import write_filled_c3d
from mocap_fill.cli import main
from tests.conftest import ROOT, SAMPLES, SHARED

DRIBBLE = SHARED / "cmu41" / "cmu_dribble_shoot_basketball.c3d"


def _environment() -> dict:
    return os.environ | {"PYTHONPATH": str(ROOT)}


def _strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def _cut_sample(path: Path) -> Path:
    """85_02 with a 2-second gap of LWRA, as a real C3D."""
    take = read_take(SAMPLES / "85_02.c3d", CMU41)
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[200:440, CMU41.index("LWRA")] = True
    write_filled_c3d(SAMPLES / "85_02.c3d", take.with_missing(removed), path)
    return path


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("model")
    assert main(["train", str(SAMPLES / "02_05.c3d"), "--out", str(out), "--seed", "1"]) == 0
    return out


@pytest.mark.slow
@pytest.mark.skipif(not DRIBBLE.is_file(), reason="../shared/data/cmu41 is not present")
def test_a_damaged_take_gives_strict_json_and_no_warnings(model_dir, tmp_path):
    """512 zeroed bytes at offset 24576 of the dribble take: adaptive fills samples it can give
    no standard deviation for; fill.json says null there, and numpy warns of nothing."""
    damaged = tmp_path / "damaged.c3d"
    data = bytearray(DRIBBLE.read_bytes())
    data[24576 : 24576 + 512] = bytes(512)
    damaged.write_bytes(bytes(data))
    out = tmp_path / "out"
    command = [sys.executable, "-m", "mocap_fill.cli", "fill", str(damaged), "--model", str(model_dir)]
    done = subprocess.run([*command, "--out", str(out)], capture_output=True, text=True, env=_environment())
    assert done.returncode == 0, done.stderr
    assert "Warning" not in done.stderr, done.stderr
    report = _strict_json((out / "damaged.fill.json").read_text())
    assert report["samples_filled"] > 0
    unknown = [g for g in report["gap_list"] if g["filled"] and "std_mm_mean" not in g]
    assert unknown, "the damaged take should have filled samples without a standard deviation"
    assert report["model"]["sha256"] and Path(report["model"]["path"]) == model_dir.resolve()


@pytest.mark.slow
def test_a_file_too_large_for_memory_fails_alone(tmp_path):
    """Under an address-space cap of 200 MiB above what the command holds after start-up, a
    65,000-frame take (85_02 tiled, with gaps) runs out of memory: one line names it, the small
    take after it is filled, and the exit code is 1."""
    import ezc3d

    source = ezc3d.c3d(str(SAMPLES / "85_02.c3d"))
    big = ezc3d.c3d()
    for name in ("RATE", "LABELS"):
        big["parameters"]["POINT"][name]["value"] = source["parameters"]["POINT"][name]["value"]
    points = source["data"]["points"]
    n = 65_000
    tiled = np.tile(points, (1, 1, -(-n // points.shape[2])))[:, :, :n].copy()
    for k, start in enumerate(range(100, n - 100, 400)):
        tiled[:3, k % 41, start : start + 60] = np.nan
    big["data"]["points"] = tiled
    big_path, small_path = tmp_path / "long.c3d", _cut_sample(tmp_path / "small.c3d")
    big.write(str(big_path))
    capped = (
        "import os, resource, sys\n"
        "from mocap_fill.cli import main\n"
        "held = int(open('/proc/self/statm').read().split()[0]) * os.sysconf('SC_PAGE_SIZE')\n"
        "resource.setrlimit(resource.RLIMIT_AS, (held + 200 * 2**20, resource.RLIM_INFINITY))\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    out = tmp_path / "out"
    arguments = ["fill", str(big_path), str(small_path), "--out", str(out), "--method", "trial-pca"]
    done = subprocess.run(
        [sys.executable, "-c", capped, *arguments, "--marker-set", "cmu41"],
        capture_output=True,
        text=True,
        env=_environment(),
    )
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert lines[0].startswith(f"mocap-fill: {big_path}: out of memory") and len(lines) == 2, done.stderr
    assert lines[1] == "mocap-fill: 1 of 2 inputs failed"
    assert "small.c3d: filled 240 samples" in done.stdout
    assert (out / "small.fill.json").is_file() and not (out / "long.c3d").exists()
    assert not list(out.glob(".*.part*"))


@pytest.mark.slow  # fills a dozen takes while watching the folder, then kills the fill
def test_an_output_never_appears_without_its_fill_json(tmp_path):
    """A fill of twelve takes, watched while it runs and killed half-way: every output seen has
    its fill.json beside it; a rerun completes every take and leaves no temporary file."""
    inbox, out = tmp_path / "in", tmp_path / "out"
    inbox.mkdir()
    for i in range(12):
        shutil.copy(SAMPLES / "02_05.c3d", inbox / f"take{i:02d}.c3d")
    command = [sys.executable, "-m", "mocap_fill.cli", "fill", str(inbox), "--out", str(out), "--method", "linear"]
    # its own process group, so that the kill takes the job's reader and writer children with it
    job = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_environment(), start_new_session=True
    )
    seen_outputs = 0
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(list(out.glob("*.fill.json"))) < 5:
        for output in out.glob("*.c3d"):
            if not output.name.startswith("."):
                assert report_path(output).is_file(), f"{output} without its fill.json"
                seen_outputs += 1
        time.sleep(0.01)
    os.killpg(job.pid, signal.SIGKILL)
    job.wait()
    visible = [p for p in out.glob("*.c3d") if not p.name.startswith(".")]
    assert seen_outputs and 0 < len(visible) < 12, "the job must be watched and killed mid-batch"
    assert all(report_path(p).is_file() for p in visible)
    assert main(["fill", str(inbox), "--out", str(out), "--method", "linear"]) == 0
    for i in range(12):
        output = out / f"take{i:02d}.c3d"
        assert finished_report(inbox / output.name, [output]) is not None
    assert not list(out.glob(".*.part*"))


@pytest.mark.slow
def test_a_rerun_of_the_bulk_fill_repairs_a_lone_output_or_fill_json(tmp_path):
    """The bulk flow's per-take task, run directly: a take whose fill.json was lost, or whose
    output was lost, is filled again; one complete is skipped."""
    pytest.importorskip("prefect")
    from pipelines.bulk_fill import fill_take_task

    inbox, outbox = tmp_path / "in", tmp_path / "out"
    inbox.mkdir()
    _cut_sample(inbox / "take.c3d")
    run = fill_take_task.fn
    first = run(str(inbox / "take.c3d"), "take.c3d", {}, str(outbox), "adaptive", {})
    assert first["status"] == "filled" and first["method"] == "trial-pca", first  # no model: the fallback
    outputs = [outbox / "take.c3d", outbox / "take.parquet"]
    assert finished_report(inbox / "take.c3d", outputs) is not None and (outbox / "take.gaps.png").is_file()
    assert run(str(inbox / "take.c3d"), "take.c3d", {}, str(outbox), "adaptive", {})["status"] == "skipped"

    report_path(outputs[0]).unlink()
    assert lone_outputs(outputs) == outputs
    again = run(str(inbox / "take.c3d"), "take.c3d", {}, str(outbox), "adaptive", {})
    assert again["status"] == "filled" and "repaired" in again
    assert finished_report(inbox / "take.c3d", outputs) is not None

    outputs[1].unlink()  # a fill.json whose output is missing is not done either
    assert finished_report(inbox / "take.c3d", outputs) is None
    assert run(str(inbox / "take.c3d"), "take.c3d", {}, str(outbox), "adaptive", {})["status"] == "filled"
    assert all(p.is_file() for p in outputs) and not list(outbox.glob(".*.part*"))


def test_out_pointing_at_an_input_file_is_one_line(tmp_path, capsys):
    source = tmp_path / "take.c3d"
    shutil.copy(SAMPLES / "85_02.c3d", source)
    before = source.read_bytes()
    assert main(["fill", str(source), "--out", str(source), "--method", "linear"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"mocap-fill: error: --out {source}: is a file (one of the inputs)") and "\n" not in err
    assert source.read_bytes() == before


def test_json_text_writes_null_for_what_json_cannot_hold():
    from mocap_core.io.files import json_text

    data = {"mean": np.float64("nan"), "values": [np.inf, -np.inf, 1.5, np.int64(3), np.bool_(True)]}
    assert _strict_json(json_text(data)) == {"mean": None, "values": [None, None, 1.5, 3, True]}
    with pytest.raises(TypeError):
        json_text({"path": Path("x")})  # anything else JSON cannot hold is an error, not a string
