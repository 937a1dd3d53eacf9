"""Checks that a C3D file's header, parameters and coordinates agree, and the memory cap."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from mocap_core.io.c3d_precheck import MAX_HEADER_FRAMES, C3DLayout

# No optical capture volume is a kilometre across: a coordinate beyond it is a corrupt file.
MAX_ABS_MM = 1e6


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


def _word(values: np.ndarray | None) -> int | None:
    """The first value of an integer parameter as the unsigned 16-bit word the standard stores."""
    if values is None or not len(values) or not np.isfinite(float(values[0])):
        return None
    return int(values[0]) if values.dtype.kind == "f" else int(np.uint16(values[0]))


def _field(values: np.ndarray | None) -> int | None:
    """TRIAL:ACTUAL_START_FIELD / END_FIELD: two 16-bit words, low first."""
    if values is None or len(values) < 2 or values.dtype.kind == "f":
        return None
    return int(np.uint16(values[0])) + 65536 * int(np.uint16(values[1]))


def check_consistent(path: Path, layout: C3DLayout) -> None:
    """Refuse files whose header and parameters disagree about the data (before ezc3d reads it),
    whatever the data format: where the data start, how many points and frames, the frame range,
    the scale factor, the rates and the analog sample counts."""
    _check_data_start(path, layout)
    frames = layout.param("POINT", "FRAMES")
    if layout.header_last < MAX_HEADER_FRAMES and frames is not None and len(frames):
        declared = int(frames[0]) if frames.dtype.kind == "f" else int(np.uint16(frames[0]))
        if declared != layout.n_frames:
            raise C3DError(f"{path}: POINT:FRAMES is {declared}, the header declares {layout.n_frames} frames")
    used = layout.param("POINT", "USED")
    if used is not None and len(used) and int(np.uint16(used[0])) != layout.points:
        raise C3DError(f"{path}: POINT:USED is {int(np.uint16(used[0]))}, the header declares {layout.points} points")
    scale = layout.param("POINT", "SCALE")
    if scale is not None and len(scale) and layout.points:
        value = float(scale[0])
        if not np.isfinite(value) or value == 0:
            raise C3DError(f"{path}: POINT:SCALE is {value}")
        if (value < 0) != layout.is_float or (
            not layout.is_float and abs(value - layout.scale) > 1e-4 * abs(layout.scale)
        ):
            raise C3DError(f"{path}: POINT:SCALE {value:g} disagrees with the header's scale factor {layout.scale:g}")
    _check_frame_range(path, layout)
    _check_rates(path, layout)


def _check_data_start(path: Path, layout: C3DLayout) -> None:
    if layout.data_start <= layout.parameter_block:
        raise C3DError(
            f"{path}: corrupt header (the data start at block {layout.data_start}, which is not after the "
            f"parameter section at block {layout.parameter_block})"
        )
    declared = _word(layout.param("POINT", "DATA_START"))
    if declared and declared != layout.data_start:  # 0: not filled in by some writers
        raise C3DError(
            f"{path}: truncated or corrupt header (the data start at block {layout.data_start} by the header, "
            f"at block {declared} by POINT:DATA_START)"
        )


def _check_frame_range(path: Path, layout: C3DLayout) -> None:
    if layout.header_last >= MAX_HEADER_FRAMES:
        return  # a long take: the range lives in TRIAL only
    first = _field(layout.param("TRIAL", "ACTUAL_START_FIELD"))
    last = _field(layout.param("TRIAL", "ACTUAL_END_FIELD"))
    if first and last and (first, last) != (layout.header_first, layout.header_last):
        raise C3DError(
            f"{path}: corrupt header or parameter section (frames {layout.header_first}-{layout.header_last} "
            f"by the header, {first}-{last} by TRIAL:ACTUAL_START_FIELD/END_FIELD)"
        )


def _check_rates(path: Path, layout: C3DLayout) -> None:
    rate = layout.param("POINT", "RATE")
    point_rate = float(rate[0]) if rate is not None and len(rate) and rate.dtype.kind == "f" else None
    if point_rate and np.isfinite(point_rate) and not np.isclose(point_rate, layout.rate, rtol=1e-4):
        raise C3DError(f"{path}: the header's frame rate {layout.rate:g} Hz disagrees with POINT:RATE {point_rate:g}")
    channels = _word(layout.param("ANALOG", "USED"))
    analog = layout.param("ANALOG", "RATE")
    analog_rate = float(analog[0]) if analog is not None and len(analog) and analog.dtype.kind == "f" else None
    if channels and analog_rate and not layout.analog_per_frame:
        raise C3DError(
            f"{path}: corrupt header (no analog samples per frame, but ANALOG:USED is {channels} channels "
            f"at {analog_rate:g} Hz)"
        )
    if not layout.analog_per_frame or not channels:
        return
    if layout.analog_per_channel and layout.analog_per_channel * channels != layout.analog_per_frame:
        raise C3DError(
            f"{path}: corrupt header ({layout.analog_per_frame} analog samples per frame, but "
            f"{layout.analog_per_channel} per channel for ANALOG:USED {channels} channels)"
        )
    expected = layout.rate * layout.analog_per_frame / channels
    if analog_rate and np.isfinite(analog_rate) and not np.isclose(analog_rate, expected, rtol=1e-3):
        raise C3DError(
            f"{path}: ANALOG:RATE {analog_rate:g} Hz disagrees with the header "
            f"({layout.analog_per_frame // channels} samples per frame at {layout.rate:g} Hz)"
        )


def check_coordinates(path: Path, positions: np.ndarray, what: str = "holds") -> None:
    """Every present coordinate must be finite and inside a kilometre (positions in mm, NaN = missing)."""
    flat = positions.reshape(-1)  # fmax/fmin ignore NaN and keep inf
    largest = max(float(np.fmax.reduce(flat, initial=0.0)), -float(np.fmin.reduce(flat, initial=0.0)))
    if not np.isfinite(largest):
        raise C3DError(f"{path}: {what} non-finite coordinates: corrupt scale factor or data")
    if largest > MAX_ABS_MM:
        raise C3DError(
            f"{path}: {what} coordinates up to {largest:.3g} mm, beyond any capture volume: "
            "corrupt scale factor or data"
        )
