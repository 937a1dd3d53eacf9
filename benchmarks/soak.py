"""Soak test: fill the same 10,000-frame take 200 times in one process; memory must not grow.

    python benchmarks/soak.py [--repeats 200] [--frames 10000] [--method adaptive]

Prints the resident set size (RSS) every 20 fills and the growth from fill 20 to the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, machine

from mocap_core import CMU41, LiuMcMillanFiller
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.evaluation.protocol import window_gaps
from mocap_core.io.c3d import read_take


def rss_mb() -> float:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * 4096 / 2**20


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--frames", type=int, default=10000)
    parser.add_argument("--method", default="adaptive", choices=("adaptive", "liu2006"))
    parser.add_argument("--json", default="")
    args = parser.parse_args()
    takes = {p.name: read_take(p, CMU41) for p in sorted((DATA / "cmu41").glob("*.c3d"))}
    model = LiuMcMillanFiller().fit([t for n, t in takes.items() if not n.startswith("85_")])
    filler = AdaptiveFiller(prior_model=model).fit() if args.method == "adaptive" else model
    source = takes["85_12.c3d"]
    reps = int(np.ceil(args.frames / source.n_frames))
    take = source.with_positions(np.concatenate([source.positions] * reps)[: args.frames])
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 10, 120, 0))
    samples = []
    t0 = time.perf_counter()
    for i in range(1, args.repeats + 1):
        filler.fill(gapped)
        if i % 20 == 0:
            samples.append((i, rss_mb()))
            print(f"fill {i:4d}: RSS {samples[-1][1]:.0f} MB", flush=True)
    seconds = time.perf_counter() - t0
    growth = samples[-1][1] - samples[0][1]
    print(
        f"{args.repeats} fills of {args.frames} frames ({args.method}) in {seconds:.0f} s "
        f"({args.repeats * args.frames / seconds:,.0f} frames/s); RSS growth from fill 20 to the end: "
        f"{growth:+.1f} MB ({machine()})"
    )
    if args.json:
        Path(args.json).write_text(json.dumps({"samples": samples, "growth_mb": growth, "seconds": seconds}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
