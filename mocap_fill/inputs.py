"""Turning command-line arguments into input files and marker sets."""

from __future__ import annotations

import json
from pathlib import Path

from mocap_core.io.isolated import marker_labels_isolated
from mocap_core.markerset import BUILTIN_MARKER_SETS, MarkerSet, builtin_marker_set, infer_marker_set


def expand_inputs(items: list[str]) -> list[Path]:
    """Files as given, directories as their *.c3d files (recursively, sorted)."""
    return [path for path, _ in inputs_with_outputs(items)]


def inputs_with_outputs(items: list[str]) -> list[tuple[Path, Path]]:
    """(input file, its output path relative to the output folder): a folder's files keep
    their place in its tree, a file given by name keeps its name."""
    pairs: list[tuple[Path, Path]] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*") if p.suffix.lower() == ".c3d" and p.is_file())
            if not found:
                raise ValueError(f"{path}: no .c3d files in this folder")
            pairs.extend((p, p.relative_to(path)) for p in found)
        elif path.exists():
            pairs.append((path, Path(path.name)))
        else:
            raise ValueError(f"{path}: no such file or folder")
    return pairs


def resolve_marker_set(spec: str, files: list[Path]) -> MarkerSet:
    """A built-in name, 'infer' (labels shared by all files), or a JSON file {name, labels}."""
    if spec in BUILTIN_MARKER_SETS:
        return builtin_marker_set(spec)
    if spec == "infer":
        return infer_marker_set([marker_labels_isolated(f) for f in files])  # untrusted files: isolated
    path = Path(spec)
    if path.is_file():
        try:
            return MarkerSet.from_dict(json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not a marker-set file ({exc})") from None
    known = ", ".join(sorted(BUILTIN_MARKER_SETS))
    raise ValueError(f"unknown marker set {spec!r}: use {known}, 'infer' or a JSON file")
