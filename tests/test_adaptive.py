import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import spearmanr

from mocap_core import CMU41, SplineInterpolationFiller
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.members import members_without
from mocap_core.adaptive.validation import validation_mask
from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps
from mocap_core.fillers.kalman import KalmanSmootherFiller
from mocap_core.fillers.trial_pca import TrialPCAFiller
from mocap_core.kernels.continuity import bridge_factor
from mocap_core.kernels.rigid import nearest_rotation, rigid_bridge

# the take's Gaussian with its model std, no other estimator and no self-validation
_GAUSSIAN_ONLY = dict(members=("gaussian",))


def _gapped(take, n_missing, seed=0):
    removed = window_gaps(take.n_frames, take.n_markers, n_missing, round(take.frame_rate), seed) & take.observed
    return take.with_missing(removed), removed


@pytest.mark.slow
@pytest.mark.parametrize("n_missing", [5, 10])
def test_adaptive_beats_the_peers_on_a_held_out_subject(n_missing, liu_model, held_out):
    gapped, removed = _gapped(held_out, n_missing)
    score = {
        name: rmse_per_marker(held_out.positions, f.fill(gapped).take.positions, removed)
        for name, f in {
            "adaptive": AdaptiveFiller(prior_model=liu_model).fit(),
            "trial-pca": TrialPCAFiller().fit(),
            "kalman": KalmanSmootherFiller().fit(),
            "global-pca": liu_model.as_global_pca(),
            "liu2006": liu_model,
        }.items()
    }
    assert score["adaptive"] < 0.7 * min(v for k, v in score.items() if k != "adaptive"), score


@pytest.mark.slow
def test_each_part_helps_on_a_held_out_subject(liu_model, held_out):
    gapped, removed = _gapped(held_out, 8, seed=2)

    def rmse(**params):
        return rmse_per_marker(
            held_out.positions,
            AdaptiveFiller(prior_model=liu_model, **params).fit().fill(gapped).take.positions,
            removed,
        )

    gaussian = _GAUSSIAN_ONLY
    prior_only = rmse(use_take_statistics=False, border_correction=False, **gaussian)
    with_take = rmse(border_correction=False, **gaussian)
    with_border = rmse(**gaussian)
    full = rmse()
    assert full < 0.85 * with_border < with_take < prior_only, (full, with_border, with_take, prior_only)


@pytest.mark.slow
def test_rigid_bridging_restores_a_head_marker_within_a_few_mm(liu_model, held_out):
    """The four head markers move as one body: a 1-s gap of one of them is bridged from the
    other three far better than the Gaussian pose model can."""
    removed = np.zeros(held_out.observed.shape, dtype=bool)
    removed[200:320, CMU41.index("LFHD")] = True
    removed &= held_out.observed
    gapped = held_out.with_missing(removed)

    def rmse(estimate):
        return rmse_per_marker(held_out.positions, estimate, removed)

    rigid = rmse(rigid_bridge(gapped.positions)[0])
    gaussian = rmse(AdaptiveFiller(prior_model=liu_model, **_GAUSSIAN_ONLY).fit().fill(gapped).take.positions)
    ours = rmse(AdaptiveFiller(prior_model=liu_model).fit().fill(gapped).take.positions)
    assert rigid < 5.0 and rigid < 0.5 * gaussian, (rigid, gaussian)
    assert ours < 0.5 * gaussian, (ours, gaussian)


def test_rigid_guide_ranks_the_rigid_errors(held_out):
    """The rigid member's guide (donor residual times lever-arm dilution) must order its
    errors: over the protocol's gaps, the rank correlation of guide and squared error (0.58
    on this take before the dilution, 0.68 with it)."""
    ranks = []
    for n_missing in (5, 10, 20):
        gapped, removed = _gapped(held_out, n_missing)
        estimate, guide = rigid_bridge(gapped.positions)
        t, i = np.nonzero(removed)
        squared = ((estimate[t, i] - held_out.positions[t, i]) ** 2).mean(axis=1)
        ok = np.isfinite(squared) & np.isfinite(guide[t, i])
        ranks.append(spearmanr(squared[ok], guide[t, i][ok]).statistic)
    assert np.mean(ranks) > 0.63, ranks


def test_nearest_rotation_matches_the_svd_solution():
    rng = np.random.default_rng(3)
    m = rng.normal(size=(200, 3, 3))
    rot, proper = nearest_rotation(m)
    u, _, vt = np.linalg.svd(m)
    polar = u @ vt
    assert proper.mean() > 0.3  # the rest has det < 0 and is left to the SVD
    np.testing.assert_allclose(rot[proper], polar[proper], atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(rot[proper]), 1.0, atol=1e-9)


def test_validation_gaps_copy_the_take_pattern_on_observed_samples():
    observed = np.ones((400, 6), dtype=bool)
    observed[50:110, 1] = False
    observed[250:310, 1] = False
    observed[20:30, 4] = False
    hidden = validation_mask(observed)
    assert not (hidden & ~observed).any()
    assert 30 <= hidden[:, 1].sum() <= 90  # about one of the two shifted gaps
    assert not hidden[:, [0, 2, 3, 5]].any()
    observed[:, 3] = False  # a marker never seen has nothing to hide
    assert not validation_mask(observed)[:, 3].any()


def test_estimates_meet_the_observed_trajectory_at_gap_borders(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    marker = CMU41.index("LWRA")
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[300:420, marker] = True
    gapped = take.with_missing(removed)
    jumps = {}
    for name, filler in {
        "adaptive": AdaptiveFiller(prior_model=liu_model_small).fit(),
        "global-pca": liu_model_small.as_global_pca(),
    }.items():
        out = filler.fill(gapped).take.positions[:, marker]
        jumps[name] = max(np.linalg.norm(out[300] - out[299]), np.linalg.norm(out[420] - out[419]))
    step = np.linalg.norm(np.diff(take.positions[295:425, marker], axis=0), axis=1).max()
    assert jumps["adaptive"] <= 1.5 * step, (jumps, step)
    assert jumps["adaptive"] < jumps["global-pca"]


def test_short_gaps_are_filled_by_spline(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[100:108, [3, 20]] = True  # 8 frames, under 0.1 s
    gapped = take.with_missing(removed)
    ours = AdaptiveFiller(prior_model=liu_model_small).fit().fill(gapped).take.positions
    spline = SplineInterpolationFiller().fit().fill(gapped).take.positions
    np.testing.assert_array_equal(ours[removed], spline[removed])


@pytest.mark.slow
def test_a_marker_never_seen_in_the_take_is_estimated_from_the_prior(liu_model, held_out):
    removed = np.zeros(held_out.observed.shape, dtype=bool)
    removed[:, CMU41.index("RELB")] = True
    gapped = held_out.with_missing(removed)
    result = AdaptiveFiller(prior_model=liu_model).fit().fill(gapped)
    assert result.filled[:, CMU41.index("RELB")].all()
    ours = rmse_per_marker(held_out.positions, result.take.positions, removed)
    glob = rmse_per_marker(held_out.positions, liu_model.as_global_pca().fill(gapped).take.positions, removed)
    assert ours < glob


def test_std_is_given_exactly_for_filled_samples(liu_model_small, sample_takes):
    gapped, removed = _gapped(sample_takes["85_02.c3d"], 10)
    result = AdaptiveFiller(prior_model=liu_model_small).fit().fill(gapped)
    assert np.isfinite(result.std_mm[result.filled]).all() and (result.std_mm[result.filled] > 0).all()
    assert np.isnan(result.std_mm[~result.filled]).all()
    limited = AdaptiveFiller(prior_model=liu_model_small, max_std_mm=float(np.median(result.std_mm[removed]))).fit()
    capped = limited.fill(gapped)
    assert 0 < capped.n_filled < result.n_filled
    assert (capped.std_mm[capped.filled] <= limited.max_std_mm).all()


def test_bridge_factor_is_zero_at_borders_and_grows_inside():
    observed = np.ones((50, 1), dtype=bool)
    observed[10:30] = False
    f = bridge_factor(observed, time_constant_frames=5.0)[:, 0]
    assert (f[observed[:, 0]] == 0).all()
    assert f[10] < f[15] and f[19] == f[20] == 1.0


@pytest.mark.slow
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 10_000),
    n_gaps=st.integers(1, 40),
    max_length=st.integers(1, 400),
)
def test_fill_keeps_its_promises_for_random_gaps(liu_model_small, sample_takes, seed, n_gaps, max_length):
    """Observed samples never change, a reported fill is never NaN, and a sample reported as
    left missing is never filled, whatever the gap pattern."""
    take = sample_takes["85_02.c3d"]
    rng = np.random.default_rng(seed)
    removed = np.zeros(take.observed.shape, dtype=bool)
    for _ in range(n_gaps):
        start = int(rng.integers(0, take.n_frames))
        removed[start : start + int(rng.integers(1, max_length + 1)), int(rng.integers(0, take.n_markers))] = True
    if rng.random() < 0.3:
        removed[: int(rng.integers(1, 50)), : int(rng.integers(30, 41))] = True  # frames with few markers
    gapped = take.with_missing(removed)
    for filler in (AdaptiveFiller(prior_model=liu_model_small).fit(), liu_model_small):
        result = filler.fill(gapped)
        obs = gapped.observed
        assert np.array_equal(result.take.positions[obs], gapped.positions[obs])
        assert not np.isnan(result.take.positions[result.filled]).any()
        assert np.isnan(result.take.positions[result.unfilled]).all()
        assert not (result.filled & result.unfilled).any()
        np.testing.assert_array_equal(result.filled | result.unfilled, ~obs)


@pytest.mark.slow
def test_self_validated_std_is_better_calibrated_than_the_model_std(liu_model, held_out):
    """Share of errors within 1 and 2 std against the 68 / 95 % of a calibrated Gaussian, for
    the self-validated std and for the Gaussian model's own std (previous default)."""
    gapped, removed = _gapped(held_out, 8)

    def coverage(**params):
        result = AdaptiveFiller(prior_model=liu_model, **params).fit().fill(gapped)
        use = removed & result.filled
        ratio = np.abs(result.take.positions - held_out.positions)[use] / result.std_mm[use][:, None]
        return float((ratio <= 1).mean()), float((ratio <= 2).mean())

    ours, model_std = coverage(), coverage(**_GAUSSIAN_ONLY)

    # heavy tails: one scale cannot meet 68 % and 95 % at once; the 2-sd coverage is the one
    # a user thresholds on (--max-std-mm), so it is held to the target
    assert 0.6 < ours[0] < 0.85 and 0.9 <= ours[1] <= 0.98, ours
    assert abs(ours[1] - 0.95) < 0.5 * abs(model_std[1] - 0.95), (ours, model_std)


@pytest.mark.slow
def test_a_take_whose_only_gaps_are_whole_markers_still_combines_the_estimators(liu_model, held_out):
    """No validation gaps can be copied from a marker missing for the whole take; hiding its
    nearest seen marker measures the estimators instead (before, the Gaussian alone was used)."""
    removed = np.zeros(held_out.observed.shape, dtype=bool)
    removed[:, CMU41.index("RTHI")] = True
    gapped = held_out.with_missing(removed)

    def rmse(**params):
        result = AdaptiveFiller(prior_model=liu_model, **params).fit().fill(gapped)
        return rmse_per_marker(held_out.positions, result.take.positions, removed)

    # without the learnt placement, which the proxies cannot judge for RTHI (worn differently by
    # each subject: 93 -> 107 mm here; tests/test_placement.py measures where it helps)
    ours, gaussian = rmse(members=members_without("placement")), rmse(**_GAUSSIAN_ONLY)
    assert ours < 0.97 * gaussian, (ours, gaussian)
