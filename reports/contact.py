"""Is the motion physically realizable? Toe forces against the friction cone and actuator
efforts against their limits, over the stance, for each backend's best trial.

The cone is |f_x| <= mu f_z with f_z >= 0 (f: the ground's force on the toe). mu and the
actuator limits are read from the results (:func:`reports.trials.friction`,
:func:`reports.trials.actuators`); where the results do not record them the figure says so
and draws no bound instead of assuming one.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from reports.columns import axis_label
from reports.plotting import Figure, figure_path, legend_below, plt, save_figure
from reports.results import Results
from reports.style import mark_events, styles
from reports.trials import Trial, actuators, best_rows, contact, friction, legs, trials

__all__ = ["contact_figure", "effort_figure"]


def _percentile(parts: list[np.ndarray], q: float) -> float:
    """The ``q``-th percentile of the finite values of ``parts`` (nan when there is none: a
    trial whose forces are all NaN, e.g. every solve failed)."""
    values = np.concatenate(parts) if parts else np.empty(0)
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if values.size else float("nan")


def _headline(results: Results, scenario: str) -> list[Trial]:
    return trials(results, best_rows(results, scenario))


def contact_figure(results: Results, scenario: str, out: Path) -> list[Figure]:
    """Per stance leg: the force path in the (f_x, f_z) plane with the cone, f_z over time,
    and the friction margin mu f_z - |f_x| (or |f_x| / f_z when mu is not recorded)."""
    trs = [t for t in _headline(results, scenario) if legs(t.traj)]
    if not trs:
        return []
    mu = friction(results, scenario)
    js = sorted({j for t in trs for j in legs(t.traj)})
    looks = styles(
        trs,
        key=lambda t: [t.traj[c].to_numpy(float) for c in t.traj if re.fullmatch(r"f\d+_[xz]", c)],
    )
    fig, axes = plt.subplots(
        len(js), 3, figsize=(13, 3.4 * len(js) + 1.0), squeeze=False, layout="constrained"
    )
    marks = []
    for ax, j in zip(axes, js):
        top = 0.0
        ratios: list[np.ndarray] = []
        spread: list[np.ndarray] = []
        for trial, look in zip(trs, looks):
            traj = trial.traj
            if f"f{j}_z" not in traj:
                continue
            on = contact(traj, j)
            fx = np.where(on, traj[f"f{j}_x"].to_numpy(float), np.nan)
            fz = np.where(on, traj[f"f{j}_z"].to_numpy(float), np.nan)
            t = traj["t"]
            top = max(top, float(np.nanmax(np.abs(np.r_[fx, fz, 0.0]))))
            spread.append(np.abs(np.r_[fx, fz]))
            ax[0].plot(fx, fz, **look.kw())
            ax[1].plot(t, fz, **look.kw(label=False))
            with np.errstate(invalid="ignore", divide="ignore"):
                third = (
                    mu * fz - np.abs(fx)
                    if mu is not None
                    else np.where(fz > 0, np.abs(fx) / fz, np.nan)
                )
            ax[2].plot(t, third, **look.kw(label=False))
            ratios.append(third)
        if mu is not None and top > 0:
            fz_line = np.array([0.0, top])
            ax[0].fill_betweenx(
                fz_line, -mu * fz_line, mu * fz_line, color="tab:green", alpha=0.12, lw=0
            )
            ax[0].plot(-mu * fz_line, fz_line, color="tab:green", lw=1, label=f"cone, μ = {mu:g}")
            ax[0].plot(mu * fz_line, fz_line, color="tab:green", lw=1)
        for a in (ax[0], ax[1]):
            a.axhline(0, color="tab:red", lw=1, ls="--")
        bulk = _percentile(spread, 98) * 1.3
        if np.isfinite(bulk) and 0 < bulk < top:  # impact spikes would squash the rest
            ax[0].set(xlim=(-bulk, bulk), ylim=(-0.1 * bulk, bulk))
        if mu is not None:
            ax[2].axhline(0, color="tab:red", lw=1, ls="--")
        else:  # |f_x| / f_z explodes as f_z -> 0: show the bulk, say where it is cut
            bulk = _percentile(ratios, 95)
            if np.isfinite(bulk) and bulk > 0:
                ax[2].set_ylim(0, 3 * bulk)
        marks = mark_events([ax[1], ax[2]], trs, looks)
        ax[0].set(
            xlabel=axis_label(f"f{j}_x"), ylabel=axis_label(f"f{j}_z"), title=f"toe {j}: force"
        )
        ax[1].set(xlabel=axis_label("t"), ylabel=axis_label(f"f{j}_z"), title="f_z ≥ 0")
        ax[2].set(
            xlabel=axis_label("t"),
            ylabel=axis_label("margin" if mu is not None else "ratio"),
            title="≥ 0 inside the cone" if mu is not None else "μ not recorded: |f_x| / f_z",
        )
    legend_below(fig, axes[0, 0], marks)
    bound = (
        f"the cone |f_x| ≤ μ f_z with μ = {mu:g} (shaded) and f_z ≥ 0 (red dashed)"
        if mu is not None
        else "f_z ≥ 0 (red dashed); μ is not recorded in this results folder (scenarios.json "
        "robot.friction), so no cone is drawn and the right panel shows |f_x| / f_z where "
        "f_z > 0 (axis cut at 3x its 95th percentile)"
    )
    return [
        Figure(
            "contact",
            f"Ground force on each stance toe of each backend's best trial against {bound}; "
            "a pinned toe records, not enforces, these bounds. Left: the force path, axes "
            "cut at 1.3x the 98th percentile of |f| (impact spikes show on the right).",
            save_figure(fig, figure_path(out, scenario, "contact")),
            scenario,
        )
    ]


def effort_figure(results: Results, scenario: str, out: Path) -> list[Figure]:
    """Per actuator: applied effort (solid), commanded effort (thin, when recorded) and
    the peak limit (+-, when recorded) over time."""
    trs = _headline(results, scenario)
    acts = {t.label: actuators(results, scenario, t.traj) for t in trs}
    trs = [t for t in trs if acts[t.label]]
    if not trs:
        return []
    n = max(len(acts[t.label]) for t in trs)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    looks = styles(trs, key=lambda t: [t.traj[a.column].to_numpy(float) for a in acts[t.label]])
    fig, axes = plt.subplots(
        rows, cols, figsize=(6.5 * cols, 3.2 * rows + 1.0), squeeze=False, layout="constrained"
    )
    flat = axes.ravel()
    limits: set[str] = set()
    for i in range(n):
        ax = flat[i]
        info = next(acts[t.label][i] for t in trs if i < len(acts[t.label]))
        for trial, look in zip(trs, looks):
            if i >= len(acts[trial.label]):
                continue
            act = acts[trial.label][i]
            t = trial.traj["t"]
            ax.plot(t, trial.traj[act.column], **look.kw(label=i == 0))
            if act.commanded:
                cmd = trial.traj[act.commanded].to_numpy(float)
                ax.plot(t, cmd, color=look.color, lw=0.8, ls=(0, (1, 1)))
                sat = np.flatnonzero(trial.traj[act.column].to_numpy(float) != cmd)
                ax.plot(t.iloc[sat], trial.traj[act.column].iloc[sat], "x", color=look.color)
        if math.isfinite(info.limit):
            for sign in (1, -1):
                label = "peak limit" if sign > 0 and i == 0 else None
                ax.axhline(sign * info.limit, color="tab:red", ls="--", lw=1, label=label)
            limits.add(f"{info.name} ±{info.limit:g} {info.unit}")
        ax.set(xlabel=axis_label("t"), ylabel=f"effort [{info.unit}]", title=info.name)
    marks = mark_events(list(flat[:n]), trs, looks)
    legend_below(fig, flat[0], marks)
    for ax in flat[n:]:
        ax.set_visible(False)
    bound = (
        f"peak limits (red dashed): {'; '.join(sorted(limits))}"
        if limits
        else "no actuator limits are recorded in this results folder (scenarios.json "
        "robot.actuators), so none are drawn"
    )
    return [
        Figure(
            "efforts",
            "Actuator efforts of each backend's best trial (solid: applied; dotted and x: "
            f"commanded and saturated samples, when the trajectory records them); {bound}.",
            save_figure(fig, figure_path(out, scenario, "efforts")),
            scenario,
        )
    ]
