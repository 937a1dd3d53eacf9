"""Model directories: arrays in an npz (loaded without pickle), JSON metadata with checksums.

The store handles files, metadata, checksums and the schema; each trained filler writes and
reads its own arrays (``to_arrays`` / ``from_arrays``), found by the method name the metadata
records. Nothing in a model directory is ever executed: the forest is stored as its trees'
arrays. Loading checks, cheapest first: file sizes, the JSON's own checksum
(``content_sha256``, over everything else in it), its schema (keys, marker set, hyper-parameters
by type and range, training files), the arrays' checksum, their declared size, then the
filler's check of every array (shape, finite, in a physical range, covariances positive
definite) and that the npz holds no member the filler does not read. The checksums catch
accidents (a damaged or truncated file), not edits: whoever can edit a file can recompute
them. The content checks catch what no training produces, not a plausible forged model.
Every refusal is one line naming the model directory.
"""

from __future__ import annotations

import hashlib
import json
import time
import zipfile
import zlib
from collections.abc import Iterator, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Protocol

import numpy as np
from sklearn.utils.validation import check_is_fitted

from mocap_core.fillers.parameters import coerce_params
from mocap_core.io.files import atomic_write, file_sha256
from mocap_core.io.model_metadata import ARRAYS_FILE, check_schema
from mocap_core.markerset import MarkerSet

FORMAT_NAME = "mocap-fill-model"
FORMAT_VERSION = 3
METADATA_FILE = "model.json"
MAX_METADATA_BYTES = 16 * 2**20
MAX_ARRAYS_BYTES = 2 * 2**30  # far above any real model (cmu41: a few MB), far below memory


class ModelFileError(ValueError):
    """A model directory that cannot be loaded, with the reason."""


class StoredFiller(Protocol):
    """What a trained filler offers the store (``GlobalPCAFiller`` and its subclasses)."""

    method: str
    marker_set_: MarkerSet
    training_files_: list[dict]
    n_training_frames_: int

    def get_params(self, deep: bool = True) -> dict: ...
    def check_hyper_parameters(self, n_markers: int) -> None: ...
    def to_arrays(self) -> dict[str, np.ndarray]: ...
    def model_summary(self) -> dict[str, int]: ...

    @classmethod
    def from_arrays(
        cls, arrays: Mapping, params: Mapping, marker_set: MarkerSet, training_files: Sequence[dict], n: int
    ) -> StoredFiller: ...


def stored_class(method: object) -> type[StoredFiller]:
    """The filler class that stores ``method`` models; ``ValueError`` for any other name."""
    from mocap_core.fillers.registry import FILLERS  # at call time: the store imports no filler

    cls = FILLERS.get(method) if isinstance(method, str) else None
    if cls is None or not callable(getattr(cls, "from_arrays", None)):
        storable = sorted(name for name, c in FILLERS.items() if callable(getattr(c, "from_arrays", None)))
        raise ValueError(f"unknown model method {method!r} (models store {', '.join(storable)})")
    return cls


def _package_version() -> str:
    try:
        return metadata.version("mocap-fill")
    except metadata.PackageNotFoundError:
        return "unknown"


def _content_sha256(meta: dict) -> str:
    body = {k: v for k, v in meta.items() if k != "content_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def save_model(model: StoredFiller, directory: str | Path) -> Path:
    """Write ``model`` to ``directory``; the metadata file is written last, so a directory
    with a valid ``model.json`` always has the arrays it names. The arrays are checked as
    loading checks them first, so nothing is written that would be refused."""
    cls = stored_class(getattr(model, "method", None))
    if not isinstance(model, cls):
        raise ValueError(f"a {type(model).__name__} cannot be saved as a {model.method} model")
    check_is_fitted(model)
    arrays = model.to_arrays()
    params = model.get_params()
    cls.from_arrays(arrays, params, model.marker_set_, model.training_files_, model.n_training_frames_)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays_path = directory / ARRAYS_FILE
    atomic_write(arrays_path, lambda tmp: np.savez_compressed(str(tmp), **arrays))  # tmp ends in .npz
    meta = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "method": model.method,
        "marker_set": model.marker_set_.to_dict(),
        "hyper_parameters": params,
        "training_files": model.training_files_,
        "n_training_frames": model.n_training_frames_,
        "summary": model.model_summary(),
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
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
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
        check_schema(meta, stored_class(meta.get("method")))
    except KeyError as exc:
        raise ModelFileError(f"{path}: missing key {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: {_one_line(exc)}") from None
    return meta


class _Members(Mapping):
    """The npz's members as a mapping that records which ones the filler reads, so members
    it does not know can be refused; every value read is a plain numeric array."""

    def __init__(self, npz: np.lib.npyio.NpzFile):
        self._npz = npz
        self.read: set[str] = set()

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._npz.files:
            raise ValueError(f"{ARRAYS_FILE} has no member {name!r}")
        self.read.add(name)
        try:
            value = self._npz[name]
        except ValueError as exc:  # an object array: allow_pickle=False refuses it
            raise ValueError(f"{ARRAYS_FILE} member {name!r} cannot be read without pickle ({exc})") from None
        if value.dtype.kind not in "biuf":
            raise ValueError(f"{ARRAYS_FILE} member {name!r} has dtype {value.dtype}, not numbers")
        return value

    def __contains__(self, name: object) -> bool:
        return name in self._npz.files

    def __iter__(self) -> Iterator[str]:
        return iter(self._npz.files)

    def __len__(self) -> int:
        return len(self._npz.files)


def load_model(directory: str | Path) -> StoredFiller:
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
    cls = stored_class(meta["method"])
    params = coerce_params(meta["method"], cls().get_params(), meta["hyper_parameters"])
    marker_set = MarkerSet.from_dict(meta["marker_set"])
    try:
        with np.load(arrays_path, allow_pickle=False) as npz:
            members = _Members(npz)
            model = cls.from_arrays(members, params, marker_set, meta["training_files"], meta["n_training_frames"])
            unread = sorted(set(npz.files) - members.read)
    except (ValueError, KeyError, TypeError, EOFError, OSError, zipfile.BadZipFile, zlib.error) as exc:
        raise ModelFileError(f"{directory}: {_one_line(exc)}") from None
    if unread:
        raise ModelFileError(
            f"{directory}: {ARRAYS_FILE} has member(s) no {meta['method']} model has: {', '.join(unread)}"
        )
    if model.model_summary() != meta["summary"]:
        raise ModelFileError(f"{directory}: {METADATA_FILE} summary {meta['summary']} does not match the arrays")
    return model


def _one_line(exc: BaseException) -> str:
    """The reason on one line; errors that are not the checks' own say what kind they are."""
    text = " ".join(str(exc).split())
    if isinstance(exc, ValueError) and not isinstance(exc, zipfile.BadZipFile | np.linalg.LinAlgError) and text:
        return text
    return f"model arrays are inconsistent ({type(exc).__name__}: {text})"


def _check_declared_sizes(directory: Path, arrays_path: Path) -> None:
    """Refuse an npz whose members would decompress to more than the size cap."""
    try:
        with zipfile.ZipFile(arrays_path) as archive:
            total = sum(info.file_size for info in archive.infolist())
    except zipfile.BadZipFile as exc:
        raise ModelFileError(f"{directory}: {ARRAYS_FILE} is not an npz archive ({exc})") from None
    if total > MAX_ARRAYS_BYTES:
        raise ModelFileError(f"{directory}: {ARRAYS_FILE} declares {total} bytes of arrays, too large for a model")
