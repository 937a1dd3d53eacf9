"""Legal but hard takes: each has a defined behaviour (see the README's 'Input files')."""

import ezc3d
import numpy as np
import pytest

from mocap_core import CMU41, C3DError, SplineInterpolationFiller, read_take
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.fill_report import gap_report
from tests.conftest import SAMPLES, SHARED

ZOO = SHARED / "c3d_zoo"


def _with_units(tmp_path, unit: str, factor: float):
    c3d = ezc3d.c3d(str(SAMPLES / "85_02.c3d"))
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [unit]
    points = c3d["data"]["points"]
    points[:3] = points[:3] / factor
    c3d["data"]["points"] = points
    path = tmp_path / f"units_{unit}.c3d"
    c3d.write(str(path))
    return path


def test_metres_are_converted_to_millimetres(tmp_path):
    mm = read_take(SAMPLES / "85_02.c3d", CMU41)
    metres = read_take(_with_units(tmp_path, "m", 1000.0), CMU41)
    np.testing.assert_allclose(metres.positions, mm.positions, rtol=1e-5, atol=1e-2)


def test_unknown_units_are_refused(tmp_path):
    with pytest.raises(C3DError, match="point units 'furlong' are not a length unit"):
        read_take(_with_units(tmp_path, "furlong", 1.0), CMU41)


def test_frames_with_every_marker_missing_are_left_and_reported(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[10:40] = True  # a 0.25 s blackout: nothing to estimate from, left missing
    removed[100:106] = True  # a 0.05 s blackout: short gaps are interpolated by spline
    removed[300:400, 7] = True
    gapped = take.with_missing(removed)
    result = AdaptiveFiller(prior_model=liu_model_small).fit().fill(gapped)
    assert result.unfilled[10:40].all() and result.filled[300:400, 7].all()
    spline = SplineInterpolationFiller().fit().fill(gapped).take.positions
    np.testing.assert_array_equal(result.take.positions[100:106], spline[100:106])
    report = gap_report(gapped, result)
    blank = [g for g in report["gap_list"] if g["start_frame"] == 11]  # C3D frame numbers, 1-based
    assert len(blank) == 41 and all("too few markers" in g["reason"] for g in blank)


def test_a_single_frame_take(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    one = take.with_positions(take.positions[200:201]).with_missing(np.eye(1, 41, 5, dtype=bool))
    adaptive = AdaptiveFiller(prior_model=liu_model_small).fit().fill(one)
    assert adaptive.filled[0, 5] and np.isfinite(adaptive.take.positions[0, 5]).all()
    assert np.linalg.norm(adaptive.take.positions[0, 5] - take.positions[200, 5]) < 300.0
    spline = SplineInterpolationFiller().fit().fill(one)  # nothing to interpolate from
    assert spline.unfilled[0, 5]


@pytest.mark.skipif(not ZOO.is_dir(), reason="../shared/data/c3d_zoo is not present")
def test_duplicate_labels_first_wins_and_the_rest_are_listed():
    path = ZOO / "ktk_duplicate_labels.c3d"
    take = read_take(path)
    c3d = ezc3d.c3d(str(path))
    labels = c3d["parameters"]["POINT"]["LABELS"]["value"]
    duplicated = {x for x in labels if labels.count(x) > 1}
    assert duplicated and len(set(take.labels)) == len(take.labels)
    assert sum(take.ignored_points.count(x) for x in duplicated) == sum(labels.count(x) - 1 for x in duplicated)


@pytest.mark.skipif(not ZOO.is_dir(), reason="../shared/data/c3d_zoo is not present")
def test_integer_scaled_and_other_rate_files_read():
    alberto = read_take(ZOO / "c3dorg_AlbertoINT.c3d")  # integer data, positive scale
    assert alberto.n_frames == 4921 and np.isfinite(alberto.positions[alberto.observed]).all()
    hybrid = read_take(ZOO / "c3dorg_Walking_Hybrid_2.c3d")
    assert hybrid.frame_rate == 240.0
    filled = SplineInterpolationFiller().fit().fill(hybrid)
    assert filled.n_unfilled <= int((~hybrid.observed).sum())


@pytest.mark.parametrize("method", ["spline", "linear"])
def test_interpolation_leaves_long_blackouts_missing_as_the_readme_says(method, sample_takes):
    from mocap_core.fillers.registry import build_filler

    take = sample_takes["85_02.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[10:40] = True  # 0.25 s with nothing seen: left missing
    removed[100:106] = True  # 0.05 s: interpolated
    removed[300:400, 7] = True  # one marker: interpolated
    result = build_filler(method).fill(take.with_missing(removed))
    assert result.unfilled[10:40].all() and result.filled[100:106].all() and result.filled[300:400, 7].all()
