"""Loading a study output directory (the schema written by ``study.runner``)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from common.toml import read_toml
from reports.errors import ReportError

__all__ = ["REQUIRED_COLUMNS", "Results", "load_results", "read_json"]


@dataclass
class Results:
    """Everything a report needs from one output directory."""

    directory: Path
    summary: pd.DataFrame
    claims: dict[str, Any]
    config: dict[str, Any]
    config_text: str
    provenance: dict[str, Any]
    trajectories: dict[str, pd.DataFrame] = field(default_factory=dict)

    def trajectory(self, scenario: str, backend: str, solver: str = "", variant: str = ""):
        """The trajectory table of one row, or None if it was not run."""
        name = "__".join([scenario, backend] + [p for p in (solver, variant) if p])
        if name not in self.trajectories:
            path = self.directory / "trajectories" / f"{name}.csv"
            if not path.exists():
                return None
            try:
                self.trajectories[name] = pd.read_csv(path)
            except (OSError, UnicodeDecodeError, pd.errors.ParserError) as err:
                raise ReportError(f"{path}: not a trajectory table ({err})") from None
        return self.trajectories[name]


#: Columns every summary row carries (the keys of a row and whether it ran).
REQUIRED_COLUMNS = ("scenario", "backend", "solver", "variant", "status")


def read_json(path: Path, kind: type) -> Any:
    """A JSON file of the results folder, or ReportError naming the file and the problem."""
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as err:
        raise ReportError(f"{path}: cannot read it ({err.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ReportError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(data, kind):
        raise ReportError(f"{path}: expected a JSON {kind.__name__}, got {type(data).__name__}")
    return data


def _optional(path: Path, kind: type, empty: Any) -> Any:
    return read_json(path, kind) if path.exists() else empty


def _summary(path: Path) -> pd.DataFrame:
    rows = read_json(path, list)
    if not rows:
        raise ReportError(f"{path}: holds no rows")
    if not all(isinstance(r, dict) for r in rows):
        raise ReportError(f"{path}: every row must be a JSON object")
    missing = [c for c in REQUIRED_COLUMNS if c not in rows[0]]
    if missing:
        raise ReportError(f"{path}: rows lack the column(s) {', '.join(missing)}")
    summary = pd.DataFrame(rows)
    for col in ("solver", "variant", "failure_reason"):
        if col in summary:
            summary[col] = summary[col].fillna("")
    return summary


def load_results(directory: str | Path) -> Results:
    """Read ``summary.json``, ``claims.json``, ``config.toml``, ``provenance.json``.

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
    claims = _optional(d / "claims.json", dict, {})
    config_path = d / "config.toml"
    config = read_toml(config_path, "results", ReportError) if config_path.exists() else {}
    config_text = config_path.read_text(encoding="utf-8-sig") if config_path.exists() else ""
    provenance = _optional(d / "provenance.json", dict, {})
    return Results(d, summary, claims, config, config_text, provenance)
