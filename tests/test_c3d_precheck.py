"""The pre-check (header and parameter-section walk) has no false positives on any good file, and
agrees with ezc3d about what the file declares."""

import ezc3d
import numpy as np
import pytest

from mocap_core.io.c3d_points import ezc3d_like
from mocap_core.io.c3d_precheck import read_layout
from tests.conftest import SAMPLES, SHARED
from tests.test_c3d_zoo import EXPECTED_FAILURES, ZOO

# Files ezc3d reads; the two zoo files with no points read too, and fail later ("has no points").
GOOD = [
    *sorted((SHARED / "cmu41").glob("*.c3d")),
    *sorted((SHARED / "gait_pig").glob("*.c3d")),
    *[
        p
        for p in sorted(ZOO.glob("*.c3d"))
        if p.name not in EXPECTED_FAILURES or "no points" in EXPECTED_FAILURES[p.name]
    ],
    *sorted(SAMPLES.glob("*.c3d")),
]


@pytest.mark.skipif(not GOOD, reason="no C3D files")
@pytest.mark.parametrize("path", GOOD, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_false_positive_and_same_view_as_ezc3d(path):
    layout = read_layout(path)
    c3d = ezc3d.c3d(str(path))
    header = c3d["header"]["points"]
    if layout.parameters:  # a file without parameters (PhaseSpace): ezc3d sees no points at all
        assert layout.points == header["size"]
        assert layout.n_frames == np.asarray(c3d["data"]["points"]).shape[2]
        assert layout.rate == pytest.approx(header["frame_rate"])
    ours = ezc3d_like(layout)["parameters"]
    for group, name in (("POINT", "LABELS"), ("POINT", "UNITS"), ("ANALOG", "LABELS")):
        theirs = c3d["parameters"].get(group, {}).get(name)
        if theirs is not None and name in ours.get(group, {}):  # ezc3d adds defaults the file lacks
            assert [str(x).strip() for x in ours[group][name]["value"]] == [str(x).strip() for x in theirs["value"]]


@pytest.mark.parametrize("name", sorted(EXPECTED_FAILURES), ids=str)
def test_zoo_failures_still_fail_with_their_reason(name):
    from mocap_core.io.c3d import C3DError, read_take

    path = ZOO / name
    if not path.exists():
        pytest.skip("../shared/data/c3d_zoo is not present")
    with pytest.raises(C3DError, match=EXPECTED_FAILURES[name]):
        read_take(path)
