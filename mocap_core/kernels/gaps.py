"""Runs of missing samples along frames."""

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
