"""Placement learnt from other subjects for markers a take never shows (kernels.placement), its
place in saved models, and the ensemble's handling of an estimator without estimates and of
many samples."""

import numpy as np
import pytest

from mocap_core import CMU41
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.ensemble import N_BINS, ErrorModel, Samples
from mocap_core.adaptive.members import members_without
from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps
from mocap_core.io.model_store import ModelFileError, load_model, save_model
from mocap_core.kernels.placement import fit_placements, place_unseen
from tests.test_model_io import _rewrite_array

NEVER_SEEN = ("LWRB", "RHEE", "LTHI", "RFHD", "LKNE")


def _hidden_whole_take(take, label):
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[:, CMU41.index(label)] = True
    return removed & take.observed


@pytest.mark.slow
def test_learnt_placement_of_never_seen_markers_beats_the_trained_global_pca(training_takes, liu_model, held_out):
    """Subject 85 is in no training take; each marker in turn is missing for the whole take."""
    placements = fit_placements(training_takes)
    squared = {"placement": 0.0, "global-pca": 0.0}
    count = 0
    for label in NEVER_SEEN:
        removed = _hidden_whole_take(held_out, label)
        gapped = held_out.with_missing(removed)
        placed, guide = place_unseen(gapped.positions, placements)
        assert np.isnan(np.delete(placed, CMU41.index(label), axis=1)).all()  # only the never-seen marker
        assert np.isfinite(placed[removed]).all() and (guide[removed] > 0).all()
        glob = liu_model.as_global_pca().fill(gapped).take.positions
        squared["placement"] += ((placed[removed] - held_out.positions[removed]) ** 2).sum()
        squared["global-pca"] += ((glob[removed] - held_out.positions[removed]) ** 2).sum()
        count += removed.sum()
    ours, theirs = (np.sqrt(squared[k] / count) for k in ("placement", "global-pca"))
    assert ours < 0.5 * theirs, (ours, theirs)


@pytest.mark.slow
def test_adaptive_places_a_never_seen_marker_better_with_the_learnt_placement(liu_model, held_out):
    removed = _hidden_whole_take(held_out, "LWRB")
    gapped = held_out.with_missing(removed)

    def rmse(**params):
        result = AdaptiveFiller(prior_model=liu_model, **params).fit().fill(gapped)
        return rmse_per_marker(held_out.positions, result.take.positions, removed)

    with_placement, without = rmse(), rmse(members=members_without("placement"))
    assert with_placement < 0.8 * without, (with_placement, without)


def test_a_placement_needs_its_partners_in_the_frame(sample_takes):
    placements = fit_placements([sample_takes["02_05.c3d"]])  # one take: its own placement
    take = sample_takes["85_02.c3d"]
    marker = CMU41.index("RHEE")
    positions = take.positions.copy()
    positions[:, marker] = np.nan
    refs = placements.refs[marker, 0]
    positions[10:20, refs[1]] = np.nan  # a partner missing for ten frames: still usable, not there
    placed = place_unseen(positions, placements)[0][:, marker]
    assert np.isnan(placed[10:20]).all() and np.isfinite(np.delete(placed, np.s_[10:20], axis=0)).all()
    assert np.isnan(place_unseen(take.positions, placements)[0]).all()  # nothing is never seen


def test_saved_models_keep_their_placements(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    loaded = load_model(tmp_path / "m").body_space_.placements
    saved = liu_model_small.body_space_.placements
    np.testing.assert_array_equal(loaded.refs, saved.refs)
    np.testing.assert_array_equal(loaded.local, saved.local)


def test_a_model_saved_without_placements_fills_without_them(tmp_path, liu_model_small, sample_takes):
    save_model(liu_model_small, tmp_path / "m")
    arrays = tmp_path / "m" / "arrays.npz"
    with np.load(arrays) as data:
        content = {k: v for k, v in data.items() if not k.startswith("placement_")}
    with open(arrays, "wb") as handle:
        np.savez(handle, **content)
    _rewrite_array(tmp_path / "m", "pose_mean", lambda value: value)  # checksum of the rewritten arrays
    model = load_model(tmp_path / "m")
    assert model.body_space_.placements is None
    take = sample_takes["85_02.c3d"]
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 5, 120, 0) & take.observed)
    filler = AdaptiveFiller(prior_model=model).fit()
    assert "placement" not in [member.name for member in filler.fit().active_members()]
    assert filler.fill(gapped).filled.any()


def test_placements_naming_unknown_markers_are_refused(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    _rewrite_array(tmp_path / "m", "placement_refs", lambda refs: refs + 100)
    with pytest.raises(ModelFileError, match="marker placements"):
        load_model(tmp_path / "m")


def test_an_estimator_without_estimates_leaves_the_combination_unchanged():
    """Before, its placeholder variance (1e24) set the ridge, flattening the others' weights."""
    rng = np.random.default_rng(0)
    k, s, n_markers = 3, 200, 4
    bins, markers = rng.integers(0, N_BINS, s), rng.integers(0, n_markers, s)
    corr = np.tile(0.3 * np.ones((k, k)) + 0.7 * np.eye(k), (N_BINS, 1, 1))

    def model(k):
        full = np.pad(corr, ((0, 0), (0, k - 3), (0, k - 3)))
        full[:, range(k), range(k)] = 1.0
        bin_mse = np.vstack([np.array([[4.0], [25.0], [100.0]]) * np.ones((3, N_BINS)), np.ones((k - 3, N_BINS))])
        return ErrorModel(bin_mse, np.ones((k, n_markers)), full, np.ones(N_BINS), np.zeros(k), np.ones((k, N_BINS)))

    estimates = rng.normal(size=(k, s, 3)) * 10
    guide = np.full((k, s), np.nan)
    three = model(3).combine(Samples(estimates, bins, markers, guide))
    with_idle = np.concatenate([estimates, np.full((1, s, 3), np.nan)])
    four = model(4).combine(Samples(with_idle, bins, markers, np.full((4, s), np.nan)))
    np.testing.assert_allclose(four[0], three[0], rtol=1e-9)
    np.testing.assert_allclose(four[1], three[1], rtol=1e-9)
    # the best estimator (variance 4) carries most of the weight, as minimum variance says
    assert np.abs(three[0] - estimates[0]).mean() < np.abs(three[0] - estimates[2]).mean()


def test_the_combination_in_parts_equals_the_combination_at_once(monkeypatch):
    """Samples are combined in parts to bound the work arrays; the parts must not show (beyond
    round-off: the grouped products of ``ScaledCorrelation`` sum in another order)."""
    from mocap_core.adaptive import ensemble

    rng = np.random.default_rng(1)
    k, s, n_markers = 4, 500, 5
    bins, markers = rng.integers(0, N_BINS, s), rng.integers(0, n_markers, s)
    corr = np.tile(0.2 * np.ones((k, k)) + 0.8 * np.eye(k), (N_BINS, 1, 1))
    bin_mse = rng.uniform(1.0, 50.0, (k, N_BINS))
    model = ErrorModel(bin_mse, np.ones((k, n_markers)), corr, np.ones(N_BINS), np.zeros(k), np.ones((k, N_BINS)))
    estimates = rng.normal(size=(k, s, 3)) * 10
    estimates[1, ::3] = np.nan  # a member missing at some samples
    estimates[:, 7] = np.nan  # and a sample no member estimates
    guide, gaps = np.full((k, s), np.nan), np.repeat(np.arange(50), 10)
    whole = model.combine_with_spread(Samples(estimates, bins, markers, guide, gaps=gaps))
    monkeypatch.setattr(ensemble, "COMBINE_CHUNK", 37)
    parts = model.combine_with_spread(Samples(estimates, bins, markers, guide, gaps=gaps))
    for a, b in zip(whole, parts, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    assert np.isnan(whole[0][7]).all() and np.isnan(whole[1][7])
