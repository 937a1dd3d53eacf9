"""TRC output: every label stays one column, whatever characters the C3D file put in it."""

import numpy as np

from mocap_core import MarkerSet, Take
from mocap_core.io.trc import trc_labels, trc_text, write_trc


def _take(labels):
    positions = np.arange(4 * len(labels) * 3, dtype=float).reshape(4, len(labels), 3)
    positions[1, 0] = np.nan
    return Take(positions=positions, marker_set=MarkerSet("odd", tuple(labels)), frame_rate=100.0)


def test_tabs_and_newlines_in_labels_do_not_shift_the_columns(tmp_path):
    take = _take(["L\tFHD", "C\n7", "R\r\nFHD", "ok", "two  spaces"])
    text = trc_text(take, "take\t1.trc")
    lines = text.split("\n")
    assert len(lines) == 6 + take.n_frames + 1  # five header lines, a blank one, the frames, the final newline
    names = lines[3].split("\t")
    assert names[:2] == ["Frame#", "Time"]
    assert names[2::3] == ["L_FHD", "C_7", "R_FHD", "ok", "two_spaces"]
    assert lines[0].split("\t")[3] == "take_1.trc"
    assert len(lines[4].split("\t")) == 2 + 3 * take.n_markers
    assert all(len(line.split("\t")) == 2 + 3 * take.n_markers for line in lines[6:-1])
    write_trc(take, tmp_path / "out.trc")
    assert (tmp_path / "out.trc").read_text() == trc_text(take, "out.trc")


def test_sanitised_labels_stay_distinct_and_non_empty():
    assert trc_labels(["A B", "A\tB", "A_B", " ", "C7"]) == ["A_B", "A_B_2", "A_B_3", "M4", "C7"]
