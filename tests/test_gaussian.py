import numpy as np

from mocap_core.adaptive.precision import fit_gaussian_map
from mocap_core.evaluation.protocol import window_gaps
from mocap_core.fillers.body_space import complete_body_poses, training_covariance
from mocap_core.kernels.gaussian import GaussianModel, conditional
from mocap_core.kernels.subspace import pattern_groups


def _reference_em(data, prior, prior_frames, n_iterations):
    """EM written the direct way: complete every frame, then sum over frames."""
    n = len(data)
    groups = pattern_groups(np.isnan(data))
    model = prior
    for _ in range(n_iterations):
        completed, _, blocks = conditional(data, model, groups, want_covariance=True)
        mean = (completed.sum(axis=0) + prior.mean) / (n + 1.0)
        centred = completed - mean
        scatter = centred.T @ centred
        for (observed, rows), block in zip(groups, blocks, strict=True):
            if block is not None:
                missing = ~observed
                scatter[np.ix_(missing, missing)] += len(rows) * block
        model = GaussianModel(mean, (scatter + prior_frames * prior.covariance) / (n + prior_frames))
    return model


def test_sufficient_statistics_em_equals_the_direct_em(sample_takes):
    train = complete_body_poses(sample_takes["02_05.c3d"])[0]
    prior = GaussianModel(train.mean(axis=0), training_covariance(train))
    poses = complete_body_poses(sample_takes["85_02.c3d"])[0]
    mask = np.repeat(window_gaps(len(poses), 41, 10, 120, 0), 3, axis=1)
    data = np.where(mask, np.nan, poses)
    fast = fit_gaussian_map(data, prior, 300.0, n_iterations=4)
    slow = _reference_em(data, prior, 300.0, n_iterations=4)
    np.testing.assert_allclose(fast.mean, slow.mean, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(fast.covariance, slow.covariance, rtol=1e-7, atol=1e-4)


def test_conditional_equals_the_covariance_form(sample_takes):
    """Patterns with fewer missing than observed coordinates take the precision form; both
    must give the textbook C_mo C_oo^-1 regression and its residual variance."""
    train = complete_body_poses(sample_takes["02_05.c3d"])[0]
    model = GaussianModel(train.mean(axis=0), training_covariance(train))
    poses = complete_body_poses(sample_takes["85_02.c3d"])[0]
    for n_missing in (10, 30):  # the precision form; at 30 of 41 markers, the covariance form
        mask = np.repeat(window_gaps(len(poses), 41, n_missing, 120, 0), 3, axis=1)
        data = np.where(mask, np.nan, poses)
        completed, variance, _ = conditional(data, model)
        for observed, rows in pattern_groups(np.isnan(data)):
            missing = ~observed
            c = model.covariance
            gain = np.linalg.solve(c[np.ix_(observed, observed)], c[np.ix_(observed, missing)])
            expected = model.mean[missing] + (data[np.ix_(rows, observed)] - model.mean[observed]) @ gain
            residual = np.diag(c[np.ix_(missing, missing)] - c[np.ix_(observed, missing)].T @ gain)
            np.testing.assert_allclose(completed[np.ix_(rows, missing)], expected, rtol=1e-7, atol=1e-6)
            np.testing.assert_allclose(
                variance[np.ix_(rows, missing)],
                np.broadcast_to(residual, (len(rows), missing.sum())),
                rtol=1e-6,
                atol=1e-6,
            )


def _log_posterior(data, model, prior, prior_frames, mean_prior_frames=1.0):
    """The observed coordinates' log likelihood, pattern by pattern, plus the conjugate prior's
    log density (up to constants): the objective EM climbs, but for the mean prior's one
    pseudo-frame, which the M-step leaves out of the covariance."""
    total = 0.0
    for observed, rows in pattern_groups(np.isnan(data)):
        if not observed.any():
            continue
        x = data[np.ix_(rows, observed)] - model.mean[observed]
        cov = model.covariance[np.ix_(observed, observed)]
        _, logdet = np.linalg.slogdet(cov)
        total -= 0.5 * (len(rows) * logdet + np.einsum("ij,ij->", x @ np.linalg.inv(cov), x))
    _, logdet = np.linalg.slogdet(model.covariance)
    precision = np.linalg.inv(model.covariance)
    offset = model.mean - prior.mean
    total -= 0.5 * (prior_frames + mean_prior_frames) * logdet
    total -= 0.5 * prior_frames * np.trace(precision @ prior.covariance)
    total -= 0.5 * mean_prior_frames * offset @ precision @ offset
    return total


def test_accelerated_em_climbs_the_map_objective_faster(sample_takes):
    """Plain EM crawls along the covariance of markers seldom seen together; SQUAREM cycles
    climb the same objective further in as many steps, and every step keeps the covariance
    positive definite."""
    train = complete_body_poses(sample_takes["02_05.c3d"])[0]
    prior = GaussianModel(train.mean(axis=0), training_covariance(train))
    poses = complete_body_poses(sample_takes["85_02.c3d"])[0]
    mask = np.repeat(window_gaps(len(poses), 41, 15, 120, 0), 3, axis=1)
    data = np.where(mask, np.nan, poses)

    def objective(model):
        return _log_posterior(data, model, prior, 300.0)

    start = objective(prior)
    plain = [objective(fit_gaussian_map(data, prior, 300.0, n_iterations=k)) for k in (1, 6, 12)]
    assert start < plain[0] < plain[1] < plain[2]  # EM never descends
    fast = fit_gaussian_map(data, prior, 300.0, n_iterations=12, accelerated=True)
    assert np.all(np.linalg.eigvalsh(fast.covariance) > 0)
    # beyond the first step (which gains most of all from the other subject's prior)
    gain_fast, gain_plain = objective(fast) - plain[0], plain[2] - plain[0]
    assert gain_fast > 1.15 * gain_plain, (gain_fast, gain_plain)
