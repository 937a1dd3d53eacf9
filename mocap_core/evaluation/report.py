"""The evaluation report: report.md (tables, then figures, then protocol and versions),
results.json (every number) and PNG figures."""

from __future__ import annotations

import json
import platform
from importlib import metadata
from pathlib import Path

import numpy as np

from mocap_core.evaluation.coverage import coverage_table
from mocap_core.evaluation.report_tables import largest_table, matched_table, rmse_table, subset_table
from mocap_core.io.files import atomic_write


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "machine": f"{platform.machine()} {platform.system()}"}
    for package in ("mocap-fill", "numpy", "scipy", "scikit-learn", "ezc3d", "matplotlib"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


# Interpolating baselines: their errors are an order of magnitude above the others', so they
# must not set a figure's y-scale (their bars or lines are clipped at the top, values written).
BASELINES = ("spline", "linear")


def _y_top(values_by_method: dict[str, np.ndarray]) -> float | None:
    """The top of the y-axis: 15 % above the largest finite value of the methods other than the
    baselines, or None (matplotlib's own scale) when only baselines are shown."""
    kept = [np.asarray(v, dtype=float) for m, v in values_by_method.items() if m not in BASELINES]
    finite = np.concatenate([v[np.isfinite(v)] for v in kept]) if kept else np.array([])
    return float(finite.max()) * 1.15 if finite.size and finite.max() > 0 else None


def _plot_rmse(results: dict, methods: list[str], path: Path) -> tuple[float, float]:
    """The protocol's bars per method; returns the y-axis range drawn."""
    import matplotlib.pyplot as plt

    rows = results["scenarios"]["protocol"]
    labels = list(rows)
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for i, method in enumerate(methods):
        means = [rows[lab][method]["rmse_mm"] for lab in labels]
        spread = [rows[lab][method]["rmse_std_mm"] for lab in labels]
        ax.bar(
            np.arange(len(labels)) + (i - (len(methods) - 1) / 2) * width,
            means,
            width,
            yerr=spread,
            capsize=2,
            label=method,
        )
    top = _y_top({m: [rows[lab][m]["rmse_mm"] + rows[lab][m]["rmse_std_mm"] for lab in labels] for m in methods})
    if top is not None:
        ax.set_ylim(0, top)
        for i, method in enumerate(methods):
            for j, lab in enumerate(labels):
                value = rows[lab][method]["rmse_mm"]
                if np.isfinite(value) and value > top:  # clipped: the value is written at the top
                    x = j + (i - (len(methods) - 1) / 2) * width
                    ax.text(x, top * 0.98, f"{value:.0f}", ha="center", va="top", rotation=90, fontsize=7)
    ax.set_xticks(np.arange(len(labels)), labels)
    ax.set_xlabel("markers missing (new random set every second)")
    ax.set_ylabel("RMSE per missing marker (mm)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return ax.get_ylim()


def _plot_per_frame(case: dict, path: Path) -> tuple[float, float]:
    """Each method's error along the take; returns the y-axis range drawn."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6))
    for method, errors in case["errors"].items():
        ax.plot(np.arange(len(errors)) / case["frame_rate"], errors, lw=0.9, label=method)
    kept = {
        m: np.nanpercentile(np.asarray(e, dtype=float), 99)
        for m, e in case["errors"].items()
        if np.isfinite(np.asarray(e, dtype=float)).any()
    }
    top = _y_top({m: np.array([v]) for m, v in kept.items()})
    if top is not None:
        ax.set_ylim(0, top)  # the baselines' lines run off the top
    ax.set_xlabel("time (s)")
    ax.set_ylabel("RMSE of removed markers (mm)")
    ax.set_title(f"{case['take']}, N={case['n_missing']} missing, seed {case['seed']}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return ax.get_ylim()


def _plot_trajectory(case: dict, ours: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    truth = np.asarray(case["truth"])
    removed = np.asarray(case["removed"])
    t = np.arange(len(truth)) / case["frame_rate"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for axis, ax in enumerate(axes):
        ax.plot(t, truth[:, axis], color="black", lw=1.2, label="original")
        for method, style in (("spline", "--"), (ours, "-")):
            if method in case["estimates"]:
                est = np.asarray(case["estimates"][method], dtype=float)[:, axis]
                ax.plot(t, np.where(removed, est, np.nan), style, lw=1.2, label=method)
        ax.fill_between(t, 0, 1, where=removed, color="grey", alpha=0.15, transform=ax.get_xaxis_transform())
        shown = truth[:, axis]
        if ours in case["estimates"]:
            shown = np.concatenate([shown, np.asarray(case["estimates"][ours], dtype=float)[removed, axis]])
        low, high = np.nanmin(shown), np.nanmax(shown)
        if np.isfinite(low) and np.isfinite(high):
            margin = 0.1 * max(high - low, 1.0)
            ax.set_ylim(low - margin, high + margin)  # the truth and ours set the scale, not the spline
        ax.set_ylabel(f"{'xyz'[axis]} (mm)")
    axes[0].set_title(f"{case['marker']} in {case['take']}: gaps (shaded) at the start and in the middle")
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(directory: Path, results: dict, methods: list[str], ours: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    directory.mkdir(parents=True, exist_ok=True)
    results = dict(results, versions=_versions())
    if "protocol" in results["scenarios"]:
        _plot_rmse(results, methods, directory / "rmse_vs_missing.png")
    _plot_per_frame(results["per_frame_case"], directory / "per_frame_error.png")
    _plot_trajectory(results["trajectory_case"], ours, directory / "trajectory.png")
    text = json.dumps(results, indent=1, allow_nan=True)
    atomic_write(directory / "results.json", lambda tmp: tmp.write_text(text))

    sc = results["scenarios"]
    md = ["# mocap-fill evaluation", ""]
    if results.get("in_sample_takes"):
        names = ", ".join(t["name"] for t in results["in_sample_takes"])
        md += [
            f"**Warning:** test take(s) {names} were among the model's training files (same sha256): "
            "their scores are in-sample, not a test of new takes.",
            "",
        ]
    md += [
        "## RMSE under the paper's protocol",
        "",
        "RMSE in mm per missing marker, mean ± spread (standard deviation) over seeds.",
        "",
    ]
    if "protocol" in sc:
        md += rmse_table(sc["protocol"], methods)
    else:
        md += ["Not run (see the scenarios chosen)."]
    others = {
        label: cells for group in ("S1", "S2", "long", "single", "short") for label, cells in sc.get(group, {}).items()
    }
    if others:
        md += ["", "## Spline scenarios, long gaps, one 2-s gap per marker and short gaps", ""]
        md += rmse_table(others, methods)
    real = {label: cells for group in ("noisy", "jump", "sparse") for label, cells in sc.get(group, {}).items()}
    if real:
        md += [
            "",
            "## Real gaps: noisy borders, a jump, long takes with few gaps",
            "",
            "Noisy borders: the 3 observed samples on each side of every gap drift by a ramp up to 10 or 40 mm "
            "(one random direction per gap), scored against the clean truth. Jump: the take's second half moved "
            "by 1 m. Sparse: takes of at least 20 s, 5 markers each with one 2-s gap, 3 draws per seed.",
            "",
        ]
        md += rmse_table(real, methods)
    rows = {label: cells for group in sc.values() for label, cells in group.items()}
    md += [
        "",
        "## Seen and never-seen markers",
        "",
        "RMSE in mm over the samples of markers the gapped take shows at least once (seen) / over the samples of "
        "markers it never shows (never seen; '-' where there are none). The tables above pool both.",
        "",
        *subset_table(rows, methods),
        "",
        "## Largest error of a filled sample (mm)",
        "",
        *largest_table(rows, methods),
    ]
    if ours in methods and len(methods) > 1:
        md += [
            "",
            f"## {ours} against each method on the samples both fill",
            "",
            f"RMSE of {ours} over the other method's RMSE, both over the same samples (the ones both filled), "
            "pooled over seeds: below 1, ours is better. A method that leaves the hardest samples unfilled gets "
            "no credit for it here.",
            "",
        ]
        md += matched_table(sc, methods, ours)
    coverage = coverage_table(sc, ours)
    if coverage:
        md += ["", f"## Coverage of {ours}'s uncertainty", ""]
        md += ["Share of per-axis errors within one `std_mm` (target 68 %) and of 3-D errors within `r95_mm` "]
        md += ["(target 95 %), pooled over seeds and takes.", "", *coverage]
    if results.get("stage_ms_per_frame"):
        md += [
            "",
            "## Time per stage (liu2006, ms per frame, as in the paper's Table 1)",
            "",
            "| N | global estimate | classification | local estimate | total |",
            "|---|---|---|---|---|",
        ]
        for label, t in results["stage_ms_per_frame"].items():
            md.append(
                f"| {label} | {t['global_estimate']:.4f} | {t['classification']:.4f} | "
                f"{t['local_estimate']:.4f} | {t['total']:.4f} |"
            )
    md += [
        "",
        "## Figures",
        "",
        *(["![RMSE against markers missing](rmse_vs_missing.png)", ""] if "protocol" in sc else []),
        "![Per-frame error along one take](per_frame_error.png)",
        "",
        "![One marker's trajectory in gaps](trajectory.png)",
        "",
    ]
    md += [
        "## Protocol",
        "",
        "- Ground truth is each take's own observed samples; samples missing in the original are never scored.",
        "- Paper protocol: the take is cut into 1-second windows; in each window a fresh random set of N markers "
        "is missing for the whole window. RMSE per missing marker = sqrt(mean over scored (frame, marker) of the "
        "squared 3-D error), pooled over the test takes for each seed; mean and spread over seeds.",
        "- S1: 8 markers, set changing every second, first and last second complete. "
        "S2: the same with gaps also at the start and end.",
        "- Long gaps: 1, 3 and 5 markers missing continuously for 2, 5 and 10 s (a new set per period).",
        "- Noisy borders and the jump use the gaps of the protocol at N=5 (the same gaps for a given seed); "
        "sparse leaves out takes shorter than 20 s.",
        "- Every method fills exactly the same gapped takes. A method that leaves samples unfilled is scored "
        "on what it filled, and the share filled is shown.",
        f"- Seeds: {results['seeds']}. Test takes:",
        "",
    ]
    md += [f"  - `{t['name']}` ({t['frames']} frames, sha256 `{t['sha256'][:16]}…`)" for t in results["test_takes"]]
    if results.get("model"):
        md += [
            "",
            f"Model: `{results['model']['path']}`, trained on "
            f"{', '.join(f['name'] for f in results['model']['training_files'])}.",
        ]
    md += ["", "Versions: " + ", ".join(f"{k} {v}" for k, v in results["versions"].items()), ""]
    atomic_write(directory / "report.md", lambda tmp: tmp.write_text("\n".join(md)))
    return directory / "report.md"
