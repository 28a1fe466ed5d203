"""One numba compilation of a kernel at a time across the processes of one machine.

numba compiles a kernel on its first call in each process and keeps the machine code in its
disk cache (``cache=True``); a process that finds the kernel in the cache loads it (~ms)
instead of compiling it (~s). But nothing stops two processes that start at once (the
worker processes of ``compare`` and ``sweep``, pytest-xdist's workers) from compiling the
same kernel side by side on a cold cache: each of ``compare``'s two workers used to compile
every kernel, so its first run paid the whole compile time twice over on two cores.

:func:`locked` wraps a kernel's :meth:`numba.core.dispatcher.Dispatcher.compile` (the
method numba calls for a signature it has not compiled in this process; it tries the disk
cache first and writes it after compiling) in an exclusive ``fcntl.flock`` on a file named
after the kernel: the second process waits for the first and then loads what it wrote, and
processes that need *different* kernels compile them in parallel. The lock is taken inside
a per-process reentrant lock (numba already compiles one thing at a time per process, so
no parallelism is lost) and not again for a kernel this process is compiling already (a
kernel compiled inside another's compilation), so a process never waits for itself. Without
``fcntl`` (not POSIX) or a writable lock folder, compilation is not locked (correct, as
before). The lock files live in ``<tmp>/anchoring-study-numba-<uid>`` (empty files, reused).
"""

from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = ["lock_folder", "locked"]

_process_lock = threading.RLock()
_held: set[str] = set()


def lock_folder() -> Path | None:
    """The folder of the lock files (created if missing), None where locking is off."""
    if fcntl is None:
        return None
    folder = Path(tempfile.gettempdir()) / f"anchoring-study-numba-{os.getuid()}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
    except OSError:
        return None
    return folder if os.access(folder, os.W_OK) else None


def locked(dispatcher: Any, name: str) -> Any:
    """``dispatcher`` (a numba ``CPUDispatcher``) with its ``compile`` under the machine-wide
    lock of ``name`` (module docstring); returns the same dispatcher."""
    original = dispatcher.compile

    def compile(sig: Any) -> Any:
        folder = lock_folder()
        with _process_lock:
            if folder is None or name in _held:
                return original(sig)
            with open(folder / f"{name}.lock", "a") as handle:
                fcntl.flock(handle, fcntl.LOCK_EX)  # released when the file closes
                _held.add(name)
                try:
                    return original(sig)
                finally:
                    _held.discard(name)

    dispatcher.compile = compile
    return dispatcher
