"""How a run stops: SIGTERM like Ctrl-C, and no process left behind.

- `stop_on_sigterm`: within the block SIGTERM raises `Stopped` (a KeyboardInterrupt) in the
  main thread, so the clean-up written for Ctrl-C (cancel pending work, end the pool, exit
  non-zero) runs for `kill PID` too.
- `die_with_parent`: called first in a worker process, it ends the worker when the process that
  started the run ends, even by SIGKILL (which runs no clean-up at all).
- `end_pool`, `killing_what_it_starts`: end a process pool, or every process a block started,
  now.

Linux only where it must be (prctl, /proc); elsewhere the watchdog thread does the work alone.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator

STOP_MESSAGE = "stopped; run it again to resume"
PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCH_PERIOD_S = 0.5


class Stopped(KeyboardInterrupt):
    """The run got SIGTERM; raised like Ctrl-C's KeyboardInterrupt so the same clean-up runs."""


def _raise_stopped(signum: int, frame: object) -> None:
    raise Stopped(STOP_MESSAGE)


@contextlib.contextmanager
def stop_on_sigterm(first: Callable[[], None] | None = None) -> Iterator[None]:
    """SIGTERM raises `Stopped` inside the block, after calling `first` if given (main thread
    only: Python delivers signals there; elsewhere nothing changes). The previous handler
    comes back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if first is None:
        handler = _raise_stopped
    else:

        def handler(signum: int, frame: object) -> None:
            first()
            _raise_stopped(signum, frame)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie has ended: it is only waiting to be reaped)."""
    if os.path.exists("/proc/self/stat"):
        try:
            with open(f"/proc/{pid}/stat", "rb") as f:
                return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
        except (FileNotFoundError, ProcessLookupError):
            return False
        except OSError:
            return True  # there, but not ours to read
    try:  # no /proc: ask the kernel
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def _watch(pid: int) -> None:
    while _alive(pid):
        time.sleep(WATCH_PERIOD_S)
    os.kill(os.getpid(), signal.SIGKILL)


def _set_parent_death_signal(sig: int) -> None:
    """prctl(PR_SET_PDEATHSIG): the kernel sends `sig` when the parent thread ends (Linux)."""
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)


def die_with_parent(pid: int | None = None) -> None:
    """End this process (SIGKILL) as soon as its parent ends, and when `pid` ends if given
    (the run's driver: a pool worker's parent is the forkserver, not the driver).

    The kernel's parent-death signal covers the parent; a daemon thread watching `pid` covers
    the driver. Both work when the driver was killed by SIGKILL and ran no clean-up.
    """
    parent = os.getppid()
    _set_parent_death_signal(signal.SIGKILL)
    if not _alive(parent) or (pid is not None and not _alive(pid)):
        os.kill(os.getpid(), signal.SIGKILL)  # it ended before the signal was armed
    for watched in {parent, pid} - {None, 1}:
        threading.Thread(target=_watch, args=(watched,), daemon=True, name="die-with").start()


def descendants(pid: int | None = None) -> list[int]:
    """The processes started by `pid` (default: this one), their children and so on (Linux)."""
    children: dict[int, list[int]] = {}
    with contextlib.suppress(OSError):
        for name in os.listdir("/proc"):
            if not name.isdigit():
                continue
            try:
                with open(f"/proc/{name}/stat", "rb") as f:
                    ppid = int(f.read().rsplit(b")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(name))
    found, todo = [], [os.getpid() if pid is None else pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def kill_processes(pids: Iterable[int]) -> None:
    """SIGKILL `pids` and the process groups they lead (a Jupyter kernel leads its own, which
    holds its worker pool), then reap those that are our children."""
    pids = list(pids)
    for pid in pids:
        with contextlib.suppress(OSError):
            if os.getpgid(pid) == pid:
                os.killpg(pid, signal.SIGKILL)
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    for pid in pids:
        with contextlib.suppress(ChildProcessError, OSError):
            os.waitpid(pid, os.WNOHANG)


@contextlib.contextmanager
def killing_what_it_starts() -> Iterator[None]:
    """On any exception (Ctrl-C included) kill every process started within the block, and
    their descendants, before the exception goes on; on SIGTERM kill them first, then stop
    (a library that handles the stop, as nbclient interrupting its kernel, finds them gone)."""
    before = set(descendants())

    def kill() -> None:
        kill_processes(set(descendants()) - before)

    with stop_on_sigterm(kill):
        try:
            yield
        except BaseException:
            kill()
            raise


def end_pool(pool: object) -> None:
    """Stop a `concurrent.futures.ProcessPoolExecutor` now: cancel what has not started and
    kill its workers (their trials are flown again by the next run). `shutdown(wait=True)`
    would wait for every running trial first; the pool offers no other way than its worker
    table."""
    workers = list(getattr(pool, "_processes", None) or {})
    pool.shutdown(wait=False, cancel_futures=True)
    for worker in workers:
        with contextlib.suppress(OSError):
            os.kill(worker, signal.SIGKILL)
    for worker in workers:
        with contextlib.suppress(ChildProcessError, OSError):
            os.waitpid(worker, os.WNOHANG)
