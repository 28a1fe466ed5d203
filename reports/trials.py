"""The trials of a scenario as the figures and tables see them: rows with their trajectory,
the best row of each backend, the events of a trajectory and the robot's limits.

Everything here reads the results folder only. Trajectory columns used (``study.metrics``):
``t`` [s], ``mode`` (template mode), ``contact_{j}`` (bool), ``f{j}_x, f{j}_z`` (ground
force on toe j) [N], ``toe{j}_x, toe{j}_z``, ``hip{j}_x, hip{j}_z`` [m], ``tau_{i}`` (applied
effort of actuator i) [N or N m], ``tau_cmd_{i}`` (commanded, when the plant records it),
joint coordinates ``theta{j}_<joint>``, ``replanned`` (a horizon backend's re-plan flag).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from reports.columns import is_missing
from reports.results import Results

__all__ = [
    "Actuator",
    "Events",
    "Trial",
    "actuators",
    "best_rows",
    "events",
    "friction",
    "legs",
    "ran",
    "stance",
    "trials",
]

#: The order backends are drawn and listed in; others follow in summary order.
BACKEND_ORDER = ("decoupled", "feedback_linearizing", "traction_qp", "mpc", "oracle")


@dataclass(frozen=True)
class Trial:
    """One simulated row of the summary with its trajectory."""

    row: pd.Series
    traj: pd.DataFrame

    @property
    def backend(self) -> str:
        """The anchoring backend of the row."""
        return str(self.row["backend"])

    @property
    def label(self) -> str:
        """``backend / solver / variant`` (empty parts left out)."""
        parts = (self.row["backend"], self.row.get("solver", ""), self.row.get("variant", ""))
        return " / ".join(str(p) for p in parts if not is_missing(p))

    def value(self, column: str) -> float:
        """A numeric summary value of the row (NaN when absent or not a number)."""
        v = self.row.get(column)
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan


def ran(results: Results, scenario: str) -> pd.DataFrame:
    """The summary rows of ``scenario`` that simulated (status ``ok``), grouped by template
    variant (``scenarios.json`` order), backends in :data:`BACKEND_ORDER` within each. Of a
    case run from several drawn starting conditions only the first draw's row (every
    backend's the same starting condition): the figures and per-row tables show it, the
    cases table (``cases.json``) all of them."""
    df = results.summary
    rows = df[(df["scenario"] == scenario) & (df["status"] == "ok")]
    if "draw" in rows:
        draws = pd.to_numeric(rows["draw"], errors="coerce").fillna(0)
        rows = rows[draws == draws.groupby(rows["variant"]).transform("min")]
    declared = results.scenarios.get(scenario, {})
    declared = declared.get("variants", []) if isinstance(declared, dict) else []
    variant = {v: i for i, v in enumerate(declared if isinstance(declared, list) else [])}
    backend = {b: i for i, b in enumerate(BACKEND_ORDER)}
    order = pd.DataFrame(
        {
            "v": rows.get("variant", pd.Series("", index=rows.index)).map(
                lambda v: variant.get(v, len(variant))
            ),
            "b": rows["backend"].map(lambda b: backend.get(b, len(backend))),
        },
        index=rows.index,
    )
    return rows.loc[order.sort_values(["v", "b"], kind="stable").index]


def _numeric(rows: pd.DataFrame, column: str) -> pd.Series:
    """A column as numbers for ranking, missing as inf, rounded to 1e-9 so that rows equal
    but for solver round-off keep their summary order."""
    if column not in rows:
        return pd.Series(math.inf, index=rows.index)
    return pd.to_numeric(rows[column], errors="coerce").fillna(math.inf).round(9)


def best_rows(results: Results, scenario: str) -> pd.DataFrame:
    """Each backend's best simulated row of ``scenario`` on accuracy: task met first, then
    the smallest liftoff velocity error, then the smallest pitch error at liftoff."""
    rows = ran(results, scenario)
    if rows.empty:
        return rows
    met = (
        rows["success"].fillna(False).astype(bool)
        if "success" in rows
        else pd.Series(False, index=rows.index)
    )
    key = pd.DataFrame(
        {
            "missed": ~met,
            "velocity": _numeric(rows, "liftoff_velocity_error"),
            "pitch": _numeric(rows, "pitch_error_at_liftoff"),
        },
        index=rows.index,
    )
    picked = [
        key.loc[group.index].sort_values(["missed", "velocity", "pitch"], kind="stable").index[0]
        for _, group in rows.groupby("backend", sort=False)
    ]
    return rows.loc[picked]


def trials(results: Results, rows: pd.DataFrame) -> list[Trial]:
    """The :class:`Trial` of every row whose trajectory file exists."""
    out = []
    for _, row in rows.iterrows():
        traj = results.of_row("trajectories", row)
        if traj is not None and "t" in traj and len(traj):
            out.append(Trial(row, traj))
    return out


def legs(traj: pd.DataFrame) -> list[int]:
    """Leg indices j with a toe force ``f{j}_x, f{j}_z`` in the trajectory."""
    found = {int(m.group(1)) for c in traj.columns if (m := re.fullmatch(r"f(\d+)_z", c))}
    return sorted(j for j in found if f"f{j}_x" in traj)


def contact(traj: pd.DataFrame, j: int) -> np.ndarray:
    """Whether toe j is in contact, per sample (no contact column: where f_z != 0)."""
    col = f"contact_{j}"
    if col in traj:
        return traj[col].astype(str).str.lower().isin(("true", "1", "1.0")).to_numpy()
    return traj.get(f"f{j}_z", pd.Series(0.0, index=traj.index)).fillna(0).to_numpy() != 0


def stance(traj: pd.DataFrame) -> np.ndarray:
    """Samples with at least one toe in contact."""
    masks = [contact(traj, j) for j in legs(traj)]
    return np.any(masks, axis=0) if masks else np.ones(len(traj), dtype=bool)


@dataclass(frozen=True)
class Events:
    """Hybrid events of a trajectory [s]: touchdowns, template-mode switches inside stance
    and liftoffs (the summary's ``liftoff_time_s`` when the trajectory stops there)."""

    touchdown: tuple[float, ...]
    switch: tuple[float, ...]
    liftoff: tuple[float, ...]


def events(trial: Trial) -> Events:
    """The :class:`Events` of ``trial`` (a trajectory that starts in stance has no
    touchdown event; a trajectory that ends in stance at its liftoff gets that liftoff)."""
    traj = trial.traj
    t = traj["t"].to_numpy(dtype=float)
    on = stance(traj)
    rise = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    fall = np.flatnonzero(~on[1:] & on[:-1]) + 1
    switch: list[float] = []
    if "mode" in traj:
        mode = traj["mode"].astype(object).fillna("").astype(str).to_numpy()
        change = np.flatnonzero(mode[1:] != mode[:-1]) + 1
        switch = [float(t[i]) for i in change if on[i] and on[i - 1]]
    liftoff = [float(t[i]) for i in fall]
    lo = trial.value("liftoff_time_s")
    if math.isfinite(lo) and not any(abs(lo - x) < 1.5e-3 for x in liftoff):
        liftoff.append(lo)
    return Events(tuple(float(t[i]) for i in rise), tuple(switch), tuple(sorted(liftoff)))


@dataclass(frozen=True)
class Actuator:
    """One actuator's effort column, what it drives and its limit.

    Attributes
    ----------
    column : str
        ``tau_{i}`` (applied effort).
    commanded : str or None
        ``tau_cmd_{i}`` when the trajectory records the controller's command.
    name : str
        What it drives (``leg 0 hip``), or ``actuator i`` when unknown.
    unit : str
        ``N`` (prismatic shank), ``N m`` (revolute hip), ``N or N m`` when unknown.
    limit : float
        Peak effort [unit]; ``inf`` when unlimited or not recorded.
    """

    column: str
    commanded: str | None
    name: str
    unit: str
    limit: float


_JOINT_UNITS = {"shank": "N", "hip": "N m"}


def _robot(results: Results, scenario: str) -> dict[str, Any]:
    """The ``robot`` entry of ``scenarios.json`` for ``scenario`` ({} when absent)."""
    entry = results.scenarios.get(scenario, {})
    robot = entry.get("robot", {}) if isinstance(entry, dict) else {}
    return robot if isinstance(robot, dict) else {}


def actuators(results: Results, scenario: str, traj: pd.DataFrame) -> list[Actuator]:
    """The actuators of a trajectory. What each drives and its limit come from
    ``scenarios.json`` (``robot.actuators``: a list of ``{"joint", "effort_limit"}``) when the
    study records them; otherwise actuators pair with the joints ``theta{j}_<joint>`` in
    order when there are as many of both, and have no known limit."""
    taus = sorted(
        (c for c in traj.columns if re.fullmatch(r"tau_\d+", c)), key=lambda c: int(c[4:])
    )
    joints = [c for c in traj.columns if re.fullmatch(r"theta\d+_\w+", c)]
    declared = _robot(results, scenario).get("actuators")
    out = []
    for i, col in enumerate(taus):
        info = declared[i] if isinstance(declared, list) and i < len(declared) else {}
        info = info if isinstance(info, dict) else {}
        joint = info.get("joint") or (joints[i] if len(joints) == len(taus) else "")
        m = re.fullmatch(r"theta(\d+)_(\w+)", str(joint))
        name = f"leg {m.group(1)} {m.group(2)}" if m else f"actuator {i}"
        unit = info.get("unit") or (_JOINT_UNITS.get(m.group(2), "") if m else "") or "N or N m"
        try:
            limit = float(info.get("effort_limit", math.inf))
        except (TypeError, ValueError):
            limit = math.inf
        cmd = f"tau_cmd_{col[4:]}"
        out.append(Actuator(col, cmd if cmd in traj else None, name, unit, abs(limit)))
    return out


def friction(results: Results, scenario: str) -> float | None:
    """The true plant's Coulomb coefficient mu of ``scenario`` [-], when the results record it
    (``scenarios.json`` ``robot.friction``, the scenario's config ``friction``, or a summary
    column ``friction``); None otherwise."""
    candidates = [_robot(results, scenario).get("friction")]
    section = results.config.get(scenario, {})
    if isinstance(section, dict):
        candidates.append(section.get("friction"))
    df = results.summary
    if "friction" in df:
        candidates += list(df.loc[df["scenario"] == scenario, "friction"])
    for value in candidates:
        if isinstance(value, int | float) and not isinstance(value, bool) and value >= 0:
            if math.isfinite(value):
                return float(value)
    return None
