"""trial-pca (Gløersen & Federolf 2016) on a real cmu41 take: R1, R2 and the no-complete-frame extension."""

import numpy as np
import pytest

from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps
from mocap_core.fillers.interpolation import LinearInterpolationFiller
from mocap_core.fillers.trial_pca import TrialPCAFiller
from tests.conftest import CMU41_DIR

TAKE = "02_05.c3d"  # 1854 frames at 120 Hz


@pytest.fixture(scope="module")
def take():
    if not (CMU41_DIR / TAKE).is_file():
        pytest.skip("../shared/data/cmu41 is not present")
    from mocap_core import CMU41, read_take

    return read_take(CMU41_DIR / TAKE, CMU41)


def five_two_second_gaps(take, seed=0):
    """Five markers, one 2-s gap each; complete frames elsewhere."""
    rng = np.random.default_rng(seed)
    length = int(2 * take.frame_rate)
    mask = np.zeros(take.observed.shape, dtype=bool)
    for marker in rng.choice(take.n_markers, 5, replace=False):
        start = rng.integers(0, take.n_frames - length)
        mask[start : start + length, marker] = True
    return mask & take.observed


def errors(take, mask, filler):
    gapped = take.with_missing(mask)
    result = filler.fill(gapped)
    observed = gapped.observed
    assert np.array_equal(result.take.positions[observed], gapped.positions[observed])  # bit-identical
    assert result.filled[mask].all() and result.n_unfilled == 0
    linear = LinearInterpolationFiller().fit().fill(gapped).take.positions
    return rmse_per_marker(take.positions, result.take.positions, mask), rmse_per_marker(take.positions, linear, mask)


@pytest.mark.parametrize(("strategy", "share"), [("R1", 0.15), ("R2", 0.08)])
def test_paper_strategies_fill_two_second_gaps(take, strategy, share):
    mask = five_two_second_gaps(take)
    assert take.with_missing(mask).observed.all(axis=1).sum() > 100  # the paper's case: complete frames exist
    ours, linear = errors(take, mask, TrialPCAFiller(strategy=strategy).fit())
    assert ours < share * linear, (ours, linear)


@pytest.mark.slow
def test_no_complete_frame_uses_the_extension(take):
    mask = window_gaps(take.n_frames, take.n_markers, 10, round(take.frame_rate), seed=0) & take.observed
    assert not take.with_missing(mask).observed.all(axis=1).any()  # the paper's own protocol: none complete
    for strategy in ("R1", "R2"):
        ours, linear = errors(take, mask, TrialPCAFiller(strategy=strategy).fit())
        assert np.isfinite(ours) and ours < 0.2 * linear, (strategy, ours, linear)


def test_frames_with_too_few_markers_stay_missing(take):
    short = take.with_positions(take.positions[:400])
    mask = five_two_second_gaps(short)
    mask[100:110, 4:] = True  # only four markers seen in these frames
    result = TrialPCAFiller(min_observed_markers=5).fit().fill(short.with_missing(mask))
    assert result.unfilled[100:110].any(axis=1).all()
    assert not result.unfilled[:100].any() and not result.unfilled[110:].any()


def test_unknown_strategy_is_refused(take):
    with pytest.raises(ValueError, match="strategy"):
        TrialPCAFiller(strategy="R3").fit().fill(take)


@pytest.mark.slow
def test_extension_without_far_coordinates_keeps_its_accuracy(take):
    """fallback_min_weight (the adaptive filler's take-PCA member: 0.01) leaves out coordinates
    whose distance weight is below it; the peer itself keeps them all (0)."""
    mask = window_gaps(take.n_frames, take.n_markers, 10, round(take.frame_rate), seed=1) & take.observed
    full, _ = errors(take, mask, TrialPCAFiller().fit())
    near, _ = errors(take, mask, TrialPCAFiller(fallback_min_weight=0.01).fit())
    assert near != full and near < 1.05 * full, (near, full)


def test_a_marker_seen_only_between_the_sampled_frames_is_filled(take):
    """Marker distances come from every k-th frame (k = 3 here); a marker seen in frames 1-2
    only has no distance to anything, yet it is at distance 0 from itself: it keeps its own
    coordinates, also when far coordinates are left out (this crashed with them left out)."""
    mask = window_gaps(take.n_frames, take.n_markers, 10, round(take.frame_rate), seed=0)
    mask[:, 5] = True
    mask[1:3, 5] = False
    mask &= take.observed
    for min_weight in (0.0, 0.01):
        ours, linear = errors(take, mask, TrialPCAFiller(fallback_min_weight=min_weight).fit())
        assert ours < 0.3 * linear, (min_weight, ours, linear)
