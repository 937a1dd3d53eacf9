"""The demo: train on two bundled CMU takes, cut the paper's gaps into a third, fill, score."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mocap_core import CMU41, LiuMcMillanFiller
from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps
from mocap_core.fillers.registry import METHODS, build_filler
from mocap_core.io.c3d import read_take, write_filled_c3d
from mocap_core.io.model_store import save_model

SAMPLES = Path(__file__).resolve().parent / "samples"
TRAIN_FILES = ("02_05.c3d", "85_02.c3d")
TEST_FILE = "cmu_dribble_shoot_basketball.c3d"
MISSING = (5, 10)
OURS = "adaptive"


def run_demo(workdir: Path, seed: int = 0) -> dict[str, dict[int, float]]:
    workdir.mkdir(parents=True, exist_ok=True)
    train = [read_take(SAMPLES / name, CMU41) for name in TRAIN_FILES]
    truth = read_take(SAMPLES / TEST_FILE, CMU41)
    t0 = time.perf_counter()
    model = LiuMcMillanFiller(seed=seed).fit(train)
    print(
        f"trained liu2006 on {', '.join(TRAIN_FILES)} ({model.n_training_frames_} frames) in "
        f"{time.perf_counter() - t0:.1f} s: {model.n_segments_} segments, {model.n_local_models_} local models"
    )
    save_model(model, workdir / "model")
    methods = {name: build_filler(name, model) for name in METHODS}
    table: dict[str, dict[int, float]] = {name: {} for name in methods}
    filled_share: dict[str, dict[int, float]] = {name: {} for name in methods}
    on_common: dict[str, dict[int, tuple[float, float, float]]] = {name: {} for name in methods if name != OURS}
    for n in MISSING:
        removed = window_gaps(truth.n_frames, truth.n_markers, n, round(truth.frame_rate), seed) & truth.observed
        gapped = truth.with_missing(removed)
        estimates = {}
        for name, method in methods.items():
            result = method.fill(gapped)
            estimates[name] = result.take.positions
            table[name][n] = rmse_per_marker(truth.positions, result.take.positions, removed)
            filled_share[name][n] = float(result.filled[removed].mean())
            if name == OURS and n == MISSING[-1]:
                write_filled_c3d(SAMPLES / TEST_FILE, result.take, workdir / f"filled_{TEST_FILE}")
        for name in on_common:
            both = removed & ~np.isnan(estimates[name][..., 0]) & ~np.isnan(estimates[OURS][..., 0])
            on_common[name][n] = (
                rmse_per_marker(truth.positions, estimates[name], both),
                rmse_per_marker(truth.positions, estimates[OURS], both),
                float(both.sum() / removed.sum()),
            )
    print(f"\nRMSE in mm per missing marker on {TEST_FILE} (held out of training),")
    print("N markers missing, a new random set every second; each method is scored on the samples")
    print("it filled (in brackets where it left some missing, e.g. a marker hidden for the whole take):")
    print(f"{'method':<12}" + "".join(f"{'N=' + str(n):>16}" for n in MISSING))
    for name, row in table.items():
        share = filled_share[name]
        cells = [f"{row[n]:.1f}" + (f" ({share[n]:.0%})" if share[n] < 0.9995 else "") for n in MISSING]
        print(f"{name:<12}" + "".join(f"{cell:>16}" for cell in cells))
    print(f"\nThe same on the samples both the method and {OURS} filled (share of the missing samples):")
    print(f"{'method':<12}" + "".join(f"{'N=' + str(n) + ' method / ' + OURS:>30}" for n in MISSING))
    for name, row in on_common.items():
        cells = [f"{row[n][0]:.1f} / {row[n][1]:.1f} ({row[n][2]:.0%})" for n in MISSING]
        print(f"{name:<12}" + "".join(f"{cell:>30}" for cell in cells))
    print(f"\nmodel: {workdir / 'model'}   filled take (N={MISSING[-1]}): {workdir / ('filled_' + TEST_FILE)}")
    return table


def run_pipeline_demo(workdir: Path, seed: int = 0) -> dict:
    """The same job through the pipelines: Prefect flows with a local MLflow store in
    ``workdir``: ingest and train on the bundled manifest, then bulk-fill a gapped take."""
    import json

    from mocap_core.io.files import file_sha256
    from pipelines import settings

    settings.configure(workdir / "state")
    from pipelines.prefect_events import record_events_as_they_arrive, settle_prefect_events

    record_events_as_they_arrive()
    from pipelines import flows
    from pipelines.manifest import Entry, write_manifest

    entries = [
        Entry(Path(name).stem, subject, "bundled sample", name, file_sha256(SAMPLES / name), split, "cmu41")
        for name, subject, split in (
            ("02_05.c3d", "cmu-02", "train"),
            ("85_02.c3d", "cmu-85", "train"),
            (TEST_FILE, "cmu-basketball", "test"),
        )
    ]
    manifest = write_manifest(workdir / "samples_manifest.csv", entries, data_root=SAMPLES)
    trained = flows.train_flow([str(manifest)], str(workdir / "state" / "store"), missing=list(MISSING), seeds=[seed])
    print(
        f"pipeline: model version {trained['version']} is {trained['alias']} "
        f"(adaptive mean RMSE {trained['score']:.1f} mm on the test split), logged to MLflow"
    )
    inbox = workdir / "inbox"
    inbox.mkdir(exist_ok=True)
    truth = read_take(SAMPLES / TEST_FILE, CMU41)
    removed = window_gaps(truth.n_frames, truth.n_markers, MISSING[-1], round(truth.frame_rate), seed)
    write_filled_c3d(SAMPLES / TEST_FILE, truth.with_missing(removed & truth.observed), inbox / TEST_FILE)
    summary = flows.fill_flow(str(inbox), str(workdir / "outbox"))
    filled = read_take(workdir / "outbox" / TEST_FILE, CMU41)
    rmse = rmse_per_marker(truth.positions, filled.positions, removed & truth.observed)
    print(f"pipeline: bulk fill of {inbox} with the champion: {json.dumps(summary)}")
    print(f"pipeline: RMSE of the bulk-filled take against the original: {rmse:.1f} mm")
    settle_prefect_events()
    print(f"MLflow store: {workdir / 'state'} (mocap-fill ui --home {workdir / 'state'})")
    return summary
