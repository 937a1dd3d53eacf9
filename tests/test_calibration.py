import numpy as np

from mocap_core.evaluation.protocol import window_gaps
from mocap_core.fillers.adaptive import AdaptiveFiller


def test_the_spread_guide_thins_the_tail_of_errors_beyond_three_std(liu_model, held_out):
    """Errors come in whole gaps that are off; there the estimators disagree more than their
    error model expects, and the spread guide widens those gaps' std (LOSO: the 99th
    percentile of |error| / std at N=10 on cmu41 fell from 5.4 to 4.3 when it came in; with
    the ensemble's minimum-variance weights where a member has no estimate, here 3.8 -> 3.4 %
    beyond three std, and over LOSO seed 0 the summed coverage deviation 148 -> 93 on cmu41)."""
    beyond = {True: [], False: []}
    for n_missing in (5, 8, 10):
        removed = window_gaps(held_out.n_frames, held_out.n_markers, n_missing, 120, 0) & held_out.observed
        gapped = held_out.with_missing(removed)
        for guide in beyond:
            result = AdaptiveFiller(prior_model=liu_model, spread_guide=guide).fill(gapped)
            use = removed & result.filled
            ratio = np.abs(result.take.positions - held_out.positions)[use] / result.std_mm[use][:, None]
            beyond[guide].append(ratio > 3)
    with_guide, without = (float(np.concatenate(beyond[k]).mean()) for k in (True, False))
    assert with_guide < 0.95 * without, (with_guide, without)
