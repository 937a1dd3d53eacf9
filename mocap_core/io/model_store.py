"""Model directories: arrays in an npz (loaded without pickle), JSON metadata with checksums.

Nothing in a model directory is ever executed: the forest is stored as its trees' arrays.
Loading checks, cheapest first: file sizes, the JSON's own checksum (``content_sha256``,
over everything else in it, so an edited label list is refused), its schema, the arrays'
checksum, each array's declared size, then every array's shape against the marker set and
its values for being finite. Every message names the model directory.
"""

from __future__ import annotations

import hashlib
import json
import re
import time
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np

from mocap_core.fillers.body_space import BodySpace
from mocap_core.fillers.global_pca import GlobalPCAFiller, linear_model_arrays, linear_model_from_arrays
from mocap_core.fillers.liu2006 import LiuMcMillanFiller
from mocap_core.fillers.parameters import coerce_params
from mocap_core.io.files import atomic_write, file_sha256
from mocap_core.kernels.forest import ForestArrays
from mocap_core.kernels.subspace import LinearModel
from mocap_core.markerset import MarkerSet

FORMAT_NAME = "mocap-fill-model"
FORMAT_VERSION = 3
METADATA_FILE = "model.json"
ARRAYS_FILE = "arrays.npz"
MODEL_CLASSES = {"liu2006": LiuMcMillanFiller, "global-pca": GlobalPCAFiller}
MAX_METADATA_BYTES = 16 * 2**20
MAX_ARRAYS_BYTES = 2 * 2**30  # far above any real model (cmu41: a few MB), far below memory
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


class ModelFileError(ValueError):
    """A model directory that cannot be loaded, with the reason."""


def _package_version() -> str:
    try:
        return metadata.version("mocap-fill")
    except metadata.PackageNotFoundError:
        return "unknown"


def _content_sha256(meta: dict) -> str:
    body = {k: v for k, v in meta.items() if k != "content_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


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
    arrays = _state_arrays(model)
    atomic_write(arrays_path, lambda tmp: np.savez_compressed(str(tmp), **arrays))  # tmp ends in .npz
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
    meta["content_sha256"] = _content_sha256(meta)
    text = json.dumps(meta, indent=2, sort_keys=True)
    atomic_write(directory / METADATA_FILE, lambda tmp: tmp.write_text(text))
    return directory


def model_identity(directory: str | Path) -> str:
    """What makes two model directories the same model, whenever and wherever they were
    written: the arrays' values, the hyper-parameters and the marker set."""
    meta = read_metadata(directory)
    digest = hashlib.sha256()
    digest.update(json.dumps([meta["method"], meta["marker_set"], meta["hyper_parameters"]], sort_keys=True).encode())
    with np.load(Path(directory) / ARRAYS_FILE, allow_pickle=False) as arrays:
        for name in sorted(arrays.files):
            value = np.ascontiguousarray(arrays[name])
            digest.update(f"{name}|{value.dtype.str}|{value.shape}".encode())
            digest.update(value.tobytes())
    return digest.hexdigest()


def read_metadata(directory: str | Path) -> dict:
    """The checked metadata of a model directory."""
    directory = Path(directory)
    path = directory / METADATA_FILE
    if not path.is_file():
        raise ModelFileError(f"{directory}: not a model directory (no {METADATA_FILE})")
    if path.stat().st_size > MAX_METADATA_BYTES:
        raise ModelFileError(f"{path}: {path.stat().st_size} bytes, too large for model metadata")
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
    if meta.get("content_sha256") != _content_sha256(meta):
        raise ModelFileError(f"{path}: content checksum does not match (the file was edited or damaged)")
    try:
        _check_schema(meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    return meta


def _check_schema(meta: dict) -> None:
    if meta.get("method") not in MODEL_CLASSES:
        raise ValueError(f"unknown model method {meta.get('method')!r}")
    labels = meta["marker_set"]["labels"]
    if not isinstance(labels, list) or not all(isinstance(x, str) and x for x in labels):
        raise ValueError("marker_set.labels must be a list of non-empty strings")
    MarkerSet.from_dict(meta["marker_set"])  # duplicates, empty
    if not isinstance(meta["hyper_parameters"], dict):
        raise ValueError("hyper_parameters must be an object")
    cls = MODEL_CLASSES[meta["method"]]
    coerce_params(f"{meta['method']} hyper-parameters", cls().get_params(), meta["hyper_parameters"])
    if not isinstance(meta["training_files"], list) or not all(isinstance(t, dict) for t in meta["training_files"]):
        raise ValueError("training_files must be a list of objects")
    frames = meta["n_training_frames"]
    if not isinstance(frames, int) or isinstance(frames, bool) or frames < 0:
        raise ValueError("n_training_frames must be a non-negative integer")
    digest = (meta.get("files") or {}).get(ARRAYS_FILE)
    if not isinstance(digest, str) or not _HEX64.match(digest):
        raise ValueError(f"files.{ARRAYS_FILE} must be a sha256")


def load_model(directory: str | Path) -> GlobalPCAFiller:
    """Load a model directory after every check in the module docstring."""
    directory = Path(directory)
    meta = read_metadata(directory)
    arrays_path = directory / ARRAYS_FILE
    if not arrays_path.is_file():
        raise ModelFileError(f"{directory}: {ARRAYS_FILE} is missing")
    if arrays_path.stat().st_size > MAX_ARRAYS_BYTES:
        raise ModelFileError(f"{directory}: {ARRAYS_FILE} is {arrays_path.stat().st_size} bytes, too large for a model")
    if file_sha256(arrays_path) != meta["files"][ARRAYS_FILE]:
        raise ModelFileError(
            f"{directory}: {ARRAYS_FILE} checksum does not match {METADATA_FILE} (changed or truncated)"
        )
    _check_declared_sizes(directory, arrays_path)
    cls = MODEL_CLASSES[meta["method"]]
    params = coerce_params(meta["method"], cls().get_params(), meta["hyper_parameters"])
    model = cls(**params)
    try:
        with np.load(arrays_path, allow_pickle=False) as arrays:
            _restore(model, arrays, meta)
    except ModelFileError as exc:
        raise ModelFileError(f"{directory}: {exc}") from None
    except (KeyError, ValueError, TypeError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"{directory}: model arrays are inconsistent ({exc})") from None
    return model


def _check_declared_sizes(directory: Path, arrays_path: Path) -> None:
    """Refuse an npz whose members would decompress to more than the size cap."""
    try:
        with zipfile.ZipFile(arrays_path) as archive:
            total = sum(info.file_size for info in archive.infolist())
    except zipfile.BadZipFile as exc:
        raise ModelFileError(f"{directory}: {ARRAYS_FILE} is not an npz archive ({exc})") from None
    if total > MAX_ARRAYS_BYTES:
        raise ModelFileError(f"{directory}: {ARRAYS_FILE} declares {total} bytes of arrays, too large for a model")


def _finite_model(model: LinearModel, name: str, dim: int) -> LinearModel:
    if model.mean.shape != (dim,) or model.components.ndim != 2 or model.components.shape[1] != dim:
        raise ModelFileError(f"{name} does not match the marker set ({dim} coordinates)")
    if not (np.isfinite(model.mean).all() and np.isfinite(model.components).all()):
        raise ModelFileError(f"{name} holds non-finite values")
    return model


def _restore(model: GlobalPCAFiller, arrays, meta: dict) -> None:
    model.body_space_ = BodySpace.from_arrays(
        arrays, MarkerSet.from_dict(meta["marker_set"]), meta["training_files"], meta["n_training_frames"]
    )
    dim = model.body_space_.dimension
    model.global_model_ = _finite_model(linear_model_from_arrays(arrays, "global_"), "global model", dim)
    if isinstance(model, LiuMcMillanFiller):
        model.segment_lengths_ = np.asarray(arrays["segment_lengths"])
        model.segment_cluster_ = np.asarray(arrays["segment_cluster"])
        n_local = int(model.segment_cluster_.max()) + 1 if model.segment_cluster_.size else 0
        model.local_models_ = [
            _finite_model(linear_model_from_arrays(arrays, f"local{i}_"), f"local model {i}", dim)
            for i in range(n_local)
        ]
        model.forest_ = ForestArrays.from_arrays(arrays, "forest_")
        if model.forest_.classes.max() >= n_local or model.forest_.feature.max() >= dim:
            raise ModelFileError("forest does not match the local models or the marker set")
