"""Every C3D that write_filled_c3d writes opens in py-c3d (the ``c3d`` package) as well as in ezc3d,
with the same frames, labels, rate, units, first frame, coordinates and analog channels."""

import warnings

import ezc3d
import numpy as np
import pytest

from mocap_core import CMU41, read_take, write_filled_c3d
from tests.conftest import SAMPLES, SHARED
from tests.test_c3d_zoo import EXPECTED_FAILURES, ZOO

pyc3d = pytest.importorskip("c3d")

FILES = [
    *sorted(SAMPLES.glob("*.c3d")),
    *[p for p in sorted(ZOO.glob("*.c3d")) if p.name not in EXPECTED_FAILURES],
    *sorted((SHARED / "gait_pig").glob("*.c3d"))[:2],
    *sorted((SHARED / "cmu41").glob("HDM_dg*.c3d")),
]
_UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "dm": 100.0, "in": 25.4, "": 1.0}


def _py_c3d(path):
    with open(path, "rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # py-c3d warns about missing optional parameters
        reader = pyc3d.Reader(handle)
        frames = list(reader.read_frames())
        units = reader.get("POINT:UNITS")
        return {
            "frame_count": reader.frame_count,
            "points": np.array([f[1] for f in frames]),  # (frames, points, 5)
            "analogs": np.array([f[2] for f in frames]),  # (frames, channels, samples per frame)
            "labels": [x.strip() for x in reader.point_labels],
            "analog_labels": [x.strip() for x in reader.analog_labels] if reader.get("ANALOG:LABELS") else [],
            "rate": reader.point_rate,
            "first_frame": reader.first_frame,
            "units": units.string_value.strip() if units is not None else "",
        }


def _strings(params, group, name):
    return [str(x).strip() for x in params.get(group, {}).get(name, {}).get("value", [])]


@pytest.mark.parametrize("source", FILES, ids=lambda p: p.name)
def test_written_c3d_opens_in_py_c3d_and_ezc3d_alike(source, tmp_path):
    take = read_take(source, CMU41 if source.parent == SAMPLES else None)
    moved = take.positions.copy()
    moved[: min(5, take.n_frames), 0] += 1.25  # a change that both readers must see
    target = tmp_path / source.name
    write_filled_c3d(source, take.with_positions(moved), target)

    try:
        py_source = _py_c3d(source)
    except (KeyError, ValueError, AssertionError) as exc:  # the parameters are written as read
        pytest.skip(f"py-c3d cannot read the source either: {exc}")
    py = _py_c3d(target)
    before, after = ezc3d.c3d(str(source)), ezc3d.c3d(str(target))
    n_points = int(after["header"]["points"]["size"])
    assert py["frame_count"] == py_source["frame_count"]  # py-c3d counts ktk_walkingOptiTrack's frames from 1
    py["points"] = py["points"][: take.n_frames]  # and then reads a frame of the block's padding
    assert len(py["points"]) == take.n_frames == after["data"]["points"].shape[2]
    labels = _strings(before["parameters"], "POINT", "LABELS")[:n_points]
    assert py["labels"][: len(labels)] == labels == _strings(after["parameters"], "POINT", "LABELS")[:n_points]
    assert py["rate"] == pytest.approx(take.frame_rate) == after["header"]["points"]["frame_rate"]
    assert py["first_frame"] == py_source["first_frame"]
    assert after["header"]["points"]["first_frame"] == before["header"]["points"]["first_frame"] == take.first_frame
    units = (_strings(before["parameters"], "POINT", "UNITS") or [""])[0]
    assert py["units"].rstrip(" \0") == units

    # Coordinates and validity: py-c3d's view of the file is the take, marker by marker.
    xyz, valid = py["points"][:, :, :3], py["points"][:, :, 3] >= 0
    ezc3d_xyz = np.transpose(np.asarray(after["data"]["points"])[:3], (2, 1, 0))
    np.testing.assert_allclose(xyz[valid], ezc3d_xyz[valid], atol=1e-3)
    scale = _UNIT_TO_MM.get(units.lower(), 1.0)
    raw = [x.rsplit(":", 1)[-1].strip() for x in labels]
    for column, label in enumerate(take.labels):
        index = raw.index(label)
        observed = ~np.isnan(moved[:, column, 0])
        np.testing.assert_array_equal(valid[:, index], observed, err_msg=label)
        np.testing.assert_allclose(xyz[observed, index] * scale, moved[observed, column], atol=1e-2, err_msg=label)

    # Analog channels: the same labels and samples in both readers, and as in the source.
    analog = np.asarray(before["data"]["analogs"])[0]  # (channels, samples)
    channels = analog.shape[0]
    assert py["analog_labels"][:channels] == _strings(before["parameters"], "ANALOG", "LABELS")[:channels]
    if analog.shape[0]:
        samples = np.transpose(py["analogs"][: take.n_frames], (1, 0, 2)).reshape(analog.shape[0], -1)
        np.testing.assert_allclose(samples, analog, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(after["data"]["analogs"])[0], analog, rtol=1e-5, atol=1e-5)


@pytest.mark.skipif(not ZOO.is_dir(), reason="../shared/data/c3d_zoo is not present")
def test_some_written_files_carry_analog_channels():
    with_analogs = [p for p in FILES if np.asarray(ezc3d.c3d(str(p))["data"]["analogs"]).shape[1]]
    assert len(with_analogs) >= 5
