"""A per-take account of a fill: every gap found, what was filled, what was left and why."""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.gaps import gap_runs
from mocap_core.result import FillResult
from mocap_core.take import Take

# Filled samples with an estimated standard deviation above this are counted as uncertain.
UNCERTAIN_STD_MM = 50.0

# Why samples of a gap were left missing: a short key (for pictures and tables) and the text
# fill.json gives.
LEFT_MISSING_REASONS = {
    "absent": "marker absent from the file (not written, not filled)",
    "never_seen": "marker never observed in the take and the method cannot estimate it",
    "few_markers": "too few markers observed in some frames (fewer than 4)",
    "uncertain": "estimate too uncertain (standard deviation above the limit) or body frame not found",
    "no_estimate": "the method could not estimate these samples",
}


def gap_report(original: Take, result: FillResult, uncertain_std_mm: float = UNCERTAIN_STD_MM) -> dict:
    """Gaps of the original take with, for each, the samples filled and left and the
    estimated standard deviation and 95 % radius of the filled ones (when the method gives
    them); filled samples above ``uncertain_std_mm`` are counted as uncertain."""
    gaps = []
    observed = original.observed  # a property computed from the positions: once, not per gap
    std = result.std_mm
    base = original.first_frame + 1  # frames are the C3D's own numbers, as in every output
    for column, label in enumerate(original.labels):
        for start, stop in gap_runs(observed[:, column]):
            filled = result.filled[start:stop, column]
            entry = {
                "marker": label,
                "start_frame": int(base + start),
                "stop_frame": int(base + stop),  # the first frame after the gap
                "frames": int(stop - start),
                "filled": int(filled.sum()),
                "left_missing": int((~filled).sum()),
            }
            if std is not None and filled.any():
                values = std[start:stop, column][filled]
                known = values[np.isfinite(values)]  # a method may give no std for some samples
                if known.size:
                    entry["std_mm_mean"] = round(float(known.mean()), 2)
                    entry["std_mm_max"] = round(float(known.max()), 2)
                entry["uncertain"] = int((known > uncertain_std_mm).sum())
            if result.r95_mm is not None and filled.any():
                entry.update(_mean_and_largest("r95_mm", result.r95_mm[start:stop, column][filled]))
            if entry["left_missing"]:
                entry["reason"] = _reason(original, observed, result, column, start, stop)
            gaps.append(entry)
    return {
        "take": original.name,
        "source_sha256": original.sha256,
        "method": result.method,
        "frames": original.n_frames,
        "first_frame": base,
        "frame_rate": original.frame_rate,
        "markers": original.n_markers,
        "gaps": len(gaps),
        "samples_missing": int((~observed).sum()),
        "samples_filled": result.n_filled,
        "samples_left_missing": result.n_unfilled,
        "uncertain_std_mm": uncertain_std_mm,
        "samples_uncertain": _count_above(result.std_mm, result.filled, uncertain_std_mm),
        "std_mm_max": _largest(result.std_mm, result.filled),
        "r95_mm_max": _largest(result.r95_mm, result.filled),
        "gap_list": gaps,
    }


def _mean_and_largest(name: str, values: np.ndarray) -> dict:
    """``{name}_mean`` and ``{name}_max`` of the finite ``values`` (empty without any)."""
    known = values[np.isfinite(values)]
    if not known.size:
        return {}
    return {f"{name}_mean": round(float(known.mean()), 2), f"{name}_max": round(float(known.max()), 2)}


def _count_above(std: np.ndarray | None, filled: np.ndarray, limit: float) -> int | None:
    if std is None:
        return None
    values = std[filled]
    return int((values[np.isfinite(values)] > limit).sum())


def _largest(std: np.ndarray | None, filled: np.ndarray) -> float | None:
    """The largest estimated standard deviation (or radius) of a filled sample (None without one)."""
    if std is None:
        return None
    values = std[filled]
    values = values[np.isfinite(values)]
    return round(float(values.max()), 2) if values.size else None


def _reason(original: Take, observed: np.ndarray, result: FillResult, column: int, start: int, stop: int) -> str:
    if original.labels[column] in original.absent_markers:
        return LEFT_MISSING_REASONS["absent"]
    if not observed[:, column].any():
        return LEFT_MISSING_REASONS["never_seen"]
    few = observed[start:stop].sum(axis=1) < 4
    if few.any():
        return LEFT_MISSING_REASONS["few_markers"]
    if result.std_mm is not None:
        return LEFT_MISSING_REASONS["uncertain"]
    return LEFT_MISSING_REASONS["no_estimate"]
