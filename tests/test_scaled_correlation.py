"""The factored D R D covariances of the ensemble agree with the dense per-sample matrices."""

import numpy as np

from mocap_core.adaptive.scaled_correlation import ScaledCorrelation


def test_factored_products_match_the_dense_covariances():
    rng = np.random.default_rng(0)
    k, n_groups, n = 5, 4, 300
    a = rng.normal(size=(n_groups, k, k))
    cov = a @ a.transpose(0, 2, 1) + k * np.eye(k)
    d = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    correlations = cov / d[:, :, None] / d[:, None, :]
    group = rng.integers(0, n_groups, size=n)
    std = rng.uniform(1.0, 30.0, size=(n, k))
    dense = correlations[group] * std[:, :, None] * std[:, None, :]
    factored = ScaledCorrelation(std, correlations, group)
    w = rng.normal(size=(n, k))
    np.testing.assert_allclose(factored.times(w), np.einsum("skl,sl->sk", dense, w), rtol=1e-12)
    np.testing.assert_allclose(factored.solve(w), np.linalg.solve(dense, w[..., None])[..., 0], rtol=1e-8)
    np.testing.assert_allclose(factored.quadratic(w), np.einsum("sk,skl,sl->s", w, dense, w), rtol=1e-12)
    np.testing.assert_allclose(factored.diagonal(), std**2, rtol=1e-12)
    empty = ScaledCorrelation(np.ones((0, k)), correlations, np.zeros(0, dtype=int))
    assert empty.times(np.ones((0, k))).shape == (0, k)
