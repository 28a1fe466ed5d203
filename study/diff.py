"""``python -m study diff DIR_A DIR_B``: what differs between two ``compare`` outputs.

Compares ``config.toml`` key by key (``section.key``), ``claims.json`` number by number
and ``summary.csv`` row by row (rows keyed by scenario, backend, solver, variant), leaving
out the wall-clock columns (:data:`study.metrics.TIMING_COLUMNS`). Two numbers are equal when
``|a - b| <= tol * max(1, |a|, |b|)`` (``tol = 0``: exactly); two empty cells (NaN) are
equal; everything else is compared as text. Reads files only; simulates nothing.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.toml import read_toml
from study.errors import UsageError
from study.metrics import TIMING_COLUMNS

__all__ = ["Difference", "OutputDiff", "diff_outputs"]

#: The columns that identify a summary row (``draw`` only where a summary has it: older
#: outputs do not).
ROW_KEY = ("scenario", "backend", "solver", "variant", "draw")
#: What stands for a key or row that one side does not have.
ABSENT = "(absent)"


@dataclass(frozen=True)
class Difference:
    """One value that differs: ``key`` (``section.key``, or ``row: column``), both sides."""

    key: str
    a: str
    b: str


@dataclass(frozen=True)
class OutputDiff:
    """The result of :func:`diff_outputs`.

    Attributes
    ----------
    config, claims, summary : tuple of Difference
        Config keys, claims and summary values that differ.
    config_keys, rows, columns : int
        How many config keys (None: not compared), summary rows and non-timing columns
        were compared.
    tol : float
        The tolerance used.
    """

    config: tuple[Difference, ...]
    claims: tuple[Difference, ...]
    summary: tuple[Difference, ...]
    config_keys: int | None
    rows: int
    columns: int
    tol: float

    @property
    def equal(self) -> bool:
        """Nothing differs."""
        return not (self.config or self.claims or self.summary)

    def table(self) -> str:
        """A plain-text report: a count per part, then one line per difference."""
        if self.config_keys is None:
            config = "config: not compared"
        else:
            config = f"config: {len(self.config)} of {self.config_keys} keys differ"
        lines = [
            config,
            *_rows(self.config),
            f"claims: {len(self.claims)} values differ",
            *_rows(self.claims),
            f"summary: {len(self.summary)} values differ in {self.rows} rows x {self.columns} "
            f"columns (tol {self.tol:g}; timing columns ignored: {', '.join(TIMING_COLUMNS)})",
            *_rows(self.summary),
        ]
        return "\n".join(lines)


def _rows(diffs: tuple[Difference, ...]) -> list[str]:
    if not diffs:
        return []
    width = max(len(d.key) for d in diffs)
    side = max(len(d.a) for d in diffs)
    header = f"  {'':<{width}}  {'DIR_A':<{side}}  DIR_B"
    return [header] + [f"  {d.key:<{width}}  {d.a:<{side}}  {d.b}" for d in diffs]


def _same(a: Any, b: Any, tol: float) -> bool:
    """Numbers within ``tol`` (relative above 1, absolute below), NaN equal to NaN, lists
    element by element, anything else exactly."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, tol) for x, y in zip(a, b))
    num_a, num_b = _number(a), _number(b)
    if num_a is None or num_b is None:
        return bool(a == b)
    if math.isnan(num_a) or math.isnan(num_b):
        return math.isnan(num_a) and math.isnan(num_b)
    return abs(num_a - num_b) <= tol * max(1.0, abs(num_a), abs(num_b))


def _number(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str) and value.strip():
        try:
            return float(value)
        except ValueError:
            return None
    return None


def _flat_config(directory: Path) -> dict[str, Any]:
    data = read_toml(directory / "config.toml", "diff", error=UsageError)
    return {
        f"{section}.{key}": value
        for section, table in data.items()
        if isinstance(table, dict)
        for key, value in table.items()
    }


def _flat_claims(directory: Path) -> dict[str, Any]:
    path = directory / "claims.json"
    try:
        data = json.loads(path.read_text()) if path.exists() else {}
    except (OSError, ValueError) as err:
        raise UsageError(f"diff {path}: not readable JSON ({err})") from None
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out[prefix] = value

    if isinstance(data, list):  # claims as data (study.claims): by id, timing claims aside
        for claim in data:
            if isinstance(claim, dict) and not claim.get("timing"):
                cid = str(claim.get("id"))
                walk(cid, {"verdict": claim.get("verdict"), "values": claim.get("values", {})})
        return out
    walk("", data)
    return out


@dataclass(frozen=True)
class _Summary:
    """The rows of a ``summary.csv`` by their key, and its columns in file order."""

    rows: dict[tuple[str, ...], dict[str, str]]
    columns: list[str]


def _summary(directory: Path) -> _Summary:
    path = directory / "summary.csv"
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            columns = list(reader.fieldnames or [])
    except OSError as err:
        raise UsageError(f"diff {path}: cannot read it ({err.strerror})") from None
    missing = [c for c in ROW_KEY[:-1] if c not in columns]
    if missing:
        raise UsageError(f"diff {path}: not a study summary (no column {missing[0]})")
    keyed = {(*(r[c] for c in ROW_KEY[:-1]), r.get("draw") or "0"): r for r in rows}
    return _Summary(keyed, columns)


def _compare(
    a: dict[Any, Any], b: dict[Any, Any], tol: float, label: Any
) -> tuple[Difference, ...]:
    out = []
    for key in sorted(set(a) | set(b), key=str):
        va, vb = a.get(key, ABSENT), b.get(key, ABSENT)
        if key not in a or key not in b or not _same(va, vb, tol):
            out.append(Difference(label(key), str(va), str(vb)))
    return tuple(out)


def diff_outputs(
    dir_a: str | Path, dir_b: str | Path, tol: float = 0.0, config: bool = True
) -> OutputDiff:
    """Compare two ``compare`` output directories (module docstring); ``config=False``
    compares the summaries only. Raises :class:`UsageError` for a directory without a
    readable ``summary.csv`` (or ``config.toml``)."""
    a, b = Path(dir_a), Path(dir_b)
    config_diffs: tuple[Difference, ...] = ()
    keys = None
    if config:
        ca, cb = _flat_config(a), _flat_config(b)
        config_diffs = _compare(ca, cb, tol, str)
        keys = len(set(ca) | set(cb))
    sa, sb = _summary(a), _summary(b)
    rows_a, rows_b = sa.rows, sb.rows
    columns = [
        c
        for c in dict.fromkeys(sa.columns + sb.columns)
        if c not in TIMING_COLUMNS and c not in ROW_KEY
    ]
    summary: list[Difference] = []
    for row in sorted(set(rows_a) | set(rows_b)):
        name = "/".join(row[:-1]) + (f" draw {row[-1]}" if row[-1] != "0" else "")
        if row not in rows_a or row not in rows_b:
            summary.append(
                Difference(
                    name, "row" if row in rows_a else ABSENT, "row" if row in rows_b else ABSENT
                )
            )
            continue
        values_a = {c: rows_a[row].get(c, ABSENT) for c in columns}
        values_b = {c: rows_b[row].get(c, ABSENT) for c in columns}
        summary += _compare(values_a, values_b, tol, lambda c, name=name: f"{name}: {c}")
    claims = _compare(_flat_claims(a), _flat_claims(b), tol, str)
    return OutputDiff(
        config_diffs,
        claims,
        tuple(summary),
        keys,
        len(set(rows_a) | set(rows_b)),
        len(columns),
        tol,
    )
