"""A horizon backend's predictions against what happened.

``horizons/<trial>.csv`` (when the study writes it) holds the predicted trajectory of every
re-plan: ``t_plan`` (when the plan was made) [s], ``t`` (the predicted instant) [s] and any
of ``px, pz, phi, vx, vz, phidot``. Up to :data:`PLANS` re-plans, evenly spread, are drawn
over the realized trajectory; without the file there is no figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports.columns import axis_label
from reports.plotting import Figure, figure_path, plain, plt, save_figure
from reports.results import Results
from reports.style import mark_events, styles
from reports.trials import ran, trials

__all__ = ["PLANS", "horizon_figures"]

#: Re-plans drawn per trial.
PLANS = 4
_STATES = ("pz", "phi", "vx", "vz", "px", "phidot")


def horizon_figures(results: Results, scenario: str, out: Path) -> list[Figure]:
    """One figure per trial of ``scenario`` that has a horizons file."""
    made = []
    for trial in trials(results, ran(results, scenario)):
        plan = results.of_row("horizons", trial.row)
        if plan is None or not {"t_plan", "t"} <= set(plan.columns):
            continue
        states = [s for s in _STATES if s in plan and s in trial.traj][:4]
        if not states:
            continue
        made_at = np.unique(plan["t_plan"].dropna().to_numpy(float))
        picks = made_at[np.unique(np.linspace(0, len(made_at) - 1, PLANS).astype(int))]
        look = styles([trial])[0]
        fig, axes = plt.subplots(1, len(states), figsize=(3.4 * len(states) + 0.8, 3.6))
        axes = np.atleast_1d(axes)
        colors = plt.get_cmap("viridis")(np.linspace(0, 0.85, len(picks)))
        for ax, state in zip(axes, states):
            ax.plot(trial.traj["t"], trial.traj[state], color="k", lw=2, label="realized")
            for t0, color in zip(picks, colors):
                p = plan[plan["t_plan"] == t0]
                ax.plot(p["t"], p[state], color=color, ls="--", lw=1.4, label=f"plan @ {t0:.3f} s")
                ax.plot([t0], [p[state].iloc[0]], "o", color=color, ms=4)
            ax.set(xlabel=axis_label("t"), ylabel=axis_label(state))
        mark_events(list(axes), [trial], [look])
        axes[0].legend(fontsize=7, loc="best")
        fig.suptitle(plain(trial.label), fontsize=9)
        key = f"horizon_{trial.label.replace(' / ', '_')}"
        made.append(
            Figure(
                "horizon",
                f"{trial.label}: the predicted horizon (dashed, dot: the state it started "
                f"from) at {len(picks)} of its {len(made_at)} re-plans against the realized "
                "trajectory (black).",
                save_figure(fig, figure_path(out, scenario, key)),
                scenario,
                str(trial.row.get("variant", "")),
            )
        )
    return made
