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


def check_consistent(path: Path, layout: C3DLayout) -> None:
    """Refuse files whose header and parameters disagree about the data (before ezc3d reads it)."""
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
