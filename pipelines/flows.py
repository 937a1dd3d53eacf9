"""Prefect flows: ingest takes to Parquet, train with cached stages, bulk fill, retrain.

Import ``pipelines.settings`` and call ``configure()`` before this module (the CLI does).
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from pathlib import Path

from prefect import flow, get_run_logger, task, unmapped
from prefect.cache_policies import TASK_SOURCE, CacheKeyFnPolicy
from prefect.task_runners import ThreadPoolTaskRunner

from mocap_core.fill_report import gap_report
from mocap_core.fillers.liu2006 import LiuMcMillanFiller
from mocap_core.io.c3d import C3DError, read_take
from mocap_core.io.files import atomic_write, file_sha256
from mocap_core.io.model_store import load_model, save_model
from mocap_core.io.parquet import write_result_parquet
from mocap_core.markerset import builtin_marker_set
from mocap_core.take import MIN_SEEN_MARKER_SHARE
from pipelines import settings, store, tracking
from pipelines.locking import folder_lock, remove_stale_parts
from pipelines.manifest import ManifestError, read_manifest, resolve_entry


def _content_key(_context, parameters: dict) -> str:
    """Cache key from the content of the Parquet files a task reads, not their paths."""
    paths = parameters.get("parquet_paths") or [parameters["parquet_path"]]
    digest = hashlib.sha256()
    for path in paths:
        digest.update(file_sha256(Path(path)).encode())
    for key in sorted(parameters):
        if key not in ("parquet_paths", "parquet_path"):
            digest.update(f"{key}={json.dumps(parameters[key], sort_keys=True, default=str)}".encode())
    return digest.hexdigest()


CONTENT_CACHE = TASK_SOURCE + CacheKeyFnPolicy(cache_key_fn=_content_key)


def _cached(**kwargs):
    return task(cache_policy=CONTENT_CACHE, persist_result=True, result_storage=settings.results_dir(), **kwargs)


# ---- ingest -----------------------------------------------------------------------------


@task
def ingest_take(entry, data_root: str | None, store_root: str, dataset: str) -> dict:
    """One manifest entry -> verified C3D -> Parquet; skipped when the source is unchanged."""
    target = store.take_file(Path(store_root), dataset, entry.subject, entry.take_id)
    if target.is_file() and store.stored_metadata(target).get("source_sha256") == entry.sha256:
        return {"take_id": entry.take_id, "status": "unchanged", "path": str(target)}
    source = resolve_entry(entry, Path(data_root) if data_root else None, settings.cache_dir())
    take = read_take(source, builtin_marker_set(entry.marker_set) if entry.marker_set == "cmu41" else None)
    store.write_take(take, target, take_id=entry.take_id, subject=entry.subject, dataset=dataset, split=entry.split)
    return {"take_id": entry.take_id, "status": "written", "path": str(target)}


@flow(name="mocap-fill-ingest")
def ingest_flow(manifest_path: str, store_root: str, data_root: str | None = None) -> list[dict]:
    manifest = read_manifest(manifest_path)
    root = data_root or (str(manifest.data_root) if manifest.data_root else None)
    futures = [ingest_take.submit(e, root, store_root, manifest.name) for e in manifest.entries]
    out = []
    for entry, future in zip(manifest.entries, futures, strict=True):
        try:
            out.append(future.result())
        except (ManifestError, C3DError, OSError) as exc:
            out.append({"take_id": entry.take_id, "status": "rejected", "reason": str(exc)})
    return out


# ---- train ------------------------------------------------------------------------------


@_cached()
def segment_task(parquet_path: str, params: dict) -> list[tuple[int, int]]:
    return LiuMcMillanFiller(**params).segment_take(store.read_take(Path(parquet_path)))


@_cached()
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


EVALUATED_METHODS = ["adaptive", "liu2006", "global-pca", "spline", "linear"]


@task
def evaluate_task(
    model_dir: str, parquet_paths: list[str], missing: list[int], seeds: list[int], report_dir: str
) -> dict:
    """The evaluation protocol on the test takes, with its report (tables and figures)."""
    from mocap_core.evaluation.runner import evaluate_takes

    takes = [store.read_take(Path(p)) for p in parquet_paths]
    return evaluate_takes(takes, model_dir, EVALUATED_METHODS, list(missing), list(seeds), Path(report_dir))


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
) -> dict:
    """Ingest, train (segmentation per take and the forest cached), evaluate on the test split,
    log everything to MLflow, register the model, and crown it champion only if it beats the
    current champion on the same test takes."""
    logger = get_run_logger()
    params = dict(params or {})
    manifests = [read_manifest(p) for p in manifest_paths]
    for path in manifest_paths:
        ingest_flow(path, store_root, data_root)
    names = [m.name for m in manifests]
    train_paths = _split_paths(Path(store_root), names, "train")
    test_paths = _split_paths(Path(store_root), names, "test")
    if not train_paths or not test_paths:
        raise ValueError("the manifests need takes in both the train and the test split")
    t0 = time.perf_counter()
    segments = [f.result() for f in segment_task.map(train_paths, params=unmapped(params))]
    t_segment = time.perf_counter() - t0
    forest = forest_task(train_paths, segments, params)
    t_forest = time.perf_counter() - t0 - t_segment
    out_dir = settings.home() / "models" / f"model-{int(time.time() * 1000)}"
    model_dir = assemble_task(train_paths, segments, forest, params, str(out_dir))
    report_dir = out_dir.with_name(out_dir.name + "-report")
    results = evaluate_task(model_dir, test_paths, list(missing), list(seeds), str(report_dir))
    score = tracking.primary_score(results)

    mlflow = tracking.start_experiment()
    with mlflow.start_run() as run:
        meta = json.loads((Path(model_dir) / "model.json").read_text())
        mlflow.log_params({f"hp.{k}": v for k, v in meta["hyper_parameters"].items()})
        mlflow.log_params({"train_takes": len(train_paths), "test_takes": len(test_paths)})
        for manifest in manifests:
            mlflow.log_param(f"manifest.{manifest.name}.sha256", manifest.sha256)
            mlflow.log_artifact(str(manifest.path), "manifests")
        mlflow.log_metrics(tracking.flat_metrics(results))
        mlflow.log_artifacts(str(report_dir), "report")  # report.md, results.json and the figures
        for stage, ms in (results.get("stage_ms_per_frame") or {}).get(f"N={missing[0]}", {}).items():
            mlflow.log_metric(f"time.liu2006.{stage}_ms_per_frame", ms)
        mlflow.log_metrics(
            {"score.adaptive_mean_rmse_mm": score, "time.segmentation_s": t_segment, "time.forest_s": t_forest}
        )
        version = tracking.log_model_version(Path(model_dir), run.info.run_id)
        champion = tracking.champion_model_dir()
        champion_score = None
        if champion is not None:
            champion_results = evaluate_task(
                str(champion[1]), test_paths, list(missing), list(seeds), str(report_dir) + "-champion"
            )
            champion_score = tracking.primary_score(champion_results)
            mlflow.log_metric("score.champion_mean_rmse_mm", champion_score)
        alias = "champion" if champion_score is None or score < champion_score else "challenger"
        tracking.set_alias(version, alias)
        mlflow.set_tags({"alias": alias, "compared_with": champion[0] if champion else "none"})
        summary = {
            "run_id": run.info.run_id,
            "version": version,
            "alias": alias,
            "score": score,
            "champion_score": champion_score,
            "model_dir": str(model_dir),
        }
        mlflow.log_dict(summary, "comparison.json")
    logger.warning("model version %s is %s (score %.1f mm, champion %s)", version, alias, score, champion_score)
    return summary


# ---- bulk fill --------------------------------------------------------------------------


@task
def fill_take_task(source: str, model_dir: str, model_version: str, outbox: str) -> dict:
    """Fill one take with the model; a take in another marker set than the model's is filled
    by trial-pca on its own markers instead (and the report says so)."""
    from mocap_core.fillers.adaptive import AdaptiveFiller
    from mocap_core.fillers.trial_pca import TrialPCAFiller
    from mocap_core.io.c3d import write_filled_c3d

    path, out = Path(source), Path(outbox)
    note = ""
    try:
        model = _model(model_dir, (Path(model_dir) / "model.json").stat().st_mtime_ns)
        take = read_take(path, model.marker_set_)
        if take.seen_marker_share >= MIN_SEEN_MARKER_SHARE:
            result = AdaptiveFiller(prior_model=model).fill(take)
        else:
            note = f"marker set differs from the model's {model.marker_set_.name!r}: filled by trial-pca"
            take = read_take(path)
            result = TrialPCAFiller().fill(take)
        write_filled_c3d(path, result.take, out / path.name)
        write_result_parquet(take, result, out / f"{path.stem}.parquet")
        report = gap_report(take, result) | {"model_version": model_version, "note": note}
    except (C3DError, ValueError, OSError) as exc:
        return {"file": path.name, "status": "rejected", "reason": str(exc)}
    text = json.dumps(report, indent=1)
    atomic_write(out / f"{path.stem}.fill.json", lambda tmp: tmp.write_text(text))  # written last: marks done
    return {
        "file": path.name,
        "status": "filled",
        "method": result.method,
        "filled": result.n_filled,
        "left": result.n_unfilled,
    }


@functools.lru_cache(maxsize=4)
def _model(model_dir: str, _written_ns: int):
    """Each worker process loads (and checks) a model once per version of its files."""
    return load_model(model_dir)


def _already_done(source: Path, outbox: Path, model_version: str) -> bool:
    report = outbox / f"{source.stem}.fill.json"
    if not report.is_file():
        return False
    try:
        data = json.loads(report.read_text())
    except json.JSONDecodeError:
        return False
    return data.get("model_version") == model_version and data.get("source_sha256") == file_sha256(source)


@flow(name="mocap-fill-bulk-fill", task_runner=ThreadPoolTaskRunner(max_workers=2))
def fill_flow(inbox: str, outbox: str, model_dir: str | None = None, lock_timeout_s: float = 60.0) -> dict:
    """Fill every take in ``inbox`` not yet filled by the current model; bad files are listed
    in ``outbox/rejected.json`` and never stop the batch; inputs are never modified. A second
    job on the same outbox waits up to ``lock_timeout_s`` for the first, then gives up."""
    with folder_lock(Path(outbox), timeout_s=lock_timeout_s):
        remove_stale_parts(Path(outbox))
        return _fill_batch(inbox, outbox, model_dir)


def _fill_batch(inbox: str, outbox: str, model_dir: str | None) -> dict:
    if model_dir is None:
        champion = tracking.champion_model_dir()
        if champion is None:
            raise ValueError("no champion model in the registry: train one first or pass --model")
        version, model_path = champion
    else:
        model_path = Path(model_dir)
        version = "dir:" + json.loads((model_path / "model.json").read_text())["files"]["arrays.npz"][:16]
    out = Path(outbox)
    out.mkdir(parents=True, exist_ok=True)
    sources = sorted(p for p in Path(inbox).rglob("*") if p.suffix.lower() == ".c3d" and p.is_file())
    todo = [p for p in sources if not _already_done(p, out, version)]
    futures = fill_take_task.map(
        [str(p) for p in todo],
        model_dir=unmapped(str(model_path)),
        model_version=unmapped(version),
        outbox=unmapped(str(out)),
    )
    records = [f.result() for f in futures]
    rejected = [r for r in records if r["status"] == "rejected"]
    summary = {
        "model_version": version,
        "inputs": len(sources),
        "skipped_done": len(sources) - len(todo),
        "filled": sum(r["status"] == "filled" for r in records),
        "rejected": rejected,
    }
    text = json.dumps(summary, indent=1)
    atomic_write(out / "rejected.json", lambda tmp: tmp.write_text(json.dumps(rejected, indent=1)))
    atomic_write(out / "batch.json", lambda tmp: tmp.write_text(text))
    return summary


# ---- retrain on new subjects ------------------------------------------------------------


@flow(name="mocap-fill-retrain")
def retrain_flow(
    training_inbox: str, manifest_paths: list[str], store_root: str, subject: str = "inbox", params: dict | None = None
) -> dict:
    """Takes dropped in ``training_inbox`` are added (as training takes of ``subject``) to the
    manifests' data, the model is retrained and compared with the champion."""
    inbox = Path(training_inbox)
    lines = ["take_id,subject,description,path,sha256,split,marker_set"]
    for path in sorted(p for p in inbox.rglob("*") if p.suffix.lower() == ".c3d"):
        lines.append(f"{path.stem},{subject},training inbox,{path.relative_to(inbox)},{file_sha256(path)},train,cmu41")
    if len(lines) == 1:
        raise ValueError(f"{inbox}: no .c3d takes to retrain with")
    manifest = settings.home() / "inbox_manifest.csv"
    text = "\n".join([f"# data_root: {inbox.resolve()}", *lines]) + "\n"
    atomic_write(manifest, lambda tmp: tmp.write_text(text))
    return train_flow([*manifest_paths, str(manifest)], store_root, params=params)
