"""Sweep report: success rates, the verdict on the paper's claim, sensitivities per backend
cell, error distributions, failure reasons and figures (:func:`sweep_sections`).

Reads ``results.sqlite``, ``sweep.json`` and ``claims.json`` (written by ``study.sweep``);
runs no simulation and judges nothing (the verdict is shown as the study wrote it). A cell
is ``scenario: backend[/solver]/variant``; a vector key's components are two factors,
``key[x]`` and ``key[z]``; a trial of the random design has its draw number in ``sample``.
Sensitivities (:mod:`reports.sensitivity`) are measured from each cell's own nominal trial,
with each factor's nominal value from ``sweep.json`` (``nominal``: scenario -> factor ->
value; 0 when absent). Success rates get Wilson 95 % intervals; a grid parameter gets its
success rate and mean errors with 95 % intervals, two grid parameters a heat map. Failure
reasons are grouped by cause (a reason with its numbers taken out, or the event name
before ``:``). Every trial is exported to ``sweep_results.csv`` (and
``sweep_results.parquet`` when pyarrow is installed) with units in the column names.

Units of swept keys come from ``sweep.json`` (``units``: key -> unit) when the study writes
them, else from the key: ``noise.<state>`` has the state's unit, ``mismatch.hip_offset_*``
and ``mismatch.toe_x`` are in m, other ``mismatch.*`` are relative errors [-],
``delay.steps`` is in control periods and ``env.friction`` is mu [-].
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import sqlite3
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from common.files import write_atomic, write_atomic_with
from common.reasons import cause, clauses
from reports.claims import claim_list
from reports.columns import csv_header, format_value, header, trace
from reports.errors import ReportError
from reports.plotting import Figure, figure_path, plain, plt, save_figure
from reports.results import Results
from reports.sensitivity import METRICS as SENSITIVITY_METRICS
from reports.sensitivity import (
    factor_curves,
    joint,
    joint_table,
    one_factor,
    one_factor_table,
    tornado_figure,
)
from reports.tables import Cell, Table, claims_table

__all__ = [
    "Section",
    "distributions",
    "export",
    "factor_label",
    "failure_causes",
    "load_sweep_results",
    "param_unit",
    "rates",
    "sweep_figures",
    "sweep_sections",
    "wilson",
]

#: Metrics of a trial's summary row kept per trial.
METRICS = (
    "success",
    "liftoff_velocity_error",
    "pitch_error_at_liftoff",
    "failure_reason",
    "step_time_median_us",
    "step_time_p99_us",
    "step_time_max_us",
    "min_normal_force",
    "cone_violations",
    "min_friction_margin",
    "max_friction_ratio",
    "peak_shank_force",
    "peak_hip_torque",
)

#: Names of a vector key's components (every vector config key is a planar (x, z) pair;
#: ``study.sweep.factors`` names them alike): ``key[x]``, ``key[z]``.
COMPONENTS = ("x", "z")

#: Columns of the store's ``trials`` table the report reads.
_STORE_COLUMNS = (
    "key", "scenario", "backend", "solver", "variant", "seed", "params", "status", "error",
    "row", "seconds",
)  # fmt: skip
#: Summary columns of each stored row the report reads (the solver status counts too).
_METRICS = (
    "success", "liftoff_velocity_error", "pitch_error_at_liftoff", "failure_reason",
    "step_time_median_us", "min_normal_force", "solves_ok", "solves_inaccurate",
    "solves_time_limit", "solves_infeasible", "solves_error", "fallbacks",
)  # fmt: skip


def _stored(path: Path) -> pd.DataFrame:
    """The ``trials`` table of a sweep store, opened read-only; ReportError naming the file
    for anything that is not one (corrupt, truncated, foreign)."""
    try:
        con = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        try:
            raw = pd.read_sql_query("SELECT * FROM trials", con)
        finally:
            con.close()
    except (sqlite3.Error, pd.errors.DatabaseError) as err:
        raise ReportError(f"{path}: not a sweep results store ({err})") from None
    missing = [c for c in _STORE_COLUMNS if c not in raw.columns]
    if missing:
        raise ReportError(f"{path}: not a sweep results store (no column {missing[0]})")
    return raw


def _json(text: object, where: str) -> Any:
    try:
        return json.loads(text) if isinstance(text, str) else None
    except json.JSONDecodeError as err:
        raise ReportError(f"{where}: not valid JSON ({err})") from None


def load_sweep_results(directory: Path) -> pd.DataFrame:
    """One row per stored trial: cell, swept parameters (``p:<key>``), status and metrics.

    Raises
    ------
    ReportError
        If ``results.sqlite`` is not a sweep store or a stored row is damaged.
    """
    path = directory / "results.sqlite"
    raw = _stored(path)
    rows: list[dict[str, Any]] = []
    for _, r in raw.iterrows():
        where = f"{path}: trial {r['key']}"
        params = _json(r["params"], f"{where} params")
        metrics = _json(r["row"], f"{where} row")
        if not isinstance(params, dict) or not isinstance(metrics, dict | None):
            raise ReportError(f"{where}: damaged row (params or metrics not a JSON object)")
        row = {
            k: r[k]
            for k in (
                "key",
                "scenario",
                "backend",
                "solver",
                "variant",
                "seed",
                "status",
                "error",
                "seconds",
            )
        }
        row["sample"] = params.get("_sample", math.nan)  # set: a draw of the random design
        for k, v in params.items():
            if isinstance(v, list):
                row.update({f"p:{k}[{c}]": float(x) for c, x in zip(COMPONENTS, v)})
            elif k != "_sample":
                row[f"p:{k}"] = v
        for k in METRICS:
            row[k] = metrics.get(k) if metrics else None
        if not metrics:
            row["success"] = False
            row["failure_reason"] = r["error"]
        rows.append(row)
    df = pd.DataFrame(rows)
    return df.assign(cell=_cell(df)) if len(df) else df


def param_unit(key: str, spec: dict[str, Any] | None = None) -> str:
    """Unit of swept key ``key`` (module docstring); "" when unknown."""
    units = (spec or {}).get("units")
    if isinstance(units, dict) and isinstance(units.get(key), str):
        return units[key]
    group, _, name = key.partition(".")
    if group == "noise":
        return trace(name).unit
    if group == "mismatch":
        return "m" if name.startswith("hip_offset") or name == "toe_x" else "-"
    return {"delay.steps": "control periods", "env.friction": "-"}.get(key, "")


#: Readable names of the special swept keys (``study.sweep.spec.SPECIAL``).
_NAMES = {
    "mismatch.mass": "true body mass error",
    "mismatch.inertia": "true body inertia error",
    "mismatch.rest_length": "true leg rest length error",
    "mismatch.hip_offset_x": "true hip offset error, x",
    "mismatch.hip_offset_z": "true hip offset error, z",
    "mismatch.toe_x": "toe position estimate error, x",
    "delay.steps": "measurement delay",
    "env.friction": "ground friction coefficient μ",
}


def factor_label(key: str, spec: dict[str, Any] | None = None) -> str:
    """``name [unit]`` of a swept factor: a readable name for a special key (``noise.phi``
    -> ``φ noise std``), the field name of a config key without its section (the report
    shows the scenario), a vector component as ``name, x``."""
    unit = param_unit(key, spec)
    group, _, name = key.partition(".")
    if key in _NAMES:
        text = _NAMES[key]
    elif group == "noise":
        text = f"{trace(name).label} noise std"
    else:
        field, _, component = name.partition("[")
        text = field.replace("_", " ") + (f", {component.rstrip(']')}" if component else "")
    return f"{text} [{unit}]" if unit else text


def _param_label(p: str, spec: dict[str, Any]) -> str:
    return factor_label(p[2:], spec)


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return centre - half, centre + half


def _cell(df: pd.DataFrame) -> pd.Series:
    """``scenario: backend[/solver]/variant``: one backend cell of the sweep (the parts a
    frame has)."""

    def part(name: str, before: str, after: str = "") -> pd.Series:
        values = df[name].fillna("") if name in df else pd.Series("", index=df.index)
        return values.map(lambda v: f"{before}{v}{after}" if v else "")

    return part("scenario", "", ": ") + df["backend"] + part("solver", "/") + part("variant", "/")


def _success(df: pd.DataFrame) -> pd.Series:
    return df["success"].fillna(False).astype(bool)


def _mean_ci(values: pd.Series) -> tuple[float, float]:
    """Mean and the half-width of its 95 % normal interval (0 for fewer than 2 values)."""
    vals = pd.to_numeric(values, errors="coerce").dropna()
    if not len(vals):
        return math.nan, math.nan
    half = 1.96 * vals.std(ddof=1) / math.sqrt(len(vals)) if len(vals) > 1 else 0.0
    return float(vals.mean()), float(half)


def _parameter_figure(df: pd.DataFrame, p: str, out: Path, spec: dict[str, Any]) -> Figure:
    """Success rate (Wilson band) and mean liftoff errors (95 % band) against parameter ``p``."""
    name = p[2:]
    fig, ax = plt.subplots(1, 3, figsize=(13, 4.2), layout="constrained")
    for cell, g in df.groupby("cell"):
        points = []
        for x, gx in g.groupby(p):
            k = int(_success(gx).sum())
            points.append(
                (
                    x,
                    k / len(gx),
                    *wilson(k, len(gx)),
                    *_mean_ci(gx["liftoff_velocity_error"]),
                    *_mean_ci(gx["pitch_error_at_liftoff"]),
                )
            )
        xs, rate, lo, hi, verr, vci, perr, pci = (np.array(c, dtype=float) for c in zip(*points))
        line = ax[0].plot(xs, rate, marker="o", label=plain(cell))[0]
        color = line.get_color()
        ax[0].fill_between(xs, lo, hi, color=color, alpha=0.15)
        for a, m, c in ((ax[1], verr, vci), (ax[2], perr, pci)):
            a.plot(xs, m, marker="o", color=color)
            a.fill_between(xs, m - c, m + c, color=color, alpha=0.15)
    label = plain(_param_label(p, spec))
    ax[0].set(
        xlabel=label, ylabel="success rate [-]", ylim=(-0.05, 1.05), title="success (Wilson 95 %)"
    )
    for a, metric in ((ax[1], "liftoff_velocity_error"), (ax[2], "pitch_error_at_liftoff")):
        a.set(xlabel=label, ylabel=header(metric), title="mean (95 % interval)")
    ax[0].legend(fontsize=8)
    path = save_figure(fig, figure_path(out, None, f"sweep_{name.replace('.', '_')}"))
    return Figure("sweep", f"Success rate and liftoff errors vs {name} (bands: 95 %)", path)


def _heatmap(df: pd.DataFrame, params: list[str], out: Path, spec: dict[str, Any]) -> Figure:
    """Success rate over two swept parameters, one panel per cell, rates printed."""
    cells = sorted(df["cell"].unique())
    fig, axes = plt.subplots(
        1, len(cells), figsize=(4.4 * len(cells) + 1, 4.2), squeeze=False, layout="constrained"
    )
    im = None
    for ax, cell in zip(axes[0], cells):
        table = (
            df[df["cell"] == cell]
            .assign(ok=lambda g: _success(g).astype(float))
            .pivot_table(index=params[1], columns=params[0], values="ok", aggfunc="mean")
        )
        values = table.to_numpy(dtype=float)
        im = ax.imshow(values, origin="lower", vmin=0, vmax=1, cmap="viridis", aspect="auto")
        for (i, j), v in np.ndenumerate(values):
            if np.isfinite(v):
                shade = "white" if v < 0.5 else "black"
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=8, color=shade)
        ax.set_xticks(range(len(table.columns)), [f"{v:g}" for v in table.columns], fontsize=8)
        ax.set_yticks(range(len(table.index)), [f"{v:g}" for v in table.index], fontsize=8)
        ax.set(
            title=plain(cell),
            xlabel=plain(_param_label(params[0], spec)),
            ylabel=plain(_param_label(params[1], spec)),
        )
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label="success rate [-]")
    path = save_figure(fig, figure_path(out, None, "sweep_heatmap"))
    return Figure("sweep_heatmap", "Success rate over both swept parameters (printed).", path)


def _step_times(df: pd.DataFrame, out: Path) -> Figure | None:
    """Per-trial median and p99 controller time per step, histogram per cell."""
    panels = [c for c in ("step_time_median_us", "step_time_p99_us") if c in df]
    frames = {c: pd.to_numeric(df[c], errors="coerce") for c in panels}
    panels = [c for c in panels if frames[c].notna().any()]
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 3.8), squeeze=False)
    for ax, metric in zip(axes[0], panels):
        for cell, g in df.assign(_t=frames[metric]).groupby("cell"):
            vals = g["_t"].dropna()
            if len(vals):
                ax.hist(vals, bins=20, alpha=0.5, label=plain(cell))
        ax.set(xlabel=f"a trial's {header(metric)}", ylabel="trials [-]")
        ax.legend(fontsize=7)
    return Figure(
        "sweep_step_times",
        "Controller time per step across trials: each trial's median (left; it hides the "
        "rare slow steps such as an MPC's re-plans) and p99 (right). Python wall clock in "
        "the sweep's worker processes, so other load on the machine shows here.",
        save_figure(fig, figure_path(out, None, "sweep_step_times")),
    )


def sweep_figures(df: pd.DataFrame, out: Path, spec: dict[str, Any] | None = None) -> list[Figure]:
    """Success rate and errors with bands per grid parameter (a sweep without a
    ``[sweep.grid]`` in its ``sweep.json``: every parameter), heat maps for two, step
    times."""
    out.mkdir(parents=True, exist_ok=True)
    spec = spec or {}
    df = df if "cell" in df else df.assign(cell=_cell(df))
    grid = (spec.get("sweep") or {}).get("grid")
    params = [
        c
        for c in df.columns
        if c.startswith("p:") and (not isinstance(grid, dict) or c[2:] in grid)
    ]
    made = [_parameter_figure(df, p, out, spec) for p in params]
    if len(params) == 2:
        made.append(_heatmap(df, params, out, spec))
    times = _step_times(df, out)
    if times is not None:
        made.append(times)
    return made


def rates(df: pd.DataFrame) -> Table:
    """Trials, successes and the success rate (Wilson 95 %) per cell."""
    table = Table(
        "rates",
        "Success rate per cell",
        "",
        ["cell", "trials [-]", "successes [-]", "success rate [-]", "Wilson 95 % [-]"],
    )
    for cell, g in df.groupby("cell"):
        k, n = int(_success(g).sum()), len(g)
        lo, hi = wilson(k, n)
        table.rows.append(
            [
                Cell(str(cell), "text"),
                Cell(str(n)),
                Cell(str(k)),
                Cell(f"{k / n:.3f}"),
                Cell(f"{lo:.3f} to {hi:.3f}"),
            ]
        )
    return table


def failure_causes(df: pd.DataFrame) -> Table:
    """Failed trials grouped by cause and cell (a trial missing two bounds counts under
    both), with one example reason each."""
    failed = df[~_success(df)]
    counts: dict[tuple[str, str], list[str]] = {}
    for _, r in failed.iterrows():
        text = str(r["failure_reason"] or r["error"] or "no reason recorded")
        for clause in clauses(text):
            counts.setdefault((cause(clause), str(r["cell"])), []).append(clause)
    table = Table(
        "reasons",
        "Failure reasons",
        "Trials that missed the task, grouped by cause (numbers taken out of the reason) and "
        "cell; a trial missing several bounds counts under each.",
        ["cause", "cell", "trials [-]", "share of the cell's trials [-]", "example"],
    )
    sizes = df.groupby("cell").size()
    for (why, cell), examples in sorted(counts.items(), key=lambda kv: (-len(kv[1]), kv[0])):
        table.rows.append(
            [
                Cell(why, "text"),
                Cell(cell, "text"),
                Cell(str(len(examples))),
                Cell(f"{len(examples) / sizes[cell]:.2f}"),
                Cell(examples[0], "text small"),
            ]
        )
    return table


def _sweep_header(name: str, spec: dict[str, Any]) -> str:
    if name.startswith("p:"):
        return _param_label(name, spec)
    return csv_header(name)


def export(df: pd.DataFrame, directory: Path, spec: dict[str, Any] | None = None) -> list[Path]:
    """``sweep_results.csv`` (and ``.parquet`` with pyarrow) with ``name [unit]`` columns."""
    spec = spec or {}
    table = df.rename(columns=lambda c: _sweep_header(c, spec))
    paths = [write_atomic(directory / "sweep_results.csv", table.to_csv(index=False))]
    if importlib.util.find_spec("pyarrow") is not None:

        def write(tmp: Path) -> None:
            table.astype({c: str for c in table.columns if table[c].dtype == object}).to_parquet(
                tmp, index=False
            )

        paths.append(write_atomic_with(directory / "sweep_results.parquet", write))
    return paths


def _quantiles(values: pd.Series, metric: str) -> str:
    v = pd.to_numeric(values, errors="coerce").dropna()
    if not len(v):
        return ""
    q = v.quantile([0.05, 0.5, 0.95]).to_numpy()
    return (
        f"{format_value(metric, q[1])} ({format_value(metric, q[0])} to "
        f"{format_value(metric, q[2])})\nmax {format_value(metric, v.max())}"
    )


def distributions(df: pd.DataFrame, metrics: tuple[str, ...] = SENSITIVITY_METRICS) -> Table:
    """Per cell and metric over all its stored trials (both designs): the median, the 5 %
    to 95 % quantiles and the largest value."""
    table = Table(
        "distributions",
        "Error distributions",
        "Over every stored trial of a cell (one factor at a time and the random design): "
        "median (5 % to 95 % quantiles) and the largest value.",
        ["cell", "trials [-]", *(header(m) for m in metrics)],
    )
    for cell, g in df.groupby("cell"):
        table.rows.append(
            [
                Cell(str(cell), "text"),
                Cell(str(len(g))),
                *(Cell(_quantiles(g[m], m), "num lines") for m in metrics),
            ]
        )
    return table


@dataclass
class Section:
    """One section of the sweep report: a heading (level 2 or 3), a caption, its tables
    and figures."""

    title: str
    caption: str = ""
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    level: int = 2


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def _sensitivity_sections(
    df: pd.DataFrame, scenario: str, out: Path, spec: dict[str, Any]
) -> list[Section]:
    """Per cell of ``scenario``: its one-factor and joint tables and tornado chart; then
    the error-vs-factor curves of every factor of the scenario."""
    nominal = (spec.get("nominal") or {}).get(scenario, {})
    label = partial(factor_label, spec=spec)
    oat = [r for m in SENSITIVITY_METRICS for r in one_factor(df, m, nominal)]
    fits = {m: joint(df, m) for m in SENSITIVITY_METRICS}
    rnd = [r for rows, _ in fits.values() for r in rows]
    unexplained = {m: rest for m, (_, rest) in fits.items()}
    sections = [
        Section(
            f"Sensitivity: {scenario}",
            "Every change is measured from the backend's own nominal trial (every factor at "
            "its nominal value: no mismatch, no noise, no delay, the base leg mass, contact "
            "and touchdown), so a backend that misses the target unperturbed is not scored "
            "by that miss again.",
        )
    ]
    for cell in sorted(df["cell"].unique()):
        section = Section(str(cell), level=3)
        if any(r.cell == cell for r in oat):
            section.tables.append(one_factor_table(oat, cell, label))
        if any(r.cell == cell for r in rnd):
            section.tables.append(joint_table(rnd, unexplained, cell, label))
        path = tornado_figure(oat, cell, figure_path(out, None, f"tornado_{_slug(cell)}"), label)
        if path is not None:
            section.figures.append(
                Figure(
                    "tornado",
                    f"{cell}: change of each error from its own nominal trial at each "
                    "factor's lowest and highest swept value (one factor at a time), the "
                    "largest liftoff velocity swing on top.",
                    path,
                    scenario,
                )
            )
        sections.append(section)
    curves = Section(
        f"Errors against each factor: {scenario}",
        "Solid: one factor at a time (the others at nominal; band: 95 % interval over the "
        "trials at a value). Dashed: the random design's mean per bin of equal counts with "
        "its 95 % interval (every other random factor drawn too). Cells whose trials agree "
        "draw on top of each other (the traction QP is the decoupled anchoring while no "
        "friction bound is active).",
        level=3,
    )
    for factor in sorted(c for c in df.columns if c.startswith("p:") and df[c].notna().any()):
        path = factor_curves(
            df, factor, nominal, figure_path(out, scenario, f"curve_{_slug(factor)}"), label
        )
        if path is not None:
            curves.figures.append(
                Figure("curve", f"{scenario}: errors against {label(factor[2:])}.", path, scenario)
            )
    if curves.figures:
        sections.append(curves)
    return sections


def sweep_sections(
    df: pd.DataFrame, out: Path, spec: dict[str, Any] | None = None, claims: Any = None
) -> list[Section]:
    """The sweep report's sections: success rates, the verdict on the paper's claim (the
    sweep's ``claims.json``, as the study judged it), the sensitivities per scenario and
    cell, the error distributions, the failure reasons and the other figures."""
    spec = spec or {}
    out.mkdir(parents=True, exist_ok=True)
    sections = [Section("Success rate per cell", tables=[rates(df)])]
    if claim_list(claims):
        sections.append(
            Section(
                "Verdict on the paper's claim",
                "As the study judged it from the stored trials (claims.json beside this "
                "report; the same form as compare's).",
                [claims_table(Results(out, pd.DataFrame(), claims, {}, "", {}))],
            )
        )
    for scenario in sorted(df["scenario"].unique()):
        sections += _sensitivity_sections(df[df["scenario"] == scenario], scenario, out, spec)
    reasons = failure_causes(df)
    sections += [
        Section("Error distributions", tables=[distributions(df)]),
        Section("Failure reasons", reasons.caption, [reasons]),
    ]
    others = sweep_figures(df, out, spec)
    if others:
        sections.append(Section("Other figures", figures=others))
    return sections
