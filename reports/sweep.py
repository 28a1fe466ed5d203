"""Sweep report: success rate and liftoff errors vs each swept parameter, per backend.

Reads ``results.sqlite`` (written by ``study.sweep``); runs no simulation. Success rates get
Wilson 95 % intervals; errors their mean with a 95 % normal interval of the mean; two swept
parameters also get a success-rate heat map per backend.
"""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from reports.errors import ReportError
from reports.plotting import plain, plt, save_figure

__all__ = ["load_sweep_results", "sweep_figures", "wilson"]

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
    rows = []
    for _, r in raw.iterrows():
        where = f"{path}: trial {r['key']}"
        params = _json(r["params"], f"{where} params")
        metrics = _json(r["row"], f"{where} row")
        if not isinstance(params, dict) or not isinstance(metrics, dict | None):
            raise ReportError(f"{where}: damaged row (params or metrics not a JSON object)")
        row = {
            "key": r["key"],
            "scenario": r["scenario"],
            "backend": r["backend"],
            "solver": r["solver"],
            "variant": r["variant"],
            "seed": r["seed"],
            "status": r["status"],
            "error": r["error"],
            "seconds": r["seconds"],
        }
        for k, v in params.items():
            if k != "_sample":
                row[f"p:{k}"] = v if not isinstance(v, list) else float(np.linalg.norm(v))
        for k in _METRICS:
            row[k] = metrics.get(k) if metrics else None
        if not metrics:
            row["success"] = False
            row["failure_reason"] = r["error"]
        rows.append(row)
    return pd.DataFrame(rows)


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
    return df["backend"] + df["solver"].map(lambda s: f"/{s}" if s else "")


def _mean_ci(values: pd.Series) -> tuple[float, float]:
    """Mean and the half-width of its 95 % normal interval (0 for fewer than 2 values)."""
    vals = pd.to_numeric(values, errors="coerce").dropna()
    if not len(vals):
        return math.nan, math.nan
    half = 1.96 * vals.std(ddof=1) / math.sqrt(len(vals)) if len(vals) > 1 else 0.0
    return float(vals.mean()), float(half)


def _parameter_figure(df: pd.DataFrame, p: str, out: Path) -> tuple[str, Path]:
    """Success rate (Wilson band) and mean liftoff errors (95 % band) against parameter ``p``."""
    name = p[2:]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.4))
    for cell, g in df.groupby("cell"):
        points = []
        for x, gx in g.groupby(p):
            k = int(gx["success"].fillna(False).astype(bool).sum())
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
    label = plain(name)
    ax[0].set(
        xlabel=label, ylabel="success rate", ylim=(-0.05, 1.05), title="success (Wilson 95 %)"
    )
    ax[1].set(xlabel=label, ylabel="[m/s]", title="liftoff velocity error")
    ax[2].set(xlabel=label, ylabel="[rad]", title="pitch error at liftoff")
    ax[0].legend(fontsize=7)
    path = save_figure(fig, out / f"sweep_{name.replace('.', '_')}.png")
    return f"Success rate and liftoff errors vs {name} (bands: 95 %)", path


def _heatmap(df: pd.DataFrame, params: list[str], out: Path) -> tuple[str, Path]:
    """Success rate over two swept parameters, one panel per cell."""
    cells = sorted(df["cell"].unique())
    fig, axes = plt.subplots(1, len(cells), figsize=(3.6 * len(cells), 3.2), squeeze=False)
    for ax, cell in zip(axes[0], cells):
        table = df[df["cell"] == cell].pivot_table(
            index=params[1],
            columns=params[0],
            values="success",
            aggfunc=lambda s: float(np.mean(s.astype(bool))),
        )
        im = ax.imshow(
            table.to_numpy(dtype=float),
            origin="lower",
            vmin=0,
            vmax=1,
            cmap="viridis",
            aspect="auto",
        )
        ax.set_xticks(range(len(table.columns)), [f"{v:g}" for v in table.columns])
        ax.set_yticks(range(len(table.index)), [f"{v:g}" for v in table.index])
        ax.set(title=plain(cell), xlabel=plain(params[0][2:]), ylabel=plain(params[1][2:]))
    fig.colorbar(im, ax=axes[0].tolist(), label="success rate")
    return "Success rate over both swept parameters", save_figure(fig, out / "sweep_heatmap.png")


def _step_times(df: pd.DataFrame, out: Path) -> tuple[str, Path] | None:
    """Histogram of the trials' median controller time per step, per cell."""
    times = pd.to_numeric(df["step_time_median_us"], errors="coerce")
    if not times.notna().any():
        return None
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for cell, g in df.assign(t=times).groupby("cell"):
        vals = g["t"].dropna()
        if len(vals):
            ax.hist(vals, bins=20, alpha=0.5, label=plain(cell))
    ax.set(
        xlabel="median controller time per step of a trial [us]",
        ylabel="trials",
        title="step time across trials",
    )
    ax.legend(fontsize=7)
    return "Step-time distribution across trials", save_figure(fig, out / "sweep_step_times.png")


def sweep_figures(df: pd.DataFrame, out: Path) -> list[tuple[str, Path]]:
    """Line plots with bands per parameter, heat maps for two parameters, step times."""
    out.mkdir(parents=True, exist_ok=True)
    params = [c for c in df.columns if c.startswith("p:")]
    df = df.assign(cell=_cell(df))
    made = [_parameter_figure(df, p, out) for p in params]
    if len(params) == 2:
        made.append(_heatmap(df, params, out))
    times = _step_times(df, out)
    if times is not None:
        made.append(times)
    return made
