"""Can other subjects place a marker that a take never shows? The learnt placement alone
(``kernels.placement``), and adaptive with and without it as a member.

    python benchmarks/learnt_placement.py [--scenario "5 x 10 s"] [--json out.json]

Leave-one-subject-out over gait_pig (2-4 s takes, so the long-gap scenarios hide their
markers for the whole take): every fold's prior and placements are trained without the
subject (as in benchmarks/ablation.py). For every marker the scenario hides for a whole take,
the RMS 3-D error (mm) over the samples all three estimate. The scenario's best peer is the
trained global PCA.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import trained_prior
from common import DATA

from mocap_core.evaluation.scoring import scenarios
from mocap_core.fillers.adaptive import AdaptiveFiller
from mocap_core.io.c3d import read_take
from mocap_core.kernels.placement import place_unseen
from mocap_core.markerset import PIG59

CACHE = "/tmp/mocap_fill_ablation_cache"  # benchmarks/ablation.py's default


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="5 x 10 s")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    scenario = next(s for s in scenarios() if s.label == args.scenario)
    takes = {p.name: read_take(p, PIG59) for p in sorted((DATA / "gait_pig").glob("*.c3d"))}
    sums: dict = defaultdict(lambda: np.zeros(2))
    for subject in sorted({name[:5] for name in takes}):
        prior = trained_prior("gait_pig", subject, [t for n, t in takes.items() if n[:5] != subject], CACHE)
        fillers = {
            "adaptive without it": AdaptiveFiller(prior_model=prior, placement_estimator=False),
            "adaptive": AdaptiveFiller(prior_model=prior),
        }
        for take in (t for n, t in takes.items() if n[:5] == subject):
            mask = scenario.mask(take, 0)
            gapped = take.with_missing(mask)
            estimates = {"learnt placement": place_unseen(gapped.positions, prior.body_space_.placements)[0]}
            estimates |= {name: f.fill(gapped).take.positions for name, f in fillers.items()}
            for marker in np.flatnonzero(~gapped.observed.any(axis=0) & take.observed.any(axis=0)):
                scored = mask[:, marker].copy()
                for estimate in estimates.values():
                    scored &= np.isfinite(estimate[:, marker]).all(axis=1)
                truth = take.positions[scored, marker]
                for method, estimate in estimates.items():
                    squared = ((estimate[scored, marker] - truth) ** 2).sum()
                    for key in ((method, "all"), (method, PIG59.labels[marker])):
                        sums[key] += [squared, len(truth)]
    rows: dict = defaultdict(dict)
    for (method, marker), (sum_sq, count) in sums.items():
        rows[marker][method] = round(float(np.sqrt(sum_sq / count)), 1) if count else None
    print(f"gait_pig, {args.scenario}, never-seen markers: LOSO RMS 3-D error, mm")
    print("| marker | learnt placement | adaptive without it | adaptive |\n|---|---|---|---|")
    for marker, row in sorted(rows.items(), key=lambda kv: (kv[0] == "all", kv[0])):
        print(f"| {marker} | {row['learnt placement']} | {row['adaptive without it']} | {row['adaptive']} |")
    if args.json:
        args.json.write_text(json.dumps({"scenario": args.scenario, "rmse_mm": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
