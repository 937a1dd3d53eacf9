"""One file's fill, the same for the ``fill`` command and the bulk flow: read it in a child,
check it against the model, fill it, write its outputs, its ``fill.json`` and its gap picture.

Every file of one fill is written under a temporary name first and then renamed into place in
an order that no reader can catch half-way with an output that has no ``fill.json``: the old
outputs go first, then the picture and ``fill.json`` appear, the outputs last. A kill between
the renames leaves a ``fill.json`` whose outputs are missing, which ``finished_report`` does not
count as done, so a rerun fills that file again; an output without its ``fill.json`` (deleted,
or left by an older version) is not done either and is filled again.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mocap_core.fill_report import gap_report
from mocap_core.io.c3d import C3DError
from mocap_core.io.files import file_sha256, json_text
from mocap_core.io.isolated import marker_labels_isolated, read_take_isolated, write_filled_c3d_isolated
from mocap_core.io.parquet import write_result_parquet
from mocap_core.io.trc import trc_text
from mocap_core.markerset import MarkerSet
from mocap_core.result import FillResult
from mocap_core.routing import gaps_left_open
from mocap_core.take import Take, model_mismatch

OUTPUT_SUFFIXES = {"c3d": ".c3d", "trc": ".trc", "parquet": ".parquet"}
# What one bad file may raise; each becomes one line naming the file, and the batch goes on.
FILE_ERRORS = (C3DError, ValueError, OSError, MemoryError)


def report_path(output: Path) -> Path:
    """``take.c3d`` -> ``take.fill.json``."""
    return Path(output).with_suffix(".fill.json")


def picture_path(output: Path) -> Path:
    """``take.c3d`` -> ``take.gaps.png``."""
    return Path(output).with_suffix(".gaps.png")


def failure_line(path: str | Path, exc: BaseException) -> str:
    """One line that names the file and says what went wrong with it."""
    if isinstance(exc, MemoryError):
        detail = str(exc).splitlines()[0] if str(exc) else "MemoryError"
        return f"{path}: out of memory, the file is too large to fill here ({detail})"
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text if str(path) in text else f"{path}: {text}"


@dataclass(frozen=True)
class Chosen:
    """What fills one file: the filler, the take as read for it, the file's marker labels (in
    the file's order) and what ``fill.json`` records about the model and the run."""

    filler: object
    take: Take
    file_labels: list[str]
    record: dict = field(default_factory=dict)
    file_take: Take | None = None  # the file's own markers, for the gaps a fill leaves open
    models: str = ""  # the models that were available, named in those gaps' reasons


@dataclass(frozen=True)
class FileFilled:
    source: Path
    outputs: tuple[Path, ...]
    report: dict
    result: FillResult

    @property
    def report_path(self) -> Path:
        return report_path(self.outputs[0])

    @property
    def picture_path(self) -> Path:
        return picture_path(self.outputs[0])


def read_for_model(
    path: Path, marker_set: MarkerSet | None, need_labels: bool, model_set: bool
) -> tuple[Take, list[str]]:
    """The take in ``marker_set`` (None: all the file's marker points) and, when needed, the
    file's physical marker labels, both read in a child. A take of another set than a model's
    (``model_set``: ``marker_set`` is the model's) is refused."""
    take = read_take_isolated(path, marker_set)
    labels = marker_labels_isolated(path) if need_labels or model_set else []
    if model_set and (reason := model_mismatch(take, labels)):
        raise C3DError(f"{path}: {reason}")
    return take, labels


def fill_file(source: Path, chosen: Chosen, outputs: Sequence[Path], picture: bool = True) -> FileFilled:
    """Fill ``chosen.take`` and write it to every path of ``outputs`` (its format from its
    suffix), then its ``fill.json`` and gap picture beside the first; raises one of FILE_ERRORS."""
    source, outputs = Path(source), tuple(Path(p) for p in outputs)
    for output in outputs:
        if output.resolve() == source.resolve():
            raise C3DError(f"{source}: refusing to write over the input file")
    try:
        result = chosen.filler.fill(chosen.take)
    except MemoryError as exc:
        raise MemoryError(f"{chosen.take.n_frames} frames x {chosen.take.n_markers} markers: {exc}") from None
    report = gap_report(chosen.take, result) | chosen.record
    own = chosen.file_take if chosen.file_take is not None else chosen.take
    report["left_open"] = gaps_left_open(own, result, chosen.models)  # every gap not filled, and why
    written = [(_part_name(p), p) for p in outputs]
    parts: list[tuple[Path, Path]] = []  # (temporary, final) in the order they are renamed
    try:
        for tmp, final in written:
            _write_output(source, chosen, result, tmp, final)
        report["outputs"] = {final.name: tmp.stat().st_size for tmp, final in written}
        if picture:
            from mocap_core.gap_picture import draw_gap_picture  # matplotlib only when drawing

            png = picture_path(outputs[0])
            parts.append((_part_name(png), png))
            draw_gap_picture(chosen.take, parts[-1][0], result, report, chosen.file_labels)
        report_file = report_path(outputs[0])
        parts.append((_part_name(report_file), report_file))
        parts[-1][0].write_text(json_text(report))
        parts.extend(reversed(written))  # the first output, the one the user asked for, last
        _publish(parts, outputs)
    except BaseException:
        for tmp, _ in written + parts:
            tmp.unlink(missing_ok=True)
        raise
    return FileFilled(source=source, outputs=outputs, report=report, result=result)


def finished_report(source: Path, outputs: Sequence[Path]) -> dict | None:
    """The ``fill.json`` of a finished fill of this very source file into ``outputs`` (every
    output present, at the size it recorded), else None."""
    import json

    path = report_path(outputs[0])
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("source_sha256") != file_sha256(source):
        return None
    recorded = data.get("outputs")
    if not isinstance(recorded, dict):
        return None
    for output in map(Path, outputs):
        try:
            if output.stat().st_size != recorded.get(output.name):
                return None
        except OSError:
            return None
    return data


def lone_outputs(outputs: Sequence[Path]) -> list[Path]:
    """Outputs present without the ``fill.json`` that describes them."""
    outputs = [Path(p) for p in outputs]
    return [] if report_path(outputs[0]).exists() else [p for p in outputs if p.exists()]


def _write_output(source: Path, chosen: Chosen, result: FillResult, tmp: Path, final: Path) -> None:
    suffix = final.suffix.lower()
    if suffix == ".trc":  # the file's own column order, whichever method filled it
        labels = chosen.file_labels or list(result.take.labels)
        tmp.write_text(trc_text(result.take.in_order(labels), final.name))
    elif suffix == ".parquet":
        write_result_parquet(chosen.take, result, tmp)
    elif suffix == ".c3d":
        write_filled_c3d_isolated(source, result.take, tmp)
    else:
        raise ValueError(f"{final}: no writer for {suffix!r} outputs (c3d, trc, parquet)")


def _part_name(final: Path) -> Path:
    """A free temporary name beside ``final`` that ``remove_stale_parts`` recognises and whose
    suffix is the final one (ezc3d appends ``.c3d`` to names that end otherwise)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp = tempfile.mkstemp(prefix=f".{final.stem}.", suffix=f".part{final.suffix.lower()}", dir=final.parent)
    os.close(handle)
    return Path(tmp)


def _publish(parts: list[tuple[Path, Path]], outputs: tuple[Path, ...]) -> None:
    mode = 0o666 & ~_umask()
    for output in outputs:  # an old output must not be seen beside the new fill.json
        output.unlink(missing_ok=True)
    for tmp, final in parts:
        os.chmod(tmp, mode)
        os.replace(tmp, final)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
