"""Fill throughput (frames/s) and peak memory against take length and missing markers.

    python benchmarks/fill_speed.py [--frames 1000,5000,20000,100000] [--missing 5,10,20] [--json out.json]
                                    [--set key=value ...]  (adaptive's parameters, as in `mocap-fill --set`)

Long takes are made by repeating the real take 85_12 (subject 85 is held out of training);
gaps follow the paper's protocol. Timings are in-process after loading, best of 3 runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, best_seconds, machine, timed_peak

from mocap_core import CMU41, LinearInterpolationFiller, LiuMcMillanFiller, SplineInterpolationFiller, Take
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.evaluation.protocol import window_gaps
from mocap_core.fillers.parameters import parse_assignments
from mocap_core.fillers.registry import check_settings
from mocap_core.io.c3d import read_take


def long_take(source: Take, n_frames: int) -> Take:
    reps = int(np.ceil(n_frames / source.n_frames))
    return source.with_positions(np.concatenate([source.positions] * reps)[:n_frames])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", default="1000,5000,20000,100000")
    parser.add_argument("--missing", default="5,10,20")
    parser.add_argument("--methods", default="adaptive,liu2006,global-pca,spline,linear")
    parser.add_argument("--json", default="")
    parser.add_argument("--set", action="append", default=[], help="adaptive parameter key=value")
    args = parser.parse_args()
    settings = check_settings("adaptive", parse_assignments(args.set, "--set"))
    takes = {p.name: read_take(p, CMU41) for p in sorted((DATA / "cmu41").glob("*.c3d"))}
    train = [t for n, t in takes.items() if not n.startswith("85_")]
    t0 = time.perf_counter()
    model = LiuMcMillanFiller().fit(train)
    print(f"trained on {sum(t.n_frames for t in train)} frames in {time.perf_counter() - t0:.2f} s ({machine()})")
    available = {
        "adaptive": AdaptiveFiller(prior_model=model, **settings).fit(),
        "liu2006": model,
        "global-pca": model.as_global_pca(),
        "spline": SplineInterpolationFiller().fit(),
        "linear": LinearInterpolationFiller().fit(),
    }
    methods = {name: available[name] for name in args.methods.split(",")}
    rows = []
    print("| frames | missing | method | frames/s | peak MB |")
    print("|---|---|---|---|---|")
    for n_missing in [int(x) for x in args.missing.split(",")]:
        for n_frames in [int(x) for x in args.frames.split(",")]:
            take = long_take(takes["85_12.c3d"], n_frames)
            gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, n_missing, 120, 0))
            for name, filler in methods.items():
                seconds = best_seconds(lambda f=filler, g=gapped: f.fill(g), 1 if n_frames > 20000 else 3)
                _, peak, _ = timed_peak(lambda f=filler, g=gapped: f.fill(g))
                row = {
                    "frames": n_frames,
                    "missing": n_missing,
                    "method": name,
                    "frames_per_s": n_frames / seconds,
                    "peak_mb": peak,
                }
                rows.append(row)
                print(f"| {n_frames} | {n_missing} | {name} | {row['frames_per_s']:,.0f} | {peak:.0f} |", flush=True)
    if args.json:
        out = {"machine": machine(), "adaptive_settings": settings, "rows": rows}
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
