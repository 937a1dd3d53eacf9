"""Untrusted files are read and written in a child process: a crash, a hang or a memory blow-up
costs that file (one C3DError naming it), never the batch."""

import time
from concurrent.futures import ThreadPoolExecutor

import ezc3d
import numpy as np
import pytest

from mocap_core import CMU41, C3DError, read_take
from mocap_core.io.c3d import marker_labels
from mocap_core.io.isolated import (
    marker_labels_isolated,
    read_take_isolated,
    read_takes_by_subject_isolated,
    run_isolated,
    write_filled_c3d_isolated,
)
from tests.conftest import CMU41_DIR, SAMPLES

GOOD = SAMPLES / "85_02.c3d"


@pytest.fixture
def crashing_copy(tmp_path):
    """02_01 with ANALOG:GAIN's dimension count (byte 3959) changed from 1 to 236: ezc3d SIGSEGVs."""
    source = CMU41_DIR / "02_01.c3d"
    if not source.exists():
        pytest.skip("../shared/data/cmu41 is not present")
    data = bytearray(source.read_bytes())
    assert data[3959] == 0x01
    data[3959] = 0xEC
    path = tmp_path / "gain_dims.c3d"
    path.write_bytes(bytes(data))
    return path


def test_the_precheck_refuses_the_crashing_file_before_ezc3d(crashing_copy):
    with pytest.raises(C3DError, match=r"gain_dims\.c3d: corrupt parameter section \(parameter GAIN has 236 dim"):
        read_take(crashing_copy, CMU41)
    with pytest.raises(C3DError, match=r"gain_dims\.c3d: corrupt parameter section"):
        read_take_isolated(crashing_copy, CMU41)


def test_a_real_ezc3d_segfault_costs_only_that_file(crashing_copy):
    # ezc3d itself, without the pre-check, really crashes on this file: in a child it is one error.
    with pytest.raises(C3DError, match=r"gain_dims\.c3d: the C3D reader crashed \(signal 11, SIGSEGV\)") as info:
        run_isolated(ezc3d.c3d, (str(crashing_copy),), crashing_copy, 60, None)
    assert "\n" not in str(info.value)
    np.testing.assert_array_equal(read_take_isolated(GOOD, CMU41).positions, read_take(GOOD, CMU41).positions)


def test_a_hang_is_stopped_at_the_time_limit(tmp_path):
    start = time.monotonic()
    with pytest.raises(C3DError, match=r"slow\.c3d: the C3D reader took longer than 0\.5 s and was stopped"):
        run_isolated(time.sleep, (30,), tmp_path / "slow.c3d", 0.5, None)
    assert time.monotonic() - start < 10


def test_a_memory_blow_up_is_one_error(tmp_path):
    with pytest.raises(C3DError, match=r"big\.c3d: the C3D reader needs more memory than the 0\.25 GiB"):
        run_isolated(bytearray, (2 * 2**30,), tmp_path / "big.c3d", 60, 2**28)


def test_ordinary_errors_come_back_unchanged(tmp_path):
    empty = tmp_path / "empty.c3d"
    empty.write_bytes(b"")
    with pytest.raises(C3DError, match=r"empty\.c3d: file is empty"):
        read_take_isolated(empty, CMU41)


def test_isolated_read_and_write_match_the_plain_ones_from_threads(tmp_path, crashing_copy):
    files = sorted(SAMPLES.glob("*.c3d"))

    def job(path):
        try:
            return read_take_isolated(path, CMU41, timeout_s=120)
        except C3DError as exc:
            return exc

    with ThreadPoolExecutor(max_workers=3) as pool:
        results = list(pool.map(job, [*files, crashing_copy]))
    assert isinstance(results[-1], C3DError)
    for path, take in zip(files, results[:-1], strict=True):
        plain = read_take(path, CMU41)
        np.testing.assert_array_equal(take.positions, plain.positions)
        assert take.sha256 == plain.sha256 and take.first_frame == plain.first_frame
    target = tmp_path / "out.c3d"
    write_filled_c3d_isolated(GOOD, results[files.index(GOOD)], target)
    np.testing.assert_allclose(read_take(target, CMU41).positions, read_take(GOOD, CMU41).positions, atol=1e-3)
    assert list(read_takes_by_subject_isolated(GOOD, CMU41)) == ["Male"]
    assert marker_labels_isolated(GOOD) == marker_labels(GOOD)


def test_isolated_write_refuses_a_damaged_source(tmp_path, crashing_copy):
    take = read_take(GOOD, CMU41)
    with pytest.raises(C3DError, match=r"gain_dims\.c3d"):
        write_filled_c3d_isolated(crashing_copy, take, tmp_path / "out.c3d")
    assert not (tmp_path / "out.c3d").exists()


def test_a_writer_stopped_half_way_leaves_no_partial_file(tmp_path):
    take = read_take(GOOD, CMU41)
    target = tmp_path / "out.c3d"
    stale = tmp_path / ".out.abc123.part.c3d"  # what atomic_write leaves when its process is killed
    stale.write_bytes(b"partial")
    with pytest.raises(C3DError, match=r"85_02\.c3d: the C3D writer took longer than 0\.01 s"):
        write_filled_c3d_isolated(GOOD, take, target, timeout_s=0.01)
    assert not target.exists() and not stale.exists()


@pytest.mark.slow
def test_a_daemonic_caller_gets_the_same_isolation_through_a_subprocess(monkeypatch, crashing_copy):
    # Dask workers are daemonic processes, which multiprocessing does not let have children.
    import mocap_core.io.isolated as isolated

    class Daemon:
        daemon = True

    monkeypatch.setattr(isolated.multiprocessing, "current_process", lambda: Daemon())
    np.testing.assert_array_equal(read_take_isolated(GOOD, CMU41).positions, read_take(GOOD, CMU41).positions)
    with pytest.raises(C3DError, match=r"gain_dims\.c3d: the C3D reader crashed \(signal 11, SIGSEGV\)"):
        run_isolated(ezc3d.c3d, (str(crashing_copy),), crashing_copy, 60, None)
    with pytest.raises(C3DError, match=r"gain_dims\.c3d: corrupt parameter section"):
        read_take_isolated(crashing_copy, CMU41)
    with pytest.raises(C3DError, match=r"slow\.c3d: the C3D reader took longer than 0\.5 s"):
        run_isolated(time.sleep, (30,), "slow.c3d", 0.5, None)


@pytest.mark.slow
def test_children_do_not_rerun_the_callers_main_script(tmp_path):
    # A script without a __main__ guard (and whose imports may be slow, like a Prefect flow's)
    # must not be re-run in every child, as multiprocessing's forkserver would by default.
    import subprocess
    import sys

    runs = tmp_path / "runs.txt"
    script = tmp_path / "script.py"
    script.write_text(
        "from mocap_core.io.isolated import read_take_isolated\n"
        f"open({str(runs)!r}, 'a').write('x')\n"
        f"print(sum(read_take_isolated({str(GOOD)!r}).n_frames for _ in range(3)))\n"
    )
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["2430"] and runs.read_text() == "x"
