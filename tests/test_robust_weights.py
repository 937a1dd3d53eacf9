"""Robust per-gap weights: a member far off over one real gap loses its weight there."""

import numpy as np
import pytest

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.ensemble import N_BINS, ErrorModel, Samples
from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps


def test_a_member_far_off_over_one_gap_loses_its_weight_there_only():
    """Robust per-gap weights: validation errors say each member is as good as the others, but over
    one real gap a member is 100 mm off (take PCA where most markers are missing)."""
    rng = np.random.default_rng(2)
    k, per_gap, n_markers = 3, 40, 2
    s = 2 * per_gap
    bins, markers, gaps = rng.integers(0, N_BINS, s), rng.integers(0, n_markers, s), np.repeat([5, 9], per_gap)
    corr = np.tile(0.3 * np.ones((k, k)) + 0.7 * np.eye(k), (N_BINS, 1, 1))
    args = np.full((k, N_BINS), 4.0), np.ones((k, n_markers)), corr, np.ones(N_BINS), np.zeros(k), np.ones((k, N_BINS))
    estimates = rng.normal(size=(k, s, 3)) * 2.0  # errors around the truth, 0
    estimates[2, :per_gap] += 100.0
    guide = np.full((k, s), np.nan)
    plain = ErrorModel(*args).combine(Samples(estimates, bins, markers, guide, gaps=gaps))
    robust = ErrorModel(*args, robust_gaps=True).combine(Samples(estimates, bins, markers, guide, gaps=gaps))
    off, fine = slice(0, per_gap), slice(per_gap, s)
    assert np.abs(robust[0][off]).mean() < 0.1 * np.abs(plain[0][off]).mean()
    # where the members agree as their error model expects, the weights barely move
    assert np.abs(robust[0][fine] - plain[0][fine]).mean() < 0.25 * np.abs(plain[0][fine]).mean()
    assert np.abs(robust[0][fine]).mean() < 1.1 * np.abs(plain[0][fine]).mean()
    without_gaps = ErrorModel(*args, robust_gaps=True).combine(Samples(estimates, bins, markers, guide))
    np.testing.assert_array_equal(without_gaps[0], plain[0])


@pytest.mark.slow
def test_robust_gap_weights_help_on_a_held_out_subject(liu_model, held_out):
    """On 85_02 at N=10 and 20 the robust gap weights lower the pooled error (1.9 % with the border offsets on,
    which take off part of what a member far from the others gets wrong); the ablation measures them on LOSO."""
    squares = {True: 0.0, False: 0.0}
    for n_missing in (10, 20):
        removed = window_gaps(held_out.n_frames, held_out.n_markers, n_missing, 120, 0) & held_out.observed
        gapped = held_out.with_missing(removed)
        for robust in squares:
            filled = AdaptiveFiller(prior_model=liu_model, robust_gap_weights=robust).fit().fill(gapped).take.positions
            squares[robust] += rmse_per_marker(held_out.positions, filled, removed) ** 2
    assert squares[True] < 0.99**2 * squares[False], squares
