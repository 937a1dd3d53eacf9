"""Coverage of a fill's uncertainty on the scored samples: the share of per-axis errors within one
``std_mm`` (the target 68 %) and the share of 3-D errors within ``r95_mm`` (the target 95 %)."""

from __future__ import annotations

import numpy as np

from mocap_core.result import FillResult


def add_coverage(calib: dict, name: str, truth: np.ndarray, result: FillResult, scored: np.ndarray) -> None:
    """Append to ``calib[name]`` (the calibration counts: within 1 std, within 2 std, coordinates)
    the 3-D errors of the filled, scored samples within ``r95_mm`` and their count."""
    if result.r95_mm is None:
        return
    estimate = result.take.positions
    use = scored & np.isfinite(result.r95_mm) & ~np.isnan(estimate[..., 0])
    distance = np.linalg.norm(estimate[use] - truth[use], axis=-1)
    counts = calib.setdefault(name, [0, 0, 0])
    counts.extend([0, 0][len(counts) - 3 :])
    counts[3] += int((distance <= result.r95_mm[use]).sum())
    counts[4] += int(use.sum())


def coverage_cell(counts: list[int]) -> dict:
    """The cell's ``coverage`` entry from its counts (``add_coverage``); empty without ``r95_mm``."""
    if len(counts) < 5 or counts[4] == 0:
        return {}
    within1, _, coordinates, within_r95, samples = counts[:5]
    return {
        "coverage": {
            "within_1_std_axis": within1 / coordinates if coordinates else float("nan"),
            "within_r95_3d": within_r95 / samples,
            "samples": samples,
            "counts": [within1, coordinates, within_r95, samples],
        }
    }


def coverage_table(scenarios: dict[str, dict], method: str) -> list[str]:
    """Markdown rows: per scenario, the share of per-axis errors within one std and of 3-D errors
    within ``r95_mm`` for ``method`` (no rows when it gives no ``r95_mm``)."""
    rows = []
    for group, cells in scenarios.items():
        for label, methods in cells.items():
            coverage = methods.get(method, {}).get("coverage")
            if coverage:
                one, r95 = 100 * coverage["within_1_std_axis"], 100 * coverage["within_r95_3d"]
                rows.append(f"| {group}/{label} | {one:.1f} | {r95:.1f} | {coverage['samples']} |")
    if not rows:
        return []
    head = ["| scenario | per axis within 1 std (%) | 3-D within r95 (%) | samples |", "|---|---|---|---|"]
    return head + rows
