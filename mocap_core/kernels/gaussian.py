"""A full-covariance Gaussian pose model: conditional estimates of missing coordinates with
their variances, and its MAP fit by EM on data with missing values."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap_core.kernels.subspace import pattern_groups


@dataclass(frozen=True)
class GaussianModel:
    mean: np.ndarray  # (d,)
    covariance: np.ndarray  # (d, d)


def conditional(
    data: np.ndarray,
    model: GaussianModel,
    groups: list[tuple[np.ndarray, np.ndarray]] | None = None,
    want_covariance: bool = False,
) -> tuple[np.ndarray, np.ndarray, list]:
    """Posterior mean of the missing coordinates given the observed ones, per frame.

    Returns the completed data, the posterior variance of every coordinate (0 where observed)
    and, if asked, each group's posterior covariance of its missing block.
    """
    if groups is None:
        groups = pattern_groups(np.isnan(data))
    out = data.copy()
    variance = np.zeros_like(data)
    blocks = []
    for observed, rows in groups:
        missing = ~observed
        if not missing.any():
            blocks.append(None)
            continue
        if not observed.any():
            out[np.ix_(rows, missing)] = model.mean[missing]
            cov = model.covariance[np.ix_(missing, missing)]
        else:
            c_oo = model.covariance[np.ix_(observed, observed)]
            c_om = model.covariance[np.ix_(observed, missing)]
            gain = np.linalg.solve(c_oo, c_om)  # (o, m)
            centred = data[np.ix_(rows, observed)] - model.mean[observed]
            out[np.ix_(rows, missing)] = model.mean[missing] + centred @ gain
            cov = model.covariance[np.ix_(missing, missing)] - c_om.T @ gain
        variance[np.ix_(rows, missing)] = np.maximum(np.diag(cov), 0.0)
        blocks.append(cov if want_covariance else None)
    return out, variance, blocks


def _group_statistics(data: np.ndarray, groups) -> list[tuple[np.ndarray, int, np.ndarray, np.ndarray]]:
    """Per pattern: (observed mask, frames, sum of observed values, their raw scatter)."""
    out = []
    for observed, rows in groups:
        x = data[np.ix_(rows, observed)]
        out.append((observed, len(rows), x.sum(axis=0), x.T @ x))
    return out


def fit_gaussian_map(
    data: np.ndarray,
    prior: GaussianModel,
    prior_frames: float,
    mean_prior_frames: float = 1.0,
    *,
    n_iterations: int,
    groups: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> GaussianModel:
    """EM for the MAP Gaussian of ``data`` (NaN where missing) under a conjugate prior worth
    ``prior_frames`` frames of covariance and ``mean_prior_frames`` frames of mean.

    Each E-step works on per-pattern sufficient statistics (the observed values' sum and
    scatter, fixed across iterations): the completed data's first and second moments follow
    from them and the pattern's regression, so an iteration costs O(patterns d^3), not
    O(frames d^2).
    """
    n, d = data.shape
    if groups is None:
        groups = pattern_groups(np.isnan(data))
    stats = _group_statistics(data, groups)
    model = prior
    for _ in range(n_iterations):
        mu, cov = model.mean, model.covariance
        total = np.zeros(d)
        second = np.zeros((d, d))
        for observed, count, s_o, s_oo in stats:
            missing = ~observed
            if not missing.any():
                total += s_o
                second += s_oo
                continue
            if not observed.any():
                total[missing] += count * mu[missing]
                second[np.ix_(missing, missing)] += count * (
                    np.outer(mu[missing], mu[missing]) + cov[np.ix_(missing, missing)]
                )
                continue
            c_oo = cov[np.ix_(observed, observed)]
            c_om = cov[np.ix_(observed, missing)]
            gain = np.linalg.solve(c_oo, c_om)  # x_m = gain^T x_o + offset
            offset = mu[missing] - gain.T @ mu[observed]
            sum_m = gain.T @ s_o + count * offset
            s_oo_gain = s_oo @ gain
            cross = s_oo_gain + np.outer(s_o, offset)
            block_mm = (
                gain.T @ s_oo_gain
                + np.outer(gain.T @ s_o, offset)
                + np.outer(offset, gain.T @ s_o)
                + count * np.outer(offset, offset)
                + count * (cov[np.ix_(missing, missing)] - c_om.T @ gain)
            )
            total[observed] += s_o
            total[missing] += sum_m
            second[np.ix_(observed, observed)] += s_oo
            second[np.ix_(observed, missing)] += cross
            second[np.ix_(missing, observed)] += cross.T
            second[np.ix_(missing, missing)] += block_mm
        mean = (total + mean_prior_frames * prior.mean) / (n + mean_prior_frames)
        scatter = second - np.outer(mean, total) - np.outer(total, mean) + n * np.outer(mean, mean)
        covariance = (scatter + prior_frames * prior.covariance) / (n + prior_frames)
        model = GaussianModel(mean=mean, covariance=0.5 * (covariance + covariance.T))
    return model
