"""Trial PCA: fill gaps from the take's own marker intercorrelations, no training set.

After Gløersen & Federolf (2016): coordinates are taken relative to the subject's mean
marker trajectory (a frame moving with the subject), normalised to unit variance and
weighted by each marker's distance to the markers with gaps (a Gaussian of width
``weight_scale_mm``; markers with gaps get the small weight ``gap_marker_weight``); the PCA
keeps the components whose singular values sum to ``min_cum_sv`` of the total. The paper
builds the PCA from complete frames; under realistic occlusion there are few or none, so
here it is refitted iteratively on the data with the current estimates in place, starting
from linear interpolation in the moving frame, until the estimates stop changing.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from sklearn.base import BaseEstimator

from mocap_core.fillers.interpolation import LinearInterpolationFiller
from mocap_core.result import FillResult, merge_estimate
from mocap_core.take import Take


def moving_centre(positions: np.ndarray, n_iterations: int = 5) -> np.ndarray:
    """(frames, 3) subject centre: mean of the observed markers, corrected for which markers
    are seen by alternately fitting per-marker offsets."""
    offsets = np.zeros((positions.shape[1], 3))
    centre = np.zeros((positions.shape[0], 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames or markers never seen
        for _ in range(n_iterations):
            centre = np.nanmean(positions - offsets[None], axis=1)
            offsets = np.nan_to_num(np.nanmean(positions - centre[:, None], axis=0))
    return centre


def mean_marker_distances(positions: np.ndarray, max_frames: int = 500) -> np.ndarray:
    """(markers, markers) mean distance between markers over frames where both are seen."""
    step = max(1, len(positions) // max_frames)
    p = positions[::step]
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # marker pairs never seen together
        out = np.nanmean(d, axis=0) if np.isfinite(d).any() else np.zeros(d.shape[1:])
    return np.nan_to_num(out, nan=float(np.nanmax(out)) if np.isfinite(out).any() else 0.0)


class TrialPCAFiller(BaseEstimator):
    method = "trial-pca"

    def __init__(
        self,
        min_cum_sv: float = 0.99,
        weight_scale_mm: float = 200.0,
        gap_marker_weight: float = 0.02,
        n_iterations: int = 50,
        tolerance_mm: float = 0.1,
        min_observed_markers: int = 4,
    ):
        self.min_cum_sv = min_cum_sv
        self.weight_scale_mm = weight_scale_mm
        self.gap_marker_weight = gap_marker_weight
        self.n_iterations = n_iterations
        self.tolerance_mm = tolerance_mm
        self.min_observed_markers = min_observed_markers

    def fit(self, takes: Sequence[Take] = ()) -> TrialPCAFiller:
        """Nothing to learn from other takes."""
        return self

    def _marker_weights(self, positions: np.ndarray, observed: np.ndarray) -> np.ndarray:
        gapped = ~observed.all(axis=0)
        dist = mean_marker_distances(positions)
        nearest = dist[:, gapped].min(axis=1) if gapped.any() else np.zeros(len(dist))
        weights = np.exp(-(nearest**2) / (2 * self.weight_scale_mm**2))
        weights[gapped] = np.maximum(weights[gapped] * self.gap_marker_weight, 1e-6)
        return weights

    def fill(self, take: Take) -> FillResult:
        n, m = take.n_frames, take.n_markers
        observed = take.observed
        enough = observed.sum(axis=1) >= self.min_observed_markers
        never_seen = ~observed.any(axis=0)
        if enough.sum() < 2 or (~never_seen).sum() < 3:
            return merge_estimate(take, np.full_like(take.positions, np.nan), self.method)
        centre = moving_centre(np.where(enough[:, None, None], take.positions, np.nan))
        centre = np.where(np.isnan(centre), np.nanmean(centre, axis=0), centre)
        relative = take.with_positions(take.positions - centre[:, None])
        start = LinearInterpolationFiller().fill(relative).take.positions
        cols = np.repeat(~never_seen, 3)
        x = start.reshape(n, 3 * m)[:, cols]
        seen = np.repeat(observed, 3, axis=1)[:, cols]
        weight = np.repeat(self._marker_weights(take.positions, observed), 3)[cols]
        for _ in range(self.n_iterations):
            mean, scale = x.mean(axis=0), x.std(axis=0)
            scale = np.where(scale > 0, scale, 1.0)
            z = (x - mean) / scale * weight
            u, sv, vt = np.linalg.svd(z, full_matrices=False)
            k = int(np.searchsorted(np.cumsum(sv) / max(float(sv.sum()), 1e-300), self.min_cum_sv) + 1)
            rebuilt = ((u[:, :k] * sv[:k]) @ vt[:k]) / weight * scale + mean
            change = float(np.sqrt(np.mean((rebuilt[~seen] - x[~seen]) ** 2))) if (~seen).any() else 0.0
            x = np.where(seen, x, rebuilt)
            if change < self.tolerance_mm:
                break
        estimate = np.full((n, 3 * m), np.nan)
        estimate[:, cols] = x
        estimate = estimate.reshape(n, m, 3) + centre[:, None]
        estimate[~enough] = np.nan
        return merge_estimate(take, estimate, self.method)
