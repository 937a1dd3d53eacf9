"""The paper's evaluation protocol: N markers missing, a fresh random set every window."""

from __future__ import annotations

import numpy as np


def window_gaps(n_frames: int, n_markers: int, n_missing: int, window: int, seed: int) -> np.ndarray:
    """(frames, markers) mask: in each window of ``window`` frames, ``n_missing`` markers
    drawn at random (the same for a given seed) are missing for the whole window."""
    if not 0 < n_missing <= n_markers:
        raise ValueError(f"cannot remove {n_missing} of {n_markers} markers")
    if window < 1:
        raise ValueError("window must be at least one frame")
    rng = np.random.default_rng(seed)
    mask = np.zeros((n_frames, n_markers), dtype=bool)
    for start in range(0, n_frames, window):
        chosen = rng.choice(n_markers, size=n_missing, replace=False)
        mask[start : start + window, chosen] = True
    return mask


def single_gaps(n_frames: int, n_markers: int, n_missing: int, gap_frames: int, seed: int) -> np.ndarray:
    """(frames, markers) mask: ``n_missing`` markers drawn at random each lose one gap of
    ``gap_frames`` frames at a random place inside the take; every other sample is kept, so
    the take keeps complete frames (the case a take-only PCA method was designed for)."""
    if not 0 < n_missing <= n_markers:
        raise ValueError(f"cannot remove {n_missing} of {n_markers} markers")
    rng = np.random.default_rng(seed)
    mask = np.zeros((n_frames, n_markers), dtype=bool)
    length = min(gap_frames, max(1, n_frames - 2))
    for marker in rng.choice(n_markers, size=n_missing, replace=False):
        start = int(rng.integers(1, max(2, n_frames - length)))
        mask[start : start + length, marker] = True
    return mask


def rmse_per_marker(truth: np.ndarray, estimate: np.ndarray, scored: np.ndarray) -> float:
    """sqrt(mean over scored (frame, marker) of the squared 3-D error), in the data's units.

    Samples the estimate left missing count as unscored here; callers report them apart.
    """
    scored = scored & ~np.isnan(truth[..., 0]) & ~np.isnan(estimate[..., 0])
    if not scored.any():
        return float("nan")
    err = ((truth - estimate) ** 2).sum(axis=-1)[scored]
    return float(np.sqrt(err.mean()))
