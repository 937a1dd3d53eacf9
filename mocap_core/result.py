"""What a fill returns: the filled take and which samples were filled or left missing."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap_core.take import Take


@dataclass(frozen=True)
class FillResult:
    take: Take
    filled: np.ndarray  # (frames, markers) True where a missing sample got a value
    unfilled: np.ndarray  # (frames, markers) True where a sample is still missing
    method: str
    std_mm: np.ndarray | None = None  # (frames, markers) estimated standard deviation of filled samples
    r95_mm: np.ndarray | None = None  # (frames, markers) radius holding the true position 95 % of the time

    @property
    def n_filled(self) -> int:
        return int(self.filled.sum())

    @property
    def n_unfilled(self) -> int:
        return int(self.unfilled.sum())


def merge_estimate(take: Take, estimate: np.ndarray, method: str) -> FillResult:
    """Keep every observed sample bit-identical; take the estimate only where data is missing.
    Markers of the set that the file does not have at all are never filled: no output can
    hold them where the file has no point, and counts must equal what is written."""
    observed = take.observed
    usable = ~np.isnan(estimate).any(axis=2)
    if take.absent_markers:
        usable[:, [take.marker_set.index(label) for label in take.absent_markers]] = False
    positions = np.where(observed[:, :, None], take.positions, np.where(usable[:, :, None], estimate, np.nan))
    filled = ~observed & usable
    return FillResult(take=take.with_positions(positions), filled=filled, unfilled=~observed & ~usable, method=method)
