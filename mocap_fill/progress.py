"""Progress of long work on stderr: a tqdm bar with its ETA on a terminal, plain one-line
messages in a log (stderr not a terminal), nothing with ``--quiet``.

The core reports progress through a plain callback ``(done, total, label)``; this module is
the shell's side of it. ``--verbose`` also lets Prefect and MLflow speak.
"""

from __future__ import annotations

import logging
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager

QUIET, NORMAL, VERBOSE = 0, 1, 2
VERBOSITY_ENV = "MOCAP_FILL_VERBOSITY"
_level = NORMAL
PLAIN_EVERY_S = 10.0  # in a log, one line at most this often (and at the end)

Step = Callable[[int, int, str], None]  # (done, total, label of the last item done)


def set_verbosity(quiet: bool = False, verbose: bool = False) -> None:
    """Set the level for the whole run; below verbose, Prefect and MLflow keep to warnings."""
    global _level
    if quiet and verbose:
        raise ValueError("--quiet and --verbose exclude each other")
    _level = QUIET if quiet else VERBOSE if verbose else NORMAL
    os.environ[VERBOSITY_ENV] = str(_level)  # for the pipelines, and for flows run in child processes
    library_level = "INFO" if _level == VERBOSE else "ERROR" if _level == QUIET else "WARNING"
    for key in ("PREFECT_LOGGING_LEVEL", "MLFLOW_LOGGING_LEVEL"):  # read when Prefect/MLflow are imported
        if _level == NORMAL:
            os.environ.setdefault(key, library_level)  # a level the user set wins
        else:
            os.environ[key] = library_level
    for name in ("mlflow", "alembic", "prefect"):
        logging.getLogger(name).setLevel(library_level)
    logging.getLogger("httpx").setLevel("WARNING")  # one line per HTTP request to Prefect's server, even with --verbose
    if _level < VERBOSE:
        for module in ("mlflow", "pydantic", "prefect"):
            warnings.filterwarnings("ignore", module=module)


def verbosity() -> int:
    return _level


def say(message: str) -> None:
    """An informational line on stderr, unless quiet."""
    if _level > QUIET:
        print(message, file=sys.stderr, flush=True)


@contextmanager
def progress(what: str, total: int, unit: str) -> Iterator[Step]:
    """A step function for ``total`` items of ``unit`` (takes, fills): a tqdm bar on a terminal,
    a plain line at most every PLAIN_EVERY_S seconds and at the end otherwise."""
    if _level == QUIET or total <= 0:
        yield lambda done, total_, label="": None
        return
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, desc=what, unit=f" {unit}", file=sys.stderr, dynamic_ncols=True, leave=True)

        def step(done: int, total_: int, label: str = "") -> None:
            if total_ != bar.total:
                bar.total = total_
            if label:
                bar.set_postfix_str(label, refresh=False)
            bar.update(done - bar.n)

        try:
            yield step
        finally:
            bar.close()
        return
    started = time.monotonic()
    last = [started - PLAIN_EVERY_S]

    def plain(done: int, total_: int, label: str = "") -> None:
        now = time.monotonic()
        if done < total_ and now - last[0] < PLAIN_EVERY_S:
            return
        last[0] = now
        print(plain_line(what, done, total_, unit, now - started, label), file=sys.stderr, flush=True)

    yield plain


def plain_line(what: str, done: int, total: int, unit: str, elapsed_s: float, label: str = "") -> str:
    """``train: 3/26 takes (12%), 41 s, about 5 min 2 s left: HC003B08.c3d``."""
    share = done / total if total else 1.0
    text = f"{what}: {done}/{total} {unit} ({share:.0%}), {_duration(elapsed_s)}"
    if 0 < done < total:
        text += f", about {_duration(elapsed_s / done * (total - done))} left"
    return text + (f": {label}" if label else "")


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {seconds} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes} min"
