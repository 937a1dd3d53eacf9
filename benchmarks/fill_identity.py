"""Held-out fills saved for a bit-for-bit comparison of two versions of the code.

    python benchmarks/fill_identity.py --out fills.npz [--cache DIR]     # fill and save
    python benchmarks/fill_identity.py --out new.npz --compare ref.npz  # fill, save and compare

Run it once with PYTHONPATH on the old checkout and once on the new one: a refactoring that
must not change the fills reports a max difference of 0 and equal NaN patterns. The fills:
adaptive (defaults, and without self-validation) on the cmu41 takes of subject 85 with a
model trained on the other cmu41 takes, and on two gait_pig takes of one subject with a model
trained on the other gait_pig subjects; gaps of the paper's protocol (N=10), of the long
scenario (3 markers x 5 s) and a never-seen marker (one marker removed for the whole take,
with N=5), fixed seeds. Trained models are cached as model directories under ``--cache``.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA

from mocap_core import CMU41, LiuMcMillanFiller
from mocap_core.evaluation.scoring import Scenario
from mocap_core.fillers.registry import build_filler
from mocap_core.io.c3d import read_take
from mocap_core.io.model_store import load_model, save_model
from mocap_core.markerset import PIG59

SCENARIOS = {
    "N=10": Scenario("protocol", "N=10", 10, 1.0),
    "3 x 5 s": Scenario("long", "3 x 5 s", 3, 5.0),
    "never seen + N=5": Scenario("protocol", "N=5", 5, 1.0),
}
VARIANTS = {"default": {}, "no self-validation": {"self_validation": "false"}}
SEED = 0
NEVER_SEEN_MARKER = 7  # removed for the whole take in "never seen + N=5"


def trained(name: str, train: list, cache: Path) -> LiuMcMillanFiller:
    """LiuMcMillanFiller(seed=0) on ``train``, cached under ``cache`` by the training files' hashes."""
    key = hashlib.sha256("".join(sorted(t.sha256 for t in train)).encode()).hexdigest()[:16]
    path = cache / f"{name}_{key}"
    if (path / "model.json").is_file():
        return load_model(path)
    model = LiuMcMillanFiller(seed=0).fit(train)
    save_model(model, path)
    return load_model(path)  # the same arrays whether trained now or read from the cache


def cases() -> list[tuple[str, object, list]]:
    """(dataset, model, held-out takes) for cmu41 subject 85 and one gait_pig subject."""
    out = []
    for data, marker_set, held in (("cmu41", CMU41, ("85_",)), ("gait_pig", PIG59, ("HC002",))):
        takes = {p.name: read_take(p, marker_set) for p in sorted((DATA / data).glob("*.c3d"))}
        train = [t for n, t in takes.items() if not n.startswith(held)]
        test = [t for n, t in takes.items() if n.startswith(held)][:2]
        out.append((data, train, test))
    return out


def fills(cache: Path) -> dict[str, np.ndarray]:
    arrays = {}
    for data, train, test in cases():
        model = trained(data, train, cache)
        for take in test:
            for label, scenario in SCENARIOS.items():
                mask = scenario.mask(take, SEED)
                if label.startswith("never seen"):
                    mask[:, NEVER_SEEN_MARKER] = True
                gapped = take.with_missing(mask & take.observed)
                for variant, settings in VARIANTS.items():
                    result = build_filler("adaptive", model, settings).fill(gapped)
                    key = f"{data}|{take.name}|{label}|{variant}"
                    arrays[f"{key}|positions"] = result.take.positions
                    arrays[f"{key}|std"] = result.std_mm
                    print(f"{key}: filled {int(result.filled.sum())}", flush=True)
    return arrays


def compare(new: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> bool:
    """Print the max abs difference of every array and whether its NaN pattern is equal."""
    same = set(new) == set(ref)
    if not same:
        print(f"keys differ: only new {sorted(set(new) - set(ref))}, only ref {sorted(set(ref) - set(new))}")
    worst = 0.0
    for key in sorted(set(new) & set(ref)):
        a, b = new[key], ref[key]
        nan_equal = a.shape == b.shape and bool(np.array_equal(np.isnan(a), np.isnan(b)))
        diff = float(np.nanmax(np.abs(a - b))) if nan_equal and np.isfinite(a).any() else 0.0
        worst = max(worst, diff)
        same = same and nan_equal and diff == 0.0
        if not nan_equal or diff:
            print(f"{key}: max abs diff {diff:.3g}, NaN pattern {'equal' if nan_equal else 'DIFFERENT'}")
    print(f"{len(ref)} arrays compared: max abs diff {worst:.3g}; {'IDENTICAL' if same else 'DIFFERENT'}")
    return same


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="the .npz the fills are written to")
    parser.add_argument("--compare", default="", help="a reference .npz to compare the fills with")
    parser.add_argument("--cache", default="/tmp/mocap_fill_identity_cache", help="trained models")
    args = parser.parse_args()
    t0 = time.perf_counter()
    arrays = fills(Path(args.cache))
    np.savez_compressed(args.out, **arrays)
    print(f"{len(arrays)} arrays written to {args.out} in {time.perf_counter() - t0:.0f} s")
    if args.compare:
        with np.load(args.compare) as ref:
            return 0 if compare(arrays, dict(ref)) else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
