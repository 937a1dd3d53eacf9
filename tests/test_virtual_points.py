"""Physical markers only: computed points stored in a C3D are never part of a marker set."""

import numpy as np
import pytest

from mocap_core.io.c3d import marker_labels
from mocap_core.io.virtual_points import scalar_points, virtual_labels
from mocap_core.markerset import CMU41, PIG59
from tests.conftest import SAMPLES, SHARED

GAIT = SHARED / "gait_pig"


def test_rules_on_names():
    labels = [
        "HEDO",
        "HEDA",
        "HEDL",
        "HEDP",
        "LHJC",
        "CentreOfMass",
        "LHLX",
        "LHLX0",
        "LTIB",
        "LTIB1",
        "LFOF0",
        "LFOF1",
        "LPROXFF",
        "LD1M0",
        "LHE1",
        "LSTL",
        "LSTLv",
        "T10",
        "T12",
        "C7",
        "LASI",
        "LTOE",
    ]
    virtual = virtual_labels(labels, model_outputs=["LKneeAngles"])
    assert virtual == set(labels) - {"LHLX", "LTIB", "LSTL", "T10", "T12", "C7", "LASI", "LTOE"}
    assert virtual_labels(["LFHD", "LFHO"]) == set()  # one axis-like name is not a segment's axes
    assert virtual_labels(["Foot_Marker1", "Foot_Marker2", "2000", "2001"]) == set()  # numbered markers


def test_scalar_stored_as_a_point():
    xyz = np.zeros((5, 2, 3))
    xyz[:, 0] = [10.0, 20.0, 30.0]
    xyz[:, 1, 2] = 18.4  # only z: an arch height, not a position
    assert scalar_points(["LTOE", "LArchHeight"], xyz) == {"LArchHeight"}


def test_cmu_takes_keep_their_41_markers():
    for path in sorted(SAMPLES.glob("*.c3d")):
        assert marker_labels(path) == list(CMU41.labels) or set(marker_labels(path)) == set(CMU41.labels)


@pytest.mark.slow
@pytest.mark.skipif(not GAIT.is_dir(), reason="../shared/data/gait_pig is not present")
def test_plug_in_gait_takes_infer_exactly_the_59_markers():
    for path in sorted(GAIT.glob("*.c3d")):
        assert set(marker_labels(path)) == set(PIG59.labels), path.name


@pytest.mark.skipif(not GAIT.is_dir(), reason="../shared/data/gait_pig is not present")
def test_info_shows_the_inferred_physical_set(capsys):
    from mocap_fill.cli import main

    assert main(["info", str(GAIT / "HC002D06.c3d"), "--marker-set", "infer"]) == 0
    out = capsys.readouterr().out
    assert "markers: 59 (inferred)" in out
    shown = next(line for line in out.splitlines() if line.strip().startswith("marker set:")).split(":", 1)[1].split()
    assert set(shown) == set(PIG59.labels) and "HEDO" in out.split("ignored points")[1]
