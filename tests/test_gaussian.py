import numpy as np

from mocap_core.evaluation.protocol import window_gaps
from mocap_core.fillers.body_space import complete_body_poses, training_covariance
from mocap_core.kernels.gaussian import GaussianModel, conditional
from mocap_core.kernels.precision import fit_gaussian_map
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
