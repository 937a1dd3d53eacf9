"""The ingest flow: manifest entries -> verified C3D -> partitioned Parquet store."""

from __future__ import annotations

from pathlib import Path

from prefect import flow, task

from mocap_core.io.c3d import C3DError
from mocap_core.io.isolated import read_take_isolated
from mocap_core.markerset import BUILTIN_MARKER_SETS, builtin_marker_set
from pipelines import settings, store
from pipelines.manifest import ManifestError, read_manifest, resolve_entry


@task
def ingest_take(entry, data_root: str | None, store_root: str, dataset: str) -> dict:
    """One manifest entry -> Parquet; skipped when the source is unchanged."""
    target = store.take_file(Path(store_root), dataset, entry.subject, entry.take_id)
    if target.is_file() and store.stored_metadata(target).get("source_sha256") == entry.sha256:
        return {"take_id": entry.take_id, "status": "unchanged", "path": str(target)}
    source = resolve_entry(entry, Path(data_root) if data_root else None, settings.cache_dir())
    named = builtin_marker_set(entry.marker_set) if entry.marker_set in BUILTIN_MARKER_SETS else None
    take = read_take_isolated(source, named)  # 'file': the file's own physical markers
    store.write_take(take, target, take_id=entry.take_id, subject=entry.subject, dataset=dataset, split=entry.split)
    return {"take_id": entry.take_id, "status": "written", "path": str(target)}


@flow(name="mocap-fill-ingest")
def ingest_flow(manifest_path: str, store_root: str, data_root: str | None = None) -> list[dict]:
    manifest = read_manifest(manifest_path)
    root = data_root or (str(manifest.data_root) if manifest.data_root else None)
    futures = [ingest_take.submit(e, root, store_root, manifest.name) for e in manifest.entries]
    out = []
    for entry, future in zip(manifest.entries, futures, strict=True):
        try:
            out.append(future.result())
        except (ManifestError, C3DError, OSError) as exc:
            out.append({"take_id": entry.take_id, "status": "rejected", "reason": str(exc)})
    return out
