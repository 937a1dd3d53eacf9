"""Runs of missing samples along frames: their frame ranges and their ids."""

from __future__ import annotations

import numpy as np


def gap_runs(observed_column: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) frame ranges where one marker is missing, stop exclusive."""
    missing = ~np.asarray(observed_column, dtype=bool)
    if not missing.any():
        return []
    edges = np.diff(np.concatenate(([0], missing.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def gap_ids(mask: np.ndarray) -> np.ndarray:
    """(frames, markers) id of the gap (run of True along frames, per marker) of every True
    sample of ``mask``, counted in the order of ``np.nonzero`` over (marker, frame); -1 elsewhere."""
    starts = mask & ~np.vstack([np.zeros((1, mask.shape[1]), dtype=bool), mask[:-1]])
    order = np.cumsum(starts.T.ravel()).reshape(mask.shape[1], mask.shape[0]).T - 1
    return np.where(mask, order, -1)
