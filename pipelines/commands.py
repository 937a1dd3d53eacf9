"""``mocap-fill pipeline ...``, ``mocap-fill schedule`` and ``mocap-fill ui``: start the flows."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from mocap_core.fillers.parameters import parse_assignments, parse_int_list
from pipelines import settings
from pipelines.prefect_events import record_events_as_they_arrive, settle_prefect_events
from pipelines.server import prefect_server
from pipelines.ui import run_ui


def _flows():
    settings.configure()
    from pipelines import flows  # imported only after the environment is set

    return flows


def _store(args) -> str:
    return args.store or str(settings.home() / "store")


def check_arguments(args: argparse.Namespace) -> None:
    """Refuse bad arguments in one line before Prefect starts (its temporary server alone takes
    seconds to a minute): manifests that do not read, an inbox or model that is not there,
    settings the method does not have."""
    from mocap_core.fillers.liu2006 import LiuMcMillanFiller
    from mocap_core.fillers.parameters import coerce_params
    from mocap_core.fillers.registry import check_settings
    from pipelines.manifest import read_manifest

    for manifest in getattr(args, "manifests", None) or []:
        read_manifest(manifest)
    if getattr(args, "param", None):
        coerce_params("liu2006 training", LiuMcMillanFiller().get_params(), parse_assignments(args.param))
    for name in ("missing", "seeds"):
        if getattr(args, name, None) is not None:
            parse_int_list(getattr(args, name))
    if args.step == "train" and args.set:
        check_settings("adaptive", parse_assignments(args.set, "--set"))
    if args.step in ("fill", "retrain") and not Path(args.inbox).is_dir():
        raise ValueError(f"{args.inbox}: the inbox is not a folder")
    if args.step == "fill":
        check_settings(args.method, parse_assignments(args.set, "--set"))
        if args.model and not (Path(args.model) / "model.json").is_file():
            raise ValueError(f"{args.model}: not a model folder (no model.json)")


def run_pipeline(args: argparse.Namespace) -> int:
    check_arguments(args)
    settings.configure(args.home)
    record_events_as_they_arrive()
    verbose = os.environ.get("MOCAP_FILL_VERBOSITY", "1") == "2"
    if not (getattr(args, "debug", False) or verbose):  # one line per failure; the runs' logs stay in the server
        os.environ.setdefault("PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL", "CRITICAL")
    with prefect_server(os.environ["PREFECT_HOME"]):  # dies with this command, even on kill -9
        return _run_step(args)


def _run_step(args: argparse.Namespace) -> int:
    flows = _flows()
    params = parse_assignments(getattr(args, "param", None) or [])
    if args.step == "ingest":
        out = [flows.ingest_flow(m, _store(args), args.data_root) for m in args.manifests]
        result = [row for rows in out for row in rows]
    elif args.step == "train":
        result = flows.train_flow(
            args.manifests,
            _store(args),
            params=params,
            missing=parse_int_list(args.missing),
            seeds=parse_int_list(args.seeds),
            data_root=args.data_root,
            fill_settings={"adaptive": parse_assignments(args.set, "--set")} if args.set else None,
        )
    elif args.step == "fill":
        flow = flows.fill_flow
        if args.dask_address:
            from prefect_dask import DaskTaskRunner

            flow = flow.with_options(task_runner=DaskTaskRunner(address=args.dask_address))
        result = flow(
            args.inbox,
            args.outbox,
            args.model,
            method=args.method,
            settings=parse_assignments(args.set, "--set"),
            session=args.session != "off",
        )
    else:
        result = flows.retrain_flow(args.inbox, args.manifests, _store(args), params=params)
    settle_prefect_events()
    print(json.dumps(result, indent=1, default=str))
    return exit_code(result)


def exit_code(result) -> int:
    """The rule ``fill`` follows too: 0 when every input was filled (or skipped, already done),
    1 when any input was rejected; a usage error exits 2 (argparse)."""
    if isinstance(result, dict):
        return 1 if result.get("rejected") else 0
    return 1 if isinstance(result, list) and any(r.get("status") == "rejected" for r in result) else 0


def _wait_for(url: str, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2):
                return
        except OSError:
            time.sleep(1)
    raise RuntimeError(f"the Prefect server at {url} did not answer within {seconds:.0f} s")


def deployments(args: argparse.Namespace) -> list:
    """The nightly cleanup and the retrain flow as deployments with cron schedules (UTC)."""
    flows = _flows()
    from prefect.schedules import Cron

    from mocap_core.fillers.registry import check_settings

    def absolute(path: str | None) -> str | None:  # a worker may start in another folder
        return str(Path(path).resolve()) if path else None

    fill_settings = parse_assignments(args.set, "--set")
    check_settings(args.method, fill_settings)  # refuse a bad setting now, not at the first tick
    cleanup = flows.fill_flow.to_deployment(
        name="nightly-cleanup",
        parameters={
            "inbox": absolute(args.inbox),
            "outbox": absolute(args.outbox),
            "model_dir": absolute(args.model),
            "method": args.method,
            "settings": fill_settings,
            "session": args.session != "off",
        },
        schedules=[Cron(args.cron, timezone="UTC")],
    )
    retrain = flows.retrain_flow.to_deployment(
        name="retrain-new-subjects",
        parameters={
            "training_inbox": absolute(args.training_inbox),
            "manifest_paths": [absolute(m) for m in args.manifests],
            "store_root": absolute(_store(args)),
        },
        schedules=[Cron(args.retrain_cron, timezone="UTC")],
    )
    return [cleanup, retrain]


def run_schedule(args: argparse.Namespace) -> int:
    settings.configure(args.home)
    server = None
    if "PREFECT_API_URL" not in os.environ:
        port = args.port
        os.environ["PREFECT_API_URL"] = f"http://127.0.0.1:{port}/api"
        server = subprocess.Popen(
            [sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1", "--port", str(port)],
            env=os.environ.copy(),
        )
        _wait_for(os.environ["PREFECT_API_URL"], 180)
    from prefect import serve

    served = deployments(args)
    print(schedule_hint(os.environ["PREFECT_API_URL"], [d.full_name for d in served], server is not None))
    try:
        serve(*served, print_starting_message=False)
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=30)
    return 0


def schedule_hint(api_url: str, names: list[str], own_server: bool) -> str:
    """What to tell a user who starts the schedule: the UI, a run command that reaches this
    server (a plain ``prefect deployment run`` would start a temporary server of its own and
    time out), and how to stop."""
    ui = api_url.removesuffix("/api")
    lines = [f"serving {len(names)} deployments on the Prefect server at {ui} (UI: {ui})"]
    lines += ["run one now from another shell:"]
    lines += [f"  PREFECT_API_URL={api_url} prefect deployment run '{name}'" for name in names]
    lines.append(
        "stop with Ctrl+C"
        + (" (this also stops the Prefect server it started)" if own_server else "")
        + f", or kill {os.getpid()}"
    )
    return "\n".join(lines)


def add_commands(sub) -> None:
    pipe = sub.add_parser("pipeline", help="run a Prefect flow: ingest, train, fill or retrain")
    steps = pipe.add_subparsers(dest="step", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--home", default=None, help="state folder (default .mocap-fill or $MOCAP_FILL_HOME)")
    common.add_argument("--store", default=None, help="Parquet store (default HOME/store)")
    ingest = steps.add_parser("ingest", parents=[common], help="manifest(s) of C3D takes -> Parquet store")
    ingest.add_argument("manifests", nargs="+")
    ingest.add_argument("--data-root", default=None)
    train = steps.add_parser("train", parents=[common], help="ingest, train, evaluate, log and register")
    train.add_argument("manifests", nargs="+")
    train.add_argument("--data-root", default=None)
    train.add_argument("--missing", default="5,10")
    train.add_argument("--seeds", default="0")
    train.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="adaptive fill-time setting")
    fill = steps.add_parser("fill", parents=[common], help="bulk fill an inbox folder with the champion")
    fill.add_argument("--inbox", required=True)
    fill.add_argument("--outbox", required=True)
    fill.add_argument("--model", default=None, help="a model directory instead of the registry's champion")
    fill.add_argument("--dask-address", default=None, help="tcp://host:port of an existing Dask scheduler")
    _fill_options(fill)
    retrain = steps.add_parser("retrain", parents=[common], help="retrain with takes from a training inbox")
    retrain.add_argument("--inbox", required=True)
    retrain.add_argument("manifests", nargs="+")
    retrain.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    pipe.set_defaults(func=run_pipeline)

    schedule = sub.add_parser("schedule", help="serve the nightly cleanup and the retrain flow on a schedule")
    schedule.add_argument("--home", default=None)
    schedule.add_argument("--store", default=None)
    schedule.add_argument("--inbox", required=True)
    schedule.add_argument("--outbox", required=True)
    schedule.add_argument("--model", default=None)
    schedule.add_argument("--training-inbox", required=True)
    schedule.add_argument("--manifests", nargs="+", required=True)
    schedule.add_argument("--cron", default="0 2 * * *", help="nightly cleanup, UTC")
    schedule.add_argument("--retrain-cron", default="0 4 * * 0", help="retrain, UTC")
    schedule.add_argument("--port", type=int, default=4200)
    _fill_options(schedule)
    schedule.set_defaults(func=run_schedule)

    ui = sub.add_parser("ui", help="open the MLflow UI on the local store")
    ui.add_argument("--home", default=None)
    ui.add_argument("--port", type=int, default=5000)
    ui.set_defaults(func=run_ui)


def _fill_options(parser) -> None:
    from mocap_core.fillers.registry import METHODS

    parser.add_argument("--method", choices=METHODS, default="adaptive")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a fill-time setting")
    parser.add_argument(
        "--session",
        choices=("on", "off"),
        default="on",
        help="adaptive: fill each take with the other takes of its session (same folder, same subject)",
    )
