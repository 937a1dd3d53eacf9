"""Cache keys for Prefect tasks: the content of the Parquet files a task reads and the
parameters it is given (and only those), plus the task's source."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from prefect import task
from prefect.cache_policies import TASK_SOURCE, CacheKeyFnPolicy

from mocap_core.io.files import file_sha256
from pipelines import settings

# Parameters that name where a file is, not what it holds: the key uses the content instead.
_LOCATIONS = ("parquet_paths", "parquet_path", "model_dir")


def _content_key(_context, parameters: dict) -> str:
    paths = parameters.get("parquet_paths") or [parameters["parquet_path"]]
    digest = hashlib.sha256()
    for path in paths:
        digest.update(file_sha256(Path(path)).encode())
    if "model_dir" in parameters:  # a model is its arrays and metadata, wherever it lies
        for name in ("arrays.npz", "model.json"):
            digest.update(file_sha256(Path(parameters["model_dir"]) / name).encode())
    for key in sorted(parameters):
        if key not in _LOCATIONS:
            digest.update(f"{key}={json.dumps(parameters[key], sort_keys=True, default=str)}".encode())
    return digest.hexdigest()


CONTENT_CACHE = TASK_SOURCE + CacheKeyFnPolicy(cache_key_fn=_content_key)


def cached_task(**kwargs):
    """A task whose result is persisted and reused while its inputs' content is unchanged."""
    return task(cache_policy=CONTENT_CACHE, persist_result=True, result_storage=settings.results_dir(), **kwargs)


def subset(params: dict, keys: tuple[str, ...]) -> dict:
    """The parameters one stage depends on, so changing another leaves its cache valid."""
    return {k: v for k, v in params.items() if k in keys}
