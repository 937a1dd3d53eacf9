"""Where everything lives by default: one folder (``.mocap-fill/`` in the working directory,
or ``$MOCAP_FILL_HOME``). Call ``configure()`` before importing Prefect or MLflow: Prefect
reads its home when imported, and its server retries until it times out if that folder is
missing."""

from __future__ import annotations

import os
from pathlib import Path

HOME_ENV = "MOCAP_FILL_HOME"


def home() -> Path:
    return Path(os.environ.get(HOME_ENV, ".mocap-fill")).resolve()


def configure(folder: str | Path | None = None) -> Path:
    """Set local defaults for Prefect and MLflow; values already in the environment win."""
    root = Path(folder).resolve() if folder else home()
    os.environ[HOME_ENV] = str(root)
    for sub in ("prefect", "results", "mlartifacts", "cache"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    defaults = {
        "PREFECT_HOME": str(root / "prefect"),
        # The ephemeral server needs ~13 s on a fresh database here, over 120 s on a busy machine;
        # the default 20 s is tight.
        "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "300",
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_LOGGING_LEVEL": "WARNING",
        "MLFLOW_TRACKING_URI": f"sqlite:///{root / 'mlflow.db'}",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "DO_NOT_TRACK": "true",
    }
    for key, value in defaults.items():
        os.environ.setdefault(key, value)
    return root


def results_dir() -> Path:
    return home() / "results"


def artifacts_uri() -> str:
    return (home() / "mlartifacts").as_uri()


def cache_dir() -> Path:
    return home() / "cache"
