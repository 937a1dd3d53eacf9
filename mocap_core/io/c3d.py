"""Read C3D files into a Take and write filled data back, keeping everything else."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from mocap_core.io.c3d_checks import C3DError, check_consistent, check_coordinates, memory_cap
from mocap_core.io.c3d_labels import match_points, subject_prefix, subjects_of
from mocap_core.io.c3d_points import ezc3d_like, read_block, write_long
from mocap_core.io.c3d_precheck import (
    MAX_HEADER_FRAMES,
    MODEL_OUTPUT_PARAMETERS,
    C3DFormatError,
    C3DLayout,
    read_layout,
)
from mocap_core.io.files import atomic_write, file_sha256
from mocap_core.io.virtual_points import scalar_points, virtual_labels
from mocap_core.markerset import MarkerSet, canonical_label, is_unlabelled
from mocap_core.take import Take

_UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "dm": 100.0, "in": 25.4}
R = TypeVar("R")
# A read may grow the process by at most this much: a corrupt file that asks ezc3d for
# more fails with an allocation error instead of exhausting the machine.
READ_MEMORY_HEADROOM = 3 * 2**30


def _names_the_file(function: Callable[..., R]) -> Callable[..., R]:
    """Any failure on a file becomes one C3DError line naming it: a damaged file can upset
    the reader in ways no check foresaw (an index, a key, a type), which must not surface as
    a bare message or a traceback, nor stop a batch."""

    @functools.wraps(function)
    def wrapper(path, *args, **kwargs):
        try:
            return function(path, *args, **kwargs)
        except C3DError:
            raise
        except MemoryError:
            raise C3DError(f"{path}: needs more memory than is available to read or write it") from None
        except Exception as exc:
            reason = str(exc).splitlines()[0].strip() if str(exc).strip() else ""
            raise C3DError(
                f"{path}: cannot be used, damaged or unexpected content ({type(exc).__name__}"
                f"{': ' + reason[:200] if reason else ''})"
            ) from exc

    return wrapper


def _layout(path: Path) -> C3DLayout:
    try:
        return read_layout(path)
    except C3DFormatError as exc:
        raise C3DError(str(exc)) from None


def _open(path: Path, layout: C3DLayout | None = None):
    """ezc3d's reading of the file (or, for a take too long for ezc3d, the parameter section's)."""
    import ezc3d

    layout = layout or _layout(path)
    if layout.n_frames > MAX_HEADER_FRAMES:
        return ezc3d_like(layout)
    try:
        with memory_cap(READ_MEMORY_HEADROOM):
            return ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises RuntimeError, OSError, ValueError, MemoryError
        reason = str(exc).split("\n")[0].strip() or type(exc).__name__
        if "bad_alloc" in reason or isinstance(exc, MemoryError):
            reason = "it declares more data than it can hold: corrupt header or parameter section"
        elif "format is not standard" in reason:
            reason = "truncated or corrupt parameter section"
        raise C3DError(f"{path}: cannot be read ({reason})") from exc


def _point_data(path: Path, c3d, layout: C3DLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(xyz (3, points, frames) in file units, residuals (points, frames), negative = invalid;
    the analog block as stored for a long take read directly, else None)."""
    if isinstance(c3d, dict):  # a long take: read the data block directly
        xyz, words, analogs = read_block(path, layout)
        return xyz, words.astype(np.float64), analogs
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64)[0]
    return points[:3], residuals, None


def _param(c3d, group: str, name: str, default=None):
    try:
        return c3d["parameters"][group][name]["value"]
    except KeyError:
        return default


def point_labels(c3d) -> list[str]:
    """All point labels, LABELS then LABELS2, LABELS3, ... as the standard extends them."""
    labels = list(_param(c3d, "POINT", "LABELS", []) or [])
    extension = 2
    while (more := _param(c3d, "POINT", f"LABELS{extension}")) is not None:
        labels.extend(more)
        extension += 1
    n_points = int(c3d["header"]["points"]["size"])
    labels = labels[:n_points]
    labels += [f"*unnamed{i}" for i in range(len(labels), n_points)]
    return [str(x) for x in labels]


def _model_output_labels(c3d) -> set[str]:
    names: set[str] = set()
    for group in MODEL_OUTPUT_PARAMETERS:
        names.update(canonical_label(x) for x in (_param(c3d, "POINT", group, []) or []))
    return names


@_names_the_file
def subject_names(path: str | Path) -> list[str]:
    """Who the file says it holds: its SUBJECTS:NAMES, else its labels' subject prefixes (``[]``: no word)."""
    c3d = _open(Path(path))
    names = [str(x).strip() for x in (_param(c3d, "SUBJECTS", "NAMES", []) or []) if str(x).strip()]
    return list(dict.fromkeys(names)) or list(dict.fromkeys(p for x in point_labels(c3d) if (p := subject_prefix(x))))


@_names_the_file
def marker_labels(path: str | Path) -> list[str]:
    """Canonical labels of the file's marker points (no model outputs, no unlabelled points)."""
    path = Path(path)
    layout = _layout(path)
    check_consistent(path, layout)
    return _marker_labels(_open(path, layout))


def _marker_labels(c3d, subject: str | None = None) -> list[str]:
    """The file's physical markers, by the rules of ``virtual_points``."""
    out: list[str] = []
    columns: list[int] = []
    for column, raw in enumerate(point_labels(c3d)):
        label = canonical_label(raw)
        if subject is not None and subject_prefix(raw) not in (subject, ""):
            continue
        if not is_unlabelled(label) and label not in out:
            out.append(label)
            columns.append(column)
    skip = virtual_labels(out, _model_output_labels(c3d))
    try:
        points = np.asarray(c3d["data"]["points"])
    except KeyError:  # a long take opened for its parameters only: the label rules decide
        points = np.empty((0, 0, 0))
    if points.ndim == 3 and points.shape[2]:
        xyz = np.moveaxis(points[:3, columns], 0, -1).transpose(1, 0, 2)  # (frames, labels, 3)
        skip |= scalar_points(out, np.where(np.isfinite(xyz), xyz, np.nan))
    return [label for label in out if label not in skip]


def _units_scale(c3d, path: Path) -> float:
    units = _param(c3d, "POINT", "UNITS", ["mm"]) or ["mm"]
    unit = str(units[0]).strip().lower() or "mm"
    if unit not in _UNIT_TO_MM:
        raise C3DError(f"{path}: point units {unit!r} are not a length unit mocap-fill knows")
    return _UNIT_TO_MM[unit]


def _point_positions(xyz: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """(frames, points, 3) positions with NaN where missing."""
    pos = np.transpose(xyz, (2, 1, 0)).copy()
    missing = np.isnan(pos).any(axis=2) | (residuals.T < 0) | np.all(pos == 0.0, axis=2)
    pos[missing] = np.nan
    return pos


def _load(path: Path):
    """(c3d parameters, layout, positions in mm (frames, points, 3), ``_point_data``), every check passed."""
    layout = _layout(path)
    check_consistent(path, layout)
    c3d = _open(path, layout)
    data = xyz, residuals, _analogs = _point_data(path, c3d, layout)
    if not point_labels(c3d):
        raise C3DError(f"{path}: has no points")
    if xyz.shape[2] == 0:
        raise C3DError(f"{path}: has no frames")
    if xyz.shape[2] != layout.n_frames:
        raise C3DError(f"{path}: {xyz.shape[2]} frames could be read, the header declares {layout.n_frames}")
    rate = float(c3d["header"]["points"]["frame_rate"])
    if not rate > 0 or not np.isfinite(rate):
        raise C3DError(f"{path}: frame rate {rate} is not positive")
    positions = _point_positions(xyz, residuals)
    positions *= _units_scale(c3d, path)
    check_coordinates(path, positions)
    return c3d, layout, positions, data


def _take(path: Path, c3d, positions: np.ndarray, marker_set: MarkerSet, subject: str | None, sha: str) -> Take:
    raw = point_labels(c3d)
    matched = match_points(raw, marker_set, subject)
    sources = np.array([matched.get(column, 0) for column in range(len(marker_set))], dtype=np.intp)
    out = positions[:, sources] if positions.shape[1] else np.zeros((positions.shape[0], len(marker_set), 3))
    out[:, [column for column in range(len(marker_set)) if column not in matched]] = np.nan
    used = set(matched.values())
    return Take(
        positions=out,
        marker_set=marker_set,
        frame_rate=float(c3d["header"]["points"]["frame_rate"]),
        source_path=str(path),
        sha256=sha,
        ignored_points=tuple(canonical_label(x) for i, x in enumerate(raw) if i not in used),
        first_frame=int(c3d["header"]["points"]["first_frame"]),
        absent_markers=tuple(label for column, label in enumerate(marker_set.labels) if column not in matched),
    )


def _own_marker_set(path: Path, c3d, subject: str | None) -> MarkerSet:
    labels = tuple(_marker_labels(c3d, subject))
    if not labels:
        raise C3DError(f"{path}: has no labelled marker points (only unlabelled points or model outputs)")
    return MarkerSet(f"{path.stem}-{subject or 'points'}", labels)


@_names_the_file
def read_take(path: str | Path, marker_set: MarkerSet | None = None) -> Take:
    """Read a C3D file; markers are matched by canonical label (ignoring case), never by position.

    With no marker set, every labelled marker point of the file is used. A file with the set's
    markers under two or more subject prefixes is refused (use ``read_takes_by_subject``).
    """
    path = Path(path)
    c3d, _, positions, _ = _load(path)
    if marker_set is None:
        marker_set = _own_marker_set(path, c3d, None)
    subjects = subjects_of(point_labels(c3d), marker_set)
    if len(subjects) > 1:
        raise C3DError(
            f"{path}: holds {len(subjects)} subjects ({', '.join(subjects)}); read each with read_takes_by_subject"
        )
    return _take(path, c3d, positions, marker_set, None, file_sha256(path))


@_names_the_file
def read_takes_by_subject(path: str | Path, marker_set: MarkerSet | None = None) -> dict[str, Take]:
    """One take per subject prefix of the file (``{"Alice": take, "Bob": take}``; ``{"": take}``
    for a file without prefixes). Write each back with ``write_filled_c3d(..., subject=name)``."""
    path = Path(path)
    c3d, _, positions, _ = _load(path)
    raw = point_labels(c3d)
    probe = marker_set or MarkerSet("all", tuple(dict.fromkeys(canonical_label(x) for x in raw if x.strip())))
    subjects = subjects_of(raw, probe) or [""]
    sha = file_sha256(path)
    out: dict[str, Take] = {}
    for subject in subjects:
        chosen = marker_set or _own_marker_set(path, c3d, subject)
        out[subject] = _take(path, c3d, positions, chosen, subject or None, sha)
    return out


@_names_the_file
def write_filled_c3d(source: str | Path, take: Take, target: str | Path, subject: str | None = None) -> None:
    """Copy ``source`` to ``target`` with the take's marker positions written in.

    The header and the parameter section are copied as stored, so every parameter (analog
    scales, offsets, units, labels, descriptions, groups of other programs) is kept; only the
    scale factor (header and POINT:SCALE) is made negative, as the data block is written as
    floats. Every other point keeps its values and residuals and the analog samples are copied
    as stored. Samples present in ``take`` become valid (residual 0 where they were invalid);
    samples still missing stay invalid. No non-finite or absurd coordinate of the take is written.
    """
    source, target = Path(source), Path(target)
    if target.resolve() == source.resolve():
        raise C3DError(f"{target}: refusing to write over the input file")
    check_coordinates(source, take.positions, "the filled take has")
    c3d, layout, _positions, _data = _load(source)
    raw = point_labels(c3d)
    subjects = subjects_of(raw, take.marker_set)
    if subject is None and len(subjects) > 1:
        raise C3DError(f"{source}: holds {len(subjects)} subjects ({', '.join(subjects)}); name the one to write")
    if layout.n_frames != take.n_frames:
        raise C3DError(f"{source}: has {layout.n_frames} frames, the take has {take.n_frames}")
    try:
        points, words, analogs = read_block(source, layout)  # the data block as stored
    except ValueError as exc:
        raise C3DError(f"{source}: cannot be read again for writing ({exc})") from None
    scale = _units_scale(c3d, source)
    matched = match_points(raw, take.marker_set, subject)
    columns, indices = list(matched), list(matched.values())
    values = np.transpose(take.positions[:, columns], (2, 1, 0)) / scale  # (3, markers, frames), file units
    present = ~np.isnan(values[0])
    old = words[indices]
    points[:3, indices] = np.where(present, values, 0.0)  # invalid samples are written as zeros
    words[indices] = np.where(present, np.where((old < 0) | np.isnan(old), 0.0, old), -1.0)
    try:
        atomic_write(target, lambda tmp: write_long(source, layout, points, words, analogs, tmp))
    except (ValueError, TypeError) as exc:
        raise C3DError(f"{source}: the filled take cannot be written as C3D ({exc})") from exc
