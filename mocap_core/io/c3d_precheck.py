"""Cheap checks of a C3D file before ezc3d reads it, so broken files fail with a clear message
instead of a huge allocation or a crash of the interpreter.

* The header: key byte, processor type, where the parameter section starts, the scale factor.
* The parameter section is walked record by record without allocating anything it declares:
  every record must lie inside the section, dimension counts must be at most 7 and the data a
  parameter declares (dimensions x element size) must fit before the next record.
* The data the file must hold (frames x (4 x points + analog samples) x bytes per value) is
  checked against the file's size, with the frame count of long takes (over 65535 frames) taken
  from TRIAL:ACTUAL_START/END_FIELD or POINT:LONG_FRAMES, so a copy cut by even one byte fails.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

BLOCK = 512
MAX_HEADER_FRAMES = 65535
_PROCESSORS = {84: "Intel", 85: "DEC", 86: "MIPS"}
_TYPES = {-1: 1, 1: 1, 2: 2, 4: 4}  # parameter type -> bytes per element
# Points that hold model outputs rather than markers are listed in these POINT parameters.
MODEL_OUTPUT_PARAMETERS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")


class C3DFormatError(ValueError):
    """The file is not a usable C3D file; the message names the file and the problem."""


def dec_to_ieee(raw: bytes | np.ndarray) -> np.ndarray:
    """DEC (VAX F) floats, as stored, to IEEE float32: swap the 16-bit halves, divide by 4."""
    words = np.frombuffer(bytes(raw), dtype="<u2").reshape(-1, 2)[:, ::-1].copy()
    return (words.view("<f4").reshape(-1) / 4.0).astype(np.float32)


@dataclass
class Parameter:
    type: int
    dims: tuple[int, ...]
    data: bytes
    at: int = 0  # where the data starts, counted from the start of the parameter section

    def numbers(self, processor: int) -> np.ndarray:
        """The values as a flat array (int16 words, uint8 bytes or float32)."""
        if self.type == 4:
            return dec_to_ieee(self.data) if processor == 85 else np.frombuffer(self.data, "<f4")
        if self.type == 2:
            return np.frombuffer(self.data, "<i2")
        return np.frombuffer(self.data, "<i1" if self.type == 1 else "u1")


@dataclass
class C3DLayout:
    """What the header and parameter section say about the data block."""

    processor: int
    points: int
    analog_per_frame: int  # analog samples per frame, all channels
    header_first: int  # 1-based, as stored
    header_last: int
    scale: float  # header scale factor (negative: float data)
    data_start: int  # 1-based block
    parameter_block: int
    rate: float
    parameters: dict[tuple[str, str], Parameter] = field(default_factory=dict)
    analog_per_channel: int = 0  # header word 10: analog samples per channel per frame

    def param(self, group: str, name: str) -> np.ndarray | None:
        p = self.parameters.get((group, name))
        return None if p is None else p.numbers(self.processor)

    @property
    def is_float(self) -> bool:
        return self.scale < 0

    @property
    def bytes_per_value(self) -> int:
        return 4 if self.is_float else 2

    @property
    def frame_bytes(self) -> int:
        return (4 * self.points + self.analog_per_frame) * self.bytes_per_value

    @property
    def n_frames(self) -> int:
        """The true frame count: long takes store it in TRIAL or POINT:LONG_FRAMES."""
        header = self.header_last - self.header_first + 1 if self.header_last >= self.header_first else 0
        if self.header_last < MAX_HEADER_FRAMES:
            return max(header, 0)
        start, end = self.param("TRIAL", "ACTUAL_START_FIELD"), self.param("TRIAL", "ACTUAL_END_FIELD")
        if start is not None and end is not None and len(start) >= 2 and len(end) >= 2:
            first = int(np.uint16(start[0])) + 65536 * int(np.uint16(start[1]))
            last = int(np.uint16(end[0])) + 65536 * int(np.uint16(end[1]))
            if last >= first:
                return max(header, last - first + 1)
        long_frames = self.param("POINT", "LONG_FRAMES")
        if long_frames is not None and len(long_frames) and math.isfinite(float(long_frames[0])):
            return max(header, int(long_frames[0]) if long_frames.dtype.kind == "f" else int(np.uint16(long_frames[0])))
        return header


def _check_description(path: Path, section: bytes, at: int, what: str, end: int) -> None:
    """A record's description: a length byte below 128 (ezc3d reads it signed) and the text, inside."""
    if at + 1 > end or section[at] >= 128 or at + 1 + section[at] > end:
        length = section[at] if at < end else "no"
        raise C3DFormatError(f"{path}: corrupt parameter section ({what} has a description of {length} bytes)")


def _walk_parameters(path: Path, section: bytes, processor: int) -> dict[tuple[str, str], Parameter]:
    groups: dict[int, str] = {}
    records: list[tuple[int, str, Parameter]] = []
    pos, end = 4, len(section)
    while pos + 2 <= end:
        name_len, group_id = struct.unpack_from("<bb", section, pos)
        name_len = abs(name_len)
        if name_len == 0:
            break
        start = pos + 2 + name_len
        if start + 2 > end:
            raise C3DFormatError(f"{path}: corrupt parameter section (a record runs past its end)")
        name = section[pos + 2 : start].decode("latin-1").strip().upper()
        offset = struct.unpack_from("<h", section, start)[0]
        body = start + 2
        if group_id < 0:
            _check_description(path, section, body, f"group {name}", end)
            groups[-group_id] = name
        elif group_id > 0:
            if body + 2 > end:
                raise C3DFormatError(f"{path}: corrupt parameter section (parameter {name} runs past its end)")
            kind, n_dims = struct.unpack_from("<b", section, body)[0], section[body + 1]
            if kind not in _TYPES:
                raise C3DFormatError(f"{path}: corrupt parameter section (parameter {name} has type {kind})")
            if n_dims > 7:
                raise C3DFormatError(f"{path}: corrupt parameter section (parameter {name} has {n_dims} dimensions)")
            dims = tuple(section[body + 2 : body + 2 + n_dims])
            data = body + 2 + n_dims
            size = math.prod(dims) * _TYPES[kind]
            if data + size > end or (offset > 0 and data + size > start + offset):
                raise C3DFormatError(
                    f"{path}: corrupt parameter section (parameter {name} declares {size} bytes of data, "
                    f"which do not fit the section)"
                )
            _check_description(path, section, data + size, f"parameter {name}", end)
            records.append((group_id, name, Parameter(kind, dims, section[data : data + size], data)))
        if offset == 0:
            break
        if offset < 0 or start + offset <= pos:
            raise C3DFormatError(f"{path}: corrupt parameter section (a record points backwards)")
        pos = start + offset
    out: dict[tuple[str, str], Parameter] = {}
    for group_id, name, parameter in records:
        out.setdefault((groups.get(group_id, f"#{group_id}"), name), parameter)
    _check_kinds(path, out)
    return out


# Parameters the reader and writer use, by kind: text must be stored as characters, numbers as
# integers or floats. A flipped type byte would otherwise turn labels into numbers or units into bytes.
_TEXT = {"LABELS", "DESCRIPTIONS", "UNITS", *MODEL_OUTPUT_PARAMETERS}
_NUMBERS = {
    "POINT": ("USED", "FRAMES", "SCALE", "RATE", "DATA_START", "LONG_FRAMES"),
    "ANALOG": ("USED", "SCALE", "OFFSET", "GEN_SCALE", "RATE"),
    "TRIAL": ("ACTUAL_START_FIELD", "ACTUAL_END_FIELD"),
}


def _is_text_name(name: str) -> bool:
    """LABELS, LABELS2, DESCRIPTIONS3, UNITS, ANGLES, ... (the standard's extensions are numbered)."""
    return name.rstrip("0123456789") in _TEXT


def _check_kinds(path: Path, parameters: dict[tuple[str, str], Parameter]) -> None:
    for (group, name), parameter in parameters.items():
        if group not in ("POINT", "ANALOG"):
            continue
        if _is_text_name(name) and parameter.type != -1:
            raise C3DFormatError(
                f"{path}: corrupt parameter section ({group}:{name} should be text, it is stored as type "
                f"{parameter.type})"
            )
    for group, names in _NUMBERS.items():
        for name in names:
            parameter = parameters.get((group, name))
            if parameter is not None and parameter.type == -1:
                raise C3DFormatError(
                    f"{path}: corrupt parameter section ({group}:{name} should be a number, it is stored as text)"
                )


def read_layout(path: str | Path) -> C3DLayout:
    """Check the header and parameter section and return what they declare (raises C3DFormatError)."""
    path = Path(path)
    if not path.exists():
        raise C3DFormatError(f"{path}: no such file")
    size = path.stat().st_size
    if size == 0:
        raise C3DFormatError(f"{path}: file is empty")
    if size < BLOCK:
        raise C3DFormatError(f"{path}: truncated ({size} bytes; a C3D header alone is 512)")
    with open(path, "rb") as handle:
        head = handle.read(BLOCK)
        if head[1] != 0x50:
            raise C3DFormatError(f"{path}: not a C3D file (header key byte is {head[1]:#x}, not 0x50)")
        parameter_block = head[0]
        if parameter_block < 2 or (parameter_block - 1) * BLOCK + 4 > size:
            raise C3DFormatError(f"{path}: parameter section starts beyond the end of the file")
        handle.seek((parameter_block - 1) * BLOCK)
        first = handle.read(4)
        processor, n_blocks = first[3], first[2]
        if processor not in _PROCESSORS:
            raise C3DFormatError(f"{path}: unknown processor type {processor} in the parameter section")
        if processor == 86:
            raise C3DFormatError(f"{path}: unsupported processor format (MIPS, big-endian)")
        # The block count is one byte: a longer section (up to the data) is not an error.
        data_block = struct.unpack_from("<H", head, 16)[0]
        handle.seek((parameter_block - 1) * BLOCK)
        section = handle.read(max(n_blocks, data_block - parameter_block, 1) * BLOCK)
    parameters = _walk_parameters(path, section, processor)
    words = struct.unpack_from("<8H", head, 2)
    raw = head[12:16]
    scale = float(dec_to_ieee(raw)[0]) if processor == 85 else struct.unpack("<f", raw)[0]
    raw_rate = head[20:24]
    rate = float(dec_to_ieee(raw_rate)[0]) if processor == 85 else struct.unpack("<f", raw_rate)[0]
    layout = C3DLayout(
        processor,
        words[0],
        words[1],
        words[2],
        words[3],
        scale,
        words[7],
        parameter_block,
        rate,
        parameters,
        analog_per_channel=struct.unpack_from("<H", head, 18)[0],
    )
    if not math.isfinite(scale) or scale == 0:
        raise C3DFormatError(f"{path}: corrupt header (scale factor {scale})")
    _check_analog(path, layout)
    declared, available = layout.n_frames * layout.frame_bytes, size - (layout.data_start - 1) * BLOCK
    if layout.n_frames and layout.points + layout.analog_per_frame and (layout.data_start == 0 or declared > available):
        raise C3DFormatError(
            f"{path}: truncated (the header declares {declared} bytes of data, the file holds {max(available, 0)})"
        )
    return layout


def _check_analog(path: Path, layout: C3DLayout) -> None:
    """Analog samples need ANALOG:USED channels with a SCALE and an OFFSET each (ezc3d crashes without)."""
    if layout.analog_per_frame == 0:
        return
    used = layout.param("ANALOG", "USED")
    channels = int(np.uint16(used[0])) if used is not None and len(used) else 0
    if channels == 0 or layout.analog_per_frame % channels:
        raise C3DFormatError(
            f"{path}: corrupt parameter section (ANALOG:USED is {channels}, the header declares "
            f"{layout.analog_per_frame} analog samples per frame)"
        )
    for name in ("SCALE", "OFFSET", "GEN_SCALE"):
        values = layout.param("ANALOG", name)
        needed = 1 if name == "GEN_SCALE" else channels
        if values is None or len(values) < needed:
            have = 0 if values is None else len(values)
            raise C3DFormatError(
                f"{path}: corrupt parameter section (ANALOG:{name} has {have} values for {channels} analog channels)"
            )


def check_c3d(path: str | Path) -> None:
    read_layout(path)
