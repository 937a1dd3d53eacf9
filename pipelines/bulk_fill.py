"""The bulk fill flow: every take in an inbox filled into an outbox, bad files reported and
never stopping the batch, inputs never modified, reruns skipping what is done."""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

from prefect import flow, task, unmapped
from prefect.futures import as_completed
from prefect.task_runners import ThreadPoolTaskRunner

from mocap_core.batch_report import write_batch_report
from mocap_core.fill_job import FILE_ERRORS, Chosen, failure_line, fill_file, finished_report, lone_outputs, report_path
from mocap_core.fillers.registry import build_filler, check_settings, filler_settings
from mocap_core.io.files import write_json
from mocap_core.io.isolated import marker_labels_isolated, read_take_isolated
from mocap_core.io.locking import folder_lock, remove_stale_parts
from mocap_core.io.model_store import load_model
from mocap_core.markerset import best_marker_set
from mocap_core.routing import missing_samples
from mocap_core.sessions import group_sessions, input_facts, is_still, read_session_take, session_takes
from mocap_core.take import model_mismatch
from mocap_fill.progress import progress
from pipelines import tracking

FALLBACK_METHOD = "trial-pca"  # for takes of a marker set no model knows: needs no training


@task
def fill_take_task(
    source: str, relative: str, models: dict, outbox: str, method: str, settings: dict, session: list | None = None
) -> dict:
    """Fill one take into ``outbox/relative`` (its place in the inbox's tree) with the model of
    the marker set that best matches the file's physical markers (``models``: {set: [version,
    directory]}); a take that matches no model's set is filled by the model-free fallback on
    its own markers, and the report says so. Skipped if already filled the same way; an output
    found without its fill.json is filled again. ``session``: the other takes of its session
    (``mocap_core.sessions``), the subject takes of an adaptive fill."""
    path, target = Path(source), Path(outbox) / relative
    outputs = [target, target.with_suffix(".parquet")]
    try:
        loaded = {
            name: (version, _model(d, (Path(d) / "model.json").stat().st_mtime_ns))
            for name, (version, d) in models.items()
        }
        if _done_by_a_current_model(path, outputs, loaded, method, settings):
            return {"file": relative, "status": "skipped"}  # decided from fill.json: no C3D read
        lone = bool(lone_outputs(outputs))
        chosen, version = _choose(path, loaded, method, settings)
        if session and version != "none" and method == "adaptive":
            chosen = _with_session(chosen, session)
        if _already_done(path, outputs, chosen.record):
            return {"file": relative, "status": "skipped"}
        done = fill_file(path, chosen, outputs)
    except FILE_ERRORS as exc:
        return {"file": relative, "status": "rejected", "reason": failure_line(path, exc)}
    return (
        {
            "file": relative,
            "status": "filled",
            "method": done.result.method,
            "model_version": version,
            "filled": done.result.n_filled,
            "left": done.result.n_unfilled,
            "marker_set": chosen.take.marker_set.name,
            "left_open": done.report["left_open"],
        }
        | ({"repaired": "an output without its fill.json was filled again"} if lone else {})
        | ({"session": done.report["session"]} if "session" in done.report else {})
    )


def _with_session(chosen: Chosen, session: list) -> Chosen:
    """``chosen`` with its filler placing never-seen markers from the session's other takes."""
    marker_set = chosen.take.marker_set
    takes, record = session_takes([Path(p) for p in session], lambda p: _session_take(str(p), _stamp(p), marker_set))
    filler = chosen.filler.for_subject(takes) if takes else chosen.filler
    return dataclasses.replace(chosen, filler=filler, record=chosen.record | {"session": record})


def _stamp(path: Path) -> tuple:
    try:
        stat = path.stat()
    except OSError:
        return ()
    return (stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=64)
def _session_take(path: str, _stamp: tuple, marker_set):
    """Each session take read once per version of the file, for every take of its session."""
    return read_session_take(Path(path), marker_set)


def _still(path: Path) -> bool:
    try:
        return is_still(read_take_isolated(path).positions)
    except FILE_ERRORS:
        return False


def _choose(path: Path, loaded: dict, method: str, settings: dict) -> tuple[Chosen, str]:
    """The model of the take's marker set, or the model-free fallback when none fits."""
    labels = marker_labels_isolated(path)  # a crash costs only this file
    own = read_take_isolated(path)  # the file's own markers: where its gaps are routes the take
    chosen = best_marker_set(labels, [m.marker_set_ for _, m in loaded.values()], missing_samples(own))
    known = ", ".join(sorted(loaded)) or "none"
    take = read_take_isolated(path, chosen) if chosen is not None else None
    if take is not None and model_mismatch(take, labels) is None:
        version, model = loaded[chosen.name]
        filler = build_filler(method, model, settings)
        note = ""
    else:
        version, take = "none", own
        filler = build_filler(FALLBACK_METHOD)
        note = f"no model for this take's marker set (models: {known}): filled by {FALLBACK_METHOD}"
    record = {
        "model_version": version,
        "marker_set": take.marker_set.name,
        "method": filler.method,
        "settings": filler_settings(filler),
        "note": note,
    }
    return Chosen(filler, take, labels, record, file_take=own, models=known), version


@functools.lru_cache(maxsize=4)
def _model(model_dir: str, _written_ns: int):
    """Each worker process loads (and checks) a model once per version of its files."""
    return load_model(model_dir)


def _already_done(source: Path, outputs: list[Path], record: dict) -> bool:
    data = finished_report(source, outputs)
    key = _run_key(record["model_version"], record["method"], record["settings"])
    return data is not None and _run_key(data.get("model_version"), data.get("method"), data.get("settings")) == key


def _done_by_a_current_model(source: Path, outputs: list[Path], loaded: dict, method: str, settings: dict) -> bool:
    """Filled before, every output in place, by the current model of its set with the same
    method and settings."""
    data = finished_report(source, outputs)
    if data is None or data.get("marker_set") not in loaded:
        return False
    version, model = loaded[data["marker_set"]]
    key = _run_key(version, method, filler_settings(build_filler(method, model, settings)))
    return _run_key(data.get("model_version"), data.get("method"), data.get("settings")) == key


def _run_key(version: str | None, method: str | None, settings: dict | None) -> str:
    return json.dumps([version, method, settings], sort_keys=True)


@flow(name="mocap-fill-bulk-fill", task_runner=ThreadPoolTaskRunner(max_workers=2))
def fill_flow(
    inbox: str,
    outbox: str,
    model_dir: str | None = None,
    lock_timeout_s: float = 60.0,
    method: str = "adaptive",
    settings: dict | None = None,
    session: bool = True,
) -> dict:
    """Fill every take in ``inbox`` not yet filled by the current model and settings; bad
    files are listed in ``outbox/rejected.json`` and never stop the batch; inputs are never
    modified. A second job on the same outbox waits up to ``lock_timeout_s``, then gives up.
    ``session``: fill each adaptive take with the other takes of its session (``mocap_core.sessions``)."""
    typed = check_settings(method, settings)
    with folder_lock(Path(outbox), timeout_s=lock_timeout_s):
        remove_stale_parts(Path(outbox))
        return _fill_batch(inbox, outbox, model_dir, method, typed, session)


def _fill_batch(
    inbox: str, outbox: str, model_dir: str | None, method: str, settings: dict, session: bool = True
) -> dict:
    if not Path(inbox).is_dir():
        raise ValueError(f"{inbox}: the inbox is not a folder")
    if model_dir is None:
        models = {name: [version, str(path)] for name, (version, path) in tracking.champions().items()}
        if not models:
            raise ValueError("no champion model in the registry: train one first or pass --model")
        model_names = {name: f"{tracking.registered_name(name)} version {v}" for name, (v, _) in models.items()}
    else:
        model_path = Path(model_dir)
        meta = json.loads((model_path / "model.json").read_text())
        models = {meta["marker_set"]["name"]: ["dir:" + meta["files"]["arrays.npz"][:16], str(model_path)]}
        model_names = {name: f"{model_path} ({name}, {v})" for name, (v, _) in models.items()}
    out = Path(outbox)
    out.mkdir(parents=True, exist_ok=True)
    sources = sorted(p for p in Path(inbox).rglob("*") if p.suffix.lower() == ".c3d" and p.is_file())
    mates = group_sessions(input_facts(sources), still=_still) if session and method == "adaptive" else {}
    futures = fill_take_task.map(
        [str(p) for p in sources],
        [str(p.relative_to(inbox)) for p in sources],  # the outbox mirrors the inbox's tree
        models=unmapped(models),
        outbox=unmapped(str(out)),
        method=unmapped(method),
        settings=unmapped(settings),
        session=[[str(m) for m in mates.get(p, [])] for p in sources],
    )
    with progress("fill", len(sources), "takes") as step:
        for done, future in enumerate(as_completed(futures), 1):
            step(done, len(sources), future.result()["file"])
    records = [f.result() for f in futures]
    rejected = [r for r in records if r["status"] == "rejected"]
    summary = {
        "models": {name: version for name, (version, _) in models.items()},
        "method": method,
        "settings": settings,
        "inputs": len(sources),
        "skipped_done": sum(r["status"] == "skipped" for r in records),
        "filled": sum(r["status"] == "filled" for r in records),
        "filled_by_model": _count_by_model(records, model_names),
        "left_open": {r["file"]: r["left_open"] for r in records if r.get("left_open")},
        "rejected": rejected,
        "sessions": {r["file"]: r["session"] for r in records if r.get("session")},
    }
    write_json(out / "rejected.json", rejected)
    write_json(out / "batch.json", summary)
    done = [report_path(out / r["file"]) for r in records if r["status"] != "rejected"]
    write_batch_report(out, done, rejected)
    return summary


def _count_by_model(records: list[dict], model_names: dict[str, str]) -> dict[str, int]:
    """Takes filled per model, each named as registered (``mocap-fill-pig59 version 1``) or by its
    directory; takes no model's set fits are counted under the fallback method."""
    counts: dict[str, int] = {}
    for record in records:
        if record["status"] != "filled":
            continue
        if record.get("model_version") == "none":
            name = f"none ({FALLBACK_METHOD} on the file's own markers)"
        else:
            marker_set = record.get("marker_set")
            name = model_names.get(marker_set, f"{marker_set} {record.get('model_version')}")
        counts[name] = counts.get(name, 0) + 1
    return counts
