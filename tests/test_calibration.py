import numpy as np
import pytest

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.evaluation.protocol import window_gaps


@pytest.mark.slow
def test_the_spread_guide_brings_the_coverage_closer_to_68_and_95(liu_model, cmu_takes):
    """Errors come in whole gaps that are off; there the estimators disagree more than their error
    model expects, and the spread guide widens those gaps' std (and narrows it where they agree).
    LOSO seed 0, summed |1 sd share - 68| + |2 sd share - 95| over 11 scenarios, without -> with the
    guide (robust gap weights on, geometric calibration): cmu41 130 -> 99, gait_pig 117 -> 103.
    Here, pooled over the two held-out takes of subject 85 at N = 5, 8, 10, with the default
    calibration (shares): 6.8 -> 5.0 (geometric: 11.2 -> 8.7)."""
    ratios = {True: [], False: []}
    for take in (cmu_takes["85_02.c3d"], cmu_takes["85_12.c3d"]):
        for n_missing in (5, 8, 10):
            removed = window_gaps(take.n_frames, take.n_markers, n_missing, 120, 0) & take.observed
            gapped = take.with_missing(removed)
            for guide in ratios:
                result = AdaptiveFiller(prior_model=liu_model, spread_guide=guide).fit().fill(gapped)
                use = removed & result.filled
                ratios[guide].append(np.abs(result.take.positions - take.positions)[use] / result.std_mm[use][:, None])

    def deviation(guide):
        z = np.concatenate(ratios[guide])
        return abs(100 * np.mean(z < 1) - 68) + abs(100 * np.mean(z < 2) - 95)

    assert deviation(True) < 0.9 * deviation(False), (deviation(True), deviation(False))


def test_the_guide_factor_is_the_power_of_the_guide_over_its_centre_per_member():
    """``ErrorModel.guide_factors`` skips the members without a slope; the others get (q / centre) ** g,
    1 where q is missing or not positive."""
    from mocap_core.adaptive.ensemble import N_BINS, ErrorModel

    rng = np.random.default_rng(4)
    k, s = 3, 50
    bins = rng.integers(0, N_BINS, s)
    centre = rng.uniform(1.0, 5.0, (k, N_BINS))
    exponent = np.array([0.4, 0.0, 1.0])
    ones = np.ones((k, N_BINS))
    model = ErrorModel(ones, np.ones((k, 2)), np.ones((N_BINS, k, k)), np.ones(N_BINS), exponent, centre)
    guide = rng.uniform(0.1, 10.0, (k, s))
    guide[0, :5] = np.nan
    guide[2, 5:8] = -1.0
    expected = (guide / centre[:, bins]) ** exponent[:, None]
    expected[0, :5] = 1.0
    expected[2, 5:8] = 1.0
    np.testing.assert_allclose(model.guide_factors(bins, guide), expected, rtol=1e-14)
    np.testing.assert_allclose(model.guide_factors(bins, guide, [2]), expected[2:], rtol=1e-14)
