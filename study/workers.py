"""Worker processes of ``compare`` and ``sweep``: as many as the work and the cores allow,
quiet on Ctrl-C, gone with their parent.

* :func:`worker_count` caps a requested ``--jobs`` by the trials to run and the cores this
  process may use (``os.sched_getaffinity``); more processes than either only cost memory
  and start-up time.
* :func:`process_pool` starts a ``ProcessPoolExecutor`` whose workers ignore SIGINT (the
  main process alone reports an interruption: no worker tracebacks), take SIGTERM's default
  action, and die when the main process dies (Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``;
  elsewhere a watchdog thread that polls the parent pid), so a killed study leaves no
  orphaned workers behind.
* :func:`stop_pool` cancels what has not started and terminates the running workers (an
  interrupted study does not wait for its trials to finish).
* :func:`uninterrupted` holds SIGINT and SIGTERM while a finished trial is recorded, so an
  interruption never leaves half a record (a trajectory without its summary row, a
  rolled-back store insert).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

__all__ = ["cores", "process_pool", "stop_pool", "uninterrupted", "worker_count"]

#: prctl option: the signal a process gets when its parent thread dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1
#: Poll period of the parent watchdog where prctl is not available [s].
WATCHDOG_PERIOD = 1.0


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def worker_count(requested: int, work: int) -> int:
    """``requested`` worker processes capped by ``work`` (trials to run) and :func:`cores`;
    at least 1."""
    return max(1, min(requested, work, cores()))


def _die_with(parent: int) -> None:
    """End this process when ``parent`` dies (module docstring)."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
            if os.getppid() != parent:  # the parent died before prctl took effect
                os._exit(1)
            return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCHDOG_PERIOD)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _init_worker(parent: int) -> None:
    """Pool initializer (module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with(parent)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool of ``workers`` processes set up as in the module docstring."""
    return ProcessPoolExecutor(
        max_workers=workers, initializer=_init_worker, initargs=(os.getpid(),)
    )


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the trials not started and terminate the running workers."""
    running = getattr(pool, "_processes", None) or {}  # the pool has no public list of them
    processes = list(running.values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)


@contextmanager
def uninterrupted() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while the block runs (in the main thread, where Python runs
    signal handlers); one that arrives meanwhile is raised again when the block ends, to the
    handler that was in place (SIGTERM before SIGINT when both came).

    The hold is at Python's level, not ``pthread_sigmask``: a mask covers only the calling
    thread, and the kernel hands a signal sent to the process to any thread that does not
    block it (a process pool's manager and feeder threads), whose C handler then has the
    main thread run the Python handler inside the block.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum: int, _frame: object) -> None:
        caught.append(signum)

    held = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.getsignal(s) for s in held}
    for s in held:
        signal.signal(s, hold)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        # SIGTERM first: a handler that raises (SIGINT's KeyboardInterrupt) ends the loop,
        # and a termination request must not be dropped for an interruption
        for signum in sorted(set(caught), key=lambda s: s != signal.SIGTERM):
            signal.raise_signal(signum)
