"""The Prefect flows and MLflow tracking, run for real on the bundled sample takes."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from mocap_core.io.files import file_sha256
from pipelines import settings
from pipelines.manifest import ManifestError, read_manifest, resolve_entry
from tests.conftest import ROOT, SAMPLES, SHARED

SAMPLE_MANIFEST = ROOT / "data_manifests" / "samples.csv"
EVALUATED = ["adaptive", "linear"]  # the primary method and a model-free one: the flows' plumbing, not the scores


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mocap-fill-home")
    saved = {k: os.environ.get(k) for k in ("MOCAP_FILL_HOME", "MLFLOW_TRACKING_URI", "PREFECT_HOME")}
    for key in saved:
        os.environ.pop(key, None)
    settings.configure(folder)
    yield folder
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture(scope="module")
def flows(home):
    from pipelines import flows

    return flows


@pytest.fixture(scope="module")
def trained(home, flows):
    """A first training run on the samples: it registers the first champion."""
    return flows.train_flow([str(SAMPLE_MANIFEST)], str(home / "store"), missing=[5], seeds=[0], methods=EVALUATED)


def _result_files(home: Path) -> set[str]:
    return {p.name for p in (home / "results").iterdir()}


def test_manifest_checksum_mismatch_names_both(tmp_path):
    text = SAMPLE_MANIFEST.read_text().replace("b46fd695", "00000000")
    bad = tmp_path / "bad.csv"
    bad.write_text(text.replace("# data_root: ..", f"# data_root: {ROOT}"))
    manifest = read_manifest(bad)
    with pytest.raises(ManifestError, match=r"has sha256 b46fd695\w+, the manifest expects 00000000"):
        resolve_entry(manifest.entries[0], manifest.data_root, tmp_path)


@pytest.mark.parametrize("path", ["../outside.c3d", "/etc/passwd", "link/02_05.c3d"])
def test_manifest_paths_cannot_leave_the_data_root(tmp_path, path):
    root = tmp_path / "root"
    root.mkdir()
    (root / "link").symlink_to(SAMPLES)  # points outside the root
    entry = read_manifest(SAMPLE_MANIFEST).entries[0].__class__("t", "s", "", path, "0" * 64, "train", "cmu41")
    with pytest.raises(ManifestError, match="data root"):
        resolve_entry(entry, root, tmp_path / "cache")


@pytest.mark.parametrize(
    ("column", "value"), [("take_id", "../../../../x"), ("subject", "../../x"), ("take_id", "a/b"), ("subject", ".")]
)
def test_manifest_names_cannot_leave_the_store(tmp_path, column, value):
    from pipelines.manifest import write_manifest

    entry = read_manifest(SAMPLE_MANIFEST).entries[0]
    bad = write_manifest(tmp_path / "bad.csv", [entry.__class__(**{**entry.__dict__, column: value})], ROOT)
    with pytest.raises(ManifestError, match=rf"bad.csv: line \d+: {column} '.*' must be letters"):
        read_manifest(bad)


def test_written_manifest_reads_back(tmp_path):
    from pipelines.manifest import write_manifest

    original = read_manifest(SAMPLE_MANIFEST)
    copy = read_manifest(write_manifest(tmp_path / "copy.csv", list(original.entries), original.data_root))
    assert copy.entries == original.entries and copy.data_root == original.data_root


def test_manifest_urls_are_fetched_once_and_verified(tmp_path):
    entry = read_manifest(SAMPLE_MANIFEST).entries[0]
    url_entry = entry.__class__(**{**entry.__dict__, "path": (SAMPLES / "02_05.c3d").as_uri()})
    first = resolve_entry(url_entry, None, tmp_path)
    assert first.is_relative_to(tmp_path) and first.read_bytes() == (SAMPLES / "02_05.c3d").read_bytes()
    assert resolve_entry(url_entry, None, tmp_path) == first


@pytest.mark.slow
def test_ingest_writes_partitioned_parquet_and_skips_unchanged(home, flows):
    from mocap_core import CMU41, read_take
    from pipelines import store

    store_root = home / "store"
    first = flows.ingest_flow(str(SAMPLE_MANIFEST), str(store_root))
    assert {r["status"] for r in first} == {"written"}
    path = store_root / "dataset=samples" / "subject=cmu-85" / "85_02.parquet"
    back = store.read_take(path)
    np.testing.assert_array_equal(back.positions, read_take(SAMPLES / "85_02.c3d", CMU41).positions)
    assert store.stored_metadata(path)["split"] == "train"
    import pyarrow.dataset as ds

    # the whole store as one table, as duckdb or polars read it: takes stay apart by take_id
    table = ds.dataset(store_root, format="parquet", partitioning="hive").to_table().to_pandas()
    per_take = table.groupby("take_id", observed=True)
    assert set(per_take.groups) == {"02_05", "85_02", "cmu_dribble_shoot_basketball"}
    assert (per_take["split"].first() == ["train", "train", "test"]).all()
    assert per_take["frame"].min()["cmu_dribble_shoot_basketball"] == 187  # the C3D's own numbers
    again = flows.ingest_flow(str(SAMPLE_MANIFEST), str(store_root))
    assert {r["status"] for r in again} == {"unchanged"}


@pytest.mark.slow
def test_train_logs_registers_and_compares(home, flows, trained):
    import mlflow

    store_root = str(home / "store")
    first = trained
    assert first["alias"] == "champion"
    cached = _result_files(home)
    second = flows.train_flow([str(SAMPLE_MANIFEST)], store_root, missing=[5], seeds=[0], methods=EVALUATED)
    # segmentation and forest came from the cache; only the champion's score is new
    assert len(_result_files(home) - cached) == 1 and cached <= _result_files(home)
    assert second["champion_score"] == pytest.approx(first["score"])
    # the identical retrain reproduced the champion: no second registered version
    assert second["version"] == first["version"] and not second["new_version"] and second["alias"] == "champion"
    run = mlflow.get_run(second["run_id"])
    assert run.data.metrics["rmse_mm.adaptive.protocol.N5"] == pytest.approx(second["score"])  # what crowns
    assert "rmse_mm.linear.S2" in run.data.metrics and "fill.adaptive.prior_frames" in run.data.params
    assert any(k.startswith("manifest.samples.sha256") for k in run.data.params)
    client = mlflow.MlflowClient()
    assert str(client.get_model_version_by_alias("mocap-fill-cmu41", "champion").version) == first["version"]

    model = mlflow.pyfunc.load_model("models:/mocap-fill-cmu41@champion")
    local = Path(mlflow.artifacts.download_artifacts("models:/mocap-fill-cmu41@champion"))
    requirements = (local / "requirements.txt").read_text()
    assert "mocap-fill" not in requirements and "ezc3d==" in requirements  # servable from PyPI alone
    assert (local / "code" / "mocap_core" / "adaptive" / "filler.py").is_file()
    assert model.metadata.get_params_schema() is not None and model.metadata.get_input_schema() is None
    from mocap_core import CMU41, read_take
    from mocap_core.io.parquet import result_table
    from mocap_core.result import FillResult

    take = read_take(SAMPLES / "cmu_dribble_shoot_basketball.c3d", CMU41)
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[100:200, 5] = True
    gapped = take.with_missing(removed)
    frame = result_table(gapped, FillResult(gapped, removed & False, removed, "x")).to_pandas()
    with pytest.raises(ValueError, match="give the frame rate"):
        model.predict(frame[["frame", "marker", "x", "y", "z"]])
    out = model.predict(frame[["frame", "marker", "x", "y", "z"]], params={"frame_rate": 120.0})
    import io

    from mlflow.pyfunc.scoring_server import predictions_to_json

    served = io.StringIO()
    predictions_to_json(out, served)  # what `mlflow models serve` sends back
    rows = json.loads(served.getvalue(), parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))["predictions"]
    assert len(rows) == len(out) and any(r["std_mm"] is None for r in rows)
    prefixed = frame.assign(marker="Male:" + frame["marker"].astype(str))[["frame", "marker", "x", "y", "z"]]
    slow = model.predict(prefixed, params={"frame_rate": 120.0, "n_em_iterations": 1})
    assert int(slow["filled"].sum()) == 100 and not np.allclose(slow["x"].astype(float), out["x"].astype(float))
    assert int(out["filled"].sum()) == 100 and out[["x", "y", "z"]].notna().all().all()


@pytest.mark.slow
def test_bulk_fill_mirrors_the_inbox_tree(home, flows, trained, tmp_path):
    """Two takes with one name in different folders both get their own outputs."""
    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    for folder, name in (("day1", "85_02.c3d"), ("day2", "02_05.c3d")):
        (inbox / folder).mkdir(parents=True)
        shutil.copy(SAMPLES / name, inbox / folder / "take.c3d")
    summary = flows.fill_flow(str(inbox), str(outbox), method="linear")
    assert summary["filled"] == 2 and summary["method"] == "linear"
    for folder in ("day1", "day2"):
        report = json.loads((outbox / folder / "take.fill.json").read_text())
        assert report["source_sha256"] == file_sha256(inbox / folder / "take.c3d")
        assert report["method"] == "linear" and report["settings"] == {"min_observed_markers": 4, "max_blackout_s": 0.1}
        assert (outbox / folder / "take.c3d").is_file() and (outbox / folder / "take.parquet").is_file()
    with pytest.raises(ValueError, match="adaptive: unknown setting"):
        flows.fill_flow(str(inbox), str(outbox), settings={"nonsense": 1})


@pytest.mark.slow
def test_bulk_fill_rejects_bad_files_and_skips_done(home, flows, trained, tmp_path):
    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    inbox.mkdir()
    shutil.copy(SAMPLES / "85_02.c3d", inbox / "good.c3d")
    (inbox / "broken.c3d").write_bytes(b"\x02\x50" + b"\x00" * 100)
    before = {p.name: p.read_bytes() for p in inbox.iterdir()}
    summary = flows.fill_flow(str(inbox), str(outbox))
    assert summary["filled"] == 1 and [r["file"] for r in summary["rejected"]] == ["broken.c3d"]
    assert "truncated" in summary["rejected"][0]["reason"]
    assert {p.name for p in outbox.iterdir()} >= {"good.c3d", "good.parquet", "good.fill.json", "rejected.json"}
    report = json.loads((outbox / "good.fill.json").read_text())
    assert report["model_version"] == summary["models"]["cmu41"] and report["marker_set"] == "cmu41"
    from tests.test_batch_report import check_report_against_outputs

    check_report_against_outputs(outbox, {"good.fill.json"}, {"broken.c3d"})
    again = flows.fill_flow(str(inbox), str(outbox))
    assert again["skipped_done"] == 1 and again["filled"] == 0
    check_report_against_outputs(outbox, {"good.fill.json"}, {"broken.c3d"})  # a skipped take keeps its row
    assert {p.name: p.read_bytes() for p in inbox.iterdir()} == before


@pytest.mark.slow
def test_schedules_are_cron_deployments(home):
    import argparse

    from pipelines.commands import deployments

    args = argparse.Namespace(
        inbox="in",
        outbox="out",
        model=None,
        training_inbox="train-in",
        manifests=[str(SAMPLE_MANIFEST)],
        store=None,
        cron="0 2 * * *",
        retrain_cron="0 4 * * 0",
        method="adaptive",
        set=["prior_frames=500"],
        session="on",
    )
    cleanup, retrain = deployments(args)
    assert cleanup.parameters["inbox"] == str(Path("in").resolve())  # a worker may start anywhere
    assert cleanup.parameters["settings"] == {"prior_frames": "500"}
    assert retrain.parameters["manifest_paths"] == [str(SAMPLE_MANIFEST.resolve())]
    args.set = ["prior_frames=lots"]
    with pytest.raises(ValueError, match="adaptive: prior_frames='lots': expected a number"):
        deployments(args)
    args.set = []
    assert cleanup.name == "nightly-cleanup" and retrain.name == "retrain-new-subjects"
    assert cleanup.schedules[0].schedule.cron == "0 2 * * *"
    assert cleanup.schedules[0].schedule.timezone == "UTC"


def test_a_second_job_on_the_same_outbox_waits_then_gives_up(tmp_path):
    from mocap_core.io.locking import FolderBusy, folder_lock

    with folder_lock(tmp_path, timeout_s=0):
        with pytest.raises(FolderBusy, match="another fill job is writing here"):
            with folder_lock(tmp_path, timeout_s=0.6, poll_s=0.1):
                pass
    with folder_lock(tmp_path, timeout_s=0):  # released: free again
        pass


@pytest.mark.slow
def test_a_killed_bulk_fill_leaves_no_partial_output_and_a_rerun_completes(home, flows, model_dir, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    inbox.mkdir()
    for i in range(12):
        shutil.copy(SAMPLES / "02_05.c3d", inbox / f"take{i:02d}.c3d")
    model = model_dir
    command = [
        sys.executable,
        "-m",
        "mocap_fill.cli",
        "pipeline",
        "fill",
        "--home",
        str(home),
        "--inbox",
        str(inbox),
        "--outbox",
        str(outbox),
        "--model",
        str(model),
    ]
    # its own process group, so the kill takes the job's Prefect server with it, as a crash would
    job = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not list(outbox.glob("*.fill.json")):
        time.sleep(0.05)
    os.killpg(job.pid, signal.SIGKILL)
    job.wait()
    from mocap_core import read_take
    from mocap_core.fill_job import finished_report

    # a kill between the renames leaves a fill.json without its outputs: not done
    done_before = {
        p.stem.removesuffix(".fill")
        for p in outbox.glob("*.fill.json")
        if finished_report(inbox / p.name.replace(".fill.json", ".c3d"), [p.with_suffix("").with_suffix(".c3d")])
    }
    assert 0 < len(done_before) < 12, "the job must be killed mid-batch"
    for path in outbox.glob("*.c3d"):
        if not path.name.startswith("."):
            read_take(path)  # whatever is visible is complete, with its fill.json
            assert path.with_suffix(".fill.json").is_file()
    summary = flows.fill_flow(str(inbox), str(outbox), str(model))
    assert summary["skipped_done"] == len(done_before)
    assert summary["filled"] + summary["skipped_done"] == 12
    assert not list(outbox.glob(".*.part*"))
    assert len(list(outbox.glob("*.fill.json"))) == 12 and len(list(outbox.glob("*.gaps.png"))) == 12


@pytest.mark.slow
def test_bulk_fill_runs_on_an_existing_dask_cluster(home, flows, model_dir, tmp_path):
    """The same flow, mapped over a Dask scheduler at a tcp:// address (a local cluster here)."""
    from distributed import LocalCluster
    from prefect_dask import DaskTaskRunner

    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    inbox.mkdir()
    for name in ("85_02.c3d", "cmu_dribble_shoot_basketball.c3d"):
        shutil.copy(SAMPLES / name, inbox / name)
    model = model_dir
    with LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1")
        flow = flows.fill_flow.with_options(task_runner=DaskTaskRunner(address=cluster.scheduler_address))
        summary = flow(str(inbox), str(outbox), str(model))
    assert summary["filled"] == 2 and not summary["rejected"]
    assert (outbox / "85_02.fill.json").is_file() and (outbox / "cmu_dribble_shoot_basketball.parquet").is_file()


@pytest.mark.slow
def test_train_run_has_the_report_figures(home, flows, trained):
    import mlflow

    runs = mlflow.search_runs(experiment_names=["mocap-fill"], order_by=["start_time DESC"], max_results=1)
    artifacts = {a.path for a in mlflow.MlflowClient().list_artifacts(runs.iloc[0].run_id, "report")}
    assert {
        "report/report.md",
        "report/results.json",
        "report/rmse_vs_missing.png",
        "report/trajectory.png",
    } <= artifacts


@pytest.mark.slow
def test_retrain_with_a_new_subject_registers_and_compares(home, flows, trained, tmp_path):
    import mlflow

    inbox = tmp_path / "training-inbox"
    inbox.mkdir()
    shutil.copy(SAMPLES / "85_02.c3d", inbox / "new_subject_take.c3d")
    before = _result_files(home)
    summary = flows.retrain_flow(
        str(inbox), [str(SAMPLE_MANIFEST)], str(home / "store"), subject="new-subject", methods=EVALUATED
    )
    # only the new take is segmented (one new cached result), and the forest is retrained (one);
    # the champion's score is a third unless an earlier test already scored it on these takes
    assert len(_result_files(home) - before) in (2, 3)
    assert summary["champion_score"] is not None
    assert summary["alias"] == ("champion" if summary["score"] < summary["champion_score"] else "challenger")
    run = mlflow.get_run(summary["run_id"])
    assert int(run.data.params["train_takes"]) == 3  # the two sample training takes and the new one
    stored = home / "store" / "dataset=inbox_manifest" / "subject=new-subject" / "new_subject_take.parquet"
    assert stored.is_file()


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED / "gait_pig").is_dir(), reason="../shared/data/gait_pig is not present")
def test_each_marker_set_has_its_champion_and_takes_go_to_their_own(home, flows, trained, tmp_path):
    """Training on the gait manifest crowns a pig59 champion beside the cmu41 one; a bulk fill
    sends each take to the champion of its own set, and a take of a set with no model to the
    model-free fallback, saying so."""
    from pipelines.manifest import write_manifest

    gait = read_manifest(ROOT / "data_manifests" / "gait_pig.csv")
    train = [e for e in gait.entries if e.split == "train"][:4]
    test = [e for e in gait.entries if e.split == "test"][:1]
    small = write_manifest(tmp_path / "gait_small.csv", train + test, gait.data_root)
    summary = flows.train_flow([str(small)], str(home / "store"), missing=[5], seeds=[0], methods=EVALUATED)
    assert summary["registered_model"] == "mocap-fill-pig59" and summary["alias"] == "champion"
    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    inbox.mkdir()
    shutil.copy(SAMPLES / "85_02.c3d", inbox / "cmu.c3d")
    shutil.copy(gait.data_root / test[0].path, inbox / "gait.c3d")
    shutil.copy(SHARED / "c3d_zoo" / "ktk_walkingOptiTrack.c3d", inbox / "other.c3d")
    batch = flows.fill_flow(str(inbox), str(outbox))
    assert set(batch["models"]) >= {"cmu41", "pig59"} and batch["filled"] == 3, batch
    assert batch["filled_by_model"] == {
        f"mocap-fill-cmu41 version {batch['models']['cmu41']}": 1,
        f"mocap-fill-pig59 version {batch['models']['pig59']}": 1,
        "none (trial-pca on the file's own markers)": 1,
    }
    reports = {name: json.loads((outbox / f"{name}.fill.json").read_text()) for name in ("cmu", "gait", "other")}
    assert reports["cmu"]["marker_set"] == "cmu41" and reports["cmu"]["model_version"] == batch["models"]["cmu41"]
    assert reports["gait"]["marker_set"] == "pig59" and reports["gait"]["model_version"] == batch["models"]["pig59"]
    assert reports["gait"]["markers"] == 59 and reports["gait"]["method"] == "adaptive"
    assert (
        reports["other"]["method"] == "trial-pca" and "no model for this take's marker set" in reports["other"]["note"]
    )
