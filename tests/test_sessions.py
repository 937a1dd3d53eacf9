"""Sessions (``mocap_core.sessions``): the takes of one subject in one folder fill each other's
never-seen markers, in ``mocap-fill fill`` without being asked (``--session off`` to disable)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.io.c3d import subject_names, write_filled_c3d
from mocap_core.sessions import SessionTakes, TakeFacts, group_sessions, is_still, named_static
from mocap_fill.cli import main
from tests.conftest import SAMPLES, SHARED

GAIT = SHARED / "gait_pig"
needs_gait = pytest.mark.skipif(not GAIT.is_dir(), reason="../shared/data/gait_pig is not present")


def test_grouping_by_folder_and_subject():
    a, b = Path("lab/day1"), Path("lab/day2")
    facts = [
        TakeFacts(a / "walk1.c3d", ("Ann",)),
        TakeFacts(a / "walk2.c3d", ("Ann",)),
        TakeFacts(a / "Static01.c3d"),  # no subject: a static trial by its name joins Ann's session
        TakeFacts(a / "run1.c3d"),  # no subject, moves: alone
        TakeFacts(b / "walk1.c3d", ("Ann",)),  # another folder: another session
        TakeFacts(b / "two.c3d", ("Ann", "Bob")),  # two subjects: alone
    ]
    mates = group_sessions(facts, still=lambda path: False)
    assert mates[a / "walk1.c3d"] == [a / "walk2.c3d", a / "Static01.c3d"]
    assert mates[a / "Static01.c3d"] == [a / "walk1.c3d", a / "walk2.c3d"]
    assert mates[a / "run1.c3d"] == [] and mates[b / "walk1.c3d"] == [] and mates[b / "two.c3d"] == []
    # a take without subject information that hardly moves is a static trial too
    still = group_sessions(facts, still=lambda path: path.name == "run1.c3d")
    assert still[a / "run1.c3d"] == [a / "walk1.c3d", a / "walk2.c3d", a / "Static01.c3d"]


def test_static_trial_rule(sample_takes):
    assert named_static("S01_Static.c3d") and named_static("cal03.c3d") and not named_static("walk.c3d")
    take = sample_takes["85_02.c3d"]
    assert not is_still(take.positions)  # a real movement
    standing = np.repeat(take.positions[:1], 200, axis=0) + np.random.default_rng(0).normal(0, 2.0, (200, 41, 3))
    assert is_still(standing)


@needs_gait
def test_subject_names_of_real_files():
    assert subject_names(GAIT / "HC002D06.c3d") == ["HC002D"]
    assert subject_names(SAMPLES / "85_02.c3d") == ["Male"]


@needs_gait
def test_sessions_of_real_takes_and_a_take_that_vanishes(tmp_path):
    from mocap_core.markerset import PIG59

    for name in ("HC002D06", "HC002D25", "HC003B08"):
        shutil.copy(GAIT / f"{name}.c3d", tmp_path / f"{name}.c3d")
    inputs = sorted(tmp_path.glob("*.c3d"))
    sessions = SessionTakes(inputs, PIG59)
    assert sessions.mates[tmp_path / "HC002D06.c3d"] == [tmp_path / "HC002D25.c3d"]
    assert sessions.mates[tmp_path / "HC003B08.c3d"] == []
    (tmp_path / "HC002D25.c3d").unlink()  # gone between the listing and the fill
    takes, record = sessions.for_take(tmp_path / "HC002D06.c3d")
    assert takes == [] and record["takes"] == [] and "HC002D25.c3d" in record["skipped"][0]
    assert sessions.for_take(tmp_path / "HC003B08.c3d") == ([], None)


@pytest.mark.slow
def test_fill_uses_the_session_and_a_lone_take_is_unchanged(model_dir, tmp_path):
    """85_02 with RFHD never shown, beside its own first 400 frames saved as another take of the
    subject (``Male``): the session places RFHD better than ``--session off``; alone in its
    folder the fill is the same byte for byte with the session on or off."""
    source = SAMPLES / "85_02.c3d"
    full = read_take(source, CMU41)
    head = CMU41.index("RFHD")
    session_dir, alone_dir = tmp_path / "session", tmp_path / "alone"
    session_dir.mkdir(), alone_dir.mkdir()
    hidden = np.broadcast_to((np.arange(full.n_markers) == head)[None, :], full.observed.shape)
    early = np.broadcast_to(np.arange(full.n_frames)[:, None] >= 400, full.observed.shape)
    write_filled_c3d(source, full.with_missing(hidden), session_dir / "85_02.c3d")
    write_filled_c3d(source, full.with_missing(early), session_dir / "85_02_early.c3d")
    shutil.copy(session_dir / "85_02.c3d", alone_dir / "85_02.c3d")
    errors = {}
    for mode in ("on", "off"):
        out = tmp_path / f"out_{mode}"
        inputs = [str(session_dir / "85_02.c3d"), str(session_dir / "85_02_early.c3d")]
        assert main(["fill", *inputs, "--out", str(out), "--model", str(model_dir), "--session", mode]) == 0
        filled = read_take(out / "85_02.c3d", CMU41).positions[:, head]
        errors[mode] = np.sqrt(np.mean(((filled - full.positions[:, head]) ** 2).sum(axis=1)))
        alone = tmp_path / f"alone_{mode}"
        assert (
            main(
                [
                    "fill",
                    str(alone_dir / "85_02.c3d"),
                    "--out",
                    str(alone),
                    "--model",
                    str(model_dir),
                    "--session",
                    mode,
                ]
            )
            == 0
        )
    assert errors["on"] < 0.5 * errors["off"], errors
    report = json.loads((tmp_path / "out_on" / "85_02.fill.json").read_text())
    (used,) = report["session"]["takes"]
    assert Path(used["path"]).name == "85_02_early.c3d" and len(used["sha256"]) == 64 and not used["static"]
    assert "session" not in json.loads((tmp_path / "out_off" / "85_02.fill.json").read_text())
    assert (tmp_path / "alone_on" / "85_02.c3d").read_bytes() == (tmp_path / "alone_off" / "85_02.c3d").read_bytes()
    assert "session" not in json.loads((tmp_path / "alone_on" / "85_02.fill.json").read_text())


@pytest.fixture(scope="module")
def flows(tmp_path_factory):
    import os

    from pipelines import settings

    saved = {k: os.environ.get(k) for k in ("MOCAP_FILL_HOME", "MLFLOW_TRACKING_URI", "PREFECT_HOME")}
    for key in saved:
        os.environ.pop(key, None)
    settings.configure(tmp_path_factory.mktemp("mocap-fill-home"))
    from pipelines import flows

    yield flows
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.mark.slow
def test_bulk_fill_uses_the_session_and_names_it_in_batch_json(flows, model_dir, tmp_path):
    """The inbox holds 85_02 with RFHD never shown, its early frames as another take of the
    subject, and a take of another subject (02_05): 85_02 is filled with the early take (named
    with its sha256 in fill.json and batch.json), 02_05 alone; ``session=False`` uses none."""
    source = SAMPLES / "85_02.c3d"
    full = read_take(source, CMU41)
    head = CMU41.index("RFHD")
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    hidden = np.broadcast_to((np.arange(full.n_markers) == head)[None, :], full.observed.shape)
    early = np.broadcast_to(np.arange(full.n_frames)[:, None] >= 400, full.observed.shape)
    write_filled_c3d(source, full.with_missing(hidden), inbox / "85_02.c3d")
    write_filled_c3d(source, full.with_missing(early), inbox / "85_02_early.c3d")
    shutil.copy(SAMPLES / "02_05.c3d", inbox / "02_05.c3d")
    errors = {}
    for session in (True, False):
        outbox = tmp_path / f"outbox_{session}"
        summary = flows.fill_flow(str(inbox), str(outbox), str(model_dir), session=session)
        assert summary["filled"] == 3 and not summary["rejected"]
        filled = read_take(outbox / "85_02.c3d", CMU41).positions[:, head]
        errors[session] = np.sqrt(np.mean(((filled - full.positions[:, head]) ** 2).sum(axis=1)))
        if session:
            (used,) = summary["sessions"]["85_02.c3d"]["takes"]
            assert Path(used["path"]).name == "85_02_early.c3d" and len(used["sha256"]) == 64
            assert "02_05.c3d" not in summary["sessions"]
            batch = json.loads((outbox / "batch.json").read_text())
            assert batch["sessions"]["85_02.c3d"]["takes"][0]["sha256"] == used["sha256"]
        else:
            assert summary["sessions"] == {}
    assert errors[True] < 0.5 * errors[False], errors


@pytest.mark.slow
@needs_gait
def test_the_subjects_elbow_is_not_placed_on_the_turning_wrist_bar():
    """HC040's other take ranks the wrist bar (RWRA, RWRB) first for RELB: within a gait trial it
    hardly turns against the elbow, between takes it does (223 mm from it). The training's spread
    of the triple, added to the subject's, ranks a steadier triple first (measured: 223 -> 66 mm)."""
    from mocap_core.kernels.placement import fit_placements, place_unseen, with_subject
    from mocap_core.markerset import PIG59

    others = sorted(p for p in GAIT.glob("*.c3d") if not p.name.startswith("HC040"))
    training = fit_placements([read_take(path, PIG59) for path in others])  # every other subject
    filled, other = (read_take(GAIT / f"{name}.c3d", PIG59) for name in ("HC040A14", "HC040A40"))
    elbow = PIG59.index("RELB")
    gapped = filled.positions.copy()
    gapped[:, elbow] = np.nan
    own_only = fit_placements([other])
    errors = {}
    for name, placements in (
        ("subject's ranking", own_only),
        ("with the training's", with_subject(training, own_only)),
    ):
        estimate = place_unseen(gapped, placements)[0][:, elbow]
        errors[name] = np.sqrt(np.nanmean(((estimate - filled.positions[:, elbow]) ** 2).sum(axis=1)))
    assert errors["subject's ranking"] > 100 and errors["with the training's"] < 0.4 * errors["subject's ranking"], (
        errors
    )
