"""The learnt placement weighs the training takes by how alike they wear the markers a take
shows (kernels.placement.similarity_weights), and saved models keep what it needs."""

import dataclasses

import numpy as np
import pytest

from mocap_core import CMU41
from mocap_core.io.model_store import ModelFileError, load_model, save_model
from mocap_core.kernels.placement import USABLE_SHARE, fit_placements, place_unseen, similarity_weights
from tests.test_model_io import _rewrite_array


@pytest.fixture(scope="module")
def placements(training_takes):
    return fit_placements(training_takes)


def _usable(positions):
    return (~np.isnan(positions[..., 0])).mean(axis=0) >= USABLE_SHARE


def test_a_training_take_is_most_like_itself_and_then_its_subjects_other_take(training_takes, placements):
    names = [t.name for t in training_takes]
    take = training_takes[names.index("02_05.c3d")]
    positions = take.positions.copy()
    positions[:, CMU41.index("RTHI")] = np.nan
    weights = similarity_weights(positions, placements, _usable(positions))
    ranked = [names[i] for i in np.argsort(-weights)]
    assert ranked[:2] == ["02_05.c3d", "02_01.c3d"], (ranked, weights)
    assert weights.max() == 1.0 and np.sort(weights)[-3] < 0.1  # other subjects weigh little


@pytest.mark.slow
def test_similar_takes_place_never_seen_markers_better_than_the_mean_of_all(cmu_takes, placements):
    """Subject 85 is in no training take; every marker in turn is missing for the whole take
    (measured: 45.7 -> 44.2 mm on 85_02, 49.1 -> 47.2 on 85_12)."""
    mean_only = dataclasses.replace(placements, take_local=None)
    squared = {"similar": 0.0, "mean": 0.0}
    for take in (cmu_takes["85_02.c3d"], cmu_takes["85_12.c3d"]):
        for marker in range(take.n_markers):
            positions = take.positions.copy()
            positions[:, marker] = np.nan
            similar = place_unseen(positions, placements)[0][:, marker]
            mean = place_unseen(positions, mean_only)[0][:, marker]
            both = np.isfinite(similar).all(axis=1) & np.isfinite(mean).all(axis=1) & take.observed[:, marker]
            assert both.mean() > 0.9
            squared["similar"] += ((similar[both] - take.positions[both, marker]) ** 2).sum()
            squared["mean"] += ((mean[both] - take.positions[both, marker]) ** 2).sum()
    ratio = np.sqrt(squared["similar"] / squared["mean"])
    assert ratio < 0.98, ratio


def test_saved_models_keep_the_per_take_placements(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    loaded = load_model(tmp_path / "m").body_space_.placements
    saved = liu_model_small.body_space_.placements
    assert saved.take_local.shape[0] == 1  # one training take
    np.testing.assert_array_equal(loaded.take_local, saved.take_local)


def test_infinite_per_take_placements_are_refused(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")

    def with_infinity(local):
        local = local.copy()
        local[0, 3, 0, 1] = np.inf
        return local

    _rewrite_array(tmp_path / "m", "placement_take_local", with_infinity)
    with pytest.raises(ModelFileError, match="per-take marker placements hold infinite"):
        load_model(tmp_path / "m")


def test_a_model_without_per_take_placements_places_at_the_mean(tmp_path, liu_model_small, sample_takes):
    save_model(liu_model_small, tmp_path / "m")
    arrays = tmp_path / "m" / "arrays.npz"
    with np.load(arrays) as data:
        content = {k: v for k, v in data.items() if k != "placement_take_local"}
    with open(arrays, "wb") as handle:
        np.savez(handle, **content)
    _rewrite_array(tmp_path / "m", "pose_mean", lambda value: value)  # checksum of the rewritten arrays
    placements = load_model(tmp_path / "m").body_space_.placements
    assert placements.take_local is None
    positions = sample_takes["85_02.c3d"].positions.copy()
    marker = CMU41.index("LKNE")
    positions[:, marker] = np.nan
    placed = place_unseen(positions, placements)[0][:, marker]
    expected = place_unseen(positions, liu_model_small.body_space_.placements)[0][:, marker]
    # one training take: its own mean is the mean of all, so the two agree
    np.testing.assert_allclose(placed, expected, atol=1e-9)
