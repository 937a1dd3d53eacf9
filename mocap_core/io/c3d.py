"""Read C3D files into a Take and write filled data back, keeping everything else."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from mocap_core.io.c3d_precheck import C3DFormatError, check_c3d
from mocap_core.io.files import atomic_write, file_sha256
from mocap_core.markerset import MarkerSet, canonical_label, infer_marker_set, is_unlabelled
from mocap_core.take import Take

# Points that hold model outputs rather than markers are listed in these POINT parameters.
_MODEL_OUTPUT_PARAMETERS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")
_UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "dm": 100.0, "in": 25.4}
# A read may grow the process by at most this much: a corrupt file that asks ezc3d for
# more fails with an allocation error instead of exhausting the machine.
READ_MEMORY_HEADROOM = 3 * 2**30


class C3DError(ValueError):
    """A C3D file that cannot be used, with the file named in the message."""


@contextmanager
def memory_cap(headroom: int):
    """Limit the address space to its current size plus ``headroom`` while inside (Linux)."""
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        with open("/proc/self/statm") as statm:
            current = int(statm.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (ImportError, OSError, ValueError):
        yield
        return
    cap = current + headroom
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    if soft != resource.RLIM_INFINITY and soft <= cap:
        yield
        return
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _open(path: Path):
    import ezc3d

    try:
        check_c3d(path)
    except C3DFormatError as exc:
        raise C3DError(str(exc)) from None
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
    for group in _MODEL_OUTPUT_PARAMETERS:
        names.update(canonical_label(x) for x in (_param(c3d, "POINT", group, []) or []))
    return names


def marker_labels(path: str | Path) -> list[str]:
    """Canonical labels of the file's marker points (no model outputs, no unlabelled points)."""
    c3d = _open(Path(path))
    skip = _model_output_labels(c3d)
    out: list[str] = []
    for raw in point_labels(c3d):
        label = canonical_label(raw)
        if label not in skip and not is_unlabelled(label) and label not in out:
            out.append(label)
    return out


def infer_marker_set_from_files(paths: list[str | Path], name: str = "inferred") -> MarkerSet:
    return infer_marker_set([marker_labels(p) for p in paths], name=name)


def _units_scale(c3d, path: Path) -> float:
    units = _param(c3d, "POINT", "UNITS", ["mm"]) or ["mm"]
    unit = str(units[0]).strip().lower() or "mm"
    if unit not in _UNIT_TO_MM:
        raise C3DError(f"{path}: point units {unit!r} are not a length unit mocap-fill knows")
    return _UNIT_TO_MM[unit]


def _point_positions(c3d) -> np.ndarray:
    """(frames, points, 3) positions with NaN where missing."""
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)[:3]  # (3, points, frames)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64)[0]
    pos = np.transpose(points, (2, 1, 0)).copy()
    res = residuals.T
    missing = np.isnan(pos).any(axis=2) | (res < 0) | np.all(pos == 0.0, axis=2)
    pos[missing] = np.nan
    return pos


def read_take(path: str | Path, marker_set: MarkerSet | None = None) -> Take:
    """Read a C3D file; markers are matched by canonical label, never by position.

    With no marker set, every labelled marker point of the file is used.
    """
    path = Path(path)
    c3d = _open(path)
    n_frames = int(np.asarray(c3d["data"]["points"]).shape[2])
    labels = [canonical_label(x) for x in point_labels(c3d)]
    if not labels:
        raise C3DError(f"{path}: has no points")
    if n_frames == 0:
        raise C3DError(f"{path}: has no frames")
    rate = float(c3d["header"]["points"]["frame_rate"])
    if not rate > 0:
        raise C3DError(f"{path}: frame rate {rate} is not positive")
    if marker_set is None:
        marker_set = MarkerSet(f"{path.stem}-points", tuple(marker_labels(path)))
    positions = _point_positions(c3d)
    positions *= _units_scale(c3d, path)
    out = np.full((n_frames, len(marker_set), 3), np.nan)
    used: set[int] = set()
    for column, label in enumerate(marker_set.labels):
        if label in labels:
            source = labels.index(label)  # the first of duplicate labels wins
            out[:, column] = positions[:, source]
            used.add(source)
    ignored = tuple(raw for i, raw in enumerate(labels) if i not in used)
    return Take(
        positions=out,
        marker_set=marker_set,
        frame_rate=rate,
        source_path=str(path),
        sha256=file_sha256(path),
        ignored_points=ignored,
        first_frame=int(c3d["header"]["points"]["first_frame"]),
    )


def write_filled_c3d(source: str | Path, take: Take, target: str | Path) -> None:
    """Copy ``source`` to ``target`` with the take's marker positions written in.

    Same frames, rate, labels and label order; every other point, parameter and analog
    channel is kept. Samples present in ``take`` become valid (residual 0 where they were
    invalid); samples still missing stay invalid.
    """
    source, target = Path(source), Path(target)
    if target.resolve() == source.resolve():
        raise C3DError(f"{target}: refusing to write over the input file")
    c3d = _open(source)
    labels = [canonical_label(x) for x in point_labels(c3d)]
    points = np.asarray(c3d["data"]["points"], dtype=np.float64).copy()
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64).copy()
    if points.shape[2] != take.n_frames:
        raise C3DError(f"{source}: has {points.shape[2]} frames, the take has {take.n_frames}")
    scale = _units_scale(c3d, source)
    for column, label in enumerate(take.labels):
        if label not in labels:
            continue
        index = labels.index(label)
        values = take.positions[:, column]  # (frames, 3), mm
        present = ~np.isnan(values[:, 0])
        points[:3, index, present] = values[present].T / scale
        was_invalid = present & ((residuals[0, index] < 0) | np.isnan(points[0, index]))
        residuals[0, index, was_invalid] = 0.0
        absent = ~present
        points[:3, index, absent] = np.nan
        residuals[0, index, absent] = -1.0
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"]["residuals"] = residuals
    _make_writable(c3d, points.shape[1], np.asarray(c3d["data"]["analogs"]).shape[1])
    try:
        atomic_write(target, lambda tmp: c3d.write(str(tmp)))
    except (RuntimeError, ValueError, TypeError) as exc:
        reason = str(exc).splitlines()[0].strip() if str(exc) else type(exc).__name__
        raise C3DError(f"{source}: the filled take cannot be written as C3D ({reason})") from exc


def _make_writable(c3d, n_points: int, n_analogs: int) -> None:
    """Repairs that ezc3d's writer needs and many vendors' files lack: label and description
    lists as long as the data they name (cut or padded) and descriptions in plain ASCII.
    Labels that name data are kept as they are."""
    for group, count in (("POINT", n_points), ("ANALOG", n_analogs)):
        params = c3d["parameters"].get(group, {})
        for name, filler in (("LABELS", "unnamed"), ("DESCRIPTIONS", "")):
            if name not in params:
                continue
            values = [str(v) for v in (params[name]["value"] or [])]
            if len(values) != count and not any(k.startswith(f"{name}2") for k in params):
                values = values[:count] + [f"{filler}{i}" if filler else "" for i in range(len(values), count)]
            if name == "DESCRIPTIONS":
                values = [v.encode("ascii", "replace").decode("ascii") for v in values]
            params[name]["value"] = values
