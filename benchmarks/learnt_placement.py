"""Can other subjects place a marker that a take never shows better than adaptive does?

    python benchmarks/learnt_placement.py [--scenario "5 x 10 s"] [--json out.json]

Leave-one-subject-out over gait_pig (2-4 s takes, so the long-gap scenarios hide their
markers for the whole take). For every marker the scenario hides for a whole take, a
placement learnt from the other subjects: the marker's mean position in the frame of three
partner markers (origin, z towards the second, y normal to the plane of the third), the three
chosen among the seven partners whose distance to it varies least within the training takes,
as the triple whose local position is most consistent over the training subjects (variance
between subjects plus within takes); placed in every frame of the held-out take from its own
partner samples. Printed per marker beside adaptive's fill of the same samples (its prior
trained without the subject, as in benchmarks/ablation.py) and the mean of the two, with the
RMS 3-D error in mm. It measures whether a never-seen marker has a better estimate than the
trained prior's; the scenario's best peer is the trained global PCA.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import trained_prior
from common import DATA

from mocap_core.evaluation.scoring import scenarios
from mocap_core.fillers.adaptive import AdaptiveFiller
from mocap_core.io.c3d import read_take
from mocap_core.markerset import PIG59

N_PARTNERS = 7
CACHE = Path("/tmp/mocap_fill_ablation_cache")


def frame_axes(positions: np.ndarray, refs) -> tuple[np.ndarray, np.ndarray]:
    """Origin (frames, 3) and axes (frames, 3, 3), one axis per row, of the frame of ``refs``."""
    origin = positions[:, refs[0]]
    z = positions[:, refs[1]] - origin
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, positions[:, refs[2]] - origin)
    y = y / np.linalg.norm(y, axis=1, keepdims=True)
    return origin, np.stack([np.cross(y, z), y, z], axis=1)


def local_position(positions: np.ndarray, marker: int, refs) -> np.ndarray:
    """(frames, 3) position of ``marker`` in the frame of ``refs`` (NaN where any is missing)."""
    origin, axes = frame_axes(positions, refs)
    return np.einsum("fij,fj->fi", axes, positions[:, marker] - origin)


def distance_variability(takes) -> np.ndarray:
    """(markers, markers) mean over ``takes`` of the within-take sd of each pair's distance."""
    total, count = 0.0, 0.0
    for take in takes:
        p = take.positions
        sd = np.nanstd(np.linalg.norm(p[:, :, None] - p[:, None], axis=3), axis=0)
        total = total + np.nan_to_num(sd)
        count = count + np.isfinite(sd)
    return np.where(count > 0, total / np.maximum(count, 1), np.inf)


def learnt_triple(train: dict, subject_of, marker: int, usable: np.ndarray, variability: np.ndarray):
    """(refs, mean local position) of the triple whose local position of ``marker`` is most
    consistent over the training takes ``train`` (name -> take)."""
    partners = [j for j in np.argsort(variability[marker]) if j != marker and usable[j]][:N_PARTNERS]
    best = None
    for refs in itertools.permutations(partners, 3):
        per_subject, within = defaultdict(list), []
        for name, take in train.items():
            local = local_position(take.positions, marker, refs)
            if np.isfinite(local).all(axis=1).sum() < 2:
                continue
            per_subject[subject_of(name)].append(np.nanmean(local, axis=0))
            within.append(np.nansum(np.nanvar(local, axis=0)))
        if len(per_subject) < 2:
            continue
        means = np.array([np.mean(v, axis=0) for v in per_subject.values()])
        score = np.var(means, axis=0, ddof=1).sum() + np.mean(within)
        if best is None or score < best[0]:
            best = (score, refs, means.mean(axis=0))
    return None if best is None else best[1:]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="5 x 10 s")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)  # frames where a partner is missing
    scenario = next(s for s in scenarios() if s.label == args.scenario)
    takes = {p.name: read_take(p, PIG59) for p in sorted((DATA / "gait_pig").glob("*.c3d"))}

    def subject_of(name: str) -> str:
        return name[:5]

    sums: dict = defaultdict(lambda: np.zeros(2))
    for subject in sorted({subject_of(n) for n in takes}):
        train = {n: t for n, t in takes.items() if subject_of(n) != subject}
        prior = trained_prior("gait_pig", subject, list(train.values()), CACHE)
        adaptive = AdaptiveFiller(prior_model=prior)
        variability = distance_variability(train.values())
        for name in (n for n in takes if subject_of(n) == subject):
            take = takes[name]
            mask = scenario.mask(take, 0)
            gapped = take.with_missing(mask)
            filled = adaptive.fill(gapped)
            usable = gapped.observed.mean(axis=0) > 0.9
            for marker in np.flatnonzero(~gapped.observed.any(axis=0) & take.observed.any(axis=0)):
                learnt = learnt_triple(train, subject_of, marker, usable, variability)
                if learnt is None:
                    continue
                refs, local = learnt
                origin, axes = frame_axes(gapped.positions, refs)
                placed = origin + local @ axes
                scored = mask[:, marker] & take.observed[:, marker] & filled.filled[:, marker]
                scored &= np.isfinite(placed).all(axis=1)
                truth, ours = take.positions[scored, marker], filled.take.positions[scored, marker]
                for method, estimate in (
                    ("learnt placement", placed[scored]),
                    ("adaptive", ours),
                    ("mean of the two", 0.5 * (placed[scored] + ours)),
                ):
                    for key in ((method, "all"), (method, PIG59.labels[marker])):
                        sums[key] += [((estimate - truth) ** 2).sum(), len(truth)]
    rows = defaultdict(dict)
    for (method, marker), (sum_sq, count) in sums.items():
        rows[marker][method] = round(float(np.sqrt(sum_sq / count)), 1)
    print(f"gait_pig, {args.scenario}, never-seen markers: LOSO RMS 3-D error, mm")
    print("| marker | learnt placement | adaptive | mean of the two |\n|---|---|---|---|")
    for marker, row in sorted(rows.items(), key=lambda kv: (kv[0] == "all", kv[0])):
        print(f"| {marker} | {row['learnt placement']} | {row['adaptive']} | {row['mean of the two']} |")
    if args.json:
        args.json.write_text(json.dumps({"scenario": args.scenario, "rmse_mm": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
