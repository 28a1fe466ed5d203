"""Loading a study output directory (the schema written by ``study.runner``)."""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["Results", "load_results"]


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
            self.trajectories[name] = pd.read_csv(path)
        return self.trajectories[name]


def load_results(directory: str | Path) -> Results:
    """Read ``summary.json``, ``claims.json``, ``config.toml``, ``provenance.json``.

    Raises
    ------
    FileNotFoundError
        If ``directory`` holds no ``summary.json`` (not a study output directory).
    """
    d = Path(directory)
    summary_path = d / "summary.json"
    if not summary_path.exists():
        raise FileNotFoundError(f"{d} has no summary.json (not a study output directory)")
    summary = pd.DataFrame(json.loads(summary_path.read_text()))
    for col in ("solver", "variant", "failure_reason"):
        if col in summary:
            summary[col] = summary[col].fillna("")
    claims = json.loads((d / "claims.json").read_text()) if (d / "claims.json").exists() else {}
    config_text = (d / "config.toml").read_text() if (d / "config.toml").exists() else ""
    config = tomllib.loads(config_text) if config_text else {}
    prov_path = d / "provenance.json"
    provenance = json.loads(prov_path.read_text()) if prov_path.exists() else {}
    return Results(d, summary, claims, config, config_text, provenance)
