"""Prefect tasks beside ``tracking``: log a training run to MLflow, and crown the new model
champion only if it beats the current champion on the same test takes."""

from __future__ import annotations

import json
from pathlib import Path

from prefect import get_run_logger, task

from pipelines import tracking


@task
def log_training_run(
    model_dir: str, report_dir: str, results: dict, manifests: list, counts: dict, timings: dict, fill_settings: dict
) -> tuple[str, str, bool]:
    """One MLflow run: hyper-parameters, fill settings, manifests, metrics, report, model.
    Returns (run id, registered version, whether that version is new)."""
    mlflow = tracking.start_experiment()
    with mlflow.start_run() as run:
        meta = json.loads((Path(model_dir) / "model.json").read_text())
        mlflow.log_params({f"hp.{k}": v for k, v in meta["hyper_parameters"].items()})
        for method, values in fill_settings.items():
            mlflow.log_params({f"fill.{method}.{k}": v for k, v in values.items()})
        mlflow.log_params(counts)
        for manifest in manifests:
            mlflow.log_param(f"manifest.{manifest.name}.sha256", manifest.sha256)
            mlflow.log_artifact(str(manifest.path), "manifests")
        mlflow.log_metrics(tracking.flat_metrics(results))
        mlflow.log_artifacts(report_dir, "report")  # report.md, results.json and the figures
        mlflow.log_metrics({f"time.{k}": v for k, v in timings.items()})
        mlflow.log_metric(f"score.{tracking.PRIMARY_METHOD}_mean_rmse_mm", tracking.primary_score(results))
        version, new = tracking.log_model_version(Path(model_dir), run.info.run_id)
        return run.info.run_id, version, new


@task
def promote(
    run_id: str,
    marker_set: str,
    version: str,
    new: bool,
    score: float,
    champion: tuple | None,
    champion_score: float | None,
) -> dict:
    """Set the champion or challenger alias and log the comparison in the run. A retrain that
    reproduced a registered model changes no alias."""
    mlflow = tracking.start_experiment()
    if not new:
        alias = "champion" if champion and champion[0] == version else "challenger"
    else:
        alias = "champion" if champion_score is None or score < champion_score else "challenger"
        tracking.set_alias(marker_set, version, alias)
    summary = {
        "run_id": run_id,
        "registered_model": tracking.registered_name(marker_set),
        "version": version,
        "new_version": new,
        "alias": alias,
        "score": score,
        "champion_score": champion_score,
    }
    with mlflow.start_run(run_id=run_id):
        if champion_score is not None:
            mlflow.log_metric("score.champion_mean_rmse_mm", champion_score)
        mlflow.set_tags({"alias": alias, "compared_with": champion[0] if champion else "none"})
        mlflow.log_dict(summary, "comparison.json")
    get_run_logger().info(
        "%s version %s is %s (score %.1f mm, champion %s)", marker_set, version, alias, score, champion_score
    )
    return summary
