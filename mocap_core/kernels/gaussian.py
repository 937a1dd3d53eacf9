"""A full-covariance Gaussian pose model and its conditional estimates of missing coordinates
with their variances (its MAP fit by EM on data with missing values is ``adaptive.precision``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap_core.kernels.subspace import pattern_groups


@dataclass(frozen=True)
class GaussianModel:
    mean: np.ndarray  # (d,)
    covariance: np.ndarray  # (d, d)


def precision_matrix(covariance: np.ndarray) -> np.ndarray:
    """C^-1, symmetrised (also for a stack of matrices)."""
    p = np.linalg.inv(covariance)
    return 0.5 * (p + np.swapaxes(p, -1, -2))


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
    precision = None  # C^-1, once, for the patterns with fewer missing than observed coordinates
    for observed, rows in groups:
        missing = ~observed
        if not missing.any():
            blocks.append(None)
            continue
        centred = data[np.ix_(rows, observed)] - model.mean[observed]
        if not observed.any():
            out[np.ix_(rows, missing)] = model.mean[missing]
            cov = model.covariance[np.ix_(missing, missing)]
        elif missing.sum() < observed.sum():  # x_m | x_o ~ N(mu_m - P_mm^-1 P_mo (x_o - mu_o), P_mm^-1)
            if precision is None:
                precision = precision_matrix(model.covariance)
            cov = precision_matrix(precision[np.ix_(missing, missing)])
            gain_t = -(cov @ precision[np.ix_(missing, observed)])  # (m, o)
            out[np.ix_(rows, missing)] = model.mean[missing] + centred @ gain_t.T
        else:
            c_oo = model.covariance[np.ix_(observed, observed)]
            c_om = model.covariance[np.ix_(observed, missing)]
            gain = np.linalg.solve(c_oo, c_om)  # (o, m)
            out[np.ix_(rows, missing)] = model.mean[missing] + centred @ gain
            cov = model.covariance[np.ix_(missing, missing)] - c_om.T @ gain
        variance[np.ix_(rows, missing)] = np.maximum(np.diag(cov), 0.0)
        blocks.append(cov if want_covariance else None)
    return out, variance, blocks
