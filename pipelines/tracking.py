"""MLflow: runs, the pyfunc model and the registry's champion/challenger aliases, one
registered model per marker set (``mocap-fill-cmu41``, ``mocap-fill-pig59``, ...)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

import mocap_core
from pipelines import settings

EXPERIMENT = "mocap-fill"
REGISTERED_PREFIX = "mocap-fill-"
PRIMARY_METHOD = "adaptive"


def quiet_mlflow() -> None:
    """Below ``--verbose``, MLflow's own lines ('Successfully registered model ...', download bars) are kept back."""
    if os.environ.get("MOCAP_FILL_VERBOSITY", "1") != "2":
        os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
        from mlflow.utils.logging_utils import disable_logging

        disable_logging()


def start_experiment():
    import mlflow

    quiet_mlflow()

    if mlflow.get_experiment_by_name(EXPERIMENT) is None:
        mlflow.create_experiment(EXPERIMENT, artifact_location=settings.artifacts_uri())
    mlflow.set_experiment(EXPERIMENT)
    return mlflow


def flat_metrics(results: dict) -> dict[str, float]:
    """MLflow metric names from an evaluation result: rmse_mm.<method>.<group>.<scenario>, the
    group left out where it is the scenario's own name (S1, S2)."""
    out = {}
    for group, rows in results["scenarios"].items():
        for label, cells in rows.items():
            key = label.replace("=", "").replace(" ", "").replace(".", "p")
            for method, cell in cells.items():
                if np.isfinite(cell["rmse_mm"]):
                    name = key if key == group else f"{group}.{key}"
                    out[f"rmse_mm.{method}.{name}"] = cell["rmse_mm"]
    return out


def primary_score(results: dict) -> float:
    """Mean RMSE of the primary method over the protocol's N: the number champions are chosen by."""
    cells = results["scenarios"]["protocol"].values()
    return float(np.mean([c[PRIMARY_METHOD]["rmse_mm"] for c in cells]))


SERVING_PACKAGES = ("mlflow", "numpy", "scipy", "scikit-learn", "ezc3d", "pandas", "pyarrow")


def serving_requirements() -> list[str]:
    """The PyPI packages the logged model needs, pinned to the versions it was logged with."""
    from importlib import metadata

    return [f"{name}=={metadata.version(name)}" for name in SERVING_PACKAGES]


def registered_name(marker_set: str) -> str:
    """The registered model of one marker set: each set has its own champion."""
    return f"{REGISTERED_PREFIX}{marker_set}"


def marker_set_of(model_dir: str | Path) -> str:
    """The name of a model directory's marker set."""
    import json

    return json.loads((Path(model_dir) / "model.json").read_text())["marker_set"]["name"]


def registered_version_of(identity: str, marker_set: str) -> str | None:
    """The registered version holding the model with this identity, if any."""
    import mlflow
    from mlflow.exceptions import MlflowException

    try:
        versions = mlflow.MlflowClient().search_model_versions(f"name='{registered_name(marker_set)}'")
    except MlflowException:
        return None
    same = [v for v in versions if (v.tags or {}).get("model_identity") == identity]
    return str(min(int(v.version) for v in same)) if same else None


def log_model_version(model_dir: Path, run_id: str) -> tuple[str, bool]:
    """Log the model as an MLflow pyfunc in the current run and register it; returns the
    version and whether it was new. A model identical to a registered one (same arrays,
    hyper-parameters and marker set) is not registered twice: its version is returned."""
    import mlflow

    from mocap_core.io.model_store import model_identity

    identity = model_identity(model_dir)
    marker_set = marker_set_of(model_dir)
    existing = registered_version_of(identity, marker_set)
    if existing is not None:
        mlflow.set_tag("duplicate_of_version", existing)
        return existing, False
    mlflow.log_artifacts(str(model_dir), "mocap_model")  # plain files, for the fill flow to download
    example, signature = _example_and_signature(model_dir)
    info = mlflow.pyfunc.log_model(
        name="model",
        python_model=str(Path(__file__).with_name("pyfunc_model.py")),  # models from code: no pickle
        artifacts={"model_dir": str(model_dir)},
        # the package travels with the model (it is on no public index), so `mlflow models
        # serve` can build its environment from PyPI alone
        code_paths=[str(Path(mocap_core.__file__).resolve().parent)],
        pip_requirements=serving_requirements(),
        signature=signature,
        input_example=(example, {"frame_rate": 120.0}),
    )
    version = mlflow.register_model(info.model_uri, registered_name(marker_set), tags={"model_identity": identity})
    return str(version.version), True


def _example_and_signature(model_dir: Path):
    """A real input (the model's mean pose for six frames, one marker missing in two) and the
    signature inferred from it and its filled output, with the parameters predict accepts.
    The input columns are not enforced: a marker column read from Parquet is categorical,
    which MLflow's schema check refuses; ``predict`` checks the columns itself."""
    from mlflow.models import ModelSignature, infer_signature

    from mocap_core.fillers.registry import build_filler, fill_time_defaults
    from mocap_core.io.model_store import load_model
    from pipelines.pyfunc_model import filled_frame, take_from_frame

    model = load_model(model_dir)
    pose = model.body_space_.pose_prior.mean.reshape(-1, 3)
    labels = list(model.marker_set_.labels)
    rows = [(f, label, *xyz) for f in range(6) for label, xyz in zip(labels, pose, strict=True)]
    example = pd.DataFrame(rows, columns=["frame", "marker", "x", "y", "z"])
    example.loc[(example["marker"] == labels[-1]) & example["frame"].isin([2, 3]), ["x", "y", "z"]] = np.nan
    frames, take = take_from_frame(example, model.marker_set_, 120.0)
    output = filled_frame(frames, build_filler("adaptive", model).fill(take))
    # frame_rate 0 means "read it from the time_s column": MLflow fills in defaults, so a
    # non-zero default would be a silent frame rate.
    defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in fill_time_defaults("adaptive").items()}
    params = {"frame_rate": 0.0} | {k: v for k, v in defaults.items() if v is not None}  # names as a 1-D list
    inferred = infer_signature(example, output, params=params)
    return example, ModelSignature(inputs=None, outputs=inferred.outputs, params=inferred.params)


def champion_model_dir(marker_set: str) -> tuple[str, Path] | None:
    """(version, local model directory) of the marker set's current champion, or None."""
    import mlflow
    from mlflow.exceptions import MlflowException

    quiet_mlflow()
    client = mlflow.MlflowClient()
    try:
        version = client.get_model_version_by_alias(registered_name(marker_set), "champion")
    except MlflowException:
        return None
    local = Path(tempfile.mkdtemp(prefix="champion-"))
    path = mlflow.artifacts.download_artifacts(artifact_uri=f"runs:/{version.run_id}/mocap_model", dst_path=str(local))
    return str(version.version), Path(path)


def champions() -> dict[str, tuple[str, Path]]:
    """Every marker set's champion: {marker set: (version, local model directory)}."""
    import mlflow

    names = [m.name for m in mlflow.MlflowClient().search_registered_models()]
    sets = [n.removeprefix(REGISTERED_PREFIX) for n in names if n.startswith(REGISTERED_PREFIX)]
    return {s: found for s in sets if (found := champion_model_dir(s)) is not None}


def set_alias(marker_set: str, version: str, alias: str) -> None:
    import mlflow

    mlflow.MlflowClient().set_registered_model_alias(registered_name(marker_set), alias, version)
