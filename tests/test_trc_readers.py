"""TRC outputs open in OpenSim: a strict reader of the TRC layout always, OpenSim's own reader
where the ``opensim`` package is installed. The take is a real gait trial whose markers are
still missing at the end of many rows (the rows OpenSim refused when they ended in empty fields)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED

from mocap_core import MarkerSet, Take
from mocap_core.io.trc import trc_text

GAIT = SHARED / "c3d_zoo" / "btk_Gait.c3d"
HEADER_KEYS = ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate", "OrigDataStartFrame"]


def read_trc_strictly(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(labels, times, positions (frames, markers, 3)) of a TRC file, refusing any departure from
    the layout: the three header lines, names and axes lines of matching width, and every data
    row with exactly 2 + 3 * NumMarkers fields, each a number or nan."""
    lines = path.read_text().split("\n")
    assert lines[-1] == "", "the file ends with a newline"
    lines = lines[:-1]
    first = lines[0].split("\t")
    assert first[:3] == ["PathFileType", "4", "(X/Y/Z)"] and len(first) == 4
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    assert keys[: len(HEADER_KEYS)] == HEADER_KEYS and len(keys) == len(values) == 8
    header = dict(zip(keys, values, strict=True))
    n_frames, n_markers = int(header["NumFrames"]), int(header["NumMarkers"])
    assert float(header["DataRate"]) > 0 and header["Units"] in ("mm", "m")
    width = 2 + 3 * n_markers
    names = lines[3].split("\t")
    assert names[:2] == ["Frame#", "Time"] and len(names) == width
    labels = names[2::3]
    assert all(labels) and all(not x for i, x in enumerate(names[2:]) if i % 3) and len(set(labels)) == n_markers
    axes = lines[4].split("\t")
    assert axes[:2] == ["", ""] and axes[2:] == [f"{a}{i}" for i in range(1, n_markers + 1) for a in "XYZ"]
    assert lines[5] == ""
    rows = lines[6:]
    assert len(rows) == n_frames
    data = np.empty((n_frames, width))
    for number, row in enumerate(rows, start=7):
        fields = row.split("\t")
        assert len(fields) == width, f"line {number}: {len(fields)} fields, expected {width}"
        assert all(field for field in fields), f"line {number}: an empty field"
        data[number - 7] = [float(field) for field in fields]  # float() takes 'nan' and refuses the rest
    frames, times = data[:, 0], data[:, 1]
    assert np.all(np.isfinite(frames)) and np.all(np.diff(frames) == 1)
    assert frames[0] == int(header["OrigDataStartFrame"]) and np.all(np.diff(times) > 0)
    return labels, times, data[:, 2:].reshape(n_frames, n_markers, 3)


@pytest.fixture(scope="module")
def gait_trc(tmp_path_factory) -> Path:
    """The issue's reproduction: the gait trial filled by trial-pca into TRC through the CLI."""
    if not GAIT.is_file():
        pytest.skip(f"{GAIT} is not present")
    out = tmp_path_factory.mktemp("trc")
    command = ["mocap-fill", "fill", str(GAIT), "--method", "trial-pca", "--format", "trc", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return out / "btk_Gait.trc"


@pytest.mark.slow
def test_gait_trc_has_every_column_in_every_row(gait_trc):
    labels, _, positions = read_trc_strictly(gait_trc)
    missing = np.isnan(positions)
    assert missing.any(axis=2).sum() > 1000  # samples trial-pca left open are written, as nan
    assert np.array_equal(missing.any(axis=2), missing.all(axis=2))  # a sample is missing as a whole
    assert missing[:, -1].any(), "rows whose last marker is missing are in the test"
    assert len(labels) == positions.shape[1]


@pytest.mark.slow
def test_missing_samples_are_written_as_opensim_writes_them():
    positions = np.arange(3 * 2 * 3, dtype=float).reshape(3, 2, 3)
    positions[1, 1] = np.nan
    text = trc_text(Take(positions, MarkerSet("two", ("A", "B")), 100.0), "t.trc")
    assert text.split("\n")[7].split("\t")[-3:] == ["nan", "nan", "nan"]


@pytest.mark.slow
def test_opensim_reads_the_gait_trc(gait_trc):
    """In a child: OpenSim's reader throws C++ exceptions the test should see as a failure, not a crash."""
    pytest.importorskip("opensim")
    labels, _, positions = read_trc_strictly(gait_trc)
    script = (
        "import sys, opensim\n"
        "table = opensim.TimeSeriesTableVec3(sys.argv[1])\n"
        "print(table.getNumRows(), table.getNumColumns(), ' '.join(table.getColumnLabels()))\n"
        "column = table.getDependentColumnAtIndex(table.getNumColumns() - 1)\n"
        "print(' '.join(repr(column[i][0]) for i in range(table.getNumRows())))\n"
    )
    done = subprocess.run([sys.executable, "-c", script, str(gait_trc)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    shape, last_column = done.stdout.splitlines()
    rows, columns, *names = shape.split()
    assert (int(rows), int(columns), names) == (positions.shape[0], positions.shape[1], labels)
    read_back = np.array([float(x) for x in last_column.split()])
    written = positions[:, -1, 0]
    assert np.array_equal(np.isnan(read_back), np.isnan(written))
    assert np.allclose(read_back[~np.isnan(written)], written[~np.isnan(written)], atol=1e-4)
    assert math.isnan(read_back[np.isnan(written)][0])
