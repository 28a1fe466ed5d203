"""Writing output files safely: never half a file, never through a link.

:func:`write_atomic` writes into a fresh temporary file beside the target and moves it into
place with ``os.replace``: a reader sees the old file or the new one, never a partial one,
and a symbolic link at the target is replaced by the file instead of overwriting the link's
target.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["write_atomic", "write_atomic_with"]


def write_atomic_with(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a fresh temporary path beside ``path``, then move it into place.

    The temporary name is created exclusively by :func:`tempfile.mkstemp` (no collision with
    a user's file); on any error it is removed and the target is left as it was.
    """
    target = Path(path)
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o666 & ~umask)  # mkstemp's 0600 would hide the output from its readers
    try:
        write(tmp)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically (module docstring)."""
    raw = data.encode("utf-8") if isinstance(data, str) else data

    def write(tmp: Path) -> None:
        tmp.write_bytes(raw)

    return write_atomic_with(path, write)
