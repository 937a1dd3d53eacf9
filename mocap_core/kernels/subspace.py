"""Linear pose models and their least-squares fill, one solve per missing pattern."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinearModel:
    """A mean pose (d,) and orthonormal components (k, d), leading first."""

    mean: np.ndarray
    components: np.ndarray

    @property
    def n_components(self) -> int:
        return self.components.shape[0]

    def validate(self, name: str, dim: int, max_components: int, limit: float) -> None:
        """Raise ``ValueError`` unless the mean is (dim,) and finite within +-``limit``, and the
        components are 1 to ``max_components`` finite orthonormal rows of length ``dim``."""
        if self.mean.dtype.kind != "f" or self.components.dtype.kind != "f":
            raise ValueError(f"{name} is not stored as floats")
        if self.mean.shape != (dim,) or self.components.ndim != 2 or self.components.shape[1] != dim:
            raise ValueError(f"{name} does not match the marker set ({dim} coordinates)")
        if not 1 <= self.n_components <= max_components:
            raise ValueError(f"{name} has {self.n_components} components, expected 1 to {max_components}")
        if not (np.isfinite(self.mean).all() and np.isfinite(self.components).all()):
            raise ValueError(f"{name} holds non-finite values")
        if np.abs(self.mean).max() > limit:
            raise ValueError(f"{name} has a mean pose beyond {limit:g} mm")
        gram = self.components @ self.components.T
        if np.abs(gram - np.eye(self.n_components)).max() > 1e-6:
            raise ValueError(f"{name} components are not orthonormal")


def fit_pca(poses: np.ndarray, n_components: int | None = None, variance: float | None = None) -> LinearModel:
    """PCA of complete poses (frames, d), by count or by retained variance fraction."""
    if poses.ndim != 2 or len(poses) < 2:
        raise ValueError(f"PCA needs at least two complete poses, got shape {poses.shape}")
    mean = poses.mean(axis=0)
    _, singular, vt = np.linalg.svd(poses - mean, full_matrices=False)
    if variance is not None:
        energy = np.cumsum(singular**2) / max(float(np.sum(singular**2)), 1e-300)
        n_components = int(np.searchsorted(energy, variance) + 1)
    n_components = min(int(n_components or vt.shape[0]), vt.shape[0], len(poses) - 1)
    return LinearModel(mean=mean, components=vt[:n_components].copy())


def pattern_groups(missing: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(observed mask (d,), row indices) for every distinct missing pattern, complete rows too."""
    if len(missing) == 0:
        return []
    packed = np.ascontiguousarray(np.packbits(missing, axis=1))
    keys = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
    _, inverse = np.unique(keys, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.flatnonzero(np.diff(inverse[order])) + 1
    return [(~missing[rows[0]], rows) for rows in np.split(order, bounds)]


def missing_patterns(missing: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(missing pattern (d,), row indices) for each distinct pattern that has any gap."""
    return [(~observed, rows) for observed, rows in pattern_groups(missing) if not observed.all()]


def solve_missing(
    poses: np.ndarray,
    model: LinearModel,
    min_known: int,
    groups: list[tuple[np.ndarray, np.ndarray]] | None = None,
    select: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fill NaN coordinates of ``poses`` (frames, d) from ``model`` by least squares.

    x_missing = V (U^T U)^-1 U^T (s - mean_known), with U, V the component rows of the known
    and missing coordinates: one k x k solve per missing pattern, shared by all its frames.
    ``groups`` (from ``missing_patterns``) may be passed in to reuse the grouping, and
    ``select`` (frames,) limits the solve to some rows. Returns the filled poses and a
    (frames,) mask of rows left as they are for having fewer than ``min_known`` known values.
    """
    out = poses.copy()
    unsolved = np.zeros(len(poses), dtype=bool)
    if groups is None:
        groups = missing_patterns(np.isnan(poses))
    for pattern, all_rows in groups:
        rows = all_rows if select is None else all_rows[select[all_rows]]
        if len(rows) == 0:
            continue
        known = ~pattern
        n_known = int(known.sum())
        if n_known < min_known:
            unsolved[rows] = True
            continue
        k = min(model.n_components, n_known)
        u = model.components[:k, known].T  # (n_known, k)
        v = model.components[:k, pattern].T  # (n_missing, k)
        s = poses[np.ix_(rows, known)] - model.mean[known]
        coef = np.linalg.solve(u.T @ u, u.T @ s.T)  # (k, rows)
        out[np.ix_(rows, pattern)] = (v @ coef).T + model.mean[pattern]
    return out, unsolved
