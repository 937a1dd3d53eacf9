"""The report's tables (markdown): RMSE per scenario, seen / never-seen, largest errors, matched ratios."""

from __future__ import annotations

import numpy as np

from mocap_core.evaluation.scoring import matched_ratio


def fmt(value: float) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:.1f}"


def rmse_table(rows: dict[str, dict[str, dict]], methods: list[str], with_spread: bool = True) -> list[str]:
    labels = list(rows)
    lines = _header(labels)
    for method in methods:
        cells = []
        for label in labels:
            cell = rows[label][method]
            text = fmt(cell["rmse_mm"])
            if with_spread and len(cell["rmse_mm_per_seed"]) > 1:
                text += f" ± {fmt(cell['rmse_std_mm'])}"
            if cell["filled_share"] < 0.9995:
                text += f" ({cell['filled_share']:.1%} filled)"
            cells.append(text)
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return lines


def subset_table(rows: dict[str, dict[str, dict]], methods: list[str]) -> list[str]:
    """Per scenario and method: RMSE over the seen samples / over the never-seen samples."""
    labels = list(rows)
    lines = _header(labels)
    for method in methods:
        cells = []
        for label in labels:
            cell = rows[label][method]
            parts = ["-" if cell[s]["scored_samples"] == 0 else fmt(cell[s]["rmse_mm"]) for s in ("seen", "never_seen")]
            cells.append(" / ".join(parts))
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return lines


def largest_table(rows: dict[str, dict[str, dict]], methods: list[str]) -> list[str]:
    labels = list(rows)
    lines = _header(labels)
    for method in methods:
        lines.append(f"| {method} | " + " | ".join(fmt(rows[lab][method]["max_error_mm"]) for lab in labels) + " |")
    return lines


def matched_table(scenarios: dict[str, dict], methods: list[str], ours: str) -> list[str]:
    """Per scenario, ``ours``' RMSE over each other method's on the samples both filled."""
    rows = {label: cells for group in scenarios.values() for label, cells in group.items()}
    labels = list(rows)
    lines = ["| against | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    for other in (m for m in methods if m != ours):
        cells = []
        for label in labels:
            ratio = matched_ratio(rows[label], ours, other) if other in rows[label] else float("nan")
            cells.append("n/a" if not np.isfinite(ratio) else f"{ratio:.2f}")
        lines.append(f"| {other} | " + " | ".join(cells) + " |")
    return lines


def _header(labels: list[str]) -> list[str]:
    """A Markdown table's first two lines: a method column, then one column per label."""
    return ["| method | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
