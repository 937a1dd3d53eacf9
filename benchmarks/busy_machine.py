"""train, fill and evaluate on an idle and on a busy machine, for two checkouts side by side.

    python benchmarks/busy_machine.py --model MODEL_DIR --gapped TAKE.c3d [--before /path/to/other/checkout]
        [--rounds 3] [--json out.json]

Each command runs as ``mocap-fill`` in a fresh interpreter with PYTHONPATH set to the checkout.
"Busy" is a second process spinning on a core (``while True: pass``), as a second bulk worker
would be. The runs alternate (checkout, load) within every round so that the other load of a
shared machine falls on both alike; the table gives the median over rounds of the wall seconds
and of the CPU seconds of the command and its children (the spinner excluded). ``train`` is
``mocap-fill train`` on every cmu41 take (seconds of the fit as printed, and wall seconds),
``fill`` fills TAKE.c3d with ``--method adaptive`` and MODEL_DIR, ``evaluate`` scores adaptive
and trial-pca on cmu41 85_02 with 10 missing markers and seed 0.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, machine

HERE = Path(__file__).resolve().parents[1]
CLI = "import sys; from mocap_fill.cli import main; sys.exit(main())"


def commands(model: str, gapped: str, scratch: Path) -> dict[str, list[str]]:
    cmu = DATA / "cmu41"
    return {
        "train": ["train", str(cmu), "--out", str(scratch / "model")],
        "fill": ["fill", gapped, "--model", model, "--out", str(scratch / "filled")],
        "evaluate": [
            *("evaluate", str(cmu / "85_02.c3d"), "--model", model, "--methods", "adaptive,trial-pca"),
            *("--missing", "10", "--seeds", "0", "--report", str(scratch / "report")),
        ],
    }


def run(checkout: Path, args: list[str], cwd: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    t0, cpu0 = time.perf_counter(), _children_cpu_s()
    done = subprocess.run([sys.executable, "-c", CLI, *args], env=env, cwd=cwd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu_s() - cpu0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:2])} in {checkout} failed: {done.stderr.strip()[-500:]}")
    fit = re.search(r" in ([\d.]+) s:", done.stdout)
    return {"wall_s": wall, "cpu_s": cpu, **({"fit_s": float(fit.group(1))} if fit else {})}


def _children_cpu_s() -> float:
    """User and system CPU seconds of the waited-for children (the command and its workers)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def load_average() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0]) if Path("/proc/loadavg").exists() else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--gapped", required=True, help="a cmu41 take with gaps, to fill")
    parser.add_argument("--before", default="", help="the other checkout (default: none, this one only)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--commands", default="train,fill,evaluate")
    parser.add_argument("--json", default="")
    args = parser.parse_args()
    checkouts = {"after": HERE} | ({"before": Path(args.before).resolve()} if args.before else {})
    wanted = args.commands.split(",")
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for round_no in range(args.rounds):
            for load in ("idle", "busy"):
                spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if load == "busy" else None
                try:
                    order = list(checkouts.items())
                    for label, checkout in order if round_no % 2 == 0 else order[::-1]:
                        scratch = Path(tmp) / f"{label}-{load}-{round_no}"
                        scratch.mkdir()
                        for name in wanted:
                            row = {"round": round_no, "load": load, "checkout": label, "command": name}
                            row |= {"load_average": load_average()}
                            row |= run(checkout, commands(args.model, args.gapped, scratch)[name], Path(tmp))
                            runs.append(row)
                            print(json.dumps(row), flush=True)
                finally:
                    if spinner is not None:
                        spinner.kill()
                        spinner.wait()
    print(f"\n| command | load | {' | '.join(checkouts)} |  (median of {args.rounds}, {machine()})")
    print("|---|---|" + "---|" * len(checkouts))
    for name in wanted:
        for load in ("idle", "busy"):
            cells = []
            for label in checkouts:
                rows = [r for r in runs if (r["command"], r["load"], r["checkout"]) == (name, load, label)]
                wall = statistics.median(r["wall_s"] for r in rows)
                fit = [r["fit_s"] for r in rows if "fit_s" in r]
                cpu = statistics.median(r["cpu_s"] for r in rows)
                cells.append(f"{wall:.1f} s, CPU {cpu:.1f}" + (f" (fit {statistics.median(fit):.1f})" if fit else ""))
            print(f"| {name} | {load} | {' | '.join(cells)} |")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {"machine": machine(), "checkouts": {k: str(v) for k, v in checkouts.items()}, "runs": runs}, indent=1
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
