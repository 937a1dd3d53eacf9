"""The std's factor matched to the target shares within one and two std
(adaptive.calibration.share_scale, ``calibration="shares"``)."""

import numpy as np
import pytest

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.calibration import MIN_SHARE_SAMPLES, share_scale
from mocap_core.evaluation.protocol import window_gaps


def _shares(z, c):
    return [float((np.abs(z) < k * c).mean()) for k in (1, 2)]


def test_gaussian_errors_keep_their_std():
    z = np.random.default_rng(0).normal(size=20000)
    assert abs(share_scale(z) - 1.0) <= 0.02


def test_heavy_tailed_errors_get_a_smaller_std_closer_to_both_targets():
    z = np.random.default_rng(1).standard_t(4, size=20000)
    z = z / np.sqrt((z**2).mean())  # a mean square of 1, as the mean-square calibration leaves it
    c = share_scale(z)
    before, after = _shares(z, 1.0), _shares(z, c)
    assert c < 0.95, c
    assert before[0] > 0.73  # too many within one std
    deviation = [abs(s[0] - 0.68) + abs(s[1] - 0.95) for s in (before, after)]
    assert deviation[1] < 0.7 * deviation[0], (before, after)


def test_too_few_errors_leave_the_std_alone():
    z = np.random.default_rng(2).standard_t(3, size=MIN_SHARE_SAMPLES - 1)
    assert share_scale(np.concatenate([z, [np.nan, np.inf]])) == 1.0


@pytest.mark.slow
def test_matched_shares_bring_held_out_coverage_closer_to_68_and_95(liu_model, cmu_takes):
    """Subject 85 is in no training take; pooled over its two takes at N = 5, 8, 10, shares
    within 1 / 2 std: geometric 76.2 / 94.5, shares 69.7 / 91.6 (summed deviation 8.7 -> 5.0).
    LOSO seed 0 over 11 scenarios: cmu41 99 -> 64, gait_pig 101 -> 92."""
    ratios = {"geometric": [], "shares": []}
    for take in (cmu_takes["85_02.c3d"], cmu_takes["85_12.c3d"]):
        for n_missing in (5, 8, 10):
            removed = window_gaps(take.n_frames, take.n_markers, n_missing, 120, 0) & take.observed
            gapped = take.with_missing(removed)
            for calibration, found in ratios.items():
                result = AdaptiveFiller(prior_model=liu_model, calibration=calibration).fit().fill(gapped)
                use = removed & result.filled
                found.append(np.abs(result.take.positions - take.positions)[use] / result.std_mm[use][:, None])
    shares = {k: [100 * float((np.concatenate(v) < c).mean()) for c in (1, 2)] for k, v in ratios.items()}
    deviation = {k: abs(s[0] - 68) + abs(s[1] - 95) for k, s in shares.items()}
    assert deviation["shares"] < 0.75 * deviation["geometric"], shares
    assert abs(shares["shares"][0] - 68) < abs(shares["geometric"][0] - 68) and shares["shares"][1] > 90, shares
