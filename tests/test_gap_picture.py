"""The gap picture: rows by body part in the file's order, each sample's state, a PNG beside
every fill.json, ``info --plot``, and the drawing time of a long take."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.fill_report import gap_report
from mocap_core.fillers.registry import build_filler
from mocap_core.gap_picture import (
    BODY_PARTS,
    FILLED,
    MISSING,
    OBSERVED,
    draw_gap_picture,
    row_order,
    sample_states,
)
from mocap_core.markerset import PIG59
from mocap_fill.cli import main
from tests.conftest import SAMPLES, SHARED

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.fixture(scope="module")
def cut_take():
    """85_02 with a 2-second gap of LWRA and the whole take of RTOE hidden."""
    take = read_take(SAMPLES / "85_02.c3d", CMU41)
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[200:440, CMU41.index("LWRA")] = True
    removed[:, CMU41.index("RTOE")] = True
    return take.with_missing(removed)


def test_rows_are_grouped_by_body_part_in_the_files_order():
    groups = row_order(CMU41.labels)
    parts = [part for part, _ in groups]
    assert parts == [p for p in BODY_PARTS if any(label in CMU41.labels for label in BODY_PARTS[p])]
    rows = [CMU41.labels[c] for _, columns in groups for c in columns]
    assert sorted(rows) == sorted(CMU41.labels)
    head = dict(groups)["head"]
    assert [CMU41.labels[c] for c in head] == ["LFHD", "RFHD", "LBHD", "RBHD"]
    # the file's order within a part, not the set's
    file_order = ["RBHD", "LBHD", "RFHD", "LFHD"] + [label for label in CMU41.labels if not label.endswith("HD")]
    assert [CMU41.labels[c] for c in dict(row_order(CMU41.labels, file_order))["head"]] == file_order[:4]
    assert len(dict(row_order(PIG59.labels))["left foot"]) == 10  # LHEE ... LHLX
    assert row_order(("M1", "M2", "M3")) == [("", [0, 1, 2])]  # no known part: one group, the file's order


def test_states_say_observed_filled_and_why_left(cut_take):
    before = sample_states(cut_take)
    lwra, rtoe = CMU41.index("LWRA"), CMU41.index("RTOE")
    assert (before[200:440, lwra] == MISSING).all() and (before[:200, lwra] == OBSERVED).all()
    result = build_filler("trial-pca").fill(cut_take)  # cannot estimate a marker never seen
    states = sample_states(cut_take, result, gap_report(cut_take, result))
    assert (states[200:440, lwra] == FILLED).all()
    never_seen = states[:, rtoe]
    assert (never_seen > FILLED).all() and len(np.unique(never_seen)) == 1  # one reason, left missing
    assert (states[cut_take.observed] == OBSERVED).all()


def test_picture_is_written_beside_every_fill_json(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(["fill", str(SAMPLES / "85_02.c3d"), str(SAMPLES / "02_05.c3d"), "--out", str(out), "--method", "linear"])
        == 0
    )
    for name in ("85_02", "02_05"):
        assert (out / f"{name}.fill.json").is_file()
        width, height = _png_size(out / f"{name}.gaps.png")
        assert width == 1300 and height > 500


def test_info_plot_draws_before_filling(tmp_path, capsys):
    target = tmp_path / "pictures" / "take.png"
    assert main(["info", str(SAMPLES / "85_02.c3d"), "--plot", str(target)]) == 0
    assert f"gap picture: {target}" in capsys.readouterr().out
    assert _png_size(target)[0] == 1300
    assert main(["info", str(SAMPLES / "85_02.c3d"), str(SAMPLES / "02_05.c3d"), "--plot", str(target)]) == 1
    assert "--plot draws one take" in capsys.readouterr().err


@pytest.mark.skipif(not (SHARED / "cmu41").is_dir(), reason="../shared/data/cmu41 is not present")
def test_a_100000_frame_take_draws_in_under_5_s(tmp_path):
    """01_01 tiled to 100,000 frames with 2,000 gaps, filled by linear: the picture costs
    well under 5 s of CPU (measured as CPU time: the test machine is shared)."""
    base = read_take(SHARED / "cmu41" / "01_01.c3d", CMU41)
    n = 100_000
    take = base.with_positions(np.tile(base.positions, (-(-n // base.n_frames), 1, 1))[:n])
    rng = np.random.default_rng(0)
    removed = np.zeros(take.observed.shape, dtype=bool)
    for marker, start, length in zip(
        rng.integers(41, size=2000), rng.integers(n, size=2000), rng.integers(5, 120, size=2000), strict=True
    ):
        removed[start : start + length, marker] = True
    take = take.with_missing(removed)
    result = build_filler("linear").fill(take)
    report = gap_report(take, result)
    draw_gap_picture(take, tmp_path / "warm.png", result, report)  # fonts and caches, once per process
    started = time.process_time()
    draw_gap_picture(take, tmp_path / "long.png", result, report)
    assert time.process_time() - started < 5.0
    assert _png_size(tmp_path / "long.png")[0] == 1300
