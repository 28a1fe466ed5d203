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

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["load_sweep_results", "sweep_figures", "wilson"]


def load_sweep_results(directory: Path) -> pd.DataFrame:
    """One row per stored trial: cell, swept parameters (``p:<key>``), status and metrics."""
    con = sqlite3.connect(directory / "results.sqlite")
    try:
        raw = pd.read_sql_query("SELECT * FROM trials", con)
    finally:
        con.close()
    rows = []
    for _, r in raw.iterrows():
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
        for k, v in json.loads(r["params"]).items():
            if k != "_sample":
                row[f"p:{k}"] = v if not isinstance(v, list) else float(np.linalg.norm(v))
        metrics = json.loads(r["row"]) if r["row"] not in (None, "null") else None
        for k in (
            "success",
            "liftoff_velocity_error",
            "pitch_error_at_liftoff",
            "failure_reason",
            "step_time_median_us",
            "min_normal_force",
        ):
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


def sweep_figures(df: pd.DataFrame, out: Path) -> list[tuple[str, Path]]:
    """Line plots with bands per parameter, heat maps for two parameters, step times."""
    out.mkdir(parents=True, exist_ok=True)
    params = [c for c in df.columns if c.startswith("p:")]
    df = df.assign(cell=_cell(df))
    made = []
    for p in params:
        fig, ax = plt.subplots(1, 3, figsize=(13, 3.4))
        for cell, g in df.groupby("cell"):
            xs: list[float] = []
            rate: list[float] = []
            lo: list[float] = []
            hi: list[float] = []
            verr: list[float] = []
            vci: list[float] = []
            perr: list[float] = []
            pci: list[float] = []
            for x, gx in g.groupby(p):
                n = len(gx)
                k = int(gx["success"].fillna(False).astype(bool).sum())
                a, b = wilson(k, n)
                xs.append(x)
                rate.append(k / n)
                lo.append(a)
                hi.append(b)
                for col, mean_l, ci_l in (
                    ("liftoff_velocity_error", verr, vci),
                    ("pitch_error_at_liftoff", perr, pci),
                ):
                    vals = pd.to_numeric(gx[col], errors="coerce").dropna()
                    mean_l.append(vals.mean() if len(vals) else math.nan)
                    ci_l.append(
                        1.96 * vals.std(ddof=1) / math.sqrt(len(vals)) if len(vals) > 1 else 0.0
                    )
            line = ax[0].plot(xs, rate, marker="o", label=cell)[0]
            ax[0].fill_between(xs, lo, hi, color=line.get_color(), alpha=0.15)
            for a_i, mean_l, ci_l in ((1, verr, vci), (2, perr, pci)):
                m, c = np.array(mean_l), np.array(ci_l)
                ax[a_i].plot(xs, m, marker="o", color=line.get_color())
                ax[a_i].fill_between(xs, m - c, m + c, color=line.get_color(), alpha=0.15)
        ax[0].set(
            xlabel=p[2:], ylabel="success rate", ylim=(-0.05, 1.05), title="success (Wilson 95 %)"
        )
        ax[1].set(xlabel=p[2:], ylabel="[m/s]", title="liftoff velocity error")
        ax[2].set(xlabel=p[2:], ylabel="[rad]", title="pitch error at liftoff")
        ax[0].legend(fontsize=7)
        fig.tight_layout()
        path = out / f"sweep_{p[2:].replace('.', '_')}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        made.append((f"Success rate and liftoff errors vs {p[2:]} (bands: 95 %)", path))
    if len(params) == 2:
        cells = sorted(df["cell"].unique())
        fig, axes = plt.subplots(1, len(cells), figsize=(3.6 * len(cells), 3.2), squeeze=False)
        for ax, cell in zip(axes[0], cells):
            g = df[df["cell"] == cell]
            table = g.pivot_table(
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
            ax.set(title=cell, xlabel=params[0][2:], ylabel=params[1][2:])
        fig.colorbar(im, ax=axes[0].tolist(), label="success rate")
        path = out / "sweep_heatmap.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        made.append(("Success rate over both swept parameters", path))
    times = pd.to_numeric(df["step_time_median_us"], errors="coerce")
    if times.notna().any():
        fig, ax = plt.subplots(figsize=(6, 3.4))
        for cell, g in df.assign(t=times).groupby("cell"):
            vals = g["t"].dropna()
            if len(vals):
                ax.hist(vals, bins=20, alpha=0.5, label=cell)
        ax.set(
            xlabel="median controller time per step of a trial [us]",
            ylabel="trials",
            title="step time across trials",
        )
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / "sweep_step_times.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        made.append(("Step-time distribution across trials", path))
    return made
