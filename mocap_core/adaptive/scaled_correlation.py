"""Per-sample error covariances of the ensemble's estimators, kept factored as D R D: every
sample's own standard deviations D and one of a few correlation matrices R (one per distance
bin and set of available estimators), so that a combination never forms (samples, K, K) arrays
or solves per sample. ``pairwise_correlation`` estimates R from normalised errors."""

from __future__ import annotations

import numpy as np


class ScaledCorrelation:
    """``std`` (s, K) per sample, and ``correlations`` (groups, K, K) with each sample's ``group`` (s,)."""

    def __init__(self, std: np.ndarray, correlations: np.ndarray, group: np.ndarray):
        self.std, self.correlations, self.group = std, correlations, group
        order = np.argsort(group, kind="stable")
        self._blocks = np.split(order, np.flatnonzero(np.diff(group[order])) + 1) if len(order) else []

    def _apply(self, matrices: np.ndarray, x: np.ndarray) -> np.ndarray:
        """(s, K) each sample's matrix of ``matrices`` (groups, K, K) times its row of ``x``."""
        out = np.empty_like(x)
        for rows in self._blocks:
            out[rows] = x[rows] @ matrices[self.group[rows[0]]].T
        return out

    def times(self, weight: np.ndarray) -> np.ndarray:
        """(s, K) the covariance times ``weight`` (s, K), per sample."""
        return self.std * self._apply(self.correlations, self.std * weight)

    def solve(self, x: np.ndarray) -> np.ndarray:
        """(s, K) the covariance's inverse times ``x`` (s, K), per sample: D^-1 R^-1 D^-1 x."""
        return self._apply(np.linalg.inv(self.correlations), x / self.std) / self.std

    def quadratic(self, weight: np.ndarray) -> np.ndarray:
        """(s,) weightᵀ covariance weight, per sample."""
        return (weight * self.times(weight)).sum(axis=1)

    def diagonal(self) -> np.ndarray:
        """(s, K) the variances."""
        return self.std**2 * np.diagonal(self.correlations, axis1=1, axis2=2)[self.group]


def pairwise_correlation(z: np.ndarray, min_samples: int = 10) -> np.ndarray:
    """(K, K) correlation of the estimators' normalised errors ``z`` (K, s, 3), each pair over
    the samples where both have an estimate (an estimator without estimates in a bin, such as
    rigid bridging for a marker the take never shows, must not hide how alike the others
    are); 0 for pairs with fewer than ``min_samples``; shrunk a little and kept positive
    definite."""
    k = z.shape[0]
    both = ~np.isnan(z[..., 0])  # (K, s)
    zz = np.where(both[..., None], z, 0.0).reshape(k, -1)
    cross = zz @ zz.T
    count = both.astype(float) @ both.T.astype(float)
    sq = (zz**2) @ np.repeat(both, z.shape[2], axis=1).T.astype(float)  # sq[j, l]: z_j^2 where l is seen
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cross / np.sqrt(sq * sq.T)
    corr = np.where((count >= min_samples) & np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    lam, vec = np.linalg.eigh(0.5 * (corr + corr.T))
    corr = (vec * np.maximum(lam, 1e-3)) @ vec.T
    d = np.sqrt(np.diag(corr))
    return 0.99 * corr / np.outer(d, d) + 0.01 * np.eye(k)
