"""The train flow (ingest, cached segmentation per take and forest, assembly, evaluation,
MLflow logging, champion/challenger promotion) and the retrain flow built on it."""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow, task, unmapped
from prefect.futures import as_completed

from mocap_core.fillers.liu2006 import LiuMcMillanFiller
from mocap_core.fillers.registry import check_settings
from mocap_core.io.files import file_sha256
from mocap_core.io.model_store import save_model
from mocap_fill.progress import progress
from pipelines import settings, store, tracking
from pipelines.caching import cached_task, subset
from pipelines.ingest import ingest_flow
from pipelines.manifest import Entry, read_manifest, write_manifest
from pipelines.promotion import log_training_run, promote

EVALUATED_METHODS = ["adaptive", "liu2006", "global-pca", "trial-pca", "kalman", "spline", "linear"]


@cached_task()
def segment_task(parquet_path: str, params: dict) -> list[tuple[int, int]]:
    return LiuMcMillanFiller(**params).segment_take(store.read_take(Path(parquet_path)))


@cached_task()
def forest_task(parquet_paths: list[str], segments: list, params: dict):
    model = LiuMcMillanFiller(**params)
    poses, labels = model.training_labels([store.read_take(Path(p)) for p in parquet_paths], segments)
    return model.fit_forest(poses, labels)


@task
def assemble_task(parquet_paths: list[str], segments: list, forest, params: dict, out_dir: str) -> str:
    takes = [store.read_take(Path(p)) for p in parquet_paths]
    model = LiuMcMillanFiller(**params).fit(takes, segments=segments, forest=forest)
    save_model(model, out_dir)
    return out_dir


@task
def evaluate_task(
    model_dir: str,
    parquet_paths: list[str],
    missing: list[int],
    seeds: list[int],
    report_dir: str,
    fill_settings: dict | None = None,
    methods: list[str] = tuple(EVALUATED_METHODS),
) -> dict:
    """The evaluation protocol on the test takes, with its report (tables and figures)."""
    from mocap_core.evaluation.runner import evaluate_takes

    takes = [store.read_take(Path(p)) for p in parquet_paths]
    return evaluate_takes(
        takes, model_dir, list(methods), list(missing), list(seeds), Path(report_dir), settings=fill_settings
    )


@cached_task()
def champion_score_task(
    model_dir: str,
    parquet_paths: list[str],
    missing: list[int],
    seeds: list[int],
    fill_settings: dict | None,
    methods: list[str] = tuple(EVALUATED_METHODS),
) -> float:
    """The champion's score on the test takes, cached on the model's and the takes' content:
    an unchanged champion on unchanged takes is not evaluated again."""
    import tempfile

    with tempfile.TemporaryDirectory() as report_dir:
        results = evaluate_task.fn(model_dir, parquet_paths, missing, seeds, report_dir, fill_settings, methods)
    return tracking.primary_score(results)


def _split_paths(store_root: Path, manifest_names: list[str], split: str) -> list[str]:
    paths = []
    for name in manifest_names:
        for path in sorted((store_root / f"dataset={name}").rglob("*.parquet")):
            if store.stored_metadata(path).get("split", "train") == split:
                paths.append(str(path))
    return paths


@flow(name="mocap-fill-train")
def train_flow(
    manifest_paths: list[str],
    store_root: str,
    params: dict | None = None,
    missing: list[int] = (5, 10),
    seeds: list[int] = (0,),
    data_root: str | None = None,
    fill_settings: dict | None = None,
    methods: list[str] = tuple(EVALUATED_METHODS),
) -> dict:
    """Ingest, train, evaluate on the test split, log to MLflow, register the model, and crown
    it champion only if it beats the current champion on the same test takes. ``params`` are
    liu2006 training hyper-parameters, ``fill_settings`` maps a method to its fill-time settings,
    ``methods`` are those evaluated (the champion is chosen by the primary method's score)."""
    from mocap_core.fillers.parameters import coerce_params

    params = coerce_params("liu2006 training", LiuMcMillanFiller().get_params(), params or {})
    fill_settings = {m: check_settings(m, s) for m, s in (fill_settings or {}).items()}
    manifests = [read_manifest(p) for p in manifest_paths]
    for path in manifest_paths:
        ingest_flow(path, store_root, data_root)
    names = [m.name for m in manifests]
    train_paths = _split_paths(Path(store_root), names, "train")
    test_paths = _split_paths(Path(store_root), names, "test")
    if not train_paths or not test_paths:
        raise ValueError("the manifests need takes in both the train and the test split")
    t0 = time.perf_counter()
    seg_params = subset(params, LiuMcMillanFiller.SEGMENTATION_PARAMS)
    futures = segment_task.map(train_paths, params=unmapped(seg_params))
    with progress("train: segment", len(futures), "takes") as step:
        for done, _ in enumerate(as_completed(futures), 1):
            step(done, len(futures), "")
    segments = [f.result() for f in futures]
    t_segment = time.perf_counter() - t0
    forest = forest_task(train_paths, segments, subset(params, LiuMcMillanFiller.FOREST_PARAMS))
    t_forest = time.perf_counter() - t0 - t_segment
    out_dir = settings.home() / "models" / f"model-{int(time.time() * 1000)}"
    model_dir = assemble_task(train_paths, segments, forest, params, str(out_dir))
    report_dir = out_dir.with_name(out_dir.name + "-report")
    results = evaluate_task(
        model_dir, test_paths, list(missing), list(seeds), str(report_dir), fill_settings, list(methods)
    )
    run_id, version, new = log_training_run(
        model_dir,
        str(report_dir),
        results,
        manifests,
        {"train_takes": len(train_paths), "test_takes": len(test_paths)},
        {"segmentation_s": t_segment, "forest_s": t_forest},
        results["settings"],
    )
    marker_set = tracking.marker_set_of(model_dir)
    champion = tracking.champion_model_dir(marker_set)
    champion_score = None
    if champion is not None:
        champion_score = champion_score_task(
            str(champion[1]), test_paths, list(missing), list(seeds), fill_settings, list(methods)
        )
    summary = promote(run_id, marker_set, version, new, tracking.primary_score(results), champion, champion_score)
    return summary | {"model_dir": str(model_dir)}


@flow(name="mocap-fill-retrain")
def retrain_flow(
    training_inbox: str,
    manifest_paths: list[str],
    store_root: str,
    subject: str = "inbox",
    params: dict | None = None,
    methods: list[str] = tuple(EVALUATED_METHODS),
) -> dict:
    """Takes dropped in ``training_inbox`` are added (as training takes of ``subject``) to the
    manifests' data, the model is retrained and compared with the champion."""
    inbox = Path(training_inbox)
    marker_set = read_manifest(manifest_paths[0]).entries[0].marker_set  # the new takes join that set
    entries = [
        Entry(
            path.stem, subject, "training inbox", str(path.relative_to(inbox)), file_sha256(path), "train", marker_set
        )
        for path in sorted(p for p in inbox.rglob("*") if p.suffix.lower() == ".c3d")
    ]
    if not entries:
        raise ValueError(f"{inbox}: no .c3d takes to retrain with")
    manifest = write_manifest(settings.home() / "inbox_manifest.csv", entries, data_root=inbox)
    return train_flow([*manifest_paths, str(manifest)], store_root, params=params, methods=list(methods))
