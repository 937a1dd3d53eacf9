"""Which model fills a file, and what of the file's gaps a fill left open, and why.

The file's own markers are its physical marker points (``read_take(path)`` without a set); a
model fills the markers of its set, so a file marker outside that set keeps its gaps.
"""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.gaps import gap_runs
from mocap_core.result import FillResult
from mocap_core.take import Take


def missing_samples(take: Take) -> dict[str, int]:
    """Missing samples per marker of ``take``, for the markers that have any."""
    counts = (~take.observed).sum(axis=0)
    return {label: int(n) for label, n in zip(take.labels, counts, strict=True) if n}


def gaps_left_open(file_take: Take, result: FillResult, models: str = "") -> list[dict]:
    """Per marker of the file with samples still missing after ``result``: the gaps it had, the
    samples left open and the reason. ``models`` names the models that were available (for the
    reason of a marker that none of their sets holds)."""
    filled_labels = result.take.labels
    out = []
    for column, label in enumerate(file_take.labels):
        observed = file_take.observed[:, column]
        runs = gap_runs(observed)
        if not runs:
            continue
        if label in filled_labels:
            still = result.unfilled[:, filled_labels.index(label)]
            reason = _reason(file_take, result, column, still)
        else:
            still = ~observed
            reason = f"not a marker of the set {result.take.marker_set.name!r} the take was filled with" + (
                f" (models: {models})" if models else ""
            )
        left = int(still.sum())
        if left:
            out.append({"marker": label, "gaps": len(runs), "samples_left": left, "reason": reason})
    return out


def _reason(file_take: Take, result: FillResult, column: int, still: np.ndarray) -> str:
    if not file_take.observed[:, column].any():
        return f"never observed in the take, and {result.method} did not place it"
    if (file_take.observed[still].sum(axis=1) < 4).any():
        return "too few markers observed in some frames (fewer than 4)"
    if result.std_mm is not None:
        return f"{result.method}: estimate too uncertain (standard deviation above the limit) or body frame not found"
    return f"{result.method} could not estimate these samples"
