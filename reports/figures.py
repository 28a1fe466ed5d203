"""Report figures (matplotlib, Agg), one scenario at a time (scenarios are never pooled).

Per scenario: the paper-analog figures that ``scenarios.json`` names for it (``fig3``,
``fig4``, ``fig4_snapshots``, ``fig6``; a scenario without names gets the generic traces),
stick-figure snapshots and an animation (:mod:`reports.snapshots`), toe forces against the
friction cone and efforts against actuator limits (:mod:`reports.contact`), controller time
by phase (:mod:`reports.timing`) and an MPC's predicted horizons (:mod:`reports.horizon`).
Then the figures across scenarios: problem size and the benchmarks.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from itertools import repeat
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from reports.columns import axis_label, is_missing
from reports.contact import contact_figure, effort_figure
from reports.distributions import error_distributions
from reports.horizon import horizon_figures
from reports.plotting import Figure, figure_path, legend_below, plain, plt, save_figure
from reports.results import Results
from reports.snapshots import animation, snapshots
from reports.style import mark_events, styles
from reports.timing import (
    bench_figure,
    problem_size,
    scenario_timing,
    timing_pass_figure,
)
from reports.trials import Trial, contact, legs, ran, stance, trials

__all__ = ["PAPER_FIGURES", "listed_figures", "make_figures", "variants"]


def variants(results: Results, scenario: str) -> list[str]:
    """The template variants of ``scenario`` that ran, in ``scenarios.json`` order."""
    rows = ran(results, scenario)
    present = list(dict.fromkeys(rows["variant"])) if "variant" in rows else [""]
    declared = results.scenarios.get(scenario, {}).get("variants", [])
    listed = [v for v in declared if v in present] if isinstance(declared, list) else []
    return listed + [v for v in present if v not in listed]


def _of_variant(results: Results, scenario: str, variant: str) -> list[Trial]:
    """The simulated trials of one template variant of ``scenario``."""
    rows = ran(results, scenario)
    if "variant" in rows:
        rows = rows[rows["variant"] == variant]
    return trials(results, rows)


def _toe_centroid(traj: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """x, z of the centroid of the toes in contact per sample (NaN in flight)."""
    xs, zs, ns = np.zeros(len(traj)), np.zeros(len(traj)), np.zeros(len(traj))
    for j in legs(traj):
        on = contact(traj, j)
        if f"toe{j}_x" in traj:
            xs += np.where(on, traj[f"toe{j}_x"].to_numpy(float), 0.0)
            zs += np.where(on, traj[f"toe{j}_z"].to_numpy(float), 0.0)
            ns += on
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ns > 0, xs / ns, np.nan), np.where(ns > 0, zs / ns, np.nan)


def _stance_series(traj: pd.DataFrame, values: np.ndarray) -> np.ndarray:
    return np.where(stance(traj), values, np.nan)


def _alpha(traj: pd.DataFrame) -> np.ndarray:
    """alpha (31) of the virtual CoM per sample [m^2/s] (NaN in flight or without r)."""
    if not {"rx", "rz", "rvx", "rvz"} <= set(traj.columns):
        return np.full(len(traj), np.nan)
    a = traj["rx"] * traj["rvz"] - traj["rz"] * traj["rvx"]
    return _stance_series(traj, a.to_numpy(float))


def _column(traj: pd.DataFrame, name: str) -> np.ndarray:
    """A trajectory column as floats (NaN when the file lacks it)."""
    return traj[name].to_numpy(float) if name in traj else np.full(len(traj), np.nan)


def _columns(traj: pd.DataFrame, *names: str) -> list[np.ndarray]:
    """Several trajectory columns (:func:`_column`)."""
    return [_column(traj, n) for n in names]


def _target(ax: Axes, value: object, label: str) -> None:
    """A dashed target line at ``value`` (nothing when it is missing)."""
    if not is_missing(value) and np.isfinite(float(value)):  # type: ignore[arg-type]
        ax.axhline(float(value), color="0.3", ls="--", lw=1.1, label=label)  # type: ignore[arg-type]


def _first(trs: list[Trial], column: str) -> object:
    """The first value of a summary column among ``trs`` (None if none has one)."""
    return next((t.row.get(column) for t in trs if not is_missing(t.row.get(column))), None)


def fig3(results: Results, scenario: str, out: Path) -> list[Figure]:
    """Fig. 3 analog: pitch; the virtual CoM (solid), physical CoM (dotted) and the template
    reference (SLIP (26), dashed) relative to the toe; alpha (31) over the stance."""
    ran = variants(results, scenario)
    trs = _of_variant(results, scenario, ran[0]) if ran else []
    if not trs:
        return []
    looks = styles(trs, key=lambda t: _columns(t.traj, "phi", "rx", "rz", "px", "pz"))
    fig, ax = plt.subplots(1, 3, figsize=(13, 4.8), layout="constrained")
    reference = None
    for trial, look in zip(trs, looks):
        traj = trial.traj
        t = traj["t"]
        ax[0].plot(t, traj["phi"], **look.kw())
        cx, cz = _toe_centroid(traj)
        ax[1].plot(_column(traj, "rx"), _column(traj, "rz"), **look.kw(label=False))
        ax[1].plot(
            traj["px"] - cx, traj["pz"] - cz, color=look.color, ls=":", lw=1.2, marker="none"
        )
        ax[2].plot(t, _alpha(traj), **look.kw(label=False))
        if reference is None and "slip_x" in traj:
            reference = traj
    if reference is not None:
        ax[1].plot(
            reference["slip_x"], reference["slip_z"], color="m", ls="--", lw=1.6, label="SLIP (26)"
        )
    _target(ax[0], _first(trs, "pitch_target"), "target φ*")
    marks = mark_events([ax[0], ax[2]], trs, looks)
    ax[0].set(xlabel=axis_label("t"), ylabel=axis_label("phi"), title="pitch")
    ax[1].set(
        xlabel="CoM x rel. toe [m]",
        ylabel="CoM z rel. toe [m]",
        title="CoM traces: virtual (solid), physical (dotted), SLIP (26) (magenta dashed)",
    )
    ax[1].title.set_fontsize(9)
    ax[1].set_aspect("equal", "datalim")
    ax[1].xaxis.set_major_locator(MaxNLocator(5))
    ax[2].set(xlabel=axis_label("t"), ylabel=axis_label("alpha"), title="angular momentum")
    legend_below(fig, ax[0], [*ax[1].get_legend_handles_labels()[0], *marks])
    path = save_figure(fig, figure_path(out, scenario, "fig3"))
    return [
        Figure(
            "fig3",
            "Fig. 3 analog: pitch (left), the virtual CoM (19) (solid) and the physical CoM "
            "(dotted) relative to the toe against the SLIP (26) started from the virtual CoM's "
            "touchdown state (magenta, dashed), and α (31) of the virtual CoM over the stance.",
            path,
            scenario,
        )
    ]


def fig4(results: Results, scenario: str, out: Path) -> list[Figure]:
    """Fig. 4 analog, one figure per template variant: rho, xdot, zdot, chi_p, alpha, phi."""
    made = []
    rho_lo = results.config.get(scenario, {}).get("rho_liftoff")
    for variant in variants(results, scenario):
        trs = _of_variant(results, scenario, variant)
        if not trs:
            continue
        looks = styles(trs, key=lambda t: _columns(t.traj, "phi", "vx", "vz", "rx", "rz", "chi"))
        fig, axes = plt.subplots(2, 3, figsize=(13, 7.4), layout="constrained")
        ax = axes.ravel()
        for trial, look in zip(trs, looks):
            traj = trial.traj
            t = traj["t"]
            rho = np.hypot(_column(traj, "rx"), _column(traj, "rz"))
            ax[0].plot(t, _stance_series(traj, rho), **look.kw())
            ax[1].plot(t, traj["vx"], **look.kw(label=False))
            ax[2].plot(t, traj["vz"], **look.kw(label=False))
            ax[3].plot(t, _stance_series(traj, _column(traj, "chi")), **look.kw(label=False))
            ax[4].plot(t, _alpha(traj), **look.kw(label=False))
            ax[5].plot(t, traj["phi"], **look.kw(label=False))
        if isinstance(rho_lo, int | float):
            _target(ax[0], rho_lo, "ρ at liftoff (config)")
        _target(ax[1], _first(trs, "target_vx"), "target")
        _target(ax[2], _first(trs, "target_vz"), "target")
        _target(ax[5], _first(trs, "pitch_target"), "target φ*")
        marks = mark_events(list(ax[1:]), trs, looks)
        for a, quantity in zip(ax, ("rho", "vx", "vz", "chi", "alpha", "phi")):
            a.set(xlabel=axis_label("t"), ylabel=axis_label(quantity))
        legend_below(fig, ax[0], marks)
        fig.suptitle(plain(f"{scenario}, template variant '{variant}'"), fontsize=10)
        key = f"fig4_{variant}" if variant else "fig4"
        made.append(
            Figure(
                "fig4",
                f"Fig. 4 analog, template variant '{variant}': template states of every "
                "backend overlaid (ρ, χ_p and α over the stance only); dashed grey: the "
                "targets; vertical lines: touchdown, the wait-to-push switch, liftoff.",
                save_figure(fig, figure_path(out, scenario, key)),
                scenario,
                variant,
            )
        )
    return made


def traces(results: Results, scenario: str, out: Path) -> list[Figure]:
    """Fig. 6 analog (and the traces of any scenario): pitch and CoM velocity, one row of
    panels per template variant (the paper's left and right columns)."""
    rows = [(v, _of_variant(results, scenario, v)) for v in variants(results, scenario)]
    rows = [(v, trs) for v, trs in rows if trs]
    if not rows:
        return []
    fig, axes = plt.subplots(
        len(rows), 3, figsize=(13, 3.4 * len(rows) + 1.2), squeeze=False, layout="constrained"
    )
    marks: list[Line2D] = []
    for ax, (variant, trs) in zip(axes, rows):
        looks = styles(trs, key=lambda t: _columns(t.traj, "phi", "vx", "vz"))
        for trial, look in zip(trs, looks):
            t = trial.traj["t"]
            for a, quantity in zip(ax, ("phi", "vx", "vz")):
                a.plot(t, trial.traj[quantity], **look.kw(label=a is ax[0]))
        _target(ax[0], _first(trs, "pitch_target"), "target φ*")
        _target(ax[1], _first(trs, "target_vx"), "target")
        _target(ax[2], _first(trs, "target_vz"), "target")
        marks = mark_events(list(ax), trs, looks) or marks
        for a, quantity in zip(ax, ("phi", "vx", "vz")):
            a.set(xlabel=axis_label("t"), ylabel=axis_label(quantity))
            a.xaxis.set_major_locator(MaxNLocator(5))
        ax[0].set_title(plain(f"variant: {variant}" if variant else scenario), loc="left")
        handles, labels = ax[0].get_legend_handles_labels()
        ax[2].legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    legend_below(fig, axes[0, 1], marks)
    return [
        Figure(
            "fig6",
            "Pitch and CoM velocity of every backend (Fig. 6 analog for the biped), one row "
            "per template variant; dashed grey: the servo targets.",
            save_figure(fig, figure_path(out, scenario, "traces")),
            scenario,
        )
    ]


Drawer = Callable[[Results, str, Path], list[Figure]]


#: Paper-analog figures by the names ``scenarios.json`` lists per scenario.
PAPER_FIGURES: dict[str, Drawer] = {
    "fig3": fig3,
    "fig4": fig4,
    "fig4_snapshots": snapshots,
    "fig6": traces,
}


def listed_figures(results: Results, scenario: str) -> list[str]:
    """The paper-analog figure names ``scenarios.json`` lists for ``scenario`` that this
    report draws (``fig6``, the generic traces, when it lists none)."""
    entry = results.scenarios.get(scenario, {})
    names = entry.get("figures", []) if isinstance(entry, dict) else []
    known = [n for n in names if isinstance(n, str) and n in PAPER_FIGURES]
    return list(dict.fromkeys(known)) or ["fig6"]


def _scenario_figures(results: Results, scenario: str, out: Path) -> list[Figure]:
    """The listed paper analogs (keyed by their listed name), snapshots unless listed, the
    animation, contact, effort, timing and horizon figures of ``scenario``."""
    names = listed_figures(results, scenario)
    made: list[Figure] = []
    for name in names:
        made += [replace(f, key=name) for f in PAPER_FIGURES[name](results, scenario, out)]
    generic: list[Drawer] = [] if any(n.endswith("snapshots") for n in names) else [snapshots]
    generic += [
        error_distributions,
        animation,
        contact_figure,
        effort_figure,
        scenario_timing,
        timing_pass_figure,
        horizon_figures,
    ]
    for draw in generic:
        made += draw(results, scenario, out)
    return made


def make_figures(results: Results, out: Path, jobs: int = 1) -> list[Figure]:
    """Every figure the results allow, per scenario (on up to ``jobs`` processes, one
    scenario each: drawing is most of a report's time), then across scenarios."""
    out.mkdir(parents=True, exist_ok=True)
    scenarios = results.scenario_names()
    made: list[Figure] = []
    if jobs > 1 and len(scenarios) > 1:
        context = multiprocessing.get_context("fork")  # the loaded modules, no re-import
        with ProcessPoolExecutor(min(jobs, len(scenarios)), mp_context=context) as pool:
            for figures in pool.map(_scenario_figures, repeat(results), scenarios, repeat(out)):
                made += figures
    else:
        for scenario in scenarios:
            made += _scenario_figures(results, scenario, out)
    for draw in (problem_size, bench_figure):
        made += draw(results, out)
    return made
