"""The C3D data block read and written directly with numpy.

Reading: for takes ezc3d cannot handle (over 65535 frames, the header's 16-bit frame count;
ezc3d reads only the first 65535), with the parameters from the pre-check's walk of the
parameter section (``C3DLayout``) presented in ezc3d's dictionary shape, so the reader's label,
unit and rate logic is shared. Writing, for every take: the source's header and parameter
section are copied as stored (so every parameter is kept; a long take's frame count lives in
TRIAL:ACTUAL_START/END_FIELD or POINT:LONG_FRAMES, which stay true) and the data block is
written as floats, with the header's scale factor and POINT:SCALE made equal and negative.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from mocap_core.io.c3d_precheck import BLOCK, C3DLayout, dec_to_ieee


def ieee_to_dec(values: np.ndarray) -> bytes:
    """IEEE float32 to DEC (VAX F) floats as stored (inverse of ``dec_to_ieee``)."""
    words = (np.asarray(values, dtype="<f4").reshape(-1) * 4.0).astype("<f4").view("<u2").reshape(-1, 2)
    return words[:, ::-1].copy().tobytes()


def ezc3d_like(layout: C3DLayout) -> dict:
    """The parameters and header in the shape ezc3d gives them (``c3d["parameters"][G][P]["value"]``)."""
    groups: dict[str, dict] = {}
    for (group, name), parameter in layout.parameters.items():
        if parameter.type == -1:
            dims = parameter.dims or (len(parameter.data),)
            width = dims[0] if dims else 0
            text = parameter.data.decode("latin-1")
            value = [text[i : i + width].rstrip(" \0") for i in range(0, len(text), width)] if width else []
            value = value if len(dims) > 1 else value[:1]
        else:
            value = parameter.numbers(layout.processor)
        groups.setdefault(group, {})[name] = {"value": value}
    rate = float(layout.rate)
    points = {"size": layout.points, "frame_rate": rate, "first_frame": _first_frame(layout) - 1}
    return {"parameters": groups, "header": {"points": points}}


def _first_frame(layout: C3DLayout) -> int:
    start = layout.param("TRIAL", "ACTUAL_START_FIELD")
    if start is not None and len(start) >= 2:
        return int(np.uint16(start[0])) + 65536 * int(np.uint16(start[1]))
    return layout.header_first


def read_block(path: str | Path, layout: C3DLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xyz (3, points, frames) float64 in file units, residual words (points, frames), analogs
    (frames, analog samples per frame) float32 as stored) for every frame the layout declares."""
    n, per_value = layout.n_frames, layout.bytes_per_value
    width = 4 * layout.points + layout.analog_per_frame
    offset = (layout.data_start - 1) * BLOCK
    if layout.is_float:
        raw = np.fromfile(path, dtype="<u1", count=n * width * 4, offset=offset)
        flat = dec_to_ieee(raw) if layout.processor == 85 else raw.view("<f4")
    else:
        flat = np.fromfile(path, dtype="<i2", count=n * width, offset=offset).astype(np.float32)
    if flat.size != n * width:
        raise ValueError(f"{path}: truncated data block ({flat.size * per_value} of {n * width * per_value} bytes)")
    frames = flat.reshape(n, width)
    points = frames[:, : 4 * layout.points].reshape(n, layout.points, 4)
    xyz = points[:, :, :3].astype(np.float64)
    if not layout.is_float:
        xyz *= layout.scale
    residual_words = points[:, :, 3].T.copy()
    return np.transpose(xyz, (2, 1, 0)), residual_words, frames[:, 4 * layout.points :].copy()


def write_long(
    source: str | Path, layout: C3DLayout, xyz: np.ndarray, residual_words: np.ndarray, analogs, target: Path
) -> None:
    """Write ``source`` with new point data (xyz (3, points, frames) in file units) as floats,
    its header and parameter section as stored and its analog samples as stored."""
    with open(source, "rb") as handle:
        head = bytearray(handle.read((layout.data_start - 1) * BLOCK))
    scale = -abs(float(layout.scale))
    section_start = (layout.parameter_block - 1) * BLOCK
    point_scale = layout.parameters.get(("POINT", "SCALE"))
    dec = layout.processor == 85
    pack = ieee_to_dec if dec else (lambda v: np.asarray(v, dtype="<f4").tobytes())
    head[12:16] = pack(np.array([scale]))
    if point_scale is not None and point_scale.data:
        if point_scale.type != 4 or len(point_scale.data) < 4:  # it could not say "floats"
            raise ValueError(f"POINT:SCALE is stored as type {point_scale.type}, not as a float")
        at = section_start + point_scale.at
        head[at : at + 4] = pack(np.array([scale]))
    n, width = xyz.shape[2], 4 * layout.points
    frames = np.empty((n, width + layout.analog_per_frame), dtype="<f4")
    block = frames[:, :width].reshape(n, layout.points, 4)
    block[:, :, :3] = np.transpose(xyz, (2, 1, 0))
    block[:, :, 3] = residual_words.T
    frames[:, width:] = np.asarray(analogs, dtype=np.float32).reshape(n, -1)
    with open(target, "wb") as out:
        out.write(bytes(head))
        if dec:
            out.write(ieee_to_dec(frames))
        else:
            frames.tofile(out)
        padding = -out.tell() % BLOCK
        out.write(b"\0" * padding)


def header_frame_fields(path: str | Path) -> tuple[int, int]:
    """(first, last) frame words of the header, for tests and diagnostics."""
    with open(path, "rb") as handle:
        head = handle.read(12)
    return struct.unpack_from("<HH", head, 6)
