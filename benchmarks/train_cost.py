"""Training time and peak memory against training size.

    python benchmarks/train_cost.py [--sizes 2000,5000,10000,all,x2,x4] [--json out.json]

Sizes are frames taken from the start of the cmu41 takes in turn; ``all`` is every cmu41
take, and ``xK`` concatenates the whole set K times to show how the cost grows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, machine, timed_peak

from mocap_core import CMU41, LiuMcMillanFiller
from mocap_core.io.c3d import read_take


def subset(takes, n_frames):
    out, left = [], n_frames
    for take in takes:
        if left <= 0:
            break
        part = take.with_positions(take.positions[:left])
        out.append(part)
        left -= part.n_frames
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="2000,5000,10000,all,x2,x4")
    parser.add_argument("--json", default="")
    args = parser.parse_args()
    takes = [read_take(p, CMU41) for p in sorted((DATA / "cmu41").glob("*.c3d"))]
    rows = []
    print(f"| training frames | takes | seconds | peak MB | segments | local models |  ({machine()})")
    print("|---|---|---|---|---|---|")
    for size in args.sizes.split(","):
        if size == "all":
            chosen = takes
        elif size.startswith("x"):
            chosen = takes * int(size[1:])
        else:
            chosen = subset(takes, int(size))
        seconds, peak, model = timed_peak(lambda c=chosen: LiuMcMillanFiller().fit(c))
        frames = sum(t.n_frames for t in chosen)
        rows.append(
            {
                "frames": frames,
                "takes": len(chosen),
                "seconds": seconds,
                "peak_mb": peak,
                "segments": model.n_segments_,
                "local_models": model.n_local_models_,
            }
        )
        print(
            f"| {frames} | {len(chosen)} | {seconds:.2f} | {peak:.0f} | {model.n_segments_} | "
            f"{model.n_local_models_} |",
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
