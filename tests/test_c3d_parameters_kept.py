"""A filled C3D keeps every parameter as it was read: compared parameter by parameter over the
whole zoo, as ezc3d reads them and as the independent ``c3d`` package (py-c3d) reads them where it
reads the source. Only POINT:SCALE changes, to its negative: the data block is written as floats."""

import warnings

import ezc3d
import numpy as np
import pytest

from mocap_core import read_take, write_filled_c3d
from mocap_core.fillers.interpolation import LinearInterpolationFiller
from tests.test_c3d_zoo import EXPECTED_FAILURES, ZOO, needs_zoo

READABLE = [p for p in sorted(ZOO.glob("*.c3d")) if p.name not in EXPECTED_FAILURES]
CHANGED = {("POINT", "SCALE")}  # made negative: float data


def _ezc3d_parameters(path) -> dict:
    out = {}
    for group, members in ezc3d.c3d(str(path))["parameters"].items():
        for name, parameter in members.items():
            if isinstance(parameter, dict) and "value" in parameter:
                value = parameter["value"]
                out[(group, name)] = [str(v) for v in value] if isinstance(value, list) else np.asarray(value)
    return out


def _py_c3d_parameters(path) -> dict:
    c3d = pytest.importorskip("c3d")
    with open(path, "rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(handle)
        return {
            (group_name, name): (param.bytes_per_element, tuple(param.dimensions), bytes(param.bytes))
            for group_name, group in reader.group_items()
            for name, param in group.param_items()
        }


def _written(path, tmp_path):
    take = read_take(path)
    target = tmp_path / path.name
    write_filled_c3d(path, LinearInterpolationFiller().fit().fill(take).take, target)
    return target


@needs_zoo
@pytest.mark.parametrize("path", READABLE, ids=lambda p: p.name)
def test_every_parameter_is_written_back_as_read_by_ezc3d(path, tmp_path):
    before, after = _ezc3d_parameters(path), _ezc3d_parameters(_written(path, tmp_path))
    assert sorted(before) == sorted(after)
    for key, value in before.items():
        if key in CHANGED:
            np.testing.assert_array_equal(np.abs(after[key]), np.abs(value))
        elif isinstance(value, list):
            assert after[key] == value, key
        else:
            np.testing.assert_array_equal(after[key], value, err_msg=str(key))


@needs_zoo
@pytest.mark.parametrize("path", READABLE, ids=lambda p: p.name)
def test_every_parameter_is_written_back_as_read_by_py_c3d(path, tmp_path):
    try:
        before = _py_c3d_parameters(path)
    except (KeyError, ValueError, AssertionError) as exc:
        pytest.skip(f"py-c3d cannot read the source: {exc}")
    after = _py_c3d_parameters(_written(path, tmp_path))
    assert sorted(before) == sorted(after)
    changed = [key for key in before if before[key] != after[key]]
    assert set(changed) <= CHANGED, changed


@needs_zoo
def test_btk_eb015_analog_units_scales_offsets_and_labels_are_kept(tmp_path):
    """The files where ezc3d's writer blanked ANALOG:UNITS, reset scales and offsets and cut labels."""
    for name in ("btk_Eb015pi_pc_int.c3d", "btk_Eb015vr_dec_real.c3d"):
        before, after = _ezc3d_parameters(ZOO / name), _ezc3d_parameters(_written(ZOO / name, tmp_path))
        assert after[("ANALOG", "UNITS")] == before[("ANALOG", "UNITS")] and "nt" in before[("ANALOG", "UNITS")]
        for key in (("ANALOG", "SCALE"), ("ANALOG", "OFFSET")):
            np.testing.assert_array_equal(after[key], before[key])
        assert len(after[("POINT", "LABELS")]) == len(before[("POINT", "LABELS")]) == 48
        assert len(after[("ANALOG", "LABELS")]) == len(before[("ANALOG", "LABELS")]) == 32
