"""Header and parameter section are checked against each other for every data format (integer
files too), and every refusal is one line naming the file: on the shared files the issue names."""

import struct

import pytest

from mocap_core.io.c3d import C3DError, marker_labels, read_take
from mocap_core.io.c3d_precheck import BLOCK, read_layout
from mocap_fill.cli import main
from tests.conftest import SHARED

DRIBBLE = SHARED / "cmu41" / "cmu_dribble_shoot_basketball.c3d"  # DEC, integer data, data at block 16
EB015_INT = SHARED / "c3d_zoo" / "btk_Eb015pi_pc_int.c3d"  # Intel, integer data, data at block 11
EB015_REAL = SHARED / "c3d_zoo" / "btk_Eb015vr_dec_real.c3d"  # DEC, float data
GAIT = SHARED / "gait_pig" / "HC21A06.c3d"


def _mutant(tmp_path, source, edits: dict[int, bytes], name: str | None = None):
    if not source.is_file():
        pytest.skip(f"{source} is not present")
    data = bytearray(source.read_bytes())
    for at, new in edits.items():
        data[at : at + len(new)] = new
    path = tmp_path / (name or source.name)
    path.write_bytes(bytes(data))
    return path


def _one_line_naming(message: str, path) -> None:
    assert "\n" not in message.strip() and str(path) in message, message
    assert "Traceback" not in message and "truth value" not in message


@pytest.mark.parametrize(
    "source, block", [(DRIBBLE, 1), (DRIBBLE, 15), (EB015_INT, 1), (EB015_INT, 10), (EB015_REAL, 1), (EB015_REAL, 12)]
)
def test_a_header_data_start_that_disagrees_with_point_data_start_is_refused(tmp_path, source, block):
    path = _mutant(tmp_path, source, {16: struct.pack("<H", block)})
    for read in (read_take, marker_labels):
        with pytest.raises(C3DError, match=r"data start|truncated") as info:
            read(path)
        _one_line_naming(str(info.value), path)


@pytest.mark.parametrize("source", [DRIBBLE, EB015_INT])
def test_fill_refuses_an_integer_file_with_a_moved_data_start(tmp_path, capsys, source):
    path = _mutant(tmp_path, source, {16: b"\x01\x00"})
    out = tmp_path / "out"
    code = main(["fill", str(path), "--method", "spline", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and not list(out.glob("*.c3d"))
    assert len(err) == 2 and "data start" in err[0]  # the file's line, then the count of failures
    _one_line_naming(err[0], path)


@pytest.mark.parametrize(
    "source, edits, reason",
    [
        (DRIBBLE, {6: struct.pack("<HH", 190, 683)}, "TRIAL:ACTUAL_START_FIELD"),  # frame range moved by 3
        (DRIBBLE, {20: struct.pack("<f", 60.0)}, "POINT:RATE"),  # DEC float bytes reread as Intel: rate differs
        (EB015_INT, {20: struct.pack("<f", 100.0)}, "POINT:RATE"),
        (EB015_INT, {18: struct.pack("<H", 8)}, "per channel"),
        (EB015_INT, {4: struct.pack("<H", 32)}, "analog"),
        (EB015_REAL, {4: struct.pack("<H", 0)}, "no analog samples"),  # found by the fuzz: analogs read as points
    ],
)
def test_other_header_fields_of_integer_files_are_checked(tmp_path, source, edits, reason):
    path = _mutant(tmp_path, source, edits)
    with pytest.raises(C3DError) as info:
        read_take(path)
    assert reason.lower() in str(info.value).lower()
    _one_line_naming(str(info.value), path)


def _point_units_type_at(source):
    layout = read_layout(source)
    parameter = layout.parameters[("POINT", "UNITS")]
    return (layout.parameter_block - 1) * BLOCK + parameter.at - 2 - len(parameter.dims)


def test_hc21a06_with_byte_1071_changed_names_the_file_in_info_and_fill(tmp_path, capsys):
    if not GAIT.is_file():
        pytest.skip(f"{GAIT} is not present")
    assert _point_units_type_at(GAIT) == 1071  # the byte is POINT:UNITS's type: text becomes bytes
    path = _mutant(tmp_path, GAIT, {1071: b"\x01"})
    assert main(["info", str(path)]) == 1
    err = capsys.readouterr().err.strip()
    _one_line_naming(err, path)
    assert "POINT:UNITS" in err
    assert main(["fill", str(path), "--method", "spline", "--out", str(tmp_path / "out")]) == 1
    first = capsys.readouterr().err.strip().splitlines()[0]
    _one_line_naming(first, path)
    assert "POINT:UNITS" in first
