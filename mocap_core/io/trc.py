"""OpenSim TRC output.

Coordinates are written in the C3D's own laboratory axes and units (for the CMU data: z up,
millimetres); no axis swap is applied, so rotate in OpenSim if your model expects y up.
Every row has every column: a sample that is still missing is written as ``nan`` in each of
its three coordinates, as OpenSim's own TRC writer does (its reader counts the fields of each
row and refuses a row that ends in empty ones).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mocap_core.io.files import atomic_write
from mocap_core.take import Take

MISSING = "nan"  # what OpenSim's TRCFileAdapter writes for a missing coordinate, and reads back


def trc_labels(labels: tuple[str, ...] | list[str]) -> list[str]:
    """Marker names safe for TRC's tab-separated header: tabs, newlines and other control or blank
    characters become ``_`` (a label must stay one column), empty names get ``M<n>``, and names
    made equal by this get ``_2``, ``_3``, ... so each column keeps its own name."""
    out: list[str] = []
    seen: set[str] = set()
    for i, label in enumerate(labels, start=1):
        name = re.sub(r"[\x00-\x1f\x7f\s]+", "_", str(label).strip()) or f"M{i}"
        candidate, k = name, 2
        while candidate in seen:
            candidate, k = f"{name}_{k}", k + 1
        seen.add(candidate)
        out.append(candidate)
    return out


def trc_text(take: Take, file_name: str) -> str:
    n, m = take.n_frames, take.n_markers
    file_name = trc_labels([file_name])[0]
    rate = f"{take.frame_rate:.6g}"
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{file_name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate}\t{rate}\t{n}\t{m}\tmm\t{rate}\t{take.first_frame + 1}\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{label}\t\t" for label in trc_labels(take.labels)),  # 2 + 3 m fields
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)),
        "",
    ]
    values = np.char.mod("%.5f", take.positions.reshape(n, 3 * m))
    values[np.isnan(take.positions.reshape(n, 3 * m))] = MISSING
    for row, number, time_s in zip(values, take.frame_numbers, take.times_s, strict=True):
        lines.append(f"{number}\t{time_s:.6f}\t" + "\t".join(row))
    return "\n".join(lines) + "\n"


def write_trc(take: Take, target: str | Path) -> None:
    target = Path(target)
    text = trc_text(take, target.name)
    atomic_write(target, lambda tmp: tmp.write_text(text))
