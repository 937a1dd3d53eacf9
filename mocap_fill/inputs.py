"""Turning command-line arguments into input files and marker sets."""

from __future__ import annotations

import json
from pathlib import Path

from mocap_core.io.isolated import marker_labels_isolated
from mocap_core.markerset import (
    BUILTIN_MARKER_SETS,
    MarkerSet,
    best_marker_set,
    builtin_marker_set,
    fits_set,
    infer_marker_set,
    set_coverage,
    set_match,
)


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
    """A built-in name, 'auto' (the built-in set the first file fits), 'infer' (labels shared by
    all files), or a JSON file {name, labels}."""
    if spec in BUILTIN_MARKER_SETS:
        return builtin_marker_set(spec)
    if spec == "auto":
        return builtin_set_of(files[0])
    if spec == "infer":
        return infer_marker_set([marker_labels_isolated(f) for f in files])  # untrusted files: isolated
    path = Path(spec)
    if path.is_file():
        try:
            return MarkerSet.from_dict(json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not a marker-set file ({exc})") from None
    known = ", ".join(sorted(BUILTIN_MARKER_SETS))
    raise ValueError(f"unknown marker set {spec!r}: use {known}, 'auto', 'infer' or a JSON file")


def builtin_set_of(path: Path) -> MarkerSet:
    """The built-in marker set a file's markers fit best; a one-line error when none fits."""
    labels = marker_labels_isolated(path)
    found = best_marker_set(labels, BUILTIN_MARKER_SETS.values())
    if found is None:
        raise ValueError(f"{path}: {_fit_hint(labels, None)}")
    return found


def check_fits(path: Path, marker_set: MarkerSet) -> None:
    """Refuse, in one line naming the sets that would fit, a file whose markers are not of ``marker_set``."""
    labels = marker_labels_isolated(path)
    if not fits_set(labels, marker_set):
        raise ValueError(
            f"{path}: its markers are not the {marker_set.name!r} set's ({set_match(labels, marker_set):.0%} "
            f"shared, {set_coverage(labels, marker_set):.0%} of its markers); {_fit_hint(labels, marker_set)}"
        )


def _fit_hint(labels: list[str], refused: MarkerSet | None) -> str:
    fitting = [name for name, ms in BUILTIN_MARKER_SETS.items() if ms != refused and fits_set(labels, ms)]
    if fitting:
        return f"they fit {' and '.join(fitting)}: pass --marker-set {fitting[0]}"
    known = ", ".join(sorted(BUILTIN_MARKER_SETS))
    return f"they fit no built-in set ({known}): pass --marker-set infer or a JSON file {{name, labels}}"
