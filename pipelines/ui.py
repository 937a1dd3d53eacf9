"""``mocap-fill ui``: MLflow's UI on the local store, stopped with everything it started."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys

from pipelines import settings


def run_ui(args: argparse.Namespace) -> int:
    settings.configure(args.home)
    artifacts = settings.artifacts_uri()
    command = [
        sys.executable,
        "-m",
        "mlflow",
        "ui",
        "--backend-store-uri",
        os.environ["MLFLOW_TRACKING_URI"],
        "--default-artifact-root",
        artifacts,
        "--host",
        "127.0.0.1",
        "--port",
        str(args.port),
    ]
    server = subprocess.Popen(command, start_new_session=True)  # its own group: stopped as a whole below
    print(f"MLflow UI: http://127.0.0.1:{args.port} (stop with Ctrl+C or kill {os.getpid()})", flush=True)

    def stop(signum, _frame):
        raise SystemExit(128 + signum)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return server.wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stop_group(server)


def stop_group(process: subprocess.Popen, grace_s: float = 10.0) -> None:
    """Stop a child started with ``start_new_session`` and every process it started (MLflow's
    UI runs its web server in workers of its own)."""
    try:
        os.killpg(process.pid, signal.SIGTERM)  # also when the leader is gone and its workers are not
    except ProcessLookupError:
        return
    try:
        process.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(process.pid, signal.SIGKILL)  # whatever did not stop in the grace time
    except ProcessLookupError:
        pass
    process.wait()
