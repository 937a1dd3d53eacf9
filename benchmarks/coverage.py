"""Coverage of the adaptive filler's uncertainty, leave-one-subject-out.

    python benchmarks/coverage.py [--data cmu41|gait_pig] [--missing 5,10,20] [--groups protocol,long]
                                  [--seeds 0] [--subjects k] [--out benchmarks/results/coverage_<data>.json]

For each subject of ``data_manifests/<data>.csv`` (its ``subject`` column), the prior is trained
on the other subjects' takes (``ablation.trained_prior``, cached) and the subject's takes are
filled under the scenarios of ``mocap_core.evaluation.scoring``. Per scenario, pooled over folds,
seeds and takes: the share of per-axis errors within one ``std_mm`` (target 68 +- 5 %) and of
3-D errors within ``r95_mm`` (target 95 +- 3 %).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import trained_prior
from common import DATA, machine

from mocap_core import CMU41
from mocap_core.evaluation.scoring import evaluate
from mocap_core.fillers.parameters import parse_int_list
from mocap_core.fillers.registry import build_filler
from mocap_core.io.c3d import read_take
from mocap_core.markerset import PIG59

MANIFESTS = Path(__file__).resolve().parents[1] / "data_manifests"
TARGETS = {"within_1_std_axis": (0.68, 0.05), "within_r95_3d": (0.95, 0.03)}


def subjects_of(data: str) -> dict[str, list[str]]:
    """Take file names per subject, from the manifest's ``subject`` column."""
    lines = [line for line in (MANIFESTS / f"{data}.csv").read_text().splitlines() if not line.startswith("#")]
    folds: dict[str, list[str]] = defaultdict(list)
    for row in csv.DictReader(lines):
        folds[row["subject"]].append(row["path"])
    return dict(sorted(folds.items()))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default="cmu41", choices=("cmu41", "gait_pig"))
    parser.add_argument("--missing", default="5,10,20")
    parser.add_argument("--groups", default="protocol,long", help="scenario groups (scoring.SCENARIO_GROUPS)")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--subjects", type=int, default=1, help="keep every k-th subject")
    parser.add_argument("--n-jobs", type=int, default=1)
    parser.add_argument("--cache", default="/tmp/mocap_fill_ablation_cache", help="trained priors ('' = none)")
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    marker_set = CMU41 if args.data == "cmu41" else PIG59
    folds = dict(list(subjects_of(args.data).items())[:: args.subjects])
    takes = {p.name: read_take(p, marker_set) for p in sorted((DATA / args.data).glob("*.c3d"))}
    counts: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0, 0])  # within 1 std, coordinates, within r95, samples
    t0 = time.perf_counter()
    for subject, held in folds.items():
        train = [take for name, take in takes.items() if name not in held]
        prior = trained_prior(args.data, subject, train, args.cache)
        adaptive = build_filler("adaptive", prior)
        result = evaluate(
            [takes[name] for name in held],
            {"adaptive": adaptive},
            missing=parse_int_list(args.missing),
            seeds=parse_int_list(args.seeds),
            n_jobs=args.n_jobs,
            groups=args.groups.split(","),
        )
        for group, rows in result["scenarios"].items():
            for label, cells in rows.items():
                cell = cells["adaptive"]
                if "coverage" in cell:
                    acc = counts[f"{group}/{label}"]
                    for i, value in enumerate(cell["coverage"]["counts"]):
                        acc[i] += value
        print(f"{subject}: {len(held)} takes scored ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    table = {
        label: {"within_1_std_axis": w1 / n1, "within_r95_3d": w95 / n95, "samples": n95}
        for label, (w1, n1, w95, n95) in counts.items()
        if n1 and n95
    }
    print(f"{args.data}: LOSO over {len(folds)} subjects, seeds {args.seeds} ({machine()})")
    print("| scenario | per axis within 1 std | 3-D within r95 | samples |\n|---|---|---|---|")
    for label, row in table.items():
        marks = [
            f"{100 * row[key]:.1f} %" + ("" if abs(row[key] - target) <= tol else " (!)")
            for key, (target, tol) in TARGETS.items()
        ]
        print(f"| {label} | {marks[0]} | {marks[1]} | {row['samples']} |")
    out = Path(args.out or Path(__file__).resolve().parent / "results" / f"coverage_{args.data}.json")
    record = {
        "machine": machine(),
        "data": args.data,
        "subjects": list(folds),
        "missing": args.missing,
        "groups": args.groups,
        "seeds": args.seeds,
        "targets": {key: {"share": t, "tolerance": tol} for key, (t, tol) in TARGETS.items()},
        "coverage": table,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    out.write_text(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
