"""The output folder of ``compare``: where results may go and how they are written.

The rule of ``python -m study compare --out DIR``:

* ``DIR`` must be missing or empty: one compare's results are never mixed with anything
  else. A non-empty ``DIR`` is refused on one line, before any work.
* ``--force`` replaces an earlier compare output in ``DIR``: the files that run wrote, as
  listed in its ``DIR/outputs.json``, are removed first; every other file is left where it
  is. A non-empty ``DIR`` without ``outputs.json`` is refused even with ``--force``:
  nothing there is known to be compare's.
* Every file is written through :func:`common.files.write_atomic` (a temporary file moved
  into place: never half a file, a link at the target replaced, never followed), and its
  path is recorded in ``outputs.json`` *before* it is written, so that the files of a
  killed run are known to the next ``--force``. A write that fails (disk full, a directory
  in the way) is one line naming the file; what was written before stays.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path, PurePosixPath

from common.files import write_atomic, write_atomic_with
from study.errors import UsageError

__all__ = [
    "MANIFEST",
    "SUBFOLDERS",
    "OutputError",
    "OutputFolder",
    "output_path",
    "probe_writable",
]

#: The list of the files a compare run wrote, relative to its folder.
MANIFEST = "outputs.json"
#: Subfolders compare writes into (they must be real folders, not links).
SUBFOLDERS = ("trajectories", "horizons", "figures")
_KIND = "anchoring-study compare outputs"


class OutputError(UsageError):
    """An output folder that cannot be used, or a file in it that cannot be written (one
    line, exit code 2)."""


def output_path(text: str, label: str = "--out") -> Path:
    """``text`` as a folder path: not empty, not a file (:class:`OutputError` otherwise)."""
    if not text.strip():
        raise OutputError(f"{label} {text!r}: an empty path; name a folder")
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{label} {out}: is a file, not a folder")
    return out


def probe_writable(text: str, label: str = "--out") -> Path:
    """Create the folder ``text`` if needed and check that a file can be created in it (a
    fresh :func:`tempfile.mkstemp` name, removed at once: no user's file is touched)."""
    out = output_path(text, label)
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise OutputError(f"{label} {out}: cannot write there ({err.strerror})") from None
    return out


def _listed(directory: Path) -> list[str]:
    """The files ``directory/outputs.json`` lists, each checked to lie inside it."""
    path = directory / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        files = data["files"] if data.get("kind") == _KIND else None
    except (OSError, UnicodeDecodeError, ValueError, AttributeError, KeyError, TypeError):
        files = None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise OutputError(f"{path}: not a list of compare outputs; use a new or empty --out")
    for rel in files:
        parts = PurePosixPath(rel).parts
        if not parts or PurePosixPath(rel).is_absolute() or ".." in parts:
            raise OutputError(f"{path}: lists {rel!r}, outside the folder; not compare's")
    return files


class OutputFolder:
    """The ``--out`` folder of one compare run (module docstring).

    Use :meth:`prepare`; then :meth:`claim` paths before they are written by someone else
    and :meth:`write` the files.

    Attributes
    ----------
    path : Path
        The folder.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._files: list[str] = []

    @classmethod
    def prepare(cls, text: str, *, force: bool = False, label: str = "--out") -> OutputFolder:
        """The folder ``text``, checked and emptied of an earlier compare output if
        ``force`` (module docstring); :class:`OutputError` otherwise, before any work."""
        out = output_path(text, label)
        entries = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
        if entries and not force:
            raise OutputError(
                f"{label} {out}: not empty ({len(entries)} entries, e.g. {entries[0]!r}); "
                "results are never mixed: use a new folder, or --force to replace an earlier "
                "compare output there"
            )
        if entries:
            if MANIFEST not in entries:
                raise OutputError(
                    f"{label} {out}: not empty and not a compare output (no {MANIFEST}); "
                    "--force replaces only what compare wrote: use a new or empty folder"
                )
            cls._remove(out, _listed(out), label)
        probe_writable(text, label)
        for name in SUBFOLDERS:
            sub = out / name
            if sub.is_symlink() or (sub.exists() and not sub.is_dir()):
                raise OutputError(f"{label} {out}: {name} is not a folder (a link or a file)")
            try:
                sub.mkdir(exist_ok=True)
            except OSError as err:
                raise OutputError(f"{label} {sub}: cannot create it ({err.strerror})") from None
        folder = cls(out)
        folder._save()
        return folder

    @staticmethod
    def _remove(out: Path, files: list[str], label: str) -> None:
        """Remove the listed files (links themselves, never their targets); all are checked
        before the first is removed. ``outputs.json`` itself stays until the new run
        replaces it, so an interruption here leaves a folder ``--force`` still takes."""
        paths = [out / rel for rel in files]
        for path in paths:
            if path.is_dir() and not path.is_symlink():
                raise OutputError(
                    f"{label} {out}: {path.relative_to(out)} is a folder, not the file "
                    "compare wrote; move it away"
                )
        for path in paths:
            try:
                path.unlink(missing_ok=True)
            except OSError as err:
                raise OutputError(f"{label} {path}: cannot remove it ({err.strerror})") from None

    # ------------------------------------------------------------------ writing
    def claim(self, *files: str) -> None:
        """Record ``files`` (relative paths) in ``outputs.json`` before they are written."""
        new = [f for f in dict.fromkeys(files) if f not in self._files]
        if new:
            self._files.extend(new)
            self._save()

    def _save(self) -> None:
        text = json.dumps({"kind": _KIND, "files": self._files}, indent=1)
        self._guard(MANIFEST, lambda: write_atomic(self.path / MANIFEST, text))

    def write(self, rel: str, data: str | bytes) -> Path:
        """Write ``data`` to ``rel`` atomically (claimed first); :class:`OutputError` naming
        the file if that fails."""
        self.claim(rel)
        return self._guard(rel, lambda: write_atomic(self.path / rel, data))

    def write_with(self, rel: str, write: Callable[[Path], None]) -> Path:
        """:func:`common.files.write_atomic_with` on ``rel`` (claimed first)."""
        self.claim(rel)
        return self._guard(rel, lambda: write_atomic_with(self.path / rel, write))

    def _guard(self, rel: str, action: Callable[[], Path]) -> Path:
        try:
            return action()
        except OSError as err:
            raise OutputError(
                f"cannot write {self.path / rel} ({err.strerror or err}); what was written "
                f"before is kept in {self.path}"
            ) from None
