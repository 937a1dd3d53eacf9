"""The Parquet take store: one file per take, partitioned by dataset and subject.

Layout: ``ROOT/dataset=<name>/subject=<id>/<take_id>.parquet``. Columns are those of
``mocap_core.io.parquet`` (one row per frame and marker: frame, time_s, marker, x, y, z,
observed, filled, std_mm, r95_mm) plus take_id and split, so takes of one subject that share frame
numbers stay apart in a query over the store; file metadata adds take_id, subject, dataset
and split to that module's (frame_rate, first_frame, units, marker_set, source_sha256).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mocap_core.io.files import atomic_write
from mocap_core.io.parquet import result_table
from mocap_core.markerset import MarkerSet
from mocap_core.result import FillResult
from mocap_core.take import Take


def take_file(root: Path, dataset: str, subject: str, take_id: str) -> Path:
    return root / f"dataset={dataset}" / f"subject={subject}" / f"{take_id}.parquet"


def write_take(take: Take, target: Path, **labels: str) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    nothing = np.zeros(take.observed.shape, dtype=bool)
    table = result_table(take, FillResult(take, nothing, ~take.observed, "observed"))
    for column in ("take_id", "split"):
        if column in labels:
            values = pa.DictionaryArray.from_arrays(
                pa.array(np.zeros(table.num_rows, dtype=np.int32)), pa.array([labels[column]])
            )
            table = table.append_column(column, values)
    meta = {k.encode(): v.encode() for k, v in labels.items()}
    table = table.replace_schema_metadata({**table.schema.metadata, **meta})
    atomic_write(target, lambda tmp: pq.write_table(table, tmp))


def stored_metadata(path: Path) -> dict[str, str]:
    import pyarrow.parquet as pq

    raw = pq.read_schema(path).metadata or {}
    return {k.decode(): v.decode() for k, v in raw.items()}


def read_take(path: Path) -> Take:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    marker_set = MarkerSet.from_dict(json.loads(meta["marker_set"]))
    m = len(marker_set)
    n = table.num_rows // m
    xyz = np.stack([table[c].to_numpy(zero_copy_only=False) for c in "xyz"], axis=1).astype(np.float64)
    return Take(
        positions=xyz.reshape(n, m, 3),
        marker_set=marker_set,
        frame_rate=float(meta["frame_rate"]),
        source_path=meta.get("source_name", str(path)),
        sha256=meta.get("source_sha256", ""),
        first_frame=int(meta.get("first_frame", "1")) - 1,
    )
