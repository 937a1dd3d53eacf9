import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocap_core import CMU41
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.barycentric import affine_weights, barycentric_fill, second_moments
from mocap_core.adaptive.members import members_without
from mocap_core.adaptive.passes import InlineExecutor
from mocap_core.adaptive.precision import fit_gaussian_map
from mocap_core.evaluation.protocol import rmse_per_marker


def _head_gap(take):
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[200:320, CMU41.index("LFHD")] = True
    return take.with_missing(removed & take.observed), removed & take.observed


def _take_model(filler, take):
    body, _, enough = filler._body_poses(take)
    return fit_gaussian_map(body[enough], filler.body_space_.pose_prior, 1000.0, n_iterations=20, accelerated=True)


def test_weights_sum_to_one_and_fit_a_rigid_head_better_than_the_gaussian(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    gapped, removed = _head_gap(take)
    filler = AdaptiveFiller(prior_model=liu_model_small).fit()
    model = _take_model(filler, gapped)
    moments = second_moments(model, take.n_markers)
    donors = np.array([CMU41.index(m) for m in ("RFHD", "LBHD", "RBHD", "C7")])
    weights, variance = affine_weights(moments, CMU41.index("LFHD"), donors, ridge=1e-3)
    assert abs(weights.sum() - 1.0) < 1e-9 and variance >= 0.0
    estimate, _ = barycentric_fill(gapped.positions, model)
    assert not np.isnan(estimate[removed]).any()
    gaussian = (
        AdaptiveFiller(
            prior_model=liu_model_small,
            members=("gaussian",),
            border_correction=False,
        )
        .fit()
        .fill(gapped)
    )
    affine_rmse = rmse_per_marker(take.positions, estimate, removed)
    gaussian_rmse = rmse_per_marker(take.positions, gaussian.take.positions, removed)
    assert affine_rmse < 20.0 and affine_rmse < 0.7 * gaussian_rmse, (affine_rmse, gaussian_rmse)


def test_estimates_move_with_the_body_and_need_no_body_frame(liu_model_small, sample_takes):
    """Rotating and shifting every frame of a real take by its own rigid motion rotates and
    shifts the estimates the same way: the weights are free of the frame of reference."""
    take = next(iter(sample_takes.values()))
    gapped, removed = _head_gap(take)
    model = _take_model(AdaptiveFiller(prior_model=liu_model_small).fit(), gapped)
    rotations = Rotation.random(take.n_frames, random_state=0).as_matrix()
    shifts = np.random.default_rng(0).normal(scale=1000.0, size=(take.n_frames, 1, 3))
    moved = np.einsum("fij,fmj->fmi", rotations, gapped.positions) + shifts
    before, _ = barycentric_fill(gapped.positions, model)
    after, _ = barycentric_fill(moved, model)
    expected = np.einsum("fij,fmj->fmi", rotations, before) + shifts
    np.testing.assert_allclose(after[removed], expected[removed], atol=1e-6)


@pytest.mark.slow
def test_affine_member_improves_the_shoulders_that_define_the_body_frame(liu_model, held_out):
    removed = np.zeros(held_out.observed.shape, dtype=bool)
    removed[100:340, CMU41.index("LSHO")] = True
    removed[400:640, CMU41.index("RSHO")] = True
    removed &= held_out.observed
    gapped = held_out.with_missing(removed)

    def rmse(**params):
        estimate = AdaptiveFiller(prior_model=liu_model, **params).fit().fill(gapped)
        return rmse_per_marker(held_out.positions, estimate.take.positions, removed)

    with_affine = rmse(members=members_without("take-pca"))
    without = rmse(members=members_without("take-pca", "affine"))
    assert with_affine < 0.95 * without, (with_affine, without)


def test_estimator_correlation_is_measured_without_the_estimator_that_has_no_estimate(liu_model_small, sample_takes):
    """A marker hidden for the whole take: rigid bridging has no estimate, and the Gaussian's
    and the affine member's errors are still correlated as measured on the samples they share."""
    from mocap_core.adaptive.scaled_correlation import pairwise_correlation
    from mocap_core.kernels.rigid import distance_spread

    take = sample_takes["85_02.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[:, CMU41.index("RTHI")] = True
    gapped = take.with_missing(removed & take.observed)
    filler = AdaptiveFiller(prior_model=liu_model_small, members=members_without("take-pca")).fit()
    members = filler.active_members()
    pending = filler._start_pass(members, gapped, distance_spread(gapped.positions), InlineExecutor())
    result = pending.result()
    assert result.names == ("gaussian", "affine", "rigid", "prior", "placement")
    t, i = np.nonzero(removed & take.observed)
    errors = result.at(t, i) - take.positions[t, i]  # gaussian, affine, rigid (all NaN), prior, placement
    assert np.isnan(errors[2]).all() and not np.isnan(errors[[0, 1, 3]]).any()
    corr = pairwise_correlation(errors)
    a, b = errors[0].ravel(), errors[1].ravel()
    direct = (a @ b) / np.sqrt((a @ a) * (b @ b))
    assert abs(corr[0, 1] - 0.99 * direct) < 0.02, (corr[0, 1], direct)
    assert abs(corr[0, 2]) < 1e-12 and abs(corr[1, 2]) < 1e-12  # zero up to the positive-definite floor


def test_members_restricted_to_the_wanted_gaps_give_the_same_estimates_there(liu_model_small, sample_takes):
    """A validation pass needs estimates only at its hidden samples: the affine and rigid
    members skip the other gaps and give exactly the same estimates on the wanted ones."""
    from mocap_core.adaptive.validation import validation_mask
    from mocap_core.evaluation.protocol import window_gaps
    from mocap_core.kernels.rigid import distance_spread, rigid_bridge

    take = sample_takes["85_02.c3d"]
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 8, 120, 0) & take.observed)
    hidden = validation_mask(gapped.observed)
    check = gapped.with_missing(hidden)
    spread = distance_spread(gapped.positions)
    model = liu_model_small.body_space_.pose_prior
    wanted_gap_samples = 0
    for member in (
        lambda **kw: barycentric_fill(check.positions, model, 6, spread=spread, **kw),
        lambda **kw: rigid_bridge(check.positions, 6, spread=spread, step=4, **kw),
    ):
        (full, full_guide), (part, part_guide) = member(), member(wanted=hidden)
        np.testing.assert_array_equal(part[hidden], full[hidden])
        np.testing.assert_array_equal(part_guide[hidden], full_guide[hidden])
        assert np.isfinite(part[hidden]).mean() > 0.9
        skipped = ~check.observed & np.isnan(part[..., 0]) & ~np.isnan(full[..., 0])
        assert skipped.sum() > hidden.sum() // 2  # real gaps away from any hidden sample
        wanted_gap_samples += int((~np.isnan(part[..., 0]) & ~hidden).sum())
    assert wanted_gap_samples > 0  # the rest of a real gap that a hidden run joins is still bridged
