"""Leave-one-subject-out comparison of every method and of the adaptive filler's parts.

    python benchmarks/ablation.py [--missing 5,8,10,15,20] [--seeds 0] [--json out.json] [--variants a,b]

For each subject of ../shared/data/cmu41, models are trained on the other subjects only and
the subject's takes are filled under every scenario of ``mocap_core.evaluation.scoring``; errors are
pooled over all held-out takes. Prints one table per scenario group.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, machine, subject_of

from mocap_core import CMU41, LiuMcMillanFiller, SplineInterpolationFiller
from mocap_core.evaluation.scoring import evaluate
from mocap_core.fillers.adaptive import AdaptiveFiller
from mocap_core.fillers.trial_pca import TrialPCAFiller
from mocap_core.io.c3d import read_take

VARIANTS = {
    "prior only": dict(use_take_statistics=False, border_correction=False, short_gap_s=0.0),
    "+ take statistics": dict(border_correction=False, short_gap_s=0.0),
    "+ border continuity": dict(short_gap_s=0.0),
    "adaptive": {},
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--missing", default="5,8,10,15,20")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--baselines", default="trial-pca,global-pca,liu2006,spline")
    parser.add_argument("--set", action="append", default=[], help="adaptive parameter key=value")
    parser.add_argument("--json", default="")
    args = parser.parse_args()
    extra = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
    missing = [int(x) for x in args.missing.split(",")]
    seeds = [int(x) for x in args.seeds.split(",")]
    takes = {p.name: read_take(p, CMU41) for p in sorted((DATA / "cmu41").glob("*.c3d"))}
    folds = defaultdict(list)
    for name in takes:
        folds[subject_of(name)].append(name)
    pooled: dict = defaultdict(lambda: defaultdict(lambda: [0.0, 0, 0]))
    calibration: dict = defaultdict(lambda: [0, 0, 0])
    order: list[str] = []
    for subject, held in sorted(folds.items()):
        train = [t for n, t in takes.items() if n not in held]
        liu = LiuMcMillanFiller().fit(train)
        methods = {}
        for name in filter(None, args.baselines.split(",")):
            methods[name] = {
                "trial-pca": TrialPCAFiller,
                "spline": SplineInterpolationFiller,
                "global-pca": liu.as_global_pca,
                "liu2006": lambda m=liu: m,
            }[name]()
        for variant in args.variants.split(","):
            methods[variant] = AdaptiveFiller(prior_model=liu, **(VARIANTS[variant] | extra))
        order = list(methods)
        res = evaluate(
            [takes[n] for n in held],
            methods,
            missing=missing,
            seeds=seeds,
            progress=lambda msg, s=subject: print(f"{s} {msg}", file=sys.stderr, flush=True),
        )
        for group, rows in res["scenarios"].items():
            for label, cells in rows.items():
                for method, cell in cells.items():
                    if "calibration" in cell and method == "adaptive":
                        for i, v in enumerate(cell["calibration"]["counts"]):
                            calibration[f"{group}/{label}"][i] += v
                    acc = pooled[(group, label)][method]
                    acc[0] += sum(cell["sum_sq_per_seed"])
                    acc[1] += sum(cell["filled_per_seed"])
                    acc[2] += sum(cell["scored_per_seed"])
    table = {
        f"{g}/{lab}": {
            m: {"rmse_mm": float(np.sqrt(v[0] / v[1])) if v[1] else None, "filled_share": v[1] / v[2] if v[2] else None}
            for m, v in cells.items()
        }
        for (g, lab), cells in pooled.items()
    }
    labels = list(table)
    print(f"LOSO over {len(folds)} subjects, RMSE mm per missing marker ({machine()})")
    print("| method | " + " | ".join(labels) + " |")
    print("|---" * (len(labels) + 1) + "|")
    for method in order:
        cells = []
        for lab in labels:
            c = table[lab][method]
            text = "n/a" if c["rmse_mm"] is None else f"{c['rmse_mm']:.1f}"
            if c["filled_share"] is not None and c["filled_share"] < 0.9995:
                text += f" ({c['filled_share']:.0%})"
            cells.append(text)
        print(f"| {method} | " + " | ".join(cells) + " |")
    if calibration:
        print("\nadaptive: share of filled coordinates within 1 and 2 estimated standard deviations")
        print("| scenario | within 1 sd | within 2 sd |")
        print("|---|---|---|")
        for label, (w1, w2, count) in calibration.items():
            print(f"| {label} | {w1 / count:.1%} | {w2 / count:.1%} |")
        total = [sum(v[i] for v in calibration.values()) for i in range(3)]
        print(f"| all | {total[0] / total[2]:.1%} | {total[1] / total[2]:.1%} |")
    if args.json:
        out = {
            "machine": machine(),
            "table": table,
            "calibration": {
                k: {"within_1_std": v[0] / v[2], "within_2_std": v[1] / v[2]} for k, v in calibration.items()
            },
        }
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
