import numpy as np
import pytest

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.probes import gap_probes, mean_pose_distances, unseen_proxies
from mocap_core.adaptive.validation import validation_mask
from mocap_core.evaluation.protocol import single_gaps, window_gaps
from mocap_core.kernels.gaps import gap_ids, gap_runs


def test_each_gap_is_probed_by_its_nearest_marker_seen_throughout(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    removed = single_gaps(take.n_frames, take.n_markers, 8, 240, 3) & take.observed
    removed[400:405, 0] = take.observed[400:405, 0]  # a 5-frame gap: spline's, not probed
    observed = take.observed & ~removed
    available = observed & ~validation_mask(observed)
    distance = mean_pose_distances(liu_model_small.body_space_.pose_prior.mean)
    hidden, probed = gap_probes(observed, available, distance, min_frames=13, max_missing_share=0.5)
    assert not (hidden & ~available).any() and np.array_equal(hidden, probed >= 0)
    ids = gap_ids(~observed)
    n_probes = 0
    for i in np.flatnonzero(observed.any(axis=0)):
        for a, b in gap_runs(observed[:, i]):
            columns = np.flatnonzero((probed[a:b] == ids[a, i]).any(axis=0))
            if b - a < 13:
                assert len(columns) == 0
                continue
            assert len(columns) == 1, (i, a, b)
            j = columns[0]
            assert (probed[a:b, j] == ids[a, i]).all() and (probed[:, j] == ids[a, i]).sum() == b - a
            # nearest among the markers seen over the whole gap and not probing an earlier one
            free = available[a:b].all(axis=0) & ~((hidden[a:b] & (probed[a:b] != ids[a, i])).any(axis=0))
            free[i] = False
            assert distance[i, j] == distance[i, free].min()
            n_probes += 1
    assert n_probes >= 8


def test_probes_leave_every_frame_enough_markers(liu_model_small, sample_takes):
    take = sample_takes["02_05.c3d"]
    distance = mean_pose_distances(liu_model_small.body_space_.pose_prior.mean)
    for n_missing, expect_probes in ((5, True), (20, False)):
        removed = window_gaps(take.n_frames, take.n_markers, n_missing, 120, 0) & take.observed
        observed = take.observed & ~removed
        available = observed & ~validation_mask(observed)
        hidden, _ = gap_probes(observed, available, distance, min_frames=13, max_missing_share=0.5)
        missing_after = (~(available & ~hidden)).sum(axis=1)
        assert missing_after.max() <= max(0.5 * take.n_markers, (~available).sum(axis=1).max())
        assert hidden.any() == expect_probes, n_missing


def test_a_never_seen_marker_is_stood_for_by_its_nearest_seen_one(liu_model_small, sample_takes):
    take = sample_takes["02_05.c3d"]
    distance = mean_pose_distances(liu_model_small.body_space_.pose_prior.mean)
    observed = take.observed.copy()
    observed[:, 7] = False
    hidden = unseen_proxies(observed, distance)
    proxies = np.flatnonzero(hidden.any(axis=0))
    seen = np.flatnonzero(observed.any(axis=0))
    assert list(proxies) == [seen[np.argmin(distance[7, seen])]]
    assert np.array_equal(hidden[:, proxies[0]], observed[:, proxies[0]])


@pytest.mark.slow
def test_gap_probes_help_single_two_second_gaps_on_a_held_out_subject(liu_model, held_out):
    """85_02's 2-s gaps fall on movements where the estimators rank otherwise than at other
    times of the take; probes at the same frames see that (LOSO: cmu41 22.8 -> 18.1 mm when they came
    in; with robust gap weights, which correct some of the same gaps, 14.8 -> 14.0, gait_pig 11.8 -> 9.9;
    here 28.1 -> 26.2)."""
    errors = {True: [], False: []}
    for seed in (0, 1):
        removed = single_gaps(held_out.n_frames, held_out.n_markers, 5, 240, seed) & held_out.observed
        gapped = held_out.with_missing(removed)
        for probes in errors:
            filled = AdaptiveFiller(prior_model=liu_model, gap_probes=probes).fit().fill(gapped).take.positions
            errors[probes].append(((filled - held_out.positions) ** 2).sum(axis=2)[removed])
    with_probes, without = (float(np.sqrt(np.concatenate(errors[k]).mean())) for k in (True, False))
    assert with_probes < 0.95 * without, (with_probes, without)
