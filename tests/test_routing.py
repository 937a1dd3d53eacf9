"""Routing in the bulk flow: a take goes to the model whose markers hold its gaps, every gap of the
file left open is reported with its reason, and a take with a set's markers plus other points
(a bone model's) is that set's to fill, the other points kept untouched."""

from __future__ import annotations

import json

import ezc3d
import numpy as np
import pytest

from mocap_core import CMU41, LiuMcMillanFiller
from mocap_core.io.c3d import read_take, write_filled_c3d
from mocap_core.io.model_store import save_model
from mocap_core.markerset import PIG59, best_marker_set, fits_set
from mocap_core.routing import missing_samples
from mocap_fill.cli import main
from tests.conftest import SAMPLES, SHARED

PYCGM = SHARED / "c3d_zoo" / "pycgm_Movement_trial.c3d"
GAIT_DIR = SHARED / "gait_pig"
PELVIS_AND_SHANKS = ("LASI", "RASI", "LPSI", "RPSI", "LTIB", "RTIB", "RBAK")
BONE_POINTS = (
    [f"LFEM{i}" for i in range(1, 17)] + [f"RFEM{i}" for i in range(1, 17)] + [f"RHUM{i}" for i in range(1, 9)]
)
BONE_POINTS += ["PEL0", "LHJ0", "RHJ0"]
needs_zoo = pytest.mark.skipif(not PYCGM.is_file(), reason=f"{PYCGM} is not present")
needs_gait = pytest.mark.skipif(not GAIT_DIR.is_dir(), reason=f"{GAIT_DIR} is not present")


def _with_gaps(source, target, markers, frames=slice(100, 200)):
    """``source`` with ``markers`` missing over ``frames``, written as a real C3D."""
    take = read_take(source)
    removed = np.zeros(take.observed.shape, dtype=bool)
    for label in markers:
        removed[frames, take.labels.index(label)] = True
    write_filled_c3d(source, take.with_missing(removed & take.observed), target)
    return target


@pytest.fixture(scope="module")
def gapped_pycgm(tmp_path_factory):
    """The Plug-in-Gait trial with 100 frames cut from the pelvis, shank and back markers."""
    if not PYCGM.is_file():
        pytest.skip(f"{PYCGM} is not present")
    return _with_gaps(PYCGM, tmp_path_factory.mktemp("pycgm") / "pycgm.c3d", PELVIS_AND_SHANKS)


def with_bone_points(source, target) -> None:
    """``source`` with 43 more labelled points, as a CMU bone model writes them (LFEM1..., PEL0)."""
    c3d = ezc3d.c3d(str(source))
    points = c3d["data"]["points"]
    n_frames = points.shape[2]
    rng = np.random.default_rng(0)
    extra = np.ones((4, len(BONE_POINTS), n_frames))
    extra[:3] = points[:3, :1] + rng.normal(0.0, 30.0, (3, len(BONE_POINTS), 1))
    c3d["data"]["points"] = np.concatenate([points, extra], axis=1)
    meta = c3d["data"]["meta_points"]
    for key in ("residuals", "camera_masks"):
        shape = list(meta[key].shape)
        shape[1] = len(BONE_POINTS)
        meta[key] = np.concatenate([meta[key], np.zeros(shape, dtype=meta[key].dtype)], axis=1)
    prefix = c3d["parameters"]["POINT"]["LABELS"]["value"][0].rsplit(":", 1)[0] + ":"
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(c3d["parameters"]["POINT"]["LABELS"]["value"]) + [
        prefix + label for label in BONE_POINTS
    ]
    c3d["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = list(c3d["parameters"]["POINT"]["DESCRIPTIONS"]["value"]) + [
        ""
    ] * len(BONE_POINTS)
    c3d.write(str(target))


@needs_zoo
def test_a_gait_take_goes_to_the_set_that_holds_its_gaps(gapped_pycgm):
    """pycgm shares more labels with cmu41 (67 %) than with pig59 (51 %), but cmu41 has none of
    LASI, RASI, LTIB, RTIB, RBAK: its gaps are pig59's to fill."""
    own = read_take(gapped_pycgm)
    labels = list(own.labels)
    assert best_marker_set(labels, [CMU41, PIG59]) == CMU41  # on labels alone
    assert best_marker_set(labels, [CMU41, PIG59], missing_samples(own)) == PIG59
    assert best_marker_set(labels, [CMU41], missing_samples(own)) == CMU41  # the only model that fits


@needs_gait
def test_takes_of_both_shipped_sets_go_to_their_own_set(tmp_path):
    cmu = _with_gaps(SAMPLES / "85_02.c3d", tmp_path / "cmu.c3d", ("LFHD", "LKNE", "LWRA"))
    gait = _with_gaps(GAIT_DIR / "HC002D06.c3d", tmp_path / "gait.c3d", ("LFHD", "LKNE", "LWRA"), slice(10, 60))
    for path, expected in ((cmu, CMU41), (gait, PIG59), (SAMPLES / "02_05.c3d", CMU41)):
        own = read_take(path)
        assert best_marker_set(own.labels, [CMU41, PIG59], missing_samples(own)) == expected, path
        assert best_marker_set(own.labels, [PIG59, CMU41]) == expected, path


def test_a_take_with_all_of_a_sets_markers_and_bone_points_fits_the_set(tmp_path):
    with_bone_points(SAMPLES / "85_02.c3d", tmp_path / "bones.c3d")
    own = read_take(tmp_path / "bones.c3d")
    assert own.n_markers == 41 + len(BONE_POINTS)
    assert fits_set(own.labels, CMU41) and not fits_set(own.labels, PIG59)
    assert best_marker_set(own.labels, [CMU41, PIG59]) == CMU41


@pytest.fixture(scope="module")
def cmu_model_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmu-model")
    save_model(LiuMcMillanFiller(seed=0).fit([read_take(SAMPLES / "02_05.c3d", CMU41)]), out)
    return out


def test_fill_keeps_bone_points_untouched_and_lists_them(cmu_model_dir, tmp_path, capsys):
    """A CMU take with its 41 markers and a bone model's points: filled by the cmu41 model (it was
    refused: '13% shared'), the bone points written back bit for bit."""
    gapped = _with_gaps(SAMPLES / "85_02.c3d", tmp_path / "gapped.c3d", ("LWRA",))
    with_bone_points(gapped, tmp_path / "bones.c3d")
    out = tmp_path / "out"
    assert main(["fill", str(tmp_path / "bones.c3d"), "--out", str(out), "--model", str(cmu_model_dir)]) == 0, (
        capsys.readouterr().err
    )
    filled = read_take(out / "bones.c3d", CMU41)
    assert filled.observed[:, CMU41.index("LWRA")].all()
    before, after = ezc3d.c3d(str(tmp_path / "bones.c3d")), ezc3d.c3d(str(out / "bones.c3d"))
    np.testing.assert_array_equal(before["data"]["points"][:, 41:], after["data"]["points"][:, 41:])
    assert set(BONE_POINTS) <= set(read_take(out / "bones.c3d", CMU41).ignored_points)


@pytest.fixture(scope="module")
def pig_model_dir(tmp_path_factory):
    if not GAIT_DIR.is_dir():
        pytest.skip(f"{GAIT_DIR} is not present")
    out = tmp_path_factory.mktemp("pig-model")
    takes = [read_take(GAIT_DIR / name, PIG59) for name in ("HC002D25.c3d", "HC003B08.c3d", "HC003B21.c3d")]
    save_model(LiuMcMillanFiller(seed=0).fit(takes), out)
    return out


@needs_zoo
@needs_gait
@pytest.mark.slow
def test_bulk_fill_routes_pycgm_to_pig59_and_reports_what_stays_open(
    gapped_pycgm, cmu_model_dir, pig_model_dir, tmp_path
):
    from pipelines.bulk_fill import _count_by_model, fill_take_task

    models = {"cmu41": ["1", str(cmu_model_dir)], "pig59": ["1", str(pig_model_dir)]}
    record = fill_take_task.fn(str(gapped_pycgm), "pycgm.c3d", models, str(tmp_path), "adaptive", {})
    assert record["status"] == "filled" and record["marker_set"] == "pig59", record
    report = json.loads((tmp_path / "pycgm.fill.json").read_text())
    filled = read_take(tmp_path / "pycgm.c3d")
    for label in ("LASI", "RASI", "LTIB", "RTIB", "RBAK"):
        assert filled.observed[:, filled.labels.index(label)].all(), label
    open_by_marker = {g["marker"]: g for g in report["left_open"]}
    assert set(open_by_marker) == {"LPSI", "RPSI"}  # in neither set
    assert open_by_marker["LPSI"]["samples_left"] == 100
    assert "not a marker of the set 'pig59'" in open_by_marker["LPSI"]["reason"]
    assert record["left_open"] == report["left_open"]
    names = {"cmu41": "mocap-fill-cmu41 version 1", "pig59": "mocap-fill-pig59 version 1"}
    assert _count_by_model([record, record | {"model_version": "none"}], names) == {
        "mocap-fill-pig59 version 1": 1,
        "none (trial-pca on the file's own markers)": 1,
    }
