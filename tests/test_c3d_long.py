"""Takes over 65,535 frames (the header's 16-bit limit) are read and written whole."""

import struct

import numpy as np
import pytest

from mocap_core import CMU41, read_take, write_filled_c3d
from mocap_core.io.c3d_points import header_frame_fields, read_block
from mocap_core.io.c3d_precheck import BLOCK, read_layout
from tests.conftest import SAMPLES, SHARED

SOURCE = SAMPLES / "85_02.c3d"  # Intel floats, 41 points, 810 frames, no analog channels
REPEATS = 128  # 103,680 frames


def _long_copy(path, repeats=REPEATS, source=SOURCE):
    """The source's frames tiled ``repeats`` times, with the frame count where the standard keeps it
    when it does not fit the header: header last frame 65535, TRIAL:ACTUAL_START/END_FIELD as two
    16-bit words each (what ezc3d and Vicon write)."""
    layout = read_layout(source)
    data = bytearray(source.read_bytes())
    start = (layout.data_start - 1) * BLOCK
    block = bytes(data[start : start + layout.n_frames * layout.frame_bytes])
    n = layout.n_frames * repeats
    first = layout.header_first
    last = first + n - 1
    head = data[:start]
    struct.pack_into("<H", head, 8, 65535)
    section = (layout.parameter_block - 1) * BLOCK
    for name, value in (("ACTUAL_START_FIELD", first), ("ACTUAL_END_FIELD", last)):
        at = section + layout.parameters[("TRIAL", name)].at
        struct.pack_into("<HH", head, at, value & 0xFFFF, value >> 16)
    struct.pack_into("<H", head, section + layout.parameters[("POINT", "FRAMES")].at, 65535)
    path.write_bytes(bytes(head) + block * repeats)
    return n


@pytest.fixture(scope="module")
def long_file(tmp_path_factory):
    directory = tmp_path_factory.mktemp("long")
    path = directory / "long.c3d"
    n = _long_copy(path)
    take = read_take(path, CMU41)
    moved = take.positions.copy()
    moved[-5:, CMU41.index("C7")] += 2.5  # beyond frame 65,535: must survive the trip
    moved[90_000:90_100, CMU41.index("LWRA")] = np.nan
    target = directory / "filled.c3d"
    write_filled_c3d(path, take.with_positions(moved), target)
    return path, n, take, target, moved


@pytest.mark.slow
def test_a_take_of_over_100000_frames_is_read_whole(long_file):
    _path, n, take, _target, _moved = long_file
    assert n > 100_000 and take.n_frames == n
    short = read_take(SOURCE, CMU41)
    np.testing.assert_array_equal(take.positions[-810:], short.positions)
    twice = np.concatenate([short.positions, short.positions])
    np.testing.assert_array_equal(take.positions[70_000:70_810], twice[70_000 % 810 :][:810])
    assert take.first_frame == short.first_frame


@pytest.mark.slow
def test_a_take_of_over_100000_frames_is_written_whole(long_file):
    _path, n, take, target, moved = long_file
    back = read_take(target, CMU41)
    assert back.n_frames == n
    np.testing.assert_allclose(back.positions, moved, atol=1e-3, equal_nan=True)
    assert header_frame_fields(target) == (take.first_frame + 1, 65535)
    layout = read_layout(target)
    assert layout.n_frames == n and layout.scale == float(layout.param("POINT", "SCALE")[0]) < 0


@pytest.mark.slow
def test_py_c3d_sees_every_frame_of_the_written_long_take(long_file):
    c3d = pytest.importorskip("c3d")
    _path, n, take, target, _moved = long_file
    with open(target, "rb") as handle:
        reader = c3d.Reader(handle)
        assert reader.frame_count == n and reader.point_used == 41
        assert reader.first_frame == take.first_frame + 1
        assert reader.point_scale == reader.header.scale_factor < 0
    xyz, _words, _analog = read_block(target, read_layout(target))
    assert xyz.shape == (3, 41, n)


def test_a_short_take_keeps_its_count_in_the_header():
    layout = read_layout(SOURCE)
    assert layout.n_frames == 810 and layout.header_last < 65535


def test_a_long_take_of_integer_data_is_read_and_written_as_floats(tmp_path):
    source = SHARED / "c3d_zoo" / "c3dorg_AlbertoINT.c3d"  # Intel, integer data, 4921 frames, mm
    if not source.exists():
        pytest.skip("../shared/data/c3d_zoo is not present")
    path = tmp_path / "long_int.c3d"
    n = _long_copy(path, 14, source)
    assert n > 65535
    short, take = read_take(source), read_take(path)
    assert take.n_frames == n
    np.testing.assert_array_equal(take.positions[-4921:], short.positions)
    write_filled_c3d(path, take, tmp_path / "out.c3d")
    layout = read_layout(tmp_path / "out.c3d")
    assert layout.is_float and layout.n_frames == n
    np.testing.assert_allclose(read_take(tmp_path / "out.c3d", take.marker_set).positions, take.positions, atol=1e-3)
