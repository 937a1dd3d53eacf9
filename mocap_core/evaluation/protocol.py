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


def gap_runs(removed: np.ndarray) -> list[tuple[int, int, int]]:
    """(marker, first frame, frame after the last) of every run of True in a (frames, markers) mask."""
    padded = np.zeros((removed.shape[0] + 2, removed.shape[1]), dtype=np.int8)
    padded[1:-1] = removed
    edges = np.diff(padded, axis=0)
    starts, stops = np.nonzero(edges.T == 1), np.nonzero(edges.T == -1)
    return list(zip(starts[0].tolist(), starts[1].tolist(), stops[1].tolist(), strict=True))


def noisy_borders(
    positions: np.ndarray, removed: np.ndarray, amplitude: float, seed: int, width: int = 3
) -> np.ndarray:
    """A copy of ``positions`` where the ``width`` frames on each side of every gap of ``removed``
    drift along one random direction per gap by a ramp up to ``amplitude`` (full next to the gap,
    ``amplitude / width`` at the outermost frame), as a half-occluded marker's centroid does.
    Only samples observed and not removed move; a sample between two gaps closer than
    2 x ``width`` frames takes both ramps."""
    rng = np.random.default_rng([seed, 1])
    out = positions.copy()
    n_frames = positions.shape[0]
    kept = ~np.isnan(positions[..., 0]) & ~removed
    ramp = amplitude * np.arange(width, 0, -1) / width
    for marker, start, stop in gap_runs(removed):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        for frames in (np.arange(start - 1, start - 1 - width, -1), np.arange(stop, stop + width)):
            inside = (frames >= 0) & (frames < n_frames)
            frames, steps = frames[inside], ramp[inside]
            moved = kept[frames, marker]
            out[frames[moved], marker] += steps[moved, None] * direction
    return out


def jumped(positions: np.ndarray, distance: float, seed: int) -> np.ndarray:
    """A copy of ``positions`` with the second half of the frames (from ``n_frames // 2``) moved
    by ``distance`` along one random direction: two takes joined, or a teleport."""
    rng = np.random.default_rng([seed, 2])
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    out = positions.copy()
    out[positions.shape[0] // 2 :] += distance * direction
    return out
