"""The Gaussian pose model's conditionals and MAP EM in precision form: the same results as
the covariance form (tested equal to a direct EM over frames), at a fraction of the cost
when few markers are missing.

For x ~ N(mu, C) with precision P = C^-1, the missing block given the observed one is

    x_m | x_o ~ N(mu_m - P_mm^-1 P_mo (x_o - mu_o), P_mm^-1),

so each missing pattern costs one solve of its *missing* block (3 x missing markers, 15-60
coordinates) after one inversion of C per EM iteration, instead of a solve of its observed
block (about 100 coordinates): the cost of a pattern falls with the cube of that ratio.
"""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.gaussian import GaussianModel
from mocap_core.kernels.subspace import pattern_groups


def _precision(covariance: np.ndarray) -> np.ndarray:
    p = np.linalg.inv(covariance)
    return 0.5 * (p + p.T)


def _regression(precision: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(missing, observed) index arrays and, for x_m = mu_m + gain^T (x_o - mu_o), the gain^T
    (m, o) and the conditional covariance (m, m)."""
    m_idx = np.flatnonzero(~observed)
    o_idx = np.flatnonzero(observed)
    cond = np.linalg.inv(precision[np.ix_(m_idx, m_idx)])
    cond = 0.5 * (cond + cond.T)
    gain_t = -cond @ precision[np.ix_(m_idx, o_idx)]
    return m_idx, o_idx, gain_t, cond


def fit_gaussian_map(
    data: np.ndarray,
    prior: GaussianModel,
    prior_frames: float,
    mean_prior_frames: float = 1.0,
    n_iterations: int = 10,
    groups=None,
    start: GaussianModel | None = None,
) -> GaussianModel:
    """EM for the MAP Gaussian of ``data`` (NaN where missing) under a conjugate prior worth
    ``prior_frames`` frames of covariance and ``mean_prior_frames`` frames of mean, on
    per-pattern sufficient statistics (observed sums and scatter, fixed across iterations), from ``start``
    (default: the prior)."""
    n, d = data.shape
    if groups is None:
        groups = pattern_groups(np.isnan(data))
    # the observed blocks' sums and scatters do not change between iterations: summed once
    base_total = np.zeros(d)
    base_second = np.zeros((d, d))
    stats = []
    for observed, rows in groups:
        o_idx = np.flatnonzero(observed)
        x = data[np.ix_(rows, o_idx)]
        s_o, s_oo = x.sum(axis=0), x.T @ x
        base_total[o_idx] += s_o
        base_second[np.ix_(o_idx, o_idx)] += s_oo
        if not observed.all():
            stats.append((observed, len(rows), s_o, s_oo))
    model = prior if start is None else start
    for _ in range(n_iterations):
        mu, cov = model.mean, model.covariance
        precision = _precision(cov)
        total = base_total.copy()
        second = base_second.copy()
        for observed, count, s_o, s_oo in stats:
            if not observed.any():
                total += count * mu
                second += count * (np.outer(mu, mu) + cov)
                continue
            m_idx, o_idx, gain_t, cond = _regression(precision, observed)
            offset = mu[m_idx] - gain_t @ mu[o_idx]
            g_s = gain_t @ s_o
            s_oo_gain = s_oo @ gain_t.T  # (o, m)
            cross = s_oo_gain + np.outer(s_o, offset)
            block_mm = (
                gain_t @ s_oo_gain
                + np.outer(g_s, offset)
                + np.outer(offset, g_s)
                + count * (np.outer(offset, offset) + cond)
            )
            total[m_idx] += g_s + count * offset
            second[np.ix_(o_idx, m_idx)] += cross
            second[np.ix_(m_idx, o_idx)] += cross.T
            second[np.ix_(m_idx, m_idx)] += block_mm
        mean = (total + mean_prior_frames * prior.mean) / (n + mean_prior_frames)
        scatter = second - np.outer(mean, total) - np.outer(total, mean) + n * np.outer(mean, mean)
        covariance = (scatter + prior_frames * prior.covariance) / (n + prior_frames)
        model = GaussianModel(mean=mean, covariance=0.5 * (covariance + covariance.T))
    return model
