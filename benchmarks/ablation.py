"""Leave-one-subject-out comparison of every method and of the adaptive filler's parts.

    python benchmarks/ablation.py [--data cmu41|gait_pig] [--missing 5,8,10,15,20] [--seeds 0]
                                  [--json out.json] [--variants a,b] [--subjects k]
                                  [--scenarios noisy,jump,sparse]

For each subject of ../shared/data/<data> (cmu41: CMU 41-marker set, subject from the file name;
gait_pig: the 59 Plug-in-Gait markers, subject = the first 5 characters of the name), models
are trained on the other subjects only (LiuMcMillanFiller, which is also the adaptive filler's
prior model) and the subject's takes are filled under every scenario of
``mocap_core.evaluation.scoring``; errors are pooled over all held-out takes. ``--subjects k``
keeps every k-th subject (for quick iterations; final numbers use all); ``--scenarios`` keeps
those scenario groups (default all). Prints one table with every method and scenario (RMSE over
all removed samples), the same over the samples of markers the gapped take shows ("seen") and
over the never-seen ones, the largest error of any filled sample, and the calibration of every
method that reports a std.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, machine, subject_of

from mocap_core import CMU41, LiuMcMillanFiller
from mocap_core.adaptive.members import MEMBER_NAMES, members_without
from mocap_core.evaluation.scoring import SCENARIO_GROUPS, SUBSETS, evaluate, matched_ratio
from mocap_core.fillers.parameters import parse_assignments, parse_int_list
from mocap_core.fillers.registry import build_filler, check_settings
from mocap_core.io.c3d import read_take
from mocap_core.io.model_store import load_model, save_model
from mocap_core.kernels.placement import fit_placements
from mocap_core.markerset import PIG59


def _members(*names: str) -> str:
    """``members`` in the text form of ``--set`` (checked by the parameter channel)."""
    return ",".join(names)


# each part alone on top of the trained prior's Gaussian
_BASE = dict(
    members=_members("gaussian"),
    use_take_statistics=False,
    border_correction=False,
    short_gap_s=0.0,
    border_offset_s=0.0,
)
VARIANTS = {
    "prior only": _BASE,
    "take statistics alone": _BASE | dict(use_take_statistics=True),
    "border continuity alone": _BASE | dict(border_correction=True),
    "short-gap spline alone": _BASE | dict(short_gap_s=0.1),
    "rigid bridging alone": _BASE | dict(members=_members("gaussian", "rigid"), self_validation=False),
    **{
        f"{name} + self-validation alone": _BASE | dict(members=_members("gaussian", name)) for name in MEMBER_NAMES[1:]
    },
    "border offsets alone": _BASE | dict(border_offset_s=0.25),
    # the full filler without one part
    **{f"no {name}": dict(members=_members(*members_without(name))) for name in MEMBER_NAMES[1:]},
    "no affine or take-pca": dict(members=_members(*members_without("affine", "take-pca"))),
    "no gap probes": dict(gap_probes=False),
    "no spread guide": dict(spread_guide=False),
    "no robust gap weights": dict(robust_gap_weights=False),
    "no self-validation": dict(self_validation=False),
    "no error guides": dict(error_guides=False),
    "no border offsets": dict(border_offset_s=0.0),
    "adaptive": {},
}


def trained_prior(data: str, subject: str, train: list, cache: str) -> LiuMcMillanFiller:
    """LiuMcMillanFiller trained on ``train``; saved as a model directory under ``cache``
    (keyed by the training files' hashes; loaded without pickle) so that repeated LOSO runs
    train each fold once."""
    key = hashlib.sha256("".join(sorted(t.sha256 for t in train)).encode()).hexdigest()[:16]
    path = Path(cache) / f"liu_{data}_{subject}_{key}" if cache else None
    if path is not None and (path / "model.json").is_file():
        model = load_model(path)
        # placements fitted again (they take seconds), so a cached fold follows the placement code
        model.body_space_ = dataclasses.replace(model.body_space_, placements=fit_placements(train))
        return model
    model = LiuMcMillanFiller(seed=0).fit(train)
    if path is not None:
        save_model(model, path)
    return model


def _pooled_cell(subsets: dict) -> dict:
    """RMSE, share filled and largest error over all removed samples, and the same under ``seen``
    and ``never_seen``."""

    def summary(v: list) -> dict:
        return {
            "rmse_mm": float(np.sqrt(v[0] / v[1])) if v[1] else None,
            "filled_share": v[1] / v[2] if v[2] else None,
            "max_error_mm": float(v[3]) if v[1] else None,
            "scored_samples": v[2],
        }

    return summary(subsets["all"]) | {subset: summary(subsets[subset]) for subset in SUBSETS}


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", default="cmu41", choices=("cmu41", "gait_pig"))
    parser.add_argument("--subjects", type=int, default=1, help="keep every k-th subject")
    parser.add_argument("--missing", default="5,8,10,15,20")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--baselines", default="trial-pca,kalman,global-pca,liu2006,spline")
    parser.add_argument("--set", action="append", default=[], help="adaptive parameter key=value")
    parser.add_argument("--json", default="")
    parser.add_argument("--cache", default="/tmp/mocap_fill_ablation_cache", help="trained priors ('' = none)")
    parser.add_argument("--scenarios", default=",".join(SCENARIO_GROUPS), help="scenario groups to run")
    parser.add_argument("--train-only", action="store_true", help="train (and cache) the priors, no evaluation")
    args = parser.parse_args()
    extra = check_settings("adaptive", parse_assignments(args.set, "--set"))
    missing = parse_int_list(args.missing)
    seeds = parse_int_list(args.seeds)
    marker_set, subject = (CMU41, subject_of) if args.data == "cmu41" else (PIG59, lambda name: name[:5])
    takes = {p.name: read_take(p, marker_set) for p in sorted((DATA / args.data).glob("*.c3d"))}
    folds = defaultdict(list)
    for name in takes:
        folds[subject(name)].append(name)
    n_subjects = len(folds)
    folds = dict(sorted(folds.items())[:: args.subjects])
    groups = [g for g in args.scenarios.split(",") if g]
    # (group, label) -> method -> subset -> sum sq, filled, scored, largest error
    pooled: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(lambda: [0.0, 0, 0, 0.0])))
    calibration: dict = defaultdict(lambda: [0, 0, 0])
    common: dict = defaultdict(lambda: [0.0, 0])  # (scenario, method, other): sum sq, count on shared samples
    order: list[str] = []
    seconds: dict = defaultdict(float)
    for subject, held in sorted(folds.items()):
        train = [t for n, t in takes.items() if n not in held]
        liu = trained_prior(args.data, subject, train, args.cache)
        print(f"{subject}: prior trained", file=sys.stderr, flush=True)
        if args.train_only:
            continue
        methods = {}
        for name in filter(None, args.baselines.split(",")):
            methods[name] = build_filler(name, liu)
        for variant in args.variants.split(","):
            methods[variant] = build_filler("adaptive", liu, VARIANTS[variant] | extra)
        order = list(methods)
        res = evaluate(
            [takes[n] for n in held],
            methods,
            missing=missing,
            seeds=seeds,
            groups=groups,
            progress=lambda msg, s=subject: print(f"{s} {msg}", file=sys.stderr, flush=True),
        )
        for method, value in res["fill_seconds"].items():
            seconds[method] += value
        for group, rows in res["scenarios"].items():
            for label, cells in rows.items():
                for method, cell in cells.items():
                    if "calibration" in cell:
                        for i, v in enumerate(cell["calibration"]["counts"]):
                            calibration[(method, f"{group}/{label}")][i] += v
                    for other, c in cell.get("on_common", {}).items():
                        shared = common[(f"{group}/{label}", method, other)]
                        shared[0] += sum(c["sum_sq_per_seed"])
                        shared[1] += sum(c["count_per_seed"])
                    for subset, part in (("all", cell), *((s, cell[s]) for s in SUBSETS)):
                        acc = pooled[(group, label)][method][subset]
                        acc[0] += sum(part["sum_sq_per_seed"])
                        acc[1] += sum(part["filled_per_seed"])
                        acc[2] += sum(part["scored_per_seed"])
                        acc[3] = max(acc[3], np.nan_to_num(part["max_error_mm"]))
    table = {
        f"{g}/{lab}": {m: _pooled_cell(subsets) for m, subsets in cells.items()} for (g, lab), cells in pooled.items()
    }
    for (label, method, other), (sum_sq, count) in common.items():  # pooled over folds, in evaluate's form
        shared = {"sum_sq_per_seed": [sum_sq], "count_per_seed": [count]}
        table[label][method].setdefault("on_common", {})[other] = shared
    labels = list(table)
    print(
        f"{args.data}: LOSO over {len(folds)} of {n_subjects} subjects, seeds {args.seeds}, "
        f"RMSE mm per missing marker ({machine()})"
    )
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
    for subset in SUBSETS:
        print(f"\nthe same over the {subset.replace('_', '-')} samples only (largest error of a filled sample after /)")
        print("| method | " + " | ".join(labels) + " |")
        print("|---" * (len(labels) + 1) + "|")
        for method in order:
            cells = [table[lab][method][subset] for lab in labels]
            print(
                f"| {method} | " + " | ".join(f"{_mm(c['rmse_mm'])} / {_mm(c['max_error_mm'])}" for c in cells) + " |"
            )
    if "adaptive" in order and len(order) > 1:
        print("\nadaptive / each other method on the samples both fill (max over the peers, then each)")
        peers = [m for m in order if m != "adaptive" and m not in VARIANTS]
        rows = {m: [matched_ratio(table[lab], "adaptive", m) for lab in labels] for m in peers}
        columns = [[r[i] for r in rows.values() if np.isfinite(r[i])] for i in range(len(labels))]
        worst = [max(c, default=float("nan")) for c in columns]
        for name, values in [("worst peer", worst), *rows.items()]:
            print(f"| {name} | " + " | ".join("n/a" if not np.isfinite(v) else f"{v:.2f}" for v in values) + " |")
    print("\nfill time, s (all scenarios and folds): " + ", ".join(f"{m} {seconds[m]:.1f}" for m in order))
    calibrated = [m for m in order if any(k[0] == m for k in calibration)]
    if calibrated:
        print("\nshare of filled coordinates within 1 / 2 estimated standard deviations (target 68 / 95 %)")
        print("| method | " + " | ".join(labels) + " |")
        print("|---" * (len(labels) + 1) + "|")
        for method in calibrated:
            cells = []
            for lab in labels:
                w1, w2, count = calibration.get((method, lab), (0, 0, 0))
                cells.append(f"{w1 / count:.0%} / {w2 / count:.0%}" if count else "n/a")
            print(f"| {method} | " + " | ".join(cells) + " |")
    if args.json:
        out = {
            "machine": machine(),
            "table": table,
            "data": args.data,
            "subjects": sorted(folds),
            "seeds": seeds,
            "scenario_groups": groups,
            "methods": order,
            "calibration": {
                f"{m}|{k}": {"within_1_std": v[0] / v[2], "within_2_std": v[1] / v[2]}
                for (m, k), v in calibration.items()
                if v[2]
            },
        }
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
