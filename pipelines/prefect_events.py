"""Prefect's events from a pipeline command, settled while its server still runs, so that
stopping the server interrupts no write of them (and prints no traceback for a run that succeeded)."""

from __future__ import annotations

import logging
import os
import time


def record_events_as_they_arrive() -> None:
    """Before Prefect starts: its temporary server writes each task-run event as it arrives, so
    that none is pending when it stops (see ``settle_prefect_events``)."""
    os.environ.setdefault("PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_BATCH_SIZE", "1")


def settle_prefect_events() -> None:
    """Send the run's last events to Prefect's server while it still runs. Without this the
    events worker is drained at interpreter exit, when the temporary server is being stopped:
    its task-run recorder is cancelled in the middle of writing them and logs ERROR tracebacks
    ('Error flushing 1 events', CancelledError) although the run succeeded."""
    from prefect.events.worker import EventsWorker

    if os.environ.get("MOCAP_FILL_VERBOSITY", "1") != "2":  # its 'Still processing items' is what we asked for
        logging.getLogger(EventsWorker.__name__).setLevel(logging.ERROR)
    EventsWorker.drain_all(timeout=60, at_exit=False)
    _wait_for_task_runs_recorded(STARTED)


STARTED = time.time()  # this process's task runs are those that started after it


def _wait_for_task_runs_recorded(since: float, timeout_s: float = 30.0) -> None:
    """Wait until the server has written every task run of this process in a final state (the
    recorder writes them from the events just sent): then stopping it interrupts no write."""
    import datetime

    from prefect import get_client
    from prefect.client.schemas.filters import (
        TaskRunFilter,
        TaskRunFilterStartTime,
        TaskRunFilterState,
        TaskRunFilterStateType,
    )
    from prefect.client.schemas.objects import StateType

    unfinished = TaskRunFilter(
        start_time=TaskRunFilterStartTime(after_=datetime.datetime.fromtimestamp(since, datetime.timezone.utc)),
        state=TaskRunFilterState(type=TaskRunFilterStateType(any_=[StateType.PENDING, StateType.RUNNING])),
    )
    deadline = time.monotonic() + timeout_s
    with get_client(sync_client=True) as client:
        while time.monotonic() < deadline and client.read_task_runs(task_run_filter=unfinished, limit=1):
            time.sleep(0.2)
