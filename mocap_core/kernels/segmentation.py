"""PPCA segmentation of a pose sequence into single-behaviour segments (Barbic et al. 2004).

Walking forward through the take, a probabilistic PCA model is fitted to the first K frames
of the current segment and scored on the next ``window`` frames by their mean Mahalanobis
distance H(K). A new behaviour shows as a sharp rise in H; a cut is placed where the rise
exceeds the mean of earlier rises by ``threshold`` standard deviations.
"""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.blas import one_blas_thread


def _ppca_distance(total: np.ndarray, total2: np.ndarray, n: int, future: np.ndarray, variance: float) -> float:
    """Mean Mahalanobis distance of ``future`` under the PPCA model of n frames with the
    given sum and sum of outer products."""
    mean = total / n
    cov = total2 / n - np.outer(mean, mean)
    eigval, eigvec = np.linalg.eigh(cov)
    eigval, eigvec = np.maximum(eigval[::-1], 0.0), eigvec[:, ::-1]
    energy = np.cumsum(eigval) / max(float(eigval.sum()), 1e-300)
    r = int(np.searchsorted(energy, variance) + 1)
    r = min(r, len(eigval) - 1)
    noise = max(float(eigval[r:].mean()), 1e-6 * max(float(eigval[0]), 1e-12), 1e-12)
    centred = future - mean
    proj = centred @ eigvec[:, :r]
    lead = (proj**2 / np.maximum(eigval[:r], noise)).sum(axis=1)
    rest = ((centred**2).sum(axis=1) - (proj**2).sum(axis=1)) / noise
    return float(np.mean(lead + np.maximum(rest, 0.0)))


@one_blas_thread()  # hundreds of eigh calls on d x d matrices
def ppca_segment(
    poses: np.ndarray,
    window: int = 150,
    step: int = 10,
    variance: float = 0.90,
    threshold: float = 3.0,
    min_history: int = 3,
) -> list[tuple[int, int]]:
    """Cut complete poses (frames, d) into segments; returns (start, stop) pairs covering all frames."""
    n = len(poses)
    if n == 0:
        return []
    x = np.asarray(poses, dtype=np.float64)
    # Centre on the take's mean so the running second moments stay well conditioned.
    x = x - x.mean(axis=0)
    segments: list[tuple[int, int]] = []
    start = 0
    while start + 2 * window <= n:
        cut = None
        rises: list[float] = []
        previous = None
        k = window
        total = x[start : start + k].sum(axis=0)
        total2 = x[start : start + k].T @ x[start : start + k]
        while start + k + window <= n:
            h = _ppca_distance(total, total2, k, x[start + k : start + k + window], variance)
            if previous is not None:
                rise = h - previous
                if len(rises) >= min_history and rise > np.mean(rises) + threshold * np.std(rises):
                    cut = start + k
                    break
                rises.append(rise)
            previous = h
            block = x[start + k : start + k + step]
            total = total + block.sum(axis=0)
            total2 = total2 + block.T @ block
            k += step
        if cut is None:
            break
        segments.append((start, cut))
        start = cut
    segments.append((start, n))
    return segments
