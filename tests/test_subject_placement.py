"""Markers a take never shows, placed from other takes of the same subject (``for_subject``,
``kernels.placement.with_subject``, ``mocap-fill fill --subject-take``)."""

import json
from pathlib import Path

import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.evaluation.protocol import rmse_per_marker
from mocap_core.io.c3d import write_filled_c3d
from mocap_core.kernels.placement import fit_placements, place_unseen, with_subject
from mocap_fill.cli import main
from tests.conftest import SAMPLES, SHARED


def _hidden(take, labels):
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[:, [take.marker_set.index(label) for label in labels]] = True
    return removed & take.observed


def _squared_errors(take, fillers: dict, labels) -> dict:
    """Per filler, the sum over ``labels`` (each hidden in turn for the whole take) of its squared RMSE."""
    squared = dict.fromkeys(fillers, 0.0)
    for label in labels:
        removed = _hidden(take, [label])
        gapped = take.with_missing(removed)
        for name, filler in fillers.items():
            squared[name] += rmse_per_marker(take.positions, filler.fill(gapped).take.positions, removed) ** 2
    return squared


@pytest.fixture(scope="module")
def halves(sample_takes):
    """85_02 (subject 85, in no training take of ``liu_model_small``) cut in two: the first 400
    frames stand for the subject's other take, the rest is filled."""
    take = sample_takes["85_02.c3d"]
    return take.with_positions(take.positions[:400]), take.with_positions(take.positions[400:])


@pytest.mark.slow
def test_the_subjects_own_takes_place_a_never_seen_marker_better(liu_model_small, halves):
    """Measured: RFHD 24.4 -> 7.4 mm, LKNE 46.7 -> 28.4, RHEE 33.6 -> 13.5 (0.52x pooled)."""
    other, filled = halves
    trained = AdaptiveFiller(prior_model=liu_model_small).fit()
    subject = trained.for_subject([other])
    squared = _squared_errors(filled, {"trained": trained, "subject": subject}, ("RFHD", "LKNE", "RHEE"))
    assert squared["subject"] < 0.7**2 * squared["trained"], squared
    assert trained.body_space_.placements is liu_model_small.body_space_.placements  # the original is untouched


def test_markers_the_subject_never_shows_keep_the_training_placement(liu_model_small, halves):
    other, filled = halves
    knee = CMU41.index("LKNE")
    other = other.with_missing(_hidden(other, ["LKNE"]))
    training = liu_model_small.body_space_.placements
    merged = with_subject(training, fit_placements([other]))
    np.testing.assert_array_equal(merged.refs[knee], training.refs[knee])
    np.testing.assert_array_equal(merged.take_local[:, knee], training.take_local[:, knee])
    gapped = filled.with_missing(_hidden(filled, ["LKNE"]))
    np.testing.assert_array_equal(
        place_unseen(gapped.positions, merged)[0], place_unseen(gapped.positions, training)[0]
    )
    head = CMU41.index("RFHD")
    assert not np.array_equal(merged.refs[head], training.refs[head])  # the subject's own triples


def test_for_subject_refuses_takes_it_cannot_use(liu_model_small, sample_takes):
    filler = AdaptiveFiller(prior_model=liu_model_small).fit()
    with pytest.raises(ValueError, match="at least one take"):
        filler.for_subject([])
    take = sample_takes["85_02.c3d"]
    with pytest.raises(ValueError, match=r"85_02\.c3d: no marker is observed"):
        filler.for_subject([take.with_missing(np.ones(take.observed.shape, dtype=bool))])
    with pytest.raises(ValueError, match="not fitted"):
        AdaptiveFiller().for_subject([take])


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED / "cmu41").is_dir(), reason="needs ../shared/data")
def test_another_real_take_of_the_subject_places_markers_better(liu_model, held_out):
    """85_12 filled with subject 85's other take, 85_02, as its subject take (measured: LWRB
    39.0 -> 21.7 mm, LTHI 41.0 -> 23.0, RFHD 28.9 -> 6.8; 0.51x pooled)."""
    other = read_take(SHARED / "cmu41" / "85_02.c3d", CMU41)
    trained = AdaptiveFiller(prior_model=liu_model).fit()
    subject = trained.for_subject([other])
    errors = _squared_errors(held_out, {"trained": trained, "subject": subject}, ("LWRB", "LTHI", "RFHD"))
    assert errors["subject"] < 0.7**2 * errors["trained"], errors


@pytest.mark.slow
def test_cli_fills_with_a_subject_take(model_dir, tmp_path):
    """85_02 with RFHD never seen, and its first 400 frames as the subject's other take (the
    plumbing: the honest split is the in-process test above)."""
    source = SAMPLES / "85_02.c3d"
    full = read_take(source, CMU41)
    early = np.arange(full.n_frames)[:, None] < 400
    head = CMU41.index("RFHD")
    gapped_path, other_path = tmp_path / "in" / "85_02.c3d", tmp_path / "85_02_early.c3d"
    gapped_path.parent.mkdir()
    hidden = (np.arange(full.n_markers) == head)[None, :]
    write_filled_c3d(source, full.with_missing(np.broadcast_to(hidden, full.observed.shape)), gapped_path)
    write_filled_c3d(source, full.with_missing(np.broadcast_to(~early, full.observed.shape)), other_path)
    before = other_path.read_bytes()
    errors = {}
    for name, extra in (("subject", ["--subject-take", str(other_path)]), ("trained", [])):
        out = tmp_path / name
        assert main(["fill", str(gapped_path), "--out", str(out), "--model", str(model_dir), *extra]) == 0
        filled = read_take(out / "85_02.c3d", CMU41).positions[:, head]
        errors[name] = np.sqrt(np.mean(((filled - full.positions[:, head]) ** 2).sum(axis=1)))
    assert other_path.read_bytes() == before
    assert errors["subject"] < 0.5 * errors["trained"], errors
    recorded = json.loads((tmp_path / "subject" / "85_02.fill.json").read_text())["subject_takes"]
    assert [Path(r["path"]).name for r in recorded] == [other_path.name] and len(recorded[0]["sha256"]) == 64


def test_cli_stops_on_a_bad_subject_take_before_writing(model_dir, tmp_path, capsys):
    pig = SHARED / "gait_pig" / "HC002D06.c3d"
    out = tmp_path / "out"
    base = ["fill", str(SAMPLES / "85_02.c3d"), "--out", str(out), "--model", str(model_dir)]
    broken = tmp_path / "broken.c3d"
    broken.write_bytes(b"not a c3d file")
    assert main([*base, "--subject-take", str(broken)]) == 1
    assert "broken.c3d" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())
    assert main([*base, "--method", "spline", "--subject-take", str(SAMPLES / "02_05.c3d")]) == 1
    assert "--subject-take needs --method adaptive" in capsys.readouterr().err
    if pig.is_file():  # another marker set than the model's
        assert main([*base, "--subject-take", str(pig)]) == 1
        assert "HC002D06.c3d" in capsys.readouterr().err
