"""Border continuity of a gap filler: where a gap starts and ends, how far a sample is from
its borders, and the residual at the borders carried across the gap."""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.gaps import gap_runs
from mocap_core.kernels.gaussian import GaussianModel, conditional


def border_samples(observed: np.ndarray) -> np.ndarray:
    """(frames, markers) True at observed samples right before or after a gap."""
    missing = ~observed
    before = np.zeros_like(observed)
    after = np.zeros_like(observed)
    before[:-1] = observed[:-1] & missing[1:]
    after[1:] = observed[1:] & missing[:-1]
    return before | after


def border_distances(observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frames, markers) frames since the last and until the next observed sample of each
    marker (inf where there is none)."""
    n = observed.shape[0]
    frames = np.arange(n, dtype=np.float64)[:, None]
    last = np.where(observed, frames, -np.inf)
    last = np.maximum.accumulate(last, axis=0)
    following = np.where(observed, frames, np.inf)
    following = np.minimum.accumulate(following[::-1], axis=0)[::-1]
    return frames - last, following - frames


def pinned_distance(observed: np.ndarray) -> np.ndarray:
    """(frames, markers) h = since * until / (since + until) frames from the gap borders (the
    distance to the one border at a take's end; inf where a marker is never observed; 0 where
    observed): the variance of a residual pinned at both borders grows like h."""
    since, until = border_distances(observed)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(np.isinf(since) | np.isinf(until), np.minimum(since, until), since * until / (since + until))
    return np.where(observed, 0.0, h)


def bridge_factor(observed: np.ndarray, time_constant_frames: float) -> np.ndarray:
    """Share of the model's variance left after border continuity: a residual that drifts
    like a random walk with ``time_constant_frames``, pinned at the observed borders."""
    return np.clip(pinned_distance(observed) / time_constant_frames, 0.0, 1.0)


def interpolate_residuals(residual: np.ndarray, border: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """Per marker, interpolate the (frames, markers, 3) border residuals across the gaps
    (nearest value at the ends of the take); zero where a marker has no border sample."""
    out = np.zeros_like(residual)
    frames = np.arange(residual.shape[0])
    for marker in np.flatnonzero(missing.any(axis=0) & border.any(axis=0)):
        t = frames[border[:, marker]]
        query = frames[missing[:, marker]]
        for axis in range(3):
            out[query, marker, axis] = np.interp(query, t, residual[t, marker, axis])
    return out


def short_gap_mask(observed: np.ndarray, max_frames: float) -> np.ndarray:
    """(frames, markers) True in gaps of at most ``max_frames`` frames with an observed sample
    on both sides (a gap at a take's end is never short)."""
    short = np.zeros(observed.shape, dtype=bool)
    if max_frames < 1:
        return short
    n = observed.shape[0]
    for marker in np.flatnonzero(~observed.all(axis=0)):
        for start, stop in gap_runs(observed[:, marker]):
            if stop - start <= max_frames and start > 0 and stop < n:
                short[start:stop, marker] = True
    return short


def correct_borders(
    body: np.ndarray, completed: np.ndarray, model: GaussianModel, observed: np.ndarray, max_missing_share: float | None
) -> tuple[np.ndarray, float]:
    """Border continuity for poses ``body`` (frames, 3m; NaN = missing) completed by
    ``model``: the same estimate made at the observed gap borders as if missing there, its
    residuals interpolated across the gap and added (in frames where at most
    ``max_missing_share`` of the markers are missing; None = no correction); and the factor
    (at least 1) by which the model's variance understates its errors on the border samples."""
    n, m = observed.shape
    border = border_samples(observed)
    if not border.any():
        return completed, 1.0
    rows = np.flatnonzero(border.any(axis=1))  # only frames with a border sample are probed
    probe = body[rows].reshape(len(rows), m, 3).copy()
    probe[border[rows]] = np.nan
    predicted, probe_var, _ = conditional(probe.reshape(len(rows), -1), model)
    residual = np.zeros((n, m, 3))
    residual[rows] = np.where(border[rows][..., None], (body[rows] - predicted).reshape(len(rows), m, 3), 0.0)
    var = probe_var.reshape(len(rows), m, 3)[border[rows]]
    scale = max(float(np.mean(residual[border] ** 2) / max(float(np.mean(var)), 1e-9)), 1.0)
    if max_missing_share is None:
        return completed, scale
    correction = interpolate_residuals(residual, border, ~observed)
    # With many markers missing the border residuals are poor guides (measured by LOSO).
    correction *= ((~observed).mean(axis=1) <= max_missing_share)[:, None, None]
    return completed + correction.reshape(n, -1), scale
