"""Cheap checks of a C3D file's header before ezc3d reads it, so the commonest broken files
(empty, truncated, not C3D, an unsupported processor format) fail with a clear message.

The header's declared data size (frames x (4 x points + analog samples) x bytes per value)
is checked against the file's size, so a truncated copy fails before anything is allocated.
"""

from __future__ import annotations

import struct
from pathlib import Path

BLOCK = 512
_PROCESSORS = {84: "Intel", 85: "DEC", 86: "MIPS"}


class C3DFormatError(ValueError):
    """The file is not a usable C3D file; the message names the file and the problem."""


def check_c3d(path: str | Path) -> None:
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
        processor = handle.read(4)[3]
    if processor not in _PROCESSORS:
        raise C3DFormatError(f"{path}: unknown processor type {processor} in the parameter section")
    if processor == 86:
        raise C3DFormatError(f"{path}: unsupported processor format (MIPS, big-endian)")
    declared, available = declared_data_bytes(head, processor, size)
    if declared > available + BLOCK:
        raise C3DFormatError(
            f"{path}: truncated (the header declares {declared} bytes of data, the file holds {max(available, 0)})"
        )


def declared_data_bytes(head: bytes, processor: int, size: int) -> tuple[int, int]:
    """(bytes of 3-D and analog data the header declares, bytes the file has after the data start).

    Frame counts above 65535 do not fit the header; such files (last < first) are not checked.
    """

    def word(offset: int) -> int:
        return struct.unpack("<H", head[offset : offset + 2])[0]

    points, analog, first, last, data_start = word(2), word(4), word(6), word(8), word(16)
    raw = head[12:16]
    # DEC floats swap the 16-bit halves; only the sign matters here (negative = float data).
    scale = struct.unpack("<f", raw if processor == 84 else raw[2:4] + raw[0:2])[0]
    frames = last - first + 1
    if frames <= 0 or data_start == 0:
        return 0, size
    per_value = 4 if scale < 0 else 2
    return frames * (4 * points + analog) * per_value, size - (data_start - 1) * BLOCK
