"""Model directories: arrays in an npz (loaded without pickle), JSON metadata with checksums.

Nothing in a model directory is ever executed: the forest is stored as its trees' arrays.
"""

from __future__ import annotations

import json
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from mocap_core.fillers.body_space import BodySpace
from mocap_core.fillers.global_pca import GlobalPCAFiller, linear_model_arrays, linear_model_from_arrays
from mocap_core.fillers.liu2006 import LiuMcMillanFiller
from mocap_core.io.files import atomic_write, file_sha256
from mocap_core.kernels.forest import ForestArrays
from mocap_core.markerset import MarkerSet

FORMAT_NAME = "mocap-fill-model"
FORMAT_VERSION = 2
METADATA_FILE = "model.json"
ARRAYS_FILE = "arrays.npz"
MODEL_CLASSES = {"liu2006": LiuMcMillanFiller, "global-pca": GlobalPCAFiller}


class ModelFileError(ValueError):
    """A model directory that cannot be loaded, with the reason."""


def _package_version() -> str:
    try:
        return metadata.version("mocap-fill")
    except metadata.PackageNotFoundError:
        return "unknown"


def _state_arrays(model: GlobalPCAFiller) -> dict[str, np.ndarray]:
    arrays = model.body_space_.to_arrays()
    arrays |= linear_model_arrays(model.global_model_, "global_")
    if isinstance(model, LiuMcMillanFiller):
        arrays["segment_lengths"] = model.segment_lengths_
        arrays["segment_cluster"] = model.segment_cluster_
        for i, local in enumerate(model.local_models_):
            arrays |= linear_model_arrays(local, f"local{i}_")
        arrays |= model.forest_.to_arrays("forest_")
    return arrays


def save_model(model: GlobalPCAFiller, directory: str | Path) -> Path:
    """Write ``model`` to ``directory``; the metadata file is written last, so a directory
    with a valid ``model.json`` always has the arrays it names."""
    if model.method not in MODEL_CLASSES or not hasattr(model, "global_model_"):
        raise ValueError("only fitted liu2006 or global-pca models can be saved")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays_path = directory / ARRAYS_FILE
    atomic_write(arrays_path, lambda tmp: np.savez_compressed(open(tmp, "wb"), **_state_arrays(model)))
    meta = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "method": model.method,
        "marker_set": model.marker_set_.to_dict(),
        "hyper_parameters": model.get_params(),
        "training_files": model.training_files_,
        "n_training_frames": model.n_training_frames_,
        "summary": {"global_components": model.global_model_.n_components}
        | (
            {"segments": model.n_segments_, "local_models": model.n_local_models_}
            if isinstance(model, LiuMcMillanFiller)
            else {}
        ),
        "files": {ARRAYS_FILE: file_sha256(arrays_path)},
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "mocap_fill_version": _package_version(),
    }
    text = json.dumps(meta, indent=2, sort_keys=True)
    atomic_write(directory / METADATA_FILE, lambda tmp: tmp.write_text(text))
    return directory


def read_metadata(directory: str | Path) -> dict:
    directory = Path(directory)
    path = directory / METADATA_FILE
    if not path.is_file():
        raise ModelFileError(f"{directory}: not a model directory (no {METADATA_FILE})")
    try:
        meta = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise ModelFileError(f"{path}: not a mocap-fill model")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: model format version {meta.get('format_version')!r}, this mocap-fill reads version "
            f"{FORMAT_VERSION}; retrain the model"
        )
    if meta.get("method") not in MODEL_CLASSES:
        raise ModelFileError(f"{path}: unknown model method {meta.get('method')!r}")
    return meta


def load_model(directory: str | Path) -> GlobalPCAFiller:
    """Load a model directory after checking its format version and file checksums."""
    directory = Path(directory)
    meta = read_metadata(directory)
    arrays_path = directory / ARRAYS_FILE
    expected = (meta.get("files") or {}).get(ARRAYS_FILE)
    if not arrays_path.is_file():
        raise ModelFileError(f"{arrays_path}: missing")
    if file_sha256(arrays_path) != expected:
        raise ModelFileError(f"{arrays_path}: checksum does not match {METADATA_FILE} (changed or truncated)")
    cls = MODEL_CLASSES[meta["method"]]
    try:
        params = cls().get_params()
        unknown = set(meta["hyper_parameters"]) - set(params)
        if unknown:
            raise ModelFileError(f"{directory}: unknown hyper-parameters {sorted(unknown)}")
        model = cls(**meta["hyper_parameters"])
        with np.load(arrays_path, allow_pickle=False) as arrays:
            _restore(model, arrays, meta)
    except ModelFileError:
        raise
    except (KeyError, ValueError, TypeError) as exc:
        raise ModelFileError(f"{directory}: model arrays are inconsistent ({exc})") from None
    return model


def _restore(model: GlobalPCAFiller, arrays, meta: dict) -> None:
    model.body_space_ = BodySpace.from_arrays(
        arrays,
        MarkerSet.from_dict(meta["marker_set"]),
        meta.get("training_files", []),
        int(meta.get("n_training_frames", 0)),
    )
    model.global_model_ = linear_model_from_arrays(arrays, "global_")
    dim = model.body_space_.dimension
    if model.global_model_.mean.shape != (dim,) or model.global_model_.components.shape[1] != dim:
        raise ModelFileError("global model does not match the marker set")
    if isinstance(model, LiuMcMillanFiller):
        model.segment_lengths_ = np.asarray(arrays["segment_lengths"])
        model.segment_cluster_ = np.asarray(arrays["segment_cluster"])
        n_local = int(model.segment_cluster_.max()) + 1 if model.segment_cluster_.size else 0
        model.local_models_ = [linear_model_from_arrays(arrays, f"local{i}_") for i in range(n_local)]
        model.forest_ = ForestArrays.from_arrays(arrays, "forest_")
        if model.forest_.classes.max() >= n_local or model.forest_.feature.max() >= dim:
            raise ModelFileError("forest does not match the local models or the marker set")
