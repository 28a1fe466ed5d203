"""The error distributions of a scenario run from drawn starting conditions: every trial's
liftoff velocity error and pitch error at liftoff per backend, one row of panels per case,
with the study's success tolerances (``config.toml``: ``study.success_velocity_tol`` [m/s],
``study.success_pitch_tol`` [rad]) as dashed lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from reports.columns import header, is_missing
from reports.plotting import Figure, figure_path, plain, plt, save_figure
from reports.results import Results
from reports.trials import BACKEND_ORDER

__all__ = ["error_distributions"]

#: The errors drawn, and the ``[study]`` tolerance each is judged by.
ERRORS = (
    ("liftoff_velocity_error", "success_velocity_tol"),
    ("pitch_error_at_liftoff", "success_pitch_tol"),
)
#: Smallest error drawn (log axis): the oracle's errors are at the solver's tolerance.
FLOOR = 1e-10


def _drawn(results: Results, scenario: str) -> pd.DataFrame:
    """The simulated rows of ``scenario`` that ran from a drawn starting condition."""
    df = results.summary
    if "start" not in df:
        return df.iloc[0:0]
    start = df["start"].map(lambda s: isinstance(s, str) and bool(s.strip()))
    return df[(df["scenario"] == scenario) & (df["status"] == "ok") & start]


def _label(row: pd.Series) -> str:
    solver = row.get("solver", "")
    return f"{row['backend']} / {solver}" if not is_missing(solver) else str(row["backend"])


def error_distributions(results: Results, scenario: str, out: Path) -> list[Figure]:
    """One figure for ``scenario`` when it ran from drawn starting conditions (else none):
    per case (template variant) a panel per error, one column of points per backend/solver
    (every trial, jittered sideways), its median as a bar, the tolerance dashed."""
    rows = _drawn(results, scenario)
    if rows.empty:
        return []
    rows = rows.assign(_label=rows.apply(_label, axis=1))
    order = {b: i for i, b in enumerate(BACKEND_ORDER)}
    labels = sorted(
        rows["_label"].unique(), key=lambda s: (order.get(s.split(" / ")[0], len(order)), s)
    )
    variants = list(dict.fromkeys(rows["variant"]))
    tolerances = results.config.get("study", {}) if isinstance(results.config, dict) else {}
    fig, axes = plt.subplots(
        len(variants),
        len(ERRORS),
        figsize=(5.2 * len(ERRORS), 2.9 * len(variants) + 0.6),
        squeeze=False,
        layout="constrained",
    )
    jitter = np.random.default_rng(0)  # placement only: the values are the stored ones
    for i, variant in enumerate(variants):
        case = rows[rows["variant"] == variant]
        for j, (metric, tol_key) in enumerate(ERRORS):
            ax = axes[i, j]
            for k, label in enumerate(labels):
                values = pd.to_numeric(
                    case.loc[case["_label"] == label, metric], errors="coerce"
                ).dropna()
                if values.empty:
                    continue
                values = values.clip(lower=FLOOR)
                x = k + jitter.uniform(-0.18, 0.18, len(values))
                ax.plot(x, values, "o", ms=3.5, alpha=0.7, color=f"C{k}")
                ax.hlines(values.median(), k - 0.3, k + 0.3, color=f"C{k}", lw=2)
            tol = tolerances.get(tol_key)
            if isinstance(tol, int | float):
                ax.axhline(tol, ls="--", color="0.4", lw=1)
                ax.annotate(
                    f"tolerance {tol:g}",
                    (1.0, tol),
                    xycoords=("axes fraction", "data"),
                    ha="right",
                    va="bottom",
                    fontsize=7,
                    color="0.3",
                )
            ax.set_yscale("log")
            ax.set_ylim(top=2.0 * max(ax.get_ylim()[1], tol if isinstance(tol, float) else 0.0))
            ax.set_xticks(range(len(labels)), [plain(s) for s in labels], rotation=25, fontsize=7)
            ax.set_ylabel(plain(header(metric)), fontsize=8)
            ax.set_xlabel("backend / solver", fontsize=8)
            starts = case["start"].nunique()
            ax.set_title(plain(f"{variant or scenario}: {starts} starting conditions"), fontsize=9)
    return [
        Figure(
            "distributions",
            "Every trial's liftoff velocity error and pitch error at liftoff over the drawn "
            "starting conditions, per case and backend (points jittered sideways; bar: the "
            f"median; dashed: the study's success tolerance; log axis, values below {FLOOR:g} "
            "drawn at it).",
            save_figure(fig, figure_path(out, scenario, "distributions")),
            scenario,
        )
    ]
