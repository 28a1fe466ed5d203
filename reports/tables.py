"""Report tables: the headline panel, one set of summary tables per scenario, the claims,
the skipped and failed pairings, and their CSV downloads.

Every header is ``label [unit]`` and every number is formatted by its column
(:mod:`reports.columns`); a column that a results folder lacks, or that is empty for a
scenario, is left out; a summary column no group names is shown under "Other columns".
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from common.files import write_atomic
from reports.claims import Claim, claim_list, legacy_rows, mentions, verdict_class
from reports.columns import column, csv_header, format_value, header, is_missing
from reports.results import Results
from reports.timing import REPLAN, phases, timing_pass_what
from reports.trials import best_rows, ran, trials

__all__ = [
    "GROUPS",
    "HEADLINE",
    "Cell",
    "Table",
    "bench_table",
    "cases_table",
    "claims_table",
    "headline",
    "paper_beside",
    "scenario_tables",
    "skipped_table",
    "timing_pass_tables",
    "write_csvs",
]

KEYS = ("backend", "solver", "variant")


@dataclass(frozen=True)
class Cell:
    """One table cell: its text and CSS classes (``num``, ``text``, ``bad``, ``v-...``)."""

    text: str
    css: str = "num"


@dataclass
class Table:
    """A rendered table: headers and rows of :class:`Cell`."""

    name: str
    title: str
    caption: str
    headers: list[str]
    rows: list[list[Cell]] = field(default_factory=list)
    starts: set[int] = field(default_factory=set)  # rows that start a template variant


@dataclass(frozen=True)
class Group:
    """A topic of the summary tables: its title, columns and caption."""

    title: str
    columns: tuple[str, ...]
    caption: str


#: Summary tables per scenario, by name (each shows the row keys first).
GROUPS: dict[str, Group] = {
    "accuracy": Group(
        "Accuracy",
        (
            "success",
            "liftoff_time_s",
            "liftoff_vx",
            "liftoff_vz",
            "target_vx",
            "target_vz",
            "liftoff_velocity_error",
            "pitch_target",
            "pitch_at_liftoff",
            "pitch_error_at_liftoff",
            "pitch_rate_at_liftoff",
            "alpha_touchdown",
            "alpha_liftoff",
            "alpha_std",
            "virtual_vs_template_rms_m",
            "failure_reason",
        ),
        "The task: liftoff velocity against its target, pitch error and rate at liftoff, "
        "α (31) of the virtual CoM, and the virtual CoM's RMS gap to its template model.",
    ),
    "traction": Group(
        "Traction and contact",
        (
            "contact_model",
            "min_normal_force",
            "min_friction_margin",
            "max_friction_ratio",
            "cone_violations",
            "slip_events",
        ),
        "Ground forces over the stance: a negative normal force is a toe pulling on the "
        "ground; steps outside the cone need more friction than the floor has (pinned toes "
        "record, not enforce, both).",
    ),
    "efforts": Group(
        "Efforts",
        (
            "peak_shank_force",
            "peak_hip_torque",
            "peak_power_w",
            "positive_work_j",
            "energy_j",
            "saturated_steps",
            "controller_saturated_steps",
        ),
        "Peak actuator efforts, mechanical power, work and energy per stance, the steps where "
        "the plant clipped a command to its limits, and where the controller saturated its own.",
    ),
    "timing": Group(
        "Timing (closed loop)",
        (
            "step_time_median_us",
            "step_time_p90_us",
            "step_time_p99_us",
            "step_time_max_us",
            "deadline_misses",
            "solves",
            "solve_time_median_us",
        ),
        "Python wall clock of the controller call (template + anchoring) per control step "
        "inside the closed loop, and the solver's own time per solve.",
    ),
    "latency": Group(
        "Compute latency",
        ("applied_delay_median_periods", "applied_delay_max_periods"),
        "Control periods between computing a command and applying it (variants with a "
        "compute delay: fixed, measured on this machine, or from a cost model).",
    ),
    "solver": Group(
        "Solver status",
        (
            "solves",
            "solves_ok",
            "solves_inaccurate",
            "solves_time_limit",
            "solves_infeasible",
            "solves_error",
            "fallbacks",
        ),
        "Solves by the solver's status (time_limit: an iteration or time limit) and those "
        "that fell back (the backend's fallback, zero toe force or the previous plan, was "
        "applied). A trial with more than 5 % of its solves inaccurate or fallen back is not "
        "a success.",
    ),
    "size": Group(
        "Problem size",
        ("qp_variables", "qp_constraints", "qp_nnz"),
        "Variables, constraint rows and nonzeros in the paper's counting (the QP's "
        "objective upper triangle plus the orthogonality row; the MPC's nnz(H)).",
    ),
}

#: Columns of the headline panel (those the results hold), after the row keys.
HEADLINE = (
    "success",
    "liftoff_velocity_error",
    "pitch_error_at_liftoff",
    "min_normal_force",
    "min_friction_margin",
    "max_friction_ratio",
    "cone_violations",
    "slip_events",
    "peak_shank_force",
    "peak_hip_torque",
    "saturated_steps",
    "step_time_median_us",
    "step_time_p90_us",
    "replan_step_median_us",
    "pass_step_median_us",
    "pass_replan_median_us",
    "contact_model",
)
_TEXT_COLUMNS = {
    *KEYS,
    "scenario",
    "status",
    "failure_reason",
    "contact_model",
    "success",
    "name",
    "phase",
}


#: Counts that are bad when above zero.
_COUNTED_BAD = (
    "cone_violations",
    "slip_events",
    "saturated_steps",
    "deadline_misses",
    "pass_misses_wall",
    "pass_misses_cpu",
    "closed_loop_misses",
)


def _bad(column: str, value: Any) -> bool:
    """Physically unrealizable or a missed task (shown in red)."""
    if isinstance(value, bool | np.bool_):
        return column == "success" and not value
    if not isinstance(value, int | float) or is_missing(value):
        return False
    if column in ("min_normal_force", "min_friction_margin"):
        return value < 0
    return column in _COUNTED_BAD and value > 0


def _cell(column: str, value: Any) -> Cell:
    """A formatted cell, right-aligned for numbers, red where :func:`_bad`."""
    css = "text" if column in _TEXT_COLUMNS else "num"
    return Cell(format_value(column, value), f"{css} bad" if _bad(column, value) else css)


def _present(rows: pd.DataFrame, columns: tuple[str, ...] | list[str]) -> list[str]:
    """``columns`` that ``rows`` hold with at least one value."""
    return [c for c in columns if c in rows and rows[c].map(lambda v: not is_missing(v)).any()]


def _table(
    name: str,
    title: str,
    caption: str,
    rows: pd.DataFrame,
    columns: list[str],
    keys: tuple[str, ...] = KEYS,
) -> Table:
    """A :class:`Table` of ``rows``: the ``keys`` columns that hold values, then ``columns``."""
    cols = [*_present(rows, keys), *columns]
    out = Table(name, title, caption, [header(c) for c in cols])
    previous = None
    for i, (_, row) in enumerate(rows.iterrows()):
        out.rows.append([_cell(c, row.get(c)) for c in cols])
        if i and "variant" in cols and row.get("variant") != previous:
            out.starts.add(i)
        previous = row.get("variant")
    return out


def _constant(rows: pd.DataFrame, columns: list[str]) -> tuple[list[str], str]:
    """Split off the columns with one value in every row (of several rows; row keys, the
    task outcome and its reason always stay): returns the other columns and a caption
    sentence naming the constant ones with their value. Nothing is split off when every
    column is constant."""
    if len(rows) < 2:
        return columns, ""
    keep, same = [], []
    for c in columns:
        values = rows[c].map(lambda v: None if is_missing(v) else v)
        if c not in (*KEYS, "success", "failure_reason") and values.notna().all():
            if values.astype(str).nunique() == 1:
                unit = column(c).unit
                same.append(f"{column(c).label} = {format_value(c, values.iloc[0])} {unit}")
                continue
        keep.append(c)
    if not keep:
        return columns, ""
    return keep, (f" Same in every row: {'; '.join(x.strip() for x in same)}." if same else "")


#: Columns of the starting-conditions table (``cases.json``), after the case keys.
CASES = (
    "trials",
    "simulated",
    "successes",
    "success_fraction",
    "success_ci_low",
    "success_ci_high",
    "liftoff_velocity_error_median",
    "liftoff_velocity_error_p90",
    "liftoff_velocity_error_max",
    "pitch_error_at_liftoff_median",
    "pitch_error_at_liftoff_p90",
    "pitch_error_at_liftoff_max",
    "peak_shank_force_max",
    "peak_hip_torque_max",
    "min_friction_margin_min",
    "failure_reasons",
)


def cases_table(results: Results, scenario: str) -> Table | None:
    """Each case of ``scenario`` over its drawn starting conditions (``cases.json``): the
    success fraction with its Wilson interval and error quantiles; None without cases."""
    rows = pd.DataFrame([c for c in results.cases if c.get("scenario") == scenario])
    if rows.empty:
        return None
    for col in KEYS:
        if col in rows:
            rows[col] = rows[col].fillna("")
    return _table(
        f"{scenario}-cases",
        "Over the starting conditions",
        "Each case run from every drawn starting condition (the same draws for every "
        "backend): trials that met the task, the fraction with its 95 % Wilson score interval, "
        "and quantiles over the trials that simulated. The tables below show the first "
        "draw's row of each case; every row is in the full table.",
        rows,
        _present(rows, CASES),
    )


def scenario_tables(results: Results, scenario: str) -> list[Table]:
    """The summary tables of the simulated rows of ``scenario``: the cases over their
    starting conditions when it has draws (:func:`cases_table`), then one per group (and
    "Other columns" for summary columns no group names)."""
    rows = ran(results, scenario)
    cases = cases_table(results, scenario)
    out = [cases] if cases is not None else []
    if rows.empty:
        return out
    named = {c for g in GROUPS.values() for c in g.columns}
    for name, group in GROUPS.items():
        cols = _present(rows, group.columns)
        if cols:
            cols, same = _constant(rows, cols)
            out.append(_table(f"{scenario}-{name}", group.title, group.caption + same, rows, cols))
    other = [
        c
        for c in rows.columns
        if c not in named
        and c not in (*KEYS, "scenario", "status", "draw")
        and not c.startswith("_")
    ]
    other = _present(rows, other)
    if other:
        out.append(
            _table(
                f"{scenario}-other",
                "Other columns",
                "Summary columns this report does not group (labels and units from their names).",
                rows,
                other,
            )
        )
    return out


def _replan_median(results: Results, rows: pd.DataFrame) -> pd.Series:
    """Median controller time of the re-plan steps per row [us] (NaN without re-plans)."""
    values = {}
    for trial in trials(results, rows):
        traj = trial.traj
        if "step_time_us" in traj and "replanned" in traj:
            times = traj.loc[phases(traj) == REPLAN, "step_time_us"].dropna()
            if len(times):
                values[trial.row.name] = float(times.median())
    return pd.Series(values, index=rows.index, dtype=float)


def _pass_median(results: Results, scenario: str, rows: pd.DataFrame, phase: str) -> pd.Series:
    """The timing pass's median of ``phase`` per row [us] (NaN where it has none)."""
    medians = {
        (r.get("backend"), r.get("solver") or "", r.get("variant") or ""): r.get("median_us")
        for r in results.timing
        if r.get("scenario") == scenario and r.get("phase") == phase
    }
    values = [
        medians.get((r.get("backend"), r.get("solver") or "", r.get("variant") or ""))
        for _, r in rows.iterrows()
    ]
    numbers = [
        v if isinstance(v, int | float) and not isinstance(v, bool) else np.nan for v in values
    ]
    return pd.Series(numbers, index=rows.index, dtype=float)


def headline(results: Results, scenario: str) -> Table | None:
    """Each backend's best row of ``scenario`` (:func:`reports.trials.best_rows`) on
    accuracy, contact feasibility, efforts and time per step and per re-plan."""
    rows = best_rows(results, scenario)
    if rows.empty:
        return None
    rows = rows.assign(
        replan_step_median_us=_replan_median(results, rows),
        pass_step_median_us=_pass_median(results, scenario, rows, "step"),
        pass_replan_median_us=_pass_median(results, scenario, rows, "mpc_replan"),
    )
    cols, same = _constant(rows, _present(rows, HEADLINE))
    return _table(
        f"{scenario}-headline",
        scenario,
        "Each backend's best row (task met first, then the smallest liftoff velocity "
        "error, then pitch error); red: a missed task, a pulling toe, force outside the "
        "cone, a saturated actuator. Step and re-plan times: the closed loop's, and the "
        "timing pass's (the controller alone, timing.json) where it ran." + same,
        rows,
        cols,
    )


def claims_table(results: Results, scenario: str | None = None) -> Table:
    """ "Paper vs this study": the claims of ``claims.json`` as written (those resting on
    ``scenario`` only, when given); the older dict form as a key / value table."""
    claims = claim_list(results.claims)
    if claims is None:
        table = Table(
            "claims",
            "Paper vs this study",
            "claims.json holds numbers without verdicts (the older form), shown as stored.",
            ["quantity", "value"],
        )
        table.rows = [[Cell(k, "text"), Cell(v)] for k, v in legacy_rows(results.claims)]
        return table
    if scenario is not None:
        claims = [c for c in claims if mentions(c, scenario)]
    table = Table(
        "claims" if scenario is None else f"{scenario}-claims",
        "Paper vs this study",
        "Each claim of the paper, what this study measured, the comparison and why its "
        "threshold, and the verdict the study computed from those numbers (claims.json).",
        [
            "section",
            "the paper says",
            "quantity [unit]",
            "this study",
            "paper's value",
            "rule",
            "threshold",
            "why this threshold",
            "verdict",
            "rests on",
            "notes",
        ],
    )
    table.rows = [_claim_row(c) for c in claims]
    return table


def paper_beside(results: Results, scenario: str) -> Table | None:
    """The claims resting on ``scenario``, compact, for the headline panel (None without
    list-form claims about it)."""
    claims = [c for c in claim_list(results.claims) or [] if mentions(c, scenario)]
    if not claims:
        return None
    table = Table(
        f"{scenario}-paper",
        "The paper beside it",
        "The claims of claims.json that rest on this scenario.",
        ["the paper says", "paper's value", "this study", "verdict"],
    )
    table.rows = [
        [
            Cell(f"{c.section}: {c.statement}" if c.section else c.statement, "text quote"),
            Cell(c.shown_reference()),
            Cell("\n".join(c.shown_values()), "num lines"),
            Cell(c.verdict, f"text verdict {verdict_class(c.verdict)}"),
        ]
        for c in claims
    ]
    return table


def _claim_row(c: Claim) -> list[Cell]:
    """One row of the claims table, every cell as claims.json states it."""
    quantity = f"{c.quantity} [{c.unit}]" if c.unit else c.quantity
    return [
        Cell(c.section or c.id, "text"),
        Cell(c.statement, "text quote"),
        Cell(quantity, "text"),
        Cell("\n".join(c.shown_values()), "num lines"),
        Cell(c.shown_reference()),
        Cell(c.rule, "text"),
        Cell(c.shown_threshold()),
        Cell(c.reason, "text"),
        Cell(c.verdict, f"text verdict {verdict_class(c.verdict)}"),
        Cell("\n".join(c.rests_on), "text lines small"),
        Cell(c.notes, "text small"),
    ]


def skipped_table(results: Results) -> Table:
    """Pairings that did not simulate, grouped by their reason."""
    df = results.summary
    rest = df[df["status"] != "ok"]
    table = Table(
        "skipped",
        "Skipped and failed pairings",
        "Rows that did not simulate (skipped: the backend does not support the pairing; "
        "failed: the trial ended on an error), grouped by reason.",
        ["status", "reason", "rows", "pairings"],
    )
    reason = rest.get("failure_reason", pd.Series("", index=rest.index)).fillna("")
    for (status, why), g in rest.assign(_why=reason).groupby(["status", "_why"], sort=False):
        pairs = [
            " / ".join(str(r[k]) for k in ("scenario", *KEYS) if not is_missing(r.get(k)))
            for _, r in g.iterrows()
        ]
        table.rows.append(
            [
                Cell(str(status), "text"),
                Cell(str(why), "text"),
                Cell(str(len(g))),
                Cell("\n".join(pairs), "text lines small"),
            ]
        )
    return table


#: Columns of the timing pass table (``timing.json`` rows), after the row keys.
TIMING_PASS = (
    "phase",
    "steps",
    "median_us",
    "median_lo_us",
    "median_hi_us",
    "ci_low_us",
    "ci_high_us",
    "p90_us",
    "p99_us",
    "max_us",
    "cpu_median_us",
    "iterations_median",
)
#: Columns of the deadline table: the timing pass's counts apart from the closed loop's.
DEADLINES = (
    "phase",
    "control_period_us",
    "steps",
    "repeats",
    "pass_misses_wall",
    "pass_misses_cpu",
    "cpu_max_us",
    "closed_loop_misses",
    "closed_loop_max_us",
)


def timing_pass_tables(results: Results, scenario: str) -> list[Table]:
    """The timing pass rows of ``scenario`` (``timing.json``): the distributions per trial
    and phase, and the deadline misses of the pass apart from the closed loop's."""
    rows = pd.DataFrame(results.timing)
    if rows.empty or "scenario" not in rows:
        return []
    rows = rows[rows["scenario"] == scenario].drop(columns="scenario")
    if rows.empty:
        return []
    rows = rows.rename(
        columns={"deadline_misses": "pass_misses_wall", "cpu_deadline_misses": "pass_misses_cpu"}
    )
    what = timing_pass_what(results)
    notes = [w for w in results.timing_info.get("warnings", []) if isinstance(w, str)]
    mine = [w for w in notes if w.startswith(f"{scenario}/") or "/" not in w.split(":")[0]]
    warned = f" Warnings of the pass: {'; '.join(mine)}." if mine else ""
    out = [
        _table(
            f"{scenario}-timing-pass",
            "Timing pass",
            f"Per trial and phase of {scenario} (never pooled with another scenario). {what}. "
            "step / flight / stance / touchdown: the whole control call on those steps; "
            "template and anchoring: their shares of the stance steps; mpc_replan: a whole "
            "re-plan (relinearize, discretize, condense, solve); mpc_between: applying the "
            "stored plan. A case run from several drawn starting conditions is one row: the "
            "median over its draws of each statistic, the largest maximum, the summed counts "
            f"(every draw is in timing.csv).{warned}",
            rows,
            _present(rows, TIMING_PASS),
        )
    ]
    cols = _present(rows, DEADLINES)
    if {"pass_misses_wall", "closed_loop_misses"} & set(cols):
        out.append(
            _table(
                f"{scenario}-deadlines",
                "Deadline misses: timing pass vs closed loop",
                "Calls longer than the control period. Timing pass: samples (steps x "
                "repeats) over it on the wall clock and on the thread's CPU time (a wall miss "
                "within budget on the CPU is another process holding the core). Closed loop: "
                "the steps over it as timed inside the simulation, trials in worker "
                "processes, which also counts the machine's jitter.",
                rows,
                cols,
            )
        )
    return out


def bench_table(results: Results) -> Table | None:
    """The rows of ``bench.json`` (None without one)."""
    rows = pd.DataFrame([r for r in results.bench.get("results", []) if isinstance(r, dict)])
    if rows.empty or "name" not in rows:
        return None
    cols = [c for c in rows.columns if c != "name"]
    return _table(
        "bench",
        "Benchmarks",
        "python -m study bench (bench.json).",
        rows,
        _present(rows, cols),
        keys=("name",),
    )


def _csv(df: pd.DataFrame) -> str:
    """``df`` as CSV with ``name [unit]`` headers."""
    return df.rename(columns=csv_header).to_csv(index=False)


def write_csvs(results: Results, out: Path) -> dict[str, Path]:
    """``tables/<scenario>.csv`` (every summary row of the scenario), ``tables/summary.csv``
    (all rows) and ``tables/claims.csv`` (list-form claims), headers ``name [unit]`` in the
    stored units; returns the paths by name."""
    out.mkdir(parents=True, exist_ok=True)
    df = results.summary.drop(columns=list(results.summary.attrs.get("filled", ())))
    paths = {"summary": write_atomic(out / "summary.csv", _csv(df))}
    for scenario in results.scenario_names():
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario)
        paths[scenario] = write_atomic(out / f"{stem}.csv", _csv(df[df["scenario"] == scenario]))
    claims = claim_list(results.claims)
    if claims:
        frame = pd.DataFrame(
            [
                {
                    "id": c.id,
                    "section": c.section,
                    "statement": c.statement,
                    "quantity": c.quantity,
                    "unit": c.unit,
                    **{f"value: {k}": v for k, v in c.values},
                    "rule": c.rule,
                    "reference": c.reference,
                    "threshold": c.threshold,
                    "reason": c.reason,
                    "verdict": c.verdict,
                    "rests_on": "; ".join(c.rests_on),
                    "notes": c.notes,
                }
                for c in claims
            ]
        )
        paths["claims"] = write_atomic(out / "claims.csv", frame.to_csv(index=False))
    return paths
