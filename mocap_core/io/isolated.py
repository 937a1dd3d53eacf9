"""Read and write untrusted C3D files in a child process, so a crash costs only that file.

ezc3d is C++: a damaged file can crash the interpreter (SIGSEGV) or ask for more memory than the
machine has, which would kill a whole batch. ``read_take_isolated`` and ``write_filled_c3d_isolated``
run the real ``read_take`` / ``write_filled_c3d`` in a child with a time limit and an address-space
cap; a crash, a kill by timeout or a memory error becomes one ``C3DError("<path>: <reason>")``.

Children come from a forkserver (a small single-threaded process started once, with numpy, ezc3d
and this package already imported), which is safe to use from threads (Prefect's thread pool),
unlike a plain ``fork`` of a threaded process. Measured on the 2-core test machine: about 6 ms
per call for the child itself, 20-60 ms more per file than an in-process read (a fresh child reads
with cold caches), against seconds for ``spawn``. Where forkserver is missing, spawn is used.
Children die with the process that started them (Linux's parent-death signal; the forkserver
itself ends when the caller does), and a writer child writes to a temporary name that the
caller renames into place: a killed caller never gets an output renamed in after its death.
Children do not re-run the caller's ``__main__`` (see isolated_process.py), so a calling
script needs no ``if __name__ == "__main__":`` guard and its imports cost nothing per file.
A daemonic caller (a Dask worker), which multiprocessing forbids children, gets the same
isolation through a fresh interpreter (``subprocess``), at about a second per file.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from mocap_core.io.c3d import C3DError, marker_labels, read_take, read_takes_by_subject, write_filled_c3d
from mocap_core.io.isolated_process import die_with_parent, process_class
from mocap_core.markerset import MarkerSet
from mocap_core.take import Take

DEFAULT_TIMEOUT_S = 120.0
# The child may grow its address space by this much beyond what it has after start-up.
DEFAULT_MEMORY_CAP = 4 * 2**30
_TIMED_OUT = "timed out"
_context_lock = threading.Lock()
_context = None


def _get_context():
    global _context
    with _context_lock:
        if _context is None:
            if "forkserver" in multiprocessing.get_all_start_methods():
                ctx = multiprocessing.get_context("forkserver")
                # the guard ties the forkserver's life to this process's (parent-death signal)
                os.environ["MOCAP_FILL_FORKSERVER_PARENT"] = str(os.getpid())
                ctx.set_forkserver_preload(["mocap_core.io.forkserver_guard", "ezc3d", "mocap_core.io.isolated"])
            else:
                ctx = multiprocessing.get_context("spawn")
            _context = ctx
        return _context


def _limit_address_space(headroom: int | None) -> None:
    if not headroom:
        return
    try:
        import resource

        with open("/proc/self/statm") as statm:
            current = int(statm.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        cap = current + headroom if hard == resource.RLIM_INFINITY else min(current + headroom, hard)
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    except (ImportError, OSError, ValueError):
        pass


def _child(conn, function: Callable, args: tuple, cwd: str, headroom: int | None, parent: int | None = None) -> None:
    try:
        die_with_parent(parent or os.getppid())  # a forkserver child: its parent is the forkserver
        os.chdir(cwd)  # the forkserver's working directory is the one it started in
        _limit_address_space(headroom)
        result = ("ok", function(*args))
    except MemoryError:
        result = ("memory", None)
    except BaseException as exc:
        result = ("error", exc)
    try:
        try:
            conn.send(result)
        except MemoryError:
            conn.send(("memory", None))
        except OSError:
            raise
        except Exception as exc:  # an unpicklable exception or result
            conn.send(("error", C3DError(f"{args[0]}: {type(exc).__name__}: {exc}".splitlines()[0])))
    except OSError:  # the caller has gone (killed): nobody to answer, nothing to print
        os._exit(1)
    finally:
        conn.close()


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _in_forkserver(function: Callable, args: tuple, timeout_s: float, memory_cap: int | None):
    """(message or None, exit code); None for the message when the time limit stopped the child."""
    ctx = _get_context()
    receiver, sender = ctx.Pipe(duplex=False)
    process = process_class(ctx)(target=_child, args=(sender, function, args, os.getcwd(), memory_cap), daemon=True)
    message = None
    try:
        process.start()
        sender.close()
        deadline = time.monotonic() + timeout_s
        if not receiver.poll(max(deadline - time.monotonic(), 0.0)):
            return _TIMED_OUT, None
        try:
            message = receiver.recv()
        except (EOFError, OSError):
            message = None
        process.join(max(deadline - time.monotonic(), 1.0))
    finally:
        receiver.close()
        if process.is_alive():
            process.kill()
        if process.pid is not None:
            process.join()
    return message, process.exitcode


def _in_subprocess(function: Callable, args: tuple, timeout_s: float, memory_cap: int | None):
    """The same in a fresh interpreter, for daemonic processes (Dask workers), which
    multiprocessing forbids to have children. Slower: the child imports everything."""
    job = pickle.dumps((function, args, os.getcwd(), memory_cap, os.getpid()))
    command = [sys.executable, "-c", "from mocap_core.io.isolated import _subprocess_main; _subprocess_main()"]
    try:
        done = subprocess.run(command, input=job, capture_output=True, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        return _TIMED_OUT, None
    try:
        return pickle.loads(done.stdout), done.returncode
    except Exception:
        return None, done.returncode


class _Pipe:
    def __init__(self, stream):
        self.stream = stream

    def send(self, message) -> None:
        self.stream.write(pickle.dumps(message))

    def close(self) -> None:
        self.stream.flush()


def _subprocess_main() -> None:
    function, args, cwd, memory_cap, parent = pickle.loads(sys.stdin.buffer.read())
    answer = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # whatever the reader prints goes to stderr, not into the answer
    _child(_Pipe(answer), function, args, cwd, memory_cap, parent)


def run_isolated(
    function: Callable, args: tuple, path: str | Path, timeout_s: float, memory_cap: int | None, verb: str = "reader"
):
    """Run ``function(*args)`` in a child (``function`` must be importable by name); any way the
    child can fail (crash, timeout, memory) becomes a C3DError naming ``path``."""
    daemonic = multiprocessing.current_process().daemon
    run = _in_subprocess if daemonic else _in_forkserver
    message, code = run(function, args, timeout_s, memory_cap)
    if message is _TIMED_OUT:
        raise C3DError(f"{path}: the C3D {verb} took longer than {timeout_s:g} s and was stopped")
    if message is None:
        if code is not None and code < 0:
            number = -code
            if number == signal.SIGKILL:
                raise C3DError(f"{path}: the C3D {verb} was killed ({_signal_name(number)}), probably out of memory")
            name = _signal_name(number)
            raise C3DError(f"{path}: the C3D {verb} crashed (signal {number}, {name}): the file is damaged")
        raise C3DError(f"{path}: the C3D {verb} exited without an answer (exit code {code})")
    kind, value = message
    if kind == "memory":
        limit = f"{memory_cap / 2**30:.3g} GiB" if memory_cap else "the memory limit"
        raise C3DError(f"{path}: the C3D {verb} needs more memory than the {limit} allowed for one file")
    if kind == "error":
        raise value
    return value


def read_take_isolated(
    path: str | Path,
    marker_set: MarkerSet | None = None,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    memory_cap: int | None = DEFAULT_MEMORY_CAP,
) -> Take:
    """``read_take`` in a child process: same result, but a crash only costs this file."""
    return run_isolated(read_take, (path, marker_set), path, timeout_s, memory_cap, "reader")


def read_takes_by_subject_isolated(
    path: str | Path,
    marker_set: MarkerSet | None = None,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    memory_cap: int | None = DEFAULT_MEMORY_CAP,
) -> dict[str, Take]:
    """``read_takes_by_subject`` in a child process."""
    return run_isolated(read_takes_by_subject, (path, marker_set), path, timeout_s, memory_cap, "reader")


def write_filled_c3d_isolated(
    source: str | Path,
    take: Take,
    target: str | Path,
    subject: str | None = None,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    memory_cap: int | None = DEFAULT_MEMORY_CAP,
) -> None:
    """``write_filled_c3d`` in a child process (it re-reads ``source``, which may be damaged).

    The child writes a temporary file next to ``target`` and this process renames it into
    place, so a child that outlives a killed caller never puts an output in place; a child
    killed half-way leaves no partial output: its temporary files are removed here."""
    source, target = Path(source), Path(target)
    if target.resolve() == source.resolve():
        raise C3DError(f"{target}: refusing to write over the input file")
    target.parent.mkdir(parents=True, exist_ok=True)
    started = time.time()
    suffix = f".part{target.suffix.lower()}"  # a name remove_stale_parts recognises
    handle, name = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=suffix, dir=target.parent)
    os.close(handle)
    staging = Path(name)
    try:
        run_isolated(write_filled_c3d, (source, take, staging, subject), source, timeout_s, memory_cap, "writer")
        os.replace(staging, target)
    except BaseException:
        for tmp in [
            staging,
            *target.parent.glob(f".{staging.stem}.*"),
            *target.parent.glob(f".{target.stem}.*{suffix}"),
        ]:
            try:
                if tmp == staging or tmp.stat().st_mtime >= started - 1:  # this call's, not older
                    tmp.unlink()
            except OSError:
                pass
        raise


def marker_labels_isolated(
    path: str | Path, *, timeout_s: float = DEFAULT_TIMEOUT_S, memory_cap: int | None = DEFAULT_MEMORY_CAP
) -> list[str]:
    """``marker_labels`` in a child process."""
    return run_isolated(marker_labels, (path,), path, timeout_s, memory_cap, "reader")
