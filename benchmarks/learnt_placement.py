"""Can other subjects place a marker that a take never shows? The learnt placement alone
(``kernels.placement``), and adaptive with and without it as a member.

    python benchmarks/learnt_placement.py [--data gait_pig|cmu41] [--scenario "5 x 10 s"]
                                          [--seeds 0,1,2] [--json out.json]

Leave-one-subject-out (gait_pig's takes last 2-4 s, so the long-gap scenarios hide their
markers for the whole take; on cmu41 only the 202-frame HDM_dg take has such markers at
1 x 2 s): every fold's prior and placements are trained without the subject (as in
benchmarks/ablation.py). For every marker the scenario hides for a whole take, the RMS 3-D
error (mm) over the samples every column estimates. Columns: the learnt placement, the same
without its similarity weights (every training take alike), adaptive without and with it,
and an oracle, "own placement": the placement learnt from the held-out take itself, truth
included, which is how far knowing where this subject wears the marker would go; and, where
every subject has more than one take (gait_pig), adaptive given the subject's other takes
(``for_subject``, ``mocap-fill fill --subject-take``, and a session's other takes in ``fill``
and the bulk flow; subjects from data_manifests/gait_pig.csv), which a lab has in its static
trial and the session's other trials. The scenario's best peer is the trained global PCA.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import trained_prior
from common import DATA, subject_of

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.members import members_without
from mocap_core.evaluation.scoring import scenarios
from mocap_core.fillers.parameters import parse_int_list
from mocap_core.io.c3d import read_take
from mocap_core.kernels.placement import fit_placements, place_unseen
from mocap_core.markerset import CMU41, PIG59

CACHE = "/tmp/mocap_fill_ablation_cache"  # benchmarks/ablation.py's default


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="gait_pig", choices=("gait_pig", "cmu41"))
    parser.add_argument("--scenario", default="5 x 10 s")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    scenario = next(s for s in scenarios() if s.label == args.scenario)
    marker_set, subject_key = (
        (PIG59, _manifest_subjects("gait_pig").get) if args.data == "gait_pig" else (CMU41, subject_of)
    )
    takes = {p.name: read_take(p, marker_set) for p in sorted((DATA / args.data).glob("*.c3d"))}
    seeds = parse_int_list(args.seeds)
    sums: dict = defaultdict(lambda: np.zeros(2))
    by_subject = defaultdict(list)
    for name, take in takes.items():
        by_subject[subject_key(name)].append((name, take))
    with_others = all(len(own) > 1 for own in by_subject.values())
    for subject, own in sorted(by_subject.items()):
        train = [t for n, t in takes.items() if subject_key(n) != subject]
        prior = trained_prior(args.data, subject, train, CACHE)
        placements = prior.body_space_.placements
        unweighted = dataclasses.replace(placements, take_local=None)
        fillers = {
            "adaptive without it": AdaptiveFiller(prior_model=prior, members=members_without("placement")).fit(),
            "adaptive": AdaptiveFiller(prior_model=prior).fit(),
        }
        for name, take in own:
            oracle = fit_placements([take])  # the held-out take's own placement, truth included
            others = [t for n, t in own if n != name]
            subject_filler = fillers["adaptive"].for_subject(others) if with_others else None
            for seed in seeds:
                mask = scenario.mask(take, seed)
                gapped = take.with_missing(mask)
                if (gapped.observed.any(axis=0) | ~take.observed.any(axis=0)).all():
                    continue  # no marker hidden for the whole take
                estimates = {
                    "learnt placement": place_unseen(gapped.positions, placements)[0],
                    "unweighted": place_unseen(gapped.positions, unweighted)[0],
                    "own placement (oracle)": place_unseen(gapped.positions, oracle)[0],
                }
                estimates |= {method: f.fill(gapped).take.positions for method, f in fillers.items()}
                if subject_filler is not None:
                    estimates["adaptive with the subject's other takes"] = subject_filler.fill(gapped).take.positions
                _add_errors(sums, take, gapped, mask, estimates, marker_set)
    rows: dict = defaultdict(dict)
    for (method, marker), (sum_sq, count) in sums.items():
        rows[marker][method] = round(float(np.sqrt(sum_sq / count)), 1) if count else None
    columns = ["learnt placement", "unweighted", "own placement (oracle)", *fillers]
    columns += ["adaptive with the subject's other takes"] if with_others else []
    print(f"{args.data}, {args.scenario}, seeds {args.seeds}, never-seen markers: LOSO RMS 3-D error, mm")
    print("| marker | " + " | ".join(columns) + " |\n" + "|---" * (len(columns) + 1) + "|")
    for marker, row in sorted(rows.items(), key=lambda kv: (kv[0] == "all", kv[0])):
        print(f"| {marker} | " + " | ".join(str(row[c]) for c in columns) + " |")
    if args.json:
        out = {"data": args.data, "scenario": args.scenario, "seeds": args.seeds, "rmse_mm": rows}
        args.json.write_text(json.dumps(out, indent=1))
    return 0


def _manifest_subjects(data: str) -> dict[str, str]:
    """{file name: subject} from data_manifests/<data>.csv."""
    import csv

    manifest = Path(__file__).resolve().parents[1] / "data_manifests" / f"{data}.csv"
    rows = csv.DictReader(line for line in manifest.read_text().splitlines() if not line.startswith("#"))
    return {Path(row["path"]).name: row["subject"] for row in rows}


def _add_errors(sums: dict, take, gapped, mask, estimates: dict, marker_set) -> None:
    """Add each estimate's squared 3-D errors and counts, per marker hidden for the whole take
    and over all of them, on the samples every estimate fills."""
    for marker in np.flatnonzero(~gapped.observed.any(axis=0) & take.observed.any(axis=0)):
        scored = mask[:, marker].copy()
        for estimate in estimates.values():
            scored &= np.isfinite(estimate[:, marker]).all(axis=1)
        truth = take.positions[scored, marker]
        for method, estimate in estimates.items():
            squared = ((estimate[scored, marker] - truth) ** 2).sum()
            for key in ((method, "all"), (method, marker_set.labels[marker])):
                sums[key] += [squared, len(truth)]


if __name__ == "__main__":
    raise SystemExit(main())
