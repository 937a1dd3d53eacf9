"""Damaged copies of good files are refused with a reason naming the file, never read as garbage;
and nothing non-finite or absurd is ever written."""

import math
import struct

import numpy as np
import pytest

from mocap_core import CMU41, C3DError, read_take, write_filled_c3d
from mocap_core.io.c3d_precheck import BLOCK, read_layout
from tests.conftest import SAMPLES, SHARED

FLOAT_TAKE = SAMPLES / "85_02.c3d"  # Intel, float data, POINT:SCALE -0.05
INT_TAKE = SAMPLES / "cmu_dribble_shoot_basketball.c3d"  # DEC, integer data


def _copy(tmp_path, source, name, edit):
    data = bytearray(source.read_bytes())
    edit(data, read_layout(source))
    path = tmp_path / name
    path.write_bytes(bytes(data))
    return path


def _param_at(layout, group, name):
    return (layout.parameter_block - 1) * BLOCK + layout.parameters[(group, name)].at


@pytest.mark.parametrize("cut", [1, 2, 100, 511, 512])
def test_a_copy_cut_by_a_few_bytes_is_refused(tmp_path, cut):
    data = FLOAT_TAKE.read_bytes()
    path = tmp_path / "cut.c3d"
    path.write_bytes(data[:-cut])
    with pytest.raises(C3DError, match=r"cut\.c3d: truncated \(the header declares \d+ bytes of data"):
        read_take(path, CMU41)


@pytest.mark.parametrize("scale", [0.0, math.nan, math.inf, -math.inf])
def test_a_header_scale_factor_of_zero_or_not_finite_is_refused(tmp_path, scale):
    def edit(data, layout):
        data[12:16] = struct.pack("<f", scale)

    path = _copy(tmp_path, FLOAT_TAKE, "scale.c3d", edit)
    with pytest.raises(C3DError, match=r"scale\.c3d: corrupt header \(scale factor"):
        read_take(path, CMU41)


@pytest.mark.parametrize("source", [FLOAT_TAKE, INT_TAKE], ids=["float", "int"])
def test_a_point_scale_of_1e30_is_refused(tmp_path, source):
    def edit(data, layout):
        at = _param_at(layout, "POINT", "SCALE")
        if layout.processor == 85:  # DEC float: IEEE x 4 with the 16-bit halves swapped
            raw = struct.pack("<f", 4e30)
            data[at : at + 4] = raw[2:4] + raw[0:2]
        else:
            data[at : at + 4] = struct.pack("<f", 1e30)

    path = _copy(tmp_path, source, "pscale.c3d", edit)
    with pytest.raises(C3DError, match=r"pscale\.c3d: POINT:SCALE 1e\+30 disagrees with the header's scale factor"):
        read_take(path)


def test_absurd_coordinates_are_refused(tmp_path):
    # Integer data with the header and POINT:SCALE both 1e30: consistent, but coordinates are absurd.
    def edit(data, layout):
        raw = struct.pack("<f", 4e30)
        dec = raw[2:4] + raw[0:2]
        data[12:16] = dec
        at = _param_at(layout, "POINT", "SCALE")
        data[at : at + 4] = dec

    path = _copy(tmp_path, INT_TAKE, "huge.c3d", edit)
    with pytest.raises(C3DError, match=r"huge\.c3d: holds coordinates up to .* mm, beyond any capture volume"):
        read_take(path, CMU41)


def test_a_negative_point_scale_of_another_size_is_read_correctly(tmp_path):
    # In float files POINT:SCALE only scales residuals: coordinates must come out unchanged.
    def edit(data, layout):
        at = _param_at(layout, "POINT", "SCALE")
        data[at : at + 4] = struct.pack("<f", -1e30)

    path = _copy(tmp_path, FLOAT_TAKE, "neg.c3d", edit)
    np.testing.assert_array_equal(read_take(path, CMU41).positions, read_take(FLOAT_TAKE, CMU41).positions)
    write_filled_c3d(path, read_take(path, CMU41), tmp_path / "out.c3d")
    np.testing.assert_allclose(read_take(tmp_path / "out.c3d", CMU41).positions, read_take(path, CMU41).positions)


@pytest.mark.parametrize("frames", [1, 500, 809, 811, 65535])
def test_an_inconsistent_point_frames_is_refused(tmp_path, frames):
    def edit(data, layout):
        at = _param_at(layout, "POINT", "FRAMES")
        data[at : at + 2] = struct.pack("<H", frames)

    path = _copy(tmp_path, FLOAT_TAKE, "frames.c3d", edit)
    with pytest.raises(C3DError, match=rf"frames\.c3d: POINT:FRAMES is {frames}, the header declares 810 frames"):
        read_take(path, CMU41)


def test_an_inconsistent_point_used_is_refused(tmp_path):
    def edit(data, layout):
        at = _param_at(layout, "POINT", "USED")
        data[at : at + 2] = struct.pack("<H", 40)

    path = _copy(tmp_path, FLOAT_TAKE, "used.c3d", edit)
    with pytest.raises(C3DError, match=r"used\.c3d: POINT:USED is 40, the header declares 41 points"):
        read_take(path, CMU41)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, 3e34])
def test_non_finite_or_absurd_coordinates_are_never_written(tmp_path, bad):
    take = read_take(FLOAT_TAKE, CMU41)
    positions = take.positions.copy()
    positions[5, 3, 1] = bad
    target = tmp_path / "out.c3d"
    with pytest.raises(C3DError, match=r"85_02\.c3d: the filled take has (non-finite|coordinates up to)"):
        write_filled_c3d(FLOAT_TAKE, take.with_positions(positions), target)
    assert not target.exists()


def test_the_parameter_walk_refuses_records_past_the_section(tmp_path):
    def edit(data, layout):
        at = _param_at(layout, "POINT", "LABELS") - 3  # the LABELS record's dimension count
        assert data[at] == 2
        data[at + 1] = 255  # first dimension: 255-character labels x 41 do not fit
        data[at + 2] = 255

    path = _copy(tmp_path, FLOAT_TAKE, "dims.c3d", edit)
    with pytest.raises(C3DError, match=r"dims\.c3d: corrupt parameter section \(parameter LABELS declares"):
        read_take(path, CMU41)


GAIT = SHARED / "gait_pig" / "HC21A06.c3d"  # 24 analog channels


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        # Found by fuzzing: the first three one-byte changes made ezc3d crash the interpreter (SIGSEGV);
        # the last one ezc3d reads, with analog channels that cannot be right.
        (lambda d, L: d.__setitem__(_name_at(L, "POINT", "FORCES") - 1, 0xB0), "group FORCES has a description of 255"),
        (lambda d, L: d.__setitem__(_name_at(L, "ANALOG", "SCALE") + 1, 0xA1), "ANALOG:SCALE has 0 values for 24"),
        (lambda d, L: d.__setitem__(_name_at(L, "ANALOG", "OFFSET") + 5, 0x6B), "ANALOG:OFFSET has 0 values for 24"),
        (lambda d, L: d.__setitem__(_param_at(L, "ANALOG", "USED"), 7), "ANALOG:USED is 7, the header declares 240"),
    ],
    ids=["parameter-turned-group", "no-analog-scale", "no-analog-offset", "analog-used"],
)
def test_parameter_damage_that_crashed_ezc3d_is_refused_first(tmp_path, edit, reason):
    if not GAIT.exists():
        pytest.skip("../shared/data/gait_pig is not present")
    path = _copy(tmp_path, GAIT, "gait.c3d", edit)
    with pytest.raises(C3DError, match=rf"gait\.c3d: corrupt parameter section \({reason}"):
        read_take(path)


def _name_at(layout, group, name):
    """Where the parameter's name starts in the file (its data follows name, offset, type, dims)."""
    parameter = layout.parameters[(group, name)]
    return _param_at(layout, group, name) - len(parameter.dims) - 4 - len(name)
