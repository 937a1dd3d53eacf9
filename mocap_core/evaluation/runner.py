"""``mocap-fill evaluate``: score methods on test takes and write the report."""

from __future__ import annotations

import sys
from pathlib import Path

from mocap_core.evaluation.protocol import window_gaps
from mocap_core.evaluation.report import write_report
from mocap_core.evaluation.scoring import evaluate, per_frame_error, stage_timings, trajectory_case
from mocap_core.fillers.registry import filler_settings
from mocap_core.io.c3d import C3DError, marker_labels, read_take
from mocap_core.io.model_store import read_metadata
from mocap_core.methods import build_methods
from mocap_core.take import model_mismatch

TRAJECTORY_MARKERS = ("LWRA", "RWRA", "LANK")


def run_evaluation(
    files: list[Path],
    model_dir: str | None,
    method_names: list[str],
    missing: list[int],
    seeds: list[int],
    report_dir: Path,
    settings: dict | None = None,
    groups: list[str] | None = None,
    step=None,
) -> dict:
    """Read the test files as the model's marker set (refusing a file of another set, as ``fill``
    does), score and write the report. ``step(done, total, label)`` follows the fills."""
    _, marker_set = build_methods([], model_dir)
    takes = []
    for path in files:
        take = read_take(path, marker_set)
        if marker_set is not None and (reason := model_mismatch(take, marker_labels(path))):
            raise C3DError(f"{path}: {reason}")
        takes.append(take)
    return evaluate_takes(
        takes,
        model_dir,
        method_names,
        missing,
        seeds,
        report_dir,
        progress=None if step else _print_progress,
        settings=settings,
        groups=groups,
        step=step,
    )


def _print_progress(message: str) -> None:
    print(f"evaluate {message}", file=sys.stderr, flush=True)


def in_sample_takes(takes: list, meta: dict | None) -> list[dict]:
    """The test takes that are (by sha256) among the model's training files."""
    trained = {f.get("sha256") for f in (meta or {}).get("training_files", [])}
    return [{"name": t.name, "sha256": t.sha256} for t in takes if t.sha256 and t.sha256 in trained]


def evaluate_takes(
    takes: list,
    model_dir: str | None,
    method_names: list[str],
    missing: list[int],
    seeds: list[int],
    report_dir: Path,
    progress=None,
    settings: dict | None = None,
    groups: list[str] | None = None,
    step=None,
) -> dict:
    """Score the methods on in-memory takes and write the report; returns every number.
    ``settings`` maps a method name to its fill-time settings, ``groups`` the scenario groups
    to run (all by default)."""
    progress = progress or (lambda message: None)
    unknown = sorted(set(settings or {}) - set(method_names))
    if unknown:
        raise ValueError(f"settings given for method(s) not evaluated: {', '.join(unknown)}")
    methods, _ = build_methods(method_names, model_dir, settings)
    meta = read_metadata(model_dir) if model_dir else None
    results = evaluate(takes, methods, missing=missing, seeds=seeds, progress=progress, groups=groups, step=step)
    results["in_sample_takes"] = in_sample_takes(takes, meta)
    ours = next((n for n in ("adaptive", "liu2006", "global-pca", "trial-pca") if n in methods), method_names[0])
    if "liu2006" in methods:
        progress("per-stage timings")
        results["stage_ms_per_frame"] = stage_timings(takes, methods["liu2006"], missing)
    first = takes[0]
    n_case = min(10, first.n_markers) if 10 in missing or not missing else missing[len(missing) // 2]
    mask = window_gaps(first.n_frames, first.n_markers, n_case, round(first.frame_rate), seeds[0]) & first.observed
    gapped = first.with_missing(mask)
    results["per_frame_case"] = {
        "take": first.name,
        "n_missing": n_case,
        "seed": seeds[0],
        "frame_rate": first.frame_rate,
        "errors": {n: per_frame_error(first, m.fill(gapped).take.positions, mask).tolist() for n, m in methods.items()},
    }
    marker = next((m for m in TRAJECTORY_MARKERS if m in first.labels), first.labels[0])
    results["trajectory_case"] = trajectory_case(first, methods, marker)
    results["methods"] = method_names
    results["settings"] = {name: filler_settings(m) for name, m in methods.items()}
    results["missing"] = missing
    results["seeds"] = seeds
    results["test_takes"] = [
        {"name": t.name, "path": t.source_path, "sha256": t.sha256, "frames": t.n_frames} for t in takes
    ]
    if meta:
        results["model"] = {
            "path": str(model_dir),
            "training_files": meta["training_files"],
            "hyper_parameters": meta["hyper_parameters"],
            "summary": meta.get("summary", {}),
        }
    write_report(report_dir, results, method_names, ours)
    return results
