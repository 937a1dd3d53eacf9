"""Interpolation baselines: per marker and coordinate, in world coordinates.

Gaps that touch the start or end of the take are held at the nearest observed value.
A blackout (frames with fewer than ``min_observed_markers`` markers seen) is left missing
when it lasts longer than ``max_blackout_s``, as by every other method: interpolating every
marker across a long blackout invents the whole body. Shorter blackouts are interpolated.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicSpline
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from mocap_core.kernels.continuity import short_gap_mask
from mocap_core.kernels.gaps import gap_runs
from mocap_core.result import FillResult, merge_estimate
from mocap_core.take import Take


class _InterpolationFiller(BaseEstimator):
    method = ""

    def __init__(self, min_observed_markers: int = 4, max_blackout_s: float = 0.1):
        self.min_observed_markers = min_observed_markers
        self.max_blackout_s = max_blackout_s

    def fit(self, takes: Sequence[Take] = ()) -> _InterpolationFiller:
        """Nothing to learn; present so every method runs through the same API."""
        self.fitted_ = True
        return self

    def _interpolate(self, frames: np.ndarray, known: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def fill(self, take: Take) -> FillResult:
        check_is_fitted(self, "fitted_")
        estimate = np.full_like(take.positions, np.nan)
        observed = take.observed
        frames = np.arange(take.n_frames)
        for marker in range(take.n_markers):
            known = observed[:, marker]
            if known.all() or not known.any():
                continue
            missing = ~known
            values = take.positions[known, marker]
            estimate[missing, marker] = self._interpolate(frames, known, values, frames[missing])
        estimate[self._long_blackouts(take)] = np.nan
        return merge_estimate(take, estimate, self.method)

    def _long_blackouts(self, take: Take) -> np.ndarray:
        """(frames,) True in blackouts longer than ``max_blackout_s``."""
        few = take.observed.sum(axis=1) < self.min_observed_markers
        out = np.zeros(take.n_frames, dtype=bool)
        limit = self.max_blackout_s * take.frame_rate
        for start, stop in gap_runs(~few):
            if stop - start > limit:
                out[start:stop] = True
        return out


class LinearInterpolationFiller(_InterpolationFiller):
    """Linear interpolation of every coordinate across each gap.

    Parameters
    ----------
    min_observed_markers : int, default 4
        Frames with fewer observed markers count as a blackout.
    max_blackout_s : float, default 0.1
        Blackouts longer than this many seconds are left missing.
    """

    method = "linear"

    def _interpolate(self, frames, known, values, query):
        return np.stack([np.interp(query, frames[known], values[:, i]) for i in range(3)], axis=1)


class SplineInterpolationFiller(_InterpolationFiller):
    """Cubic spline through every observed sample of the marker.

    Parameters
    ----------
    min_observed_markers : int, default 4
        Frames with fewer observed markers count as a blackout.
    max_blackout_s : float, default 0.1
        Blackouts longer than this many seconds are left missing.
    """

    method = "spline"

    def _interpolate(self, frames, known, values, query):
        t = frames[known]
        if len(t) < 2:
            return np.repeat(values[:1], len(query), axis=0)
        inside = (query > t[0]) & (query < t[-1])
        out = np.where(query[:, None] <= t[0], values[0], values[-1]).astype(np.float64)
        if inside.any():
            out[inside] = CubicSpline(t, values, axis=0)(query[inside])
        return out


def spline_on_short_gaps(take: Take, estimate: np.ndarray, max_gap_frames: float) -> np.ndarray:
    """``estimate`` (frames, markers, 3) with the gaps of at most ``max_gap_frames`` frames
    filled by cubic spline instead, which wins on very short gaps."""
    short = short_gap_mask(take.observed, max_gap_frames)
    if not short.any():
        return estimate
    spline = SplineInterpolationFiller().fit().fill(take).take.positions
    return np.where(short[..., None], spline, estimate)
