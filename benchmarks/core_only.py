"""Proof that mocap_core stands alone: in an environment without Prefect, MLflow and Dask,
import it, train on a bundled take, fill another under the paper's protocol with every method,
and write a C3D; fails if any orchestration package is importable or gets imported.

    python benchmarks/core_only.py
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from pathlib import Path

SAMPLES = Path(__file__).resolve().parents[1] / "mocap_fill" / "samples"
ORCHESTRATION = ("prefect", "mlflow", "dask", "distributed", "prefect_dask")


def main() -> int:
    present = [name for name in ORCHESTRATION if importlib.util.find_spec(name) is not None]
    if present:
        print(f"core_only: this environment has {', '.join(present)}; run it in one without", file=sys.stderr)
        return 2
    from mocap_core import CMU41, LiuMcMillanFiller, read_take, write_filled_c3d
    from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps
    from mocap_core.fillers.registry import METHODS, build_filler

    model = LiuMcMillanFiller().fit([read_take(SAMPLES / "02_05.c3d", CMU41)])
    truth = read_take(SAMPLES / "85_02.c3d", CMU41)
    removed = window_gaps(truth.n_frames, truth.n_markers, 5, round(truth.frame_rate), 0) & truth.observed
    gapped = truth.with_missing(removed)
    for name in METHODS:
        result = build_filler(name, model).fill(gapped)
        print(f"core_only: {name:<12} RMSE {rmse_per_marker(truth.positions, result.take.positions, removed):7.1f} mm")
    with tempfile.TemporaryDirectory() as out:
        write_filled_c3d(SAMPLES / "85_02.c3d", result.take, Path(out) / "85_02.c3d")
    leaked = sorted({m.split(".")[0] for m in sys.modules} & {*ORCHESTRATION, "pipelines", "mocap_fill"})
    if leaked:
        print(f"core_only: mocap_core imported {', '.join(leaked)}", file=sys.stderr)
        return 1
    print("core_only: mocap_core ran without orchestration packages")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
