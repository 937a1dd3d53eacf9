"""Affine (barycentric) estimates of missing markers from their seen neighbours.

A point on a rigid body is an affine combination of four or more other points of that body
with fixed weights: ``x_i = sum_j w_j x_j`` with ``sum_j w_j = 1``, the same weights for every
axis, whatever the body's position and orientation. So the weights learnt in one frame of
reference hold in every other, and they need no body frame at all.

For a missing marker i and donors D (the ``n_donors`` seen markers whose difference to i
varies least under the pose model), the weights minimise ``E|x_i - sum_j w_j x_j|^2`` under
the pose model (mean and covariance, e.g. the take's MAP Gaussian): with
``H_jk = E[(x_j - x_i) . (x_k - x_i)]``, ``w = H^-1 1 / 1^T H^-1 1`` (ridge-regularised). The
minimum, ``w^T H w / 3``, is the estimate's expected per-axis error variance under the model.
One small solve per (marker, donor set), shared by every frame where that set is seen.
"""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.gaussian import GaussianModel
from mocap_core.kernels.subspace import pattern_groups


def second_moments(model: GaussianModel, n_markers: int) -> np.ndarray:
    """(m, m) E[x_a . x_b] of the markers' position vectors under the model."""
    mean = model.mean.reshape(n_markers, 3)
    blocks = model.covariance.reshape(n_markers, 3, n_markers, 3)
    return mean @ mean.T + np.einsum("aibi->ab", blocks)


def mean_square_distance(moments: np.ndarray) -> np.ndarray:
    """(m, m) E|x_a - x_b|^2: small for near markers that move together."""
    diag = np.diag(moments)
    return diag[:, None] + diag[None, :] - 2 * moments


def affine_weights(moments: np.ndarray, target: int, donors: np.ndarray, ridge: float) -> tuple[np.ndarray, float]:
    """Weights (k,) of ``donors`` for ``target`` and the expected per-axis error variance."""
    s = moments
    h = s[np.ix_(donors, donors)] - s[donors, target][:, None] - s[target, donors][None, :] + s[target, target]
    h = 0.5 * (h + h.T)
    h += ridge * np.trace(h) / len(donors) * np.eye(len(donors))
    inv_one = np.linalg.solve(h, np.ones(len(donors)))
    w = inv_one / inv_one.sum()
    return w, max(float(w @ h @ w) / 3.0, 0.0)


def barycentric_fill(
    positions: np.ndarray,
    model: GaussianModel,
    n_donors: int = 6,
    ridge: float = 1e-3,
    spread: np.ndarray | None = None,
    wanted: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(frames, markers, 3) estimates of every missing sample (NaN where observed or with too
    few seen donors) and (frames, markers) the model's per-axis error variance of each; with
    ``wanted`` (frames, markers), only for the missing patterns and markers that hold one of
    these samples.

    Donors: the markers nearest under the model, or, given ``spread`` (m, m) (the take's
    distance spread, NaN where unknown), the most rigid partners first and the nearest after."""
    n, m, _ = positions.shape
    observed = ~np.isnan(positions[..., 0])
    moments = second_moments(model, m)
    cost = np.sqrt(np.maximum(mean_square_distance(moments), 0.0))
    if spread is not None:
        cost = np.where(np.isfinite(spread), spread - 1e9, cost)
    np.fill_diagonal(cost, -np.inf)
    ranking = np.argsort(cost, axis=1)  # each marker's candidates, best first (itself first)
    out = np.full_like(positions, np.nan)
    variance = np.full((n, m), np.nan)
    cache: dict[tuple[int, tuple[int, ...]], tuple[np.ndarray, float]] = {}
    for seen, rows in pattern_groups(~observed):
        for i in np.flatnonzero(~seen if wanted is None else ~seen & wanted[rows].any(axis=0)):
            candidates = ranking[i][seen[ranking[i]]]
            if len(candidates) < 4:
                continue
            donors = candidates[:n_donors]
            key = (int(i), tuple(donors.tolist()))
            if key not in cache:
                cache[key] = affine_weights(moments, int(i), donors, ridge)
            w, var = cache[key]
            out[rows, i] = np.einsum("k,rkc->rc", w, positions[np.ix_(rows, donors)])
            variance[rows, i] = var
    return out, variance
