"""The schema of a model directory's metadata (``model.json``): its keys, marker set,
hyper-parameters, training files, summary and file list, each checked for type and range."""

from __future__ import annotations

import re

from mocap_core.fillers.parameters import coerce_params
from mocap_core.markerset import BUILTIN_MARKER_SETS, LEFT_SHOULDER, ORIGIN_MARKER, RIGHT_SHOULDER, MarkerSet

ARRAYS_FILE = "arrays.npz"
MIN_TRAINING_FRAMES = 10  # training refuses fewer fully observed frames
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_METADATA_KEYS = {
    "format",
    "format_version",
    "method",
    "marker_set",
    "hyper_parameters",
    "training_files",
    "n_training_frames",
    "summary",
    "files",
    "created_utc",
    "mocap_fill_version",
    "content_sha256",
}
_TRAINING_FILE_KEYS = {"name": str, "path": str, "sha256": str, "frames": int}


def check_schema(meta: dict, cls: type) -> None:
    """The metadata's keys, marker set, hyper-parameters (for the filler class ``cls``), training
    files, summary and file list; raises ``ValueError`` or ``KeyError`` naming what is wrong."""
    unknown = sorted(set(meta) - _METADATA_KEYS)
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(map(repr, unknown))}")
    marker_set = _checked_marker_set(meta["marker_set"])
    if not isinstance(meta["hyper_parameters"], dict):
        raise ValueError("hyper_parameters must be an object")
    params = coerce_params(f"{meta['method']} hyper-parameters", cls().get_params(), meta["hyper_parameters"])
    cls(**params).check_hyper_parameters(len(marker_set))
    _check_training_files(meta["training_files"])
    frames = meta["n_training_frames"]
    if not isinstance(frames, int) or isinstance(frames, bool) or not MIN_TRAINING_FRAMES <= frames < 2**40:
        raise ValueError(f"n_training_frames must be an integer of at least {MIN_TRAINING_FRAMES}")
    summary = meta["summary"]
    if not isinstance(summary, dict) or not all(_is_count(v) for v in summary.values()):
        raise ValueError("summary must be an object of counts")
    files = meta["files"]
    if not isinstance(files, dict) or set(files) != {ARRAYS_FILE} or not _HEX64.match(str(files[ARRAYS_FILE])):
        raise ValueError(f"files must name {ARRAYS_FILE} alone, with its sha256")
    if not all(isinstance(meta[k], str) for k in ("created_utc", "mocap_fill_version")):
        raise ValueError("created_utc and mocap_fill_version must be text")


def _is_count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _checked_marker_set(data: object) -> MarkerSet:
    """The metadata's marker set: unique non-empty labels with the body-frame markers, and
    exactly the built-in labels in their order when it carries a built-in set's name."""
    if not isinstance(data, dict) or set(data) != {"name", "labels"} or not isinstance(data["name"], str):
        raise ValueError("marker_set must be an object with a name and labels")
    labels = data["labels"]
    if not isinstance(labels, list) or not all(isinstance(x, str) and x.strip() == x and x for x in labels):
        raise ValueError("marker_set.labels must be a list of non-empty labels without surrounding blanks")
    marker_set = MarkerSet.from_dict(data)  # duplicates, empty
    builtin = BUILTIN_MARKER_SETS.get(marker_set.name)
    if builtin is not None and builtin.labels != marker_set.labels:
        moved = [f"{a}->{b}" for a, b in zip(builtin.labels, marker_set.labels, strict=False) if a != b][:3]
        detail = ", ".join(moved) if moved else f"{len(marker_set)} labels, not {len(builtin)}"
        raise ValueError(f"marker_set labels differ from the built-in {builtin.name} set ({detail})")
    if not marker_set.has_body_frame_markers():
        raise ValueError(f"marker_set lacks {ORIGIN_MARKER}, {LEFT_SHOULDER} or {RIGHT_SHOULDER}")
    return marker_set


def _check_training_files(files: object) -> None:
    if not isinstance(files, list) or not files:
        raise ValueError("training_files must be a non-empty list")
    for entry in files:
        if not isinstance(entry, dict) or set(entry) != set(_TRAINING_FILE_KEYS):
            raise ValueError(f"training_files entries must have exactly {', '.join(_TRAINING_FILE_KEYS)}")
        if not all(isinstance(entry[k], t) and not isinstance(entry[k], bool) for k, t in _TRAINING_FILE_KEYS.items()):
            raise ValueError("training_files entries have a value of the wrong type")
        if (entry["sha256"] and not _HEX64.match(entry["sha256"])) or entry["frames"] < 0:
            raise ValueError(f"training_files entry {entry['name']!r} has an invalid sha256 or frame count")
