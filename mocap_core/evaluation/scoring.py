"""Scoring gap fillers on takes with known ground truth, all methods on the same gaps (the
scenarios are in ``mocap_core.evaluation.scenario_plan``).

Every cell is scored three times: over all removed samples (``rmse_mm`` and the keys beside it,
the pooled number), over the samples of markers the gapped take shows at least once (``seen``)
and over those of markers it never shows (``never_seen``). ``max_error_mm`` is the largest 3-D
error of any filled sample.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Mapping

import numpy as np

from mocap_core.evaluation.coverage import add_coverage, coverage_cell
from mocap_core.evaluation.parallel import map_in_processes
from mocap_core.evaluation.scenario_plan import (  # noqa: F401 (SCENARIO_GROUPS: re-exported)
    SCENARIO_GROUPS,
    SUBSETS,
    Scenario,
    scenarios,
    select_scenarios,
)
from mocap_core.take import Take


def matched_ratio(cells: Mapping[str, dict], ours: str, other: str) -> float:
    """RMSE of ``ours`` over that of ``other`` on the samples both filled (pooled over seeds):
    a method that leaves the hardest samples unfilled is not rewarded for it. NaN when they
    share no sample."""
    mine, theirs = cells[ours].get("on_common", {}).get(other), cells[other].get("on_common", {}).get(ours)
    if not mine or not theirs or not sum(mine["count_per_seed"]) or sum(theirs["sum_sq_per_seed"]) <= 0:
        return float("nan")
    return float(np.sqrt(sum(mine["sum_sq_per_seed"]) / sum(theirs["sum_sq_per_seed"])))


def _summary(per_seed: list[tuple[float, int, int, float]]) -> dict:
    """Mean and spread over seeds of (sum sq, filled, scored, largest sq) per seed."""
    rmse = [float(np.sqrt(s / f)) if f else float("nan") for s, f, _, _ in per_seed]
    filled = sum(f for _, f, _, _ in per_seed)
    scored = sum(c for _, _, c, _ in per_seed)
    largest = [float(np.sqrt(m)) if f else float("nan") for _, f, _, m in per_seed]
    return {
        "rmse_mm": float(np.nanmean(rmse)) if np.isfinite(rmse).any() else float("nan"),
        "rmse_std_mm": float(np.nanstd(rmse)) if np.isfinite(rmse).any() else float("nan"),
        "rmse_mm_per_seed": rmse,
        "filled_share": filled / scored if scored else float("nan"),
        "scored_samples": scored,
        # raw sums, so results of several runs (folds) can be pooled exactly
        "sum_sq_per_seed": [s for s, _, _, _ in per_seed],
        "filled_per_seed": [f for _, f, _, _ in per_seed],
        "scored_per_seed": [c for _, _, c, _ in per_seed],
        "max_error_mm": float(np.nanmax(largest)) if np.isfinite(largest).any() else float("nan"),
        "max_error_mm_per_seed": largest,
    }


def evaluate(
    takes: list[Take],
    methods: Mapping[str, object],
    missing: Iterable[int] = (5, 8, 10, 15, 20),
    seeds: Iterable[int] = (0, 1, 2),
    progress: Callable[[str], None] | None = None,
    n_jobs: int | None = None,
    groups: Iterable[str] | None = None,
    step: Callable[[int, int, str], None] | None = None,
) -> dict:
    """RMSE in mm per missing marker for every scenario and method, pooled over the takes
    for each seed, then mean and spread over seeds. Also per-method fill times.

    The (scenario, seed) cells are independent and run on ``n_jobs`` processes (default: one
    per core); every cell's gaps depend only on its scenario and seed, so the numbers are the
    same for any ``n_jobs``. ``groups`` keeps only those scenario groups (SCENARIO_GROUPS);
    ``step(done, total, label)`` is called as fills complete (one cell: every take and method)."""
    seeds = list(seeds)
    plan = select_scenarios(scenarios(missing), groups)
    jobs = [(scenario, seed) for scenario in plan for seed in seeds]
    n_jobs = n_jobs or os.cpu_count() or 1
    cells_out = map_in_processes(_score_cell, [(scenario, seed, takes, methods) for scenario, seed in jobs], n_jobs)
    results: dict = {"scenarios": {}, "fill_seconds": {m: 0.0 for m in methods}, "frames_filled": 0}
    per_method: dict[str, dict[str, list]] = {}
    calib: dict[str, dict[str, list[int]]] = {}
    common_sums: dict[str, dict[str, dict[str, list]]] = {}
    for number, ((scenario, seed), (totals, cell_calib, seconds, frames, common)) in enumerate(
        zip(jobs, cells_out, strict=True), 1
    ):
        if progress and number % len(seeds) == 0:
            progress(f"[{number // len(seeds)}/{len(plan)}] {scenario.group} {scenario.label}")
        if step:
            fills = len(takes) * len(methods)
            step(number * fills, len(jobs) * fills, f"{scenario.group} {scenario.label}, seed {seed}")
        key = f"{scenario.group}/{scenario.label}"
        for name in methods:
            for subset, values in totals[name].items():
                per_method.setdefault(key, {}).setdefault(name, {}).setdefault(subset, []).append(tuple(values))
            results["fill_seconds"][name] += seconds[name]
            for other, (sum_sq, count) in common[name].items():
                acc = common_sums.setdefault(key, {}).setdefault(name, {}).setdefault(other, [[], []])
                acc[0].append(sum_sq)
                acc[1].append(count)
        for name, counts in cell_calib.items():
            acc = calib.setdefault(key, {}).setdefault(name, [0] * len(counts))
            for i, value in enumerate(counts):
                acc[i] += value
        results["frames_filled"] += frames
    for scenario in plan:
        key = f"{scenario.group}/{scenario.label}"
        cells = {}
        for name, by_subset in per_method[key].items():
            cells[name] = _summary(by_subset["all"]) | {subset: _summary(by_subset[subset]) for subset in SUBSETS}
        for name, others in common_sums.get(key, {}).items():
            cells[name]["on_common"] = {
                other: {"sum_sq_per_seed": sums, "count_per_seed": counts} for other, (sums, counts) in others.items()
            }
        for name, counts in calib.get(key, {}).items():
            within1, within2, count = counts[:3]
            if count == 0:
                continue
            cells[name]["calibration"] = {
                "within_1_std": within1 / count,
                "within_2_std": within2 / count,
                "coordinates": count,
                "counts": [within1, within2, count],
            }
            cells[name].update(coverage_cell(counts))
        results["scenarios"].setdefault(scenario.group, {})[scenario.label] = cells
    return results


def _score_cell(scenario: Scenario, seed: int, takes: list[Take], methods: Mapping[str, object]):
    """One scenario and seed over every take: per method and subset (all, seen, never seen) the
    sum sq, filled, scored and largest sq, calibration counts, fill seconds, the frames filled; and
    per ordered pair of methods (a, b), a's sum of squared errors and the count over the samples
    both filled."""
    totals = {m: {subset: [0.0, 0, 0, 0.0] for subset in ("all", *SUBSETS)} for m in methods}
    common = {a: {b: [0.0, 0] for b in methods if b != a} for a in methods}
    calib: dict[str, list[int]] = {}
    seconds = {m: 0.0 for m in methods}
    frames = 0
    for take, mask, gapped in (case for t in takes for case in scenario.cases(t, seed)):
        seen = gapped.observed.any(axis=0)
        subsets = {"all": mask, "seen": mask & seen, "never_seen": mask & ~seen}
        filled, squared = {}, {}
        for name, method in methods.items():
            t0 = time.perf_counter()
            result = method.fill(gapped)
            seconds[name] += time.perf_counter() - t0
            estimate = result.take.positions
            if result.std_mm is not None:
                _add_calibration(calib, name, take.positions, estimate, result.std_mm, mask)
                add_coverage(calib, name, take.positions, result, mask)
            filled[name] = mask & ~np.isnan(estimate[..., 0])
            squared[name] = ((estimate - take.positions) ** 2).sum(axis=-1)  # squared 3-D errors
            for subset, scored in subsets.items():
                _add_errors(totals[name][subset], squared[name], filled[name] & scored, scored)
        for a, others in common.items():
            for b, acc in others.items():
                both = filled[a] & filled[b]
                acc[0] += float(squared[a][both].sum())
                acc[1] += int(both.sum())
        frames += take.n_frames
    return totals, calib, seconds, frames, common


def _add_errors(acc: list, squared: np.ndarray, filled: np.ndarray, scored: np.ndarray) -> None:
    """Add one take's sum of squared errors, filled and scored counts and largest squared error."""
    errors = squared[filled]
    acc[0] += float(errors.sum())
    acc[1] += int(filled.sum())
    acc[2] += int(scored.sum())
    acc[3] = max(acc[3], float(errors.max())) if errors.size else acc[3]


def _add_calibration(calib: dict, name: str, truth, estimate, std_mm, scored) -> None:
    """Count filled, scored coordinates within 1 and 2 estimated standard deviations."""
    use = scored & np.isfinite(std_mm) & ~np.isnan(estimate[..., 0])
    ratio = np.abs(estimate - truth)[use] / np.maximum(std_mm[use], 1e-9)[:, None]
    acc = calib.setdefault(name, [0, 0, 0])
    acc[0] += int((ratio <= 1).sum())
    acc[1] += int((ratio <= 2).sum())
    acc[2] += int(ratio.size)


def stage_timings(takes: list[Take], model, missing: Iterable[int], seed: int = 0) -> dict[str, dict[str, float]]:
    """Per-stage fill time in ms per frame (the paper's Table 1), for each N."""
    out = {}
    for n in missing:
        totals: dict[str, float] = {}
        frames = 0
        for take in takes:
            gapped = take.with_missing(Scenario("protocol", "", n, 1.0).mask(take, seed))
            timings: dict[str, float] = {}
            model.fill(gapped, timings=timings)
            for stage, seconds in timings.items():
                totals[stage] = totals.get(stage, 0.0) + seconds
            frames += take.n_frames
        out[f"N={n}"] = {stage: 1000.0 * seconds / frames for stage, seconds in totals.items()}
    return out


def per_frame_error(truth: Take, estimate: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(frames,) RMSE over the removed markers of each frame (NaN where none removed)."""
    sq = ((estimate - truth.positions) ** 2).sum(axis=-1)
    sq = np.where(mask, sq, np.nan)
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.nanmean(sq, axis=1))


def trajectory_case(take: Take, methods: Mapping[str, object], marker: str, gap_s: float = 1.5) -> dict:
    """One marker removed for ``gap_s`` at the start of the take and in its middle, filled by
    each method: the data of the paper's Figure 4, with a gap at the start added."""
    column = take.marker_set.index(marker)
    length = max(1, round(gap_s * take.frame_rate))
    mask = np.zeros(take.observed.shape, dtype=bool)
    mask[:length, column] = True
    middle = take.n_frames // 2
    mask[middle : middle + length, column] = True
    mask &= take.observed
    gapped = take.with_missing(mask)
    return {
        "marker": marker,
        "frame_rate": take.frame_rate,
        "take": take.name,
        "truth": take.positions[:, column].tolist(),
        "removed": mask[:, column].tolist(),
        "estimates": {name: m.fill(gapped).take.positions[:, column].tolist() for name, m in methods.items()},
    }
