"""The sweep's results store: ``DIR/results.sqlite``, one row per finished trial."""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path
from typing import Any

__all__ = ["connect", "count_errors", "store_result", "stored_keys"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    key TEXT PRIMARY KEY,
    scenario TEXT, backend TEXT, solver TEXT, variant TEXT, seed INTEGER,
    params TEXT,         -- JSON object of the swept values
    status TEXT,         -- ok | error
    error TEXT,
    row TEXT,            -- JSON summary row (study.metrics.SUMMARY_COLUMNS)
    seconds REAL,        -- wall time of the trial [s]
    finished REAL        -- unix time
)
"""


def connect(path: Path) -> sqlite3.Connection:
    """Open (and create) the store; WAL journal so readers never block the writer."""
    con = sqlite3.connect(path, timeout=30)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute(_SCHEMA)
    return con


def stored_keys(path: Path) -> set[str]:
    """Keys of the trials already in the store."""
    if not path.exists():
        return set()
    con = connect(path)
    try:
        return {k for (k,) in con.execute("SELECT key FROM trials")}
    finally:
        con.close()


def store_result(con: sqlite3.Connection, result: dict[str, Any]) -> None:
    """Insert one finished trial (its own transaction; a stored key is kept as it is)."""
    t = result["trial"]
    with con:  # one transaction per finished trial
        con.execute(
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


def count_errors(con: sqlite3.Connection) -> int:
    """Stored trials whose status is not ``ok``."""
    return int(con.execute("SELECT COUNT(*) FROM trials WHERE status != 'ok'").fetchone()[0])
