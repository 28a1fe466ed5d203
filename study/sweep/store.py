"""The sweep's results store: ``DIR/results.sqlite``, one sweep definition, one row per trial.

The store records the definition it was created for (the resolved sweep file and the code
stamp, :func:`study.sweep.spec.code_stamp`) in its ``meta`` table and refuses to mix in the
trials of another definition: a changed sweep file or changed code needs another ``--out``.
While a sweep writes, it holds an exclusive advisory lock (``flock``) on the database, so a
second sweep on the same folder refuses at once instead of computing everything twice.
Every finished trial is inserted in its own transaction, so an interruption loses nothing
that finished.
"""

from __future__ import annotations

import fcntl
import json
import os
import sqlite3
import time
from pathlib import Path
from typing import Any

from study.errors import UsageError

__all__ = ["SCHEMA_VERSION", "StoreError", "SweepStore"]

#: Version of the tables below; a store of another version is refused.
SCHEMA_VERSION = 2

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS trials (
    key TEXT PRIMARY KEY,  -- hash of the trial's fully resolved definition and code stamp
    scenario TEXT, backend TEXT, solver TEXT, variant TEXT, seed INTEGER,
    params TEXT,           -- JSON object of the swept values
    status TEXT,           -- ok | error
    error TEXT,
    row TEXT,              -- JSON summary row (study.metrics.SUMMARY_COLUMNS)
    seconds REAL,          -- wall time of the trial [s]
    finished REAL          -- unix time
);
"""


class StoreError(UsageError):
    """The results folder cannot take this sweep (foreign or damaged store, another
    definition, another sweep writing); one line, exit code 2."""


class SweepStore:
    """``DIR/results.sqlite`` opened for one sweep definition (module docstring).

    Parameters
    ----------
    directory : Path
        The sweep's ``--out`` folder (created if missing).
    definition : dict
        What the store is for (JSON-serializable); compared with what it already holds.
    lock : bool
        Take the writer's lock (a sweep run); False only reads.
    """

    def __init__(self, directory: Path, definition: dict[str, Any], lock: bool = True) -> None:
        self.path = Path(directory) / "results.sqlite"
        self._lock_fd: int | None = None
        try:
            self.con = sqlite3.connect(self.path, timeout=30)
            self.con.executescript(_SCHEMA)
            self.con.execute("PRAGMA journal_mode=WAL")
        except sqlite3.DatabaseError as err:
            raise StoreError(f"{self.path}: not a sweep results store ({err})") from None
        try:
            if lock:
                self._lock()
            self._claim(definition)
        except BaseException:
            self.close()
            raise

    def _lock(self) -> None:
        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(
                f"{self.path.parent}: another sweep is writing there now (its results.sqlite "
                "is locked); wait for it to finish or use another --out"
            ) from None
        self._lock_fd = fd

    def _meta(self) -> dict[str, str]:
        try:
            return dict(self.con.execute("SELECT name, value FROM meta").fetchall())
        except sqlite3.DatabaseError as err:
            raise StoreError(f"{self.path}: not a sweep results store ({err})") from None

    def _claim(self, definition: dict[str, Any]) -> None:
        meta = self._meta()
        text = json.dumps(definition, sort_keys=True, default=list)
        if not meta:
            foreign = self.con.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
            if foreign:
                raise StoreError(
                    f"{self.path}: holds {foreign} trials of an unknown definition (an older "
                    "store); use another --out"
                )
            with self.con:
                self.con.executemany(
                    "INSERT INTO meta VALUES (?, ?)",
                    [("schema_version", str(SCHEMA_VERSION)), ("definition", text)],
                )
            return
        if meta.get("schema_version") != str(SCHEMA_VERSION):
            raise StoreError(
                f"{self.path}: store schema {meta.get('schema_version')!r}; this version "
                f"reads {SCHEMA_VERSION}; use another --out"
            )
        if meta.get("definition") != text:
            old = json.loads(meta.get("definition") or "{}")
            changed = sorted(
                k for k in definition.keys() | old.keys() if old.get(k) != _plain(definition.get(k))
            )
            raise StoreError(
                f"{self.path.parent}: holds the results of another sweep definition (changed: "
                f"{', '.join(changed)}); results are never mixed: use another --out"
            )

    # ------------------------------------------------------------------ trials
    def keys(self, status: str | None = None) -> set[str]:
        """Keys of stored trials (of one ``status`` if given)."""
        if status is None:
            rows = self.con.execute("SELECT key FROM trials")
        else:
            rows = self.con.execute("SELECT key FROM trials WHERE status = ?", (status,))
        return {k for (k,) in rows}

    def forget_errors(self) -> int:
        """Delete the trials stored with status ``error`` (to run them again); their count."""
        with self.con:
            return self.con.execute("DELETE FROM trials WHERE status = 'error'").rowcount

    def add(self, result: dict[str, Any]) -> None:
        """Insert one finished trial (its own transaction; a stored key is kept as it is)."""
        t = result["trial"]
        with self.con:
            self.con.execute(
                "INSERT OR IGNORE INTO trials VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    result["key"],
                    t["scenario"],
                    t["backend"],
                    t["solver"],
                    t["variant"],
                    t["seed"],
                    json.dumps(dict(t["params"]), default=list),
                    result["status"],
                    result["error"],
                    json.dumps(result["row"]),
                    result["seconds"],
                    time.time(),
                ),
            )

    def count_errors(self) -> int:
        """Stored trials whose status is not ``ok``."""
        query = "SELECT COUNT(*) FROM trials WHERE status != 'ok'"
        return int(self.con.execute(query).fetchone()[0])

    def close(self) -> None:
        """Release the lock and close the database."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        self.con.close()


def _plain(value: Any) -> Any:
    """``value`` as it reads back from JSON (tuples become lists)."""
    return json.loads(json.dumps(value, sort_keys=True, default=list))
