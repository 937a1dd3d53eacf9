"""Filled takes as Parquet: one row per (frame, marker), long format.

Columns: frame (int32, the C3D's own frame number, 1-based from the file's first frame),
time_s (float64, (frame - 1) / frame_rate), marker (dictionary string), x, y, z (float64, mm,
the C3D's own axes; null where still missing), observed (bool: in the original), filled
(bool: estimated by the fill), std_mm (float64: estimated standard deviation of a filled
sample, per axis; null otherwise), r95_mm (float64: radius of the sphere around a filled
sample that holds the true position 95 % of the time; null otherwise). File metadata:
frame_rate, first_frame (the frame number of the first row), units (mm), marker_set,
source_sha256, source_name, method.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mocap_core.io.files import atomic_write
from mocap_core.result import FillResult
from mocap_core.take import Take


def result_table(original: Take, result: FillResult):
    import pyarrow as pa

    n, m = original.n_frames, original.n_markers
    pos = result.take.positions.reshape(n * m, 3)
    std = result.std_mm if result.std_mm is not None else np.full((n, m), np.nan)
    r95 = result.r95_mm if result.r95_mm is not None else np.full((n, m), np.nan)
    columns = {
        "frame": pa.array(np.repeat(original.frame_numbers.astype(np.int32), m)),
        "time_s": pa.array(np.repeat(original.times_s, m)),
        "marker": pa.DictionaryArray.from_arrays(
            pa.array(np.tile(np.arange(m, dtype=np.int32), n)), pa.array(list(original.labels))
        ),
    }
    for axis, name in enumerate("xyz"):
        values = pos[:, axis]
        columns[name] = pa.array(values, mask=np.isnan(values))
    columns["observed"] = pa.array(original.observed.ravel())
    columns["filled"] = pa.array(result.filled.ravel())
    flat_std = std.ravel()
    columns["std_mm"] = pa.array(flat_std, mask=np.isnan(flat_std))
    flat_r95 = r95.ravel()
    columns["r95_mm"] = pa.array(flat_r95, mask=np.isnan(flat_r95))
    meta = {
        "frame_rate": str(original.frame_rate),
        "first_frame": str(int(original.frame_numbers[0]) if n else original.first_frame + 1),
        "units": "mm",
        "marker_set": json.dumps(original.marker_set.to_dict()),
        "source_sha256": original.sha256,
        "source_name": original.name,
        "method": result.method,
    }
    return pa.table(columns).replace_schema_metadata(meta)


def write_result_parquet(original: Take, result: FillResult, target: str | Path) -> None:
    import pyarrow.parquet as pq

    table = result_table(original, result)
    atomic_write(Path(target), lambda tmp: pq.write_table(table, tmp))
