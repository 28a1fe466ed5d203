"""Loading a study output directory (the schema written by ``study.runner``).

Besides ``summary.json`` (required) a folder may hold, each optional and each read as
untrusted input (a damaged file is one :class:`ReportError` naming it):
``claims.json`` (a list of claim objects, :mod:`reports.claims`, or the older dict of
numbers), ``scenarios.json`` (per scenario: summary, template, variants, figure names and,
if the study records it, ``robot``: ``friction`` [-] and ``actuators``), ``config.toml``,
``provenance.json``, ``cases.json`` (a list of case rows, :mod:`study.cases`: a case over
its drawn starting conditions), ``bench.json`` (``python -m study bench``), ``timing.json``
(the controller timing pass, ``study.timing_pass``: an object with ``rows`` and the pass's
``machine``, ``repeats``, ``what``, ``statistic``, ``checks``, or an older bare list of
rows; a row has ``scenario, backend, solver, variant, phase, median_us, p90_us, p99_us,
max_us`` and optionally the intervals ``median_lo_us, median_hi_us`` (older:
``ci_low_us, ci_high_us``), ``repeats``, ``steps``, ``deadline_misses``,
``cpu_deadline_misses``, ``closed_loop_misses``), ``trajectories/<trial>.csv`` and
``horizons/<trial>.csv`` (an MPC's predicted horizons: ``t_plan`` [s], ``t`` [s] and any
of ``px, pz, phi, vx, vz, phidot``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from common.toml import read_toml
from reports.columns import SUMMARY
from reports.errors import ReportError

__all__ = [
    "REQUIRED_COLUMNS",
    "TEXT_COLUMNS",
    "Results",
    "load_results",
    "read_json",
    "row_draw",
    "trial_name",
]


@dataclass
class Results:
    """Everything a report needs from one output directory."""

    directory: Path
    summary: pd.DataFrame
    claims: dict[str, Any] | list[dict[str, Any]]
    config: dict[str, Any]
    config_text: str
    provenance: dict[str, Any]
    scenarios: dict[str, Any] = field(default_factory=dict)
    bench: dict[str, Any] = field(default_factory=dict)
    timing: list[dict[str, Any]] = field(default_factory=list)
    timing_info: dict[str, Any] = field(default_factory=dict)
    cases: list[dict[str, Any]] = field(default_factory=list)
    trajectories: dict[str, pd.DataFrame | None] = field(default_factory=dict)

    def trajectory(
        self, scenario: str, backend: str, solver: str = "", variant: str = ""
    ) -> pd.DataFrame | None:
        """The trajectory table of a trial without a drawn starting condition, or None if
        it was not run (:meth:`of_row` for any summary row)."""
        return self._table("trajectories", trial_name(scenario, backend, solver, variant))

    def of_row(self, folder: str, row: Any) -> pd.DataFrame | None:
        """The ``folder/<trial>.csv`` table (``trajectories``, ``horizons``) of a summary
        row, its drawn starting condition included (:func:`row_draw`), or None."""
        name = trial_name(
            row["scenario"],
            row["backend"],
            row.get("solver", ""),
            row.get("variant", ""),
            row_draw(row),
        )
        return self._table(folder, name)

    def _table(self, folder: str, name: str) -> pd.DataFrame | None:
        key = f"{folder}/{name}"
        if key not in self.trajectories:
            path = self.directory / folder / f"{name}.csv"
            if not path.exists():
                self.trajectories[key] = None
                return None
            try:
                self.trajectories[key] = pd.read_csv(path)
            except (OSError, UnicodeDecodeError, pd.errors.ParserError) as err:
                raise ReportError(f"{path}: not a trajectory table ({err})") from None
        return self.trajectories[key]

    def scenario_names(self) -> list[str]:
        """Scenarios in the order of ``scenarios.json``, then any others of the summary."""
        listed = [s for s in self.scenarios if s in set(self.summary["scenario"])]
        return listed + [s for s in dict.fromkeys(self.summary["scenario"]) if s not in listed]


def trial_name(
    scenario: str, backend: str, solver: str = "", variant: str = "", draw: int | None = None
) -> str:
    """File stem of a trial: ``<scenario>__<backend>[__<solver>][__<variant>][__d<draw>]``
    (the draw two digits at least; None: a trial without a drawn starting condition)."""
    parts = [scenario, backend] + [p for p in (solver, variant) if p]
    return "__".join(parts + ([f"d{draw:02d}"] if draw is not None else []))


def row_draw(row: Any) -> int | None:
    """The drawn starting condition of a summary row (its ``draw`` when its ``start`` is
    not empty), None for a trial run from the config's own values (or an older output)."""
    start, draw = row.get("start"), row.get("draw")
    if not isinstance(start, str) or not start.strip():
        return None
    try:
        return int(draw)
    except (TypeError, ValueError):
        return None


#: Columns every summary row carries (the keys of a row and whether it ran).
REQUIRED_COLUMNS = ("scenario", "backend", "solver", "variant", "status")
#: The summary's text columns (text, or null where not required); ``success`` is true,
#: false or null; every other column :data:`reports.columns.SUMMARY` knows is a number or
#: null; a column it does not know (a newer output) may hold any JSON scalar.
TEXT_COLUMNS = (*REQUIRED_COLUMNS, *(c for c, col in SUMMARY.items() if not col.numeric))


#: Columns the report reads by name, and the value a summary without one (an older
#: output) gets: the text keys empty, ``success`` and ``draw`` unknown.
READ_COLUMNS: dict[str, Any] = {
    "solver": "",
    "variant": "",
    "start": "",
    "failure_reason": "",
    "success": None,
    "draw": math.nan,
}


def _kind_error(key: str, value: Any) -> str:
    """What ``value`` of summary column ``key`` should be ('' when it is that)."""
    if key == "success":
        return "" if value is None or isinstance(value, bool) else "true, false or null"
    if key in TEXT_COLUMNS:
        ok = isinstance(value, str) or (value is None and key not in REQUIRED_COLUMNS)
        return "" if ok else "text"
    if key in SUMMARY:
        number = isinstance(value, int | float) and not isinstance(value, bool)
        return "" if value is None or number else "a number or null"
    return "" if value is None or isinstance(value, str | int | float) else "a JSON scalar"


def _check_row(path: Path, index: int, row: Any) -> None:
    """One summary row: an object with the required keys and values of the right kinds
    (:data:`TEXT_COLUMNS`); :class:`ReportError` naming the row and the column."""
    if not isinstance(row, dict):
        raise ReportError(f"{path}: row {index} is not a JSON object")
    missing = [c for c in REQUIRED_COLUMNS if c not in row]
    if missing:
        raise ReportError(f"{path}: row {index} lacks the column(s) {', '.join(missing)}")
    for key, value in row.items():
        expected = _kind_error(key, value)
        if expected:
            raise ReportError(f"{path}: row {index}: {key} = {value!r}; expected {expected}")


def read_json(path: Path, kind: type | tuple[type, ...]) -> Any:
    """A JSON file of the results folder, or ReportError naming the file and the problem."""
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as err:
        raise ReportError(f"{path}: cannot read it ({err.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ReportError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(data, kind):
        kinds = kind if isinstance(kind, tuple) else (kind,)
        expected = " or ".join(k.__name__ for k in kinds)
        raise ReportError(f"{path}: expected a JSON {expected}, got {type(data).__name__}")
    return data


def _optional(path: Path, kind: type | tuple[type, ...], empty: Any) -> Any:
    return read_json(path, kind) if path.exists() else empty


def _rows(path: Path, kind: type | tuple[type, ...]) -> Any:
    """A JSON file that is ``kind``; if it is a list, every item must be an object."""
    data = _optional(path, kind, [] if kind is list else {})
    if isinstance(data, list) and not all(isinstance(r, dict) for r in data):
        raise ReportError(f"{path}: every item must be a JSON object")
    return data


def _summary(path: Path) -> pd.DataFrame:
    """The rows of ``summary.json``, checked row by row (:func:`_check_row`), with every
    column of :data:`READ_COLUMNS` present: one an older output lacks is filled empty and
    named in ``summary.attrs["filled"]``."""
    rows = read_json(path, list)
    if not rows:
        raise ReportError(f"{path}: holds no rows")
    for index, row in enumerate(rows):
        _check_row(path, index, row)
    summary = pd.DataFrame(rows)
    filled = [c for c in READ_COLUMNS if c not in summary]
    for col in filled:
        summary[col] = READ_COLUMNS[col]
    summary.attrs["filled"] = tuple(filled)  # not the folder's: left out of CSV exports
    for col in ("solver", "variant", "start", "failure_reason"):
        summary[col] = summary[col].fillna("")
    return summary


def load_results(directory: str | Path) -> Results:
    """Read a results folder (module docstring): ``summary.json`` and the optional files.

    Raises
    ------
    ReportError
        If ``directory`` holds no ``summary.json`` (not a study output directory) or a file
        of it cannot be read or parsed (the message names the file).
    """
    d = Path(directory)
    summary_path = d / "summary.json"
    if not summary_path.exists():
        raise ReportError(f"{d} has no summary.json (not a study output directory)")
    summary = _summary(summary_path)
    claims = _rows(d / "claims.json", (list, dict))
    config_path = d / "config.toml"
    config = read_toml(config_path, "results", ReportError) if config_path.exists() else {}
    config_text = config_path.read_text(encoding="utf-8-sig") if config_path.exists() else ""
    return Results(
        d,
        summary,
        claims,
        config,
        config_text,
        _optional(d / "provenance.json", dict, {}),
        scenarios=_optional(d / "scenarios.json", dict, {}),
        bench=_optional(d / "bench.json", dict, {}),
        **_timing(d / "timing.json"),
        cases=_rows(d / "cases.json", list),
    )


def _timing(path: Path) -> dict[str, Any]:
    """``timing.json``: the timing pass's object (its ``rows`` and the rest: machine,
    repeats, method, checks) or a bare list of rows; as :class:`Results` fields."""
    data = _rows(path, (list, dict))
    info = data if isinstance(data, dict) else {}
    rows = info.get("rows", []) if isinstance(data, dict) else data
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ReportError(f"{path}: rows must be a list of JSON objects")
    return {"timing": rows, "timing_info": {k: v for k, v in info.items() if k != "rows"}}
