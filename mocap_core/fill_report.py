"""A per-take account of a fill: every gap found, what was filled, what was left and why."""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.gaps import gap_runs
from mocap_core.result import FillResult
from mocap_core.take import Take

# Filled samples with an estimated standard deviation above this are counted as uncertain.
UNCERTAIN_STD_MM = 50.0


def gap_report(original: Take, result: FillResult, uncertain_std_mm: float = UNCERTAIN_STD_MM) -> dict:
    """Gaps of the original take with, for each, the samples filled and left and the
    estimated standard deviation of the filled ones (when the method gives one); filled
    samples above ``uncertain_std_mm`` are counted as uncertain."""
    gaps = []
    std = result.std_mm
    base = original.first_frame + 1  # frames are the C3D's own numbers, as in every output
    for column, label in enumerate(original.labels):
        for start, stop in gap_runs(original.observed[:, column]):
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
                entry["std_mm_mean"] = round(float(np.nanmean(values)), 2)
                entry["std_mm_max"] = round(float(np.nanmax(values)), 2)
                entry["uncertain"] = int((values > uncertain_std_mm).sum())
            if entry["left_missing"]:
                entry["reason"] = _reason(original, result, column, start, stop)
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
        "samples_missing": int((~original.observed).sum()),
        "samples_filled": result.n_filled,
        "samples_left_missing": result.n_unfilled,
        "uncertain_std_mm": uncertain_std_mm,
        "samples_uncertain": int(np.nansum(result.std_mm[result.filled] > uncertain_std_mm))
        if result.std_mm is not None
        else None,
        "gap_list": gaps,
    }


def _reason(original: Take, result: FillResult, column: int, start: int, stop: int) -> str:
    if original.labels[column] in original.absent_markers:
        return "marker absent from the file (not written, not filled)"
    if not original.observed[:, column].any():
        return "marker never observed in the take and the method cannot estimate it"
    few = original.observed[start:stop].sum(axis=1) < 4
    if few.any():
        return "too few markers observed in some frames (fewer than 4)"
    if result.std_mm is not None:
        return "estimate too uncertain (standard deviation above the limit) or body frame not found"
    return "the method could not estimate these samples"
