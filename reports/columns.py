"""The one map from a column name to its label, unit and number format.

Every table header, CSV header and figure axis of the report is built here, from
:data:`SUMMARY` (the columns of ``summary.csv``, documented in ``study.metrics``, and the
ones the study may add), :data:`TIMING` (rows of ``bench.json`` and ``timing.json``) and
:data:`TRACES` (the columns of a trajectory file). A column
the map does not know still renders: its name is the label and its unit is read from the
name's suffix (``_us`` -> us, ``_s`` -> s, ``_m`` -> m, ...), see :func:`column`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

__all__ = [
    "SUMMARY",
    "TIMING",
    "TRACES",
    "US",
    "Column",
    "axis_label",
    "column",
    "csv_header",
    "format_value",
    "header",
    "is_missing",
    "trace",
]


@dataclass(frozen=True)
class Column:
    """How one column is shown.

    Attributes
    ----------
    label : str
        Short human label (a table header without its unit).
    unit : str
        Unit of the shown value ("" for text, "-" for a dimensionless number).
    fmt : str
        Format spec of a number (``".3f"``, ``"d"``, ``".3g"``); "" for text.
    scale : float
        Shown value = stored value * ``scale`` (e.g. 1000 for a length stored in m and
        shown in mm); CSV exports keep the stored value and the stored unit.
    stored_unit : str or None
        Unit of the stored value when ``scale`` is not 1 (None: same as ``unit``).
    """

    label: str
    unit: str = ""
    fmt: str = ".3g"
    scale: float = 1.0
    stored_unit: str | None = None

    @property
    def numeric(self) -> bool:
        """Whether the column holds numbers (a text column has no format)."""
        return bool(self.fmt)


_TEXT = ""
US = "µs"

#: Summary columns: ``study.metrics`` (module docstring) and the columns the study may add.
SUMMARY: dict[str, Column] = {
    "scenario": Column("scenario", fmt=_TEXT),
    "backend": Column("backend", fmt=_TEXT),
    "solver": Column("solver", fmt=_TEXT),
    "variant": Column("variant", fmt=_TEXT),
    "status": Column("status", fmt=_TEXT),
    "success": Column("task met", fmt=_TEXT),
    "failure_reason": Column("why not", fmt=_TEXT),
    "contact_model": Column("contact model", fmt=_TEXT),
    "liftoff_time_s": Column("liftoff time", "s", ".3f"),
    "liftoff_vx": Column("liftoff ẋ", "m/s", ".3f"),
    "liftoff_vz": Column("liftoff ż", "m/s", ".3f"),
    "target_vx": Column("target ẋ", "m/s", ".3f"),
    "target_vz": Column("target ż", "m/s", ".3f"),
    "liftoff_velocity_error": Column("|v − v*| at liftoff", "m/s", ".3f"),
    "pitch_at_liftoff": Column("φ at liftoff", "rad", ".3f"),
    "pitch_target": Column("target φ*", "rad", ".3f"),
    "pitch_error_at_liftoff": Column("|φ − φ*| at liftoff", "rad", ".4f"),
    "pitch_rate_at_liftoff": Column("φ̇ at liftoff", "rad/s", ".3f"),
    "alpha_touchdown": Column("α (31) at touchdown", "m²/s", ".4f"),
    "alpha_liftoff": Column("α (31) at liftoff", "m²/s", ".4f"),
    "alpha_std": Column("std of α over stance", "m²/s", ".4f"),
    "virtual_vs_template_rms_m": Column(
        "virtual CoM vs template, RMS", "mm", ".2f", scale=1000.0, stored_unit="m"
    ),
    "min_normal_force": Column("min normal force f_z", "N", ".2f"),
    "min_friction_margin": Column("min friction margin μ f_z − |f_x|", "N", ".2f"),
    "max_friction_ratio": Column("max |f_x| / f_z", "-", ".3f"),
    "cone_violations": Column("steps outside the cone", "steps", "d"),
    "slip_events": Column("slip events", "events", "d"),
    "peak_shank_force": Column("peak shank force", "N", ".1f"),
    "peak_hip_torque": Column("peak hip torque", "N m", ".2f"),
    "saturated_steps": Column("saturated steps", "steps", "d"),
    "step_time_median_us": Column("step time, median", US, ".1f"),
    "step_time_p90_us": Column("step time, p90", US, ".1f"),
    "step_time_p99_us": Column("step time, p99", US, ".1f"),
    "step_time_max_us": Column("step time, max", US, ".1f"),
    "deadline_misses": Column("steps over the deadline", "steps", "d"),
    "solves": Column("solves", "-", "d"),
    "solves_ok": Column("solves ok", "-", "d"),
    "solves_inaccurate": Column("solves inaccurate", "-", "d"),
    "solves_time_limit": Column("solves at an iteration / time limit", "-", "d"),
    "solves_infeasible": Column("solves infeasible", "-", "d"),
    "solves_error": Column("solves with an error", "-", "d"),
    "fallbacks": Column("fallbacks applied", "-", "d"),
    "peak_power_w": Column("peak mechanical power", "W", ".1f"),
    "positive_work_j": Column("positive work per stance", "J", ".2f"),
    "energy_j": Column("energy per stance", "J", ".2f"),
    "controller_saturated_steps": Column("steps the controller saturated", "steps", "d"),
    "solve_time_median_us": Column("solver time per solve, median", US, ".1f"),
    "qp_variables": Column("variables", "-", "d"),
    "qp_constraints": Column("constraint rows", "-", "d"),
    "qp_nnz": Column("nonzeros (paper's counting)", "-", "d"),
    "replan_step_median_us": Column("re-plan step time, median", US, ".1f"),
    "pass_step_median_us": Column("step time, timing pass median", US, ".1f"),
    "pass_replan_median_us": Column("re-plan, timing pass median", US, ".1f"),
    "applied_delay_median_periods": Column("compute delay applied, median", "periods", ".1f"),
    "applied_delay_max_periods": Column("compute delay applied, max", "periods", ".1f"),
    "draw": Column("draw", "-", "d"),
    "start": Column("starting condition", fmt=_TEXT),
    # cases.json (study.cases): a case over its drawn starting conditions
    "trials": Column("trials", "-", "d"),
    "simulated": Column("simulated", "-", "d"),
    "successes": Column("task met", "trials", "d"),
    "success_fraction": Column("success fraction", "-", ".2f"),
    "success_ci_low": Column("95 % interval, low", "-", ".2f"),
    "success_ci_high": Column("95 % interval, high", "-", ".2f"),
    "min_friction_margin_min": Column("min friction margin, over draws", "N", ".2f"),
    "failure_reasons": Column("why not (trials)", fmt=_TEXT),
}
SUMMARY.update(
    {
        f"{m}_{q}": Column(f"{SUMMARY[m].label}, {q}", SUMMARY[m].unit, SUMMARY[m].fmt)
        for m in (
            "liftoff_velocity_error",
            "pitch_error_at_liftoff",
            "peak_shank_force",
            "peak_hip_torque",
        )
        for q in ("median", "p90", "max")
    }
)

#: Columns of timing rows (``bench.json`` results, ``timing.json``): :mod:`study.timing`.
TIMING: dict[str, Column] = {
    "name": Column("benchmark", fmt=_TEXT),
    "phase": Column("phase", fmt=_TEXT),
    "samples": Column("samples", "-", "d"),
    "repeats": Column("repeats", "-", "d"),
    "median_us": Column("median", US, ".1f"),
    "ci_low_us": Column("median, interval low", US, ".1f"),
    "ci_high_us": Column("median, interval high", US, ".1f"),
    "p90_us": Column("p90", US, ".1f"),
    "p99_us": Column("p99", US, ".1f"),
    "max_us": Column("max", US, ".1f"),
    "deadline_misses": Column("over the deadline", "calls", "d"),
    "ratio_to_decoupled": Column("median / decoupled step median", "-", ".2f"),
    "steps": Column("steps per repeat", "steps", "d"),
    "draws": Column("drawn starting conditions", "-", "d"),
    "timed": Column("timed", fmt=_TEXT),
    "median_lo_us": Column("median, min over repeats", US, ".1f"),
    "median_hi_us": Column("median, max over repeats", US, ".1f"),
    "control_period_us": Column("deadline (control period)", US, ".0f"),
    "pass_misses_wall": Column("timing pass: over the deadline, wall clock", "samples", "d"),
    "pass_misses_cpu": Column("timing pass: over the deadline, thread CPU", "samples", "d"),
    "cpu_median_us": Column("thread CPU time, median", US, ".1f"),
    "cpu_max_us": Column("thread CPU time, max", US, ".1f"),
    "closed_loop_misses": Column("closed loop: steps over the deadline", "steps", "d"),
    "closed_loop_max_us": Column("closed loop: max", US, ".1f"),
    "iterations_median": Column("solver iterations, median", "-", ".3g"),
}

#: Trajectory columns (``trajectories/*.csv``); ``{j}`` is a leg index.
TRACES: dict[str, Column] = {
    "t": Column("time t", "s"),
    "px": Column("CoM x", "m"),
    "pz": Column("CoM z", "m"),
    "phi": Column("pitch φ", "rad"),
    "vx": Column("CoM velocity ẋ", "m/s"),
    "vz": Column("CoM velocity ż", "m/s"),
    "phidot": Column("pitch rate φ̇", "rad/s"),
    "rx": Column("virtual CoM x rel. toe", "m"),
    "rz": Column("virtual CoM z rel. toe", "m"),
    "rho": Column("virtual leg length ρ", "m"),
    "alpha": Column("angular momentum α (31)", "m²/s"),
    "chi": Column("soft switch χ_p (22)", "-"),
    "u_phi": Column("pitch input u_φ", "N m"),
    "u_c": Column("template force u_c", "N"),
    "step_time_us": Column("controller time per step", US),
    "f_x": Column("toe force f_x", "N"),
    "f_z": Column("normal toe force f_z", "N"),
    "margin": Column("friction margin μ f_z − |f_x|", "N"),
    "ratio": Column("|f_x| / f_z", "-"),
}

_SUFFIX_UNITS = (
    ("_us", US),
    ("_ms", "ms"),
    ("_s", "s"),
    ("_mm", "mm"),
    ("_m", "m"),
    ("_n", "N"),
    ("_nm", "N m"),
    ("_rad", "rad"),
)


def column(name: str) -> Column:
    """The :class:`Column` of a summary or trajectory column; for an unknown name, the name
    itself with the unit its suffix implies (none for an unknown suffix)."""
    for table in (SUMMARY, TIMING, TRACES):
        if name in table:
            return table[name]
    low = name.lower()
    unit = next((u for suffix, u in _SUFFIX_UNITS if low.endswith(suffix)), "")
    return Column(name.replace("_", " "), unit)


def trace(name: str) -> Column:
    """The :class:`Column` of a trajectory quantity (leg-indexed names folded:
    ``f0_z`` -> ``f_z``)."""
    return column(re.sub(r"^(f)\d+(_[xz])$", r"\1\2", name))


def header(name: str) -> str:
    """Table header: ``label [unit]`` (no brackets for text columns)."""
    c = column(name)
    return f"{c.label} [{c.unit}]" if c.unit else c.label


def axis_label(name: str) -> str:
    """Figure axis label of a trajectory quantity: ``label [unit]``."""
    c = trace(name)
    return f"{c.label} [{c.unit}]" if c.unit else c.label


def csv_header(name: str) -> str:
    """CSV header: the column's own name with its stored unit, ``name [unit]``."""
    c = column(name)
    unit = c.stored_unit or c.unit
    return f"{name} [{unit}]" if unit else name


def is_missing(value: Any) -> bool:
    """None, NaN or an empty string."""
    if value is None:
        return True
    if isinstance(value, float) and math.isnan(value):
        return True
    return isinstance(value, str) and not value


def format_value(name: str, value: Any) -> str:
    """``value`` of column ``name`` as shown in a table: its format after its scale; "" for
    a missing value, ``yes``/``no`` for a boolean, text as it is; ``inf`` stays ``inf``."""
    if is_missing(value):
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    c = column(name)
    if not isinstance(value, int | float) or not c.numeric:
        return str(value)
    shown = float(value) * c.scale + 0.0  # + 0.0: no negative zero
    if math.isinf(shown):
        return "∞" if shown > 0 else "−∞"
    if c.fmt == "d" and shown == round(shown):
        text = f"{round(shown):d}"
    else:
        text = f"{shown:{c.fmt if c.fmt != 'd' else '.3g'}}"
        if shown != 0 and not any(ch in "123456789" for ch in text):
            text = f"{shown:.2g}"  # a nonzero value never shows as 0 (nor as -0.00)
    return text.replace("-", "−")
