"""Timing figures: what is timed is said in every caption, and scenarios are never pooled.

* Closed loop (every scenario): the controller time per 1 kHz step (``step_time_us``: Python
  wall clock of the template + anchoring call, measured inside the simulation loop) by phase:
  the template mode of the step (``mode``) and, for a horizon backend, its re-plan steps
  (``replanned == 1``) apart from the steps between re-plans.
* Timing pass (``timing.json``, when present): per scenario x backend x phase the median,
  p90, p99 and max of the controller replayed alone on its recorded states.
* Benchmarks (``bench.json``, when present) and the problem sizes across scenarios.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from reports.claims import claim_list
from reports.columns import US, column, is_missing
from reports.plotting import Figure, figure_path, legend_below, plain, plt, save_figure
from reports.results import Results
from reports.style import styles
from reports.trials import Trial, ran, stance, trials

__all__ = [
    "CASE_KEYS",
    "bench_figure",
    "by_case",
    "deadline_us",
    "machine_line",
    "phases",
    "problem_size",
    "scenario_timing",
    "timed_what",
    "timing_pass_figure",
    "timing_pass_what",
]

REPLAN = "re-plan"


def deadline_us(results: Results) -> float | None:
    """The control deadline of the study [us] (``study.deadline`` in config.toml [s])."""
    value = results.config.get("study", {}).get("deadline")
    return float(value) * 1e6 if isinstance(value, int | float) and value > 0 else None


def timed_what(results: Results) -> str:
    """The machine of the run, from provenance.json: CPU, cores, BLAS threads, Python."""
    p = results.provenance
    if not p:
        return "machine not recorded (no provenance.json)"
    blas = p.get("openblas_num_threads") or "not pinned"
    return (
        f"CPU {p.get('cpu', '?')} ({p.get('cpu_count', '?')} cores), OPENBLAS_NUM_THREADS = "
        f"{blas}, Python {p.get('python', '?')}"
    )


def machine_line(machine: Any, results: Results) -> str:
    """What a timing file says it ran on (``study.timing_pass.machine_info``: CPU, cores
    usable, BLAS and its thread variables, Python), or the run's provenance
    (:func:`timed_what`) when it does not say."""
    if not isinstance(machine, dict) or not machine.get("cpu"):
        return timed_what(results)
    threads = machine.get("threads")
    pinned = threads.get("OPENBLAS_NUM_THREADS") if isinstance(threads, dict) else None
    return (
        f"CPU {machine['cpu']} ({machine.get('cpus_usable', '?')} of "
        f"{machine.get('cpu_count', '?')} cores usable), BLAS {machine.get('blas', '?')} with "
        f"OPENBLAS_NUM_THREADS = {pinned or 'not pinned'}, {machine.get('python', 'Python ?')}"
    )


def timing_pass_what(results: Results) -> str:
    """The caption sentence of the timing pass (``timing.json``): what is timed, on what,
    with which statistic."""
    info = results.timing_info
    repeats = info.get("repeats")
    stat = (
        f"median over {repeats} repeats, interval [min, max] over the repeats"
        if isinstance(repeats, int) and not isinstance(repeats, bool)
        else "statistics as timing.json gives them"
    )
    machine = info.get("machine")
    share = machine.get("cpu_share") if isinstance(machine, dict) else None
    busy = (
        f"; the pass had {share:.0%} of a core (other processes ran on the machine: the "
        "wall-clock tails are theirs as much as the controller's)"
        if isinstance(share, int | float) and not isinstance(share, bool) and share < 0.9
        else ""
    )
    return (
        "Timed: Python wall clock (time.perf_counter_ns) of each trial's controller replayed "
        "alone in one process, nothing else of the study running, on the states the closed "
        f"loop recorded ({stat}); {machine_line(machine, results)}{busy}"
    )


def phases(traj: pd.DataFrame) -> pd.Series:
    """The phase of every sample: its template mode (``flight`` where none is logged and
    no toe touches), or :data:`REPLAN` where a horizon backend re-planned."""
    mode = (
        traj["mode"].astype(object).fillna("").astype(str)
        if "mode" in traj
        else pd.Series("", traj.index)
    )
    mode = mode.where(mode != "", np.where(stance(traj), "stance", "flight"))
    if "replanned" in traj:
        mode = mode.where(traj["replanned"].fillna(0).to_numpy() != 1, REPLAN)
    return mode


def _cells(trs: Sequence[Trial]) -> dict[str, list[Trial]]:
    """Trials grouped by ``backend / solver`` (template variants pooled)."""
    out: dict[str, list[Trial]] = {}
    for t in trs:
        solver = t.row.get("solver", "")
        out.setdefault(" / ".join(p for p in (t.backend, solver) if not is_missing(p)), []).append(
            t
        )
    return out


def scenario_timing(results: Results, scenario: str, out: Path) -> list[Figure]:
    """CDF of the closed-loop controller time per step, one panel per phase, one curve per
    backend / solver of ``scenario``."""
    trs = [t for t in trials(results, ran(results, scenario)) if "step_time_us" in t.traj]
    if not trs:
        return []
    cells = _cells(trs)
    samples: dict[str, dict[str, np.ndarray]] = {}
    order: list[str] = []
    for cell, group in cells.items():
        frame = pd.concat(
            [pd.DataFrame({"phase": phases(t.traj), "us": t.traj["step_time_us"]}) for t in group]
        ).dropna()
        for phase, g in frame.groupby("phase", sort=False):
            samples.setdefault(str(phase), {})[cell] = np.sort(g["us"].to_numpy(float))
        order += [p for p in frame["phase"].unique() if p not in order]
    firsts = [group[0] for group in cells.values()]
    looks = dict(zip(cells, styles(firsts)))
    limit = deadline_us(results)
    cols = 2 if len(order) == 4 else min(len(order), 3)
    rows = -(-len(order) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.4 * cols + 0.6, 3.6 * rows), squeeze=False, sharex=True
    )
    for ax in axes.ravel()[len(order) :]:
        ax.set_visible(False)
    for ax, phase in zip(axes.ravel(), order):
        for cell, values in samples[phase].items():
            look = looks[cell]
            frac = np.arange(1, len(values) + 1) / len(values)
            kw = look.kw(label=False) | {"marker": "none", "lw": 1.8}
            ax.plot(values, frac, label=plain(f"{cell} (n = {len(values)})"), **kw)
            ax.plot([np.median(values)], [0.5], "o", color=look.color, ms=4)
        if limit:
            ax.axvline(limit, color="tab:red", ls=":", label=f"deadline {limit:g} {US}")
        ax.set_xscale("log")
        ax.set(
            xlabel=f"{column('step_time_us').label} [{US}]",
            ylabel="fraction of steps [-]",
            title=plain(f"phase: {phase}"),
        )
        ax.legend(fontsize=7, loc="lower right")
    return [
        Figure(
            "timing",
            f"{scenario}: distribution (CDF; dot: median) of the controller time per control "
            "step by phase (template mode; an MPC's re-plan steps apart), per backend / "
            "solver with the template variants pooled. Timed: Python wall clock "
            "(perf_counter) of the template + anchoring call inside the closed loop, trials "
            f"run in worker processes; {timed_what(results)}. OS jitter from other processes "
            "shows in the tails; the timing pass (when present) measures the controller alone.",
            save_figure(fig, figure_path(out, scenario, "timing")),
            scenario,
        )
    ]


def _number(row: dict[str, Any], key: str) -> float:
    """A numeric field of a timing row (NaN when absent or not a number)."""
    value = row.get(key)
    return (
        float(value) if isinstance(value, int | float) and not isinstance(value, bool) else np.nan
    )


#: The keys of one timing-pass row of a case (its draws combined, :func:`by_case`).
CASE_KEYS = ("scenario", "backend", "solver", "variant", "phase")


def _combine(name: str) -> str:
    """How a timing-pass column combines over a case's draws (:func:`by_case`)."""
    if name.endswith(("max_us", "_hi_us", "ci_high_us")):
        return "max"
    if name.endswith(("_lo_us", "ci_low_us")):
        return "min"
    return "sum" if "misses" in name else "median"


def by_case(frame: pd.DataFrame) -> pd.DataFrame:
    """Timing-pass rows with the drawn starting conditions of a case (one scenario, backend,
    solver, variant and phase; ``timing.json``'s ``draw``) as one row: ``draws`` of them, the
    median over the draws of each median, p90 and p99, the extremes of the intervals and
    maxima, the sums of the deadline counts. A case without draws keeps its values."""
    if frame.empty or "draw" not in frame or not set(CASE_KEYS) <= set(frame.columns):
        return frame
    numeric = [
        c
        for c in frame.columns
        if c not in (*CASE_KEYS, "draw") and pd.api.types.is_numeric_dtype(frame[c])
    ]
    rest = [c for c in frame.columns if c not in (*CASE_KEYS, "draw", *numeric)]
    keys = frame[list(CASE_KEYS)].fillna("")
    how: dict[str, Any] = {c: _combine(c) for c in numeric} | dict.fromkeys(rest, "first")
    grouped = frame.assign(**keys, draws=1).groupby(list(CASE_KEYS), sort=False)
    out = grouped.agg({**how, "draws": "count"}).reset_index()
    counts = [c for c in numeric if _combine(c) == "sum"]
    out[counts] = grouped[counts].sum(min_count=1).to_numpy()  # no count stays no count
    return out


#: Phases the timing pass figure shows (the table has them all): the whole step and its
#: template and anchoring shares, an MPC's re-plans apart from the steps between them.
FIGURE_PHASES = ("step", "template", "anchoring", "mpc_replan", "mpc_between")


def _interval(part: list[dict[str, Any]], stat: str) -> tuple[np.ndarray, np.ndarray]:
    """The interval of ``stat`` per row: ``<stat>_lo_us`` / ``<stat>_hi_us`` of the timing
    pass, or the older ``ci_low_us`` / ``ci_high_us`` of the median."""
    lo = np.array([_number(r, f"{stat}_lo_us") for r in part])
    hi = np.array([_number(r, f"{stat}_hi_us") for r in part])
    if stat == "median" and np.isnan(lo).all():
        lo = np.array([_number(r, "ci_low_us") for r in part])
        hi = np.array([_number(r, "ci_high_us") for r in part])
    return lo, hi


def timing_pass_figure(results: Results, scenario: str, out: Path) -> list[Figure]:
    """``scenario``'s rows of ``timing.json`` (scenarios are never pooled): median (dot, with
    its interval across repeats), p90 (|), p99 (triangle) and max (x) per trial, one panel
    per phase of :data:`FIGURE_PHASES` the scenario has."""
    frame = by_case(pd.DataFrame(results.timing))
    if frame.empty or not {"scenario", "phase", "median_us"} <= set(frame.columns):
        return []
    rows = frame[frame["scenario"].astype(str) == scenario]
    if rows.empty:
        return []
    limit = deadline_us(results)
    present = set(rows["phase"].astype(str))
    phase_names = [p for p in FIGURE_PHASES if p in present] or sorted(present)
    n = max(len(g) for _, g in rows.groupby("phase"))
    cols = min(len(phase_names), 3)
    grid = -(-len(phase_names) // cols)
    fig, axes = plt.subplots(
        grid,
        cols,
        figsize=(4.6 * cols + 2.5, (0.3 * n + 1.6) * grid + 0.8),
        squeeze=False,
        sharex=True,
        layout="constrained",
    )
    for ax in axes.ravel()[len(phase_names) :]:
        ax.set_visible(False)
    for ax, phase in zip(axes.ravel(), phase_names):
        part = rows[rows["phase"].astype(str) == phase].to_dict("records")
        labels = [
            " / ".join(str(r[k]) for k in ("backend", "solver", "variant") if r.get(k))
            for r in part
        ]
        y = np.arange(len(part))
        med = np.array([_number(r, "median_us") for r in part])
        lo, hi = _interval(part, "median")
        ax.errorbar(
            med,
            y,
            xerr=np.nan_to_num(np.abs(np.vstack([med - lo, hi - med]))),
            fmt="o",
            color="k",
            capsize=3,
            label="median (interval across repeats)",
        )
        for key, marker, name in (("p90_us", "|", "p90"), ("p99_us", "^", "p99")):
            ax.plot([_number(r, key) for r in part], y, marker, color="tab:blue", label=name)
        ax.plot([_number(r, "max_us") for r in part], y, "x", color="tab:red", label="max")
        if limit:
            ax.axvline(limit, color="tab:red", ls=":", label=f"deadline {limit:g} {US}")
        ax.set_yticks(y, [plain(lab) for lab in labels], fontsize=8)
        ax.set_ylim(-0.6, len(part) - 0.4)
        ax.set_xscale("log")
        ax.set(
            xlabel=f"controller time per call [{US}]",
            ylabel="trial (backend / solver / variant)",
            title=plain(f"phase: {phase}"),
        )
    legend_below(fig, axes[0, 0])
    return [
        Figure(
            "timing_pass",
            f"{scenario} only (scenarios are never pooled): the timing pass (timing.json), "
            f"per trial and phase (step: the whole control call; template / anchoring: "
            f"their shares of the stance steps; mpc_replan: a whole re-plan; a case run "
            f"from several drawn starting conditions is one row: the median of its draws' "
            f"statistics, the largest maximum). "
            f"{timing_pass_what(results)}. The dotted line is the control deadline.",
            save_figure(fig, figure_path(out, scenario, "timing_pass")),
            scenario,
        )
    ]


def bench_figure(results: Results, out: Path) -> list[Figure]:
    """``bench.json``: median (bar), p90 (|) and p99 (triangle) of every benchmark."""
    rows = [r for r in results.bench.get("results", []) if isinstance(r, dict) and r.get("name")]
    if not rows:
        return []
    fig, ax = plt.subplots(figsize=(11, 0.32 * len(rows) + 1.4))
    y = np.arange(len(rows))[::-1]
    ax.barh(y, [_number(r, "median_us") for r in rows], color="0.7", label="median")
    ax.plot([_number(r, "p90_us") for r in rows], y, "|", color="k", ms=10, label="p90")
    ax.plot([_number(r, "p99_us") for r in rows], y, "^", color="tab:red", ms=5, label="p99")
    limit = deadline_us(results)
    if limit:
        ax.axvline(limit, color="tab:red", ls=":", label=f"deadline {limit:g} {US}")
    ax.set_yticks(y, [plain(r["name"]) for r in rows], fontsize=8)
    ax.set_xscale("log")
    ax.set(xlabel=f"time per call [{US}]", ylabel="benchmark", title="python -m study bench")
    ax.legend(fontsize=7, loc="lower right")
    machine = results.bench.get("timed_on")
    return [
        Figure(
            "bench",
            "Benchmarks (bench.json, python -m study bench: one process, benchmarks "
            "interleaved, each on one scenario's recorded stance, study.bench). Timed: Python "
            f"wall clock per call; "
            f"{machine_line(machine, results)}"
            + ("" if isinstance(machine, dict) else " (bench.json does not say its own)")
            + ".",
            save_figure(fig, figure_path(out, None, "bench")),
        )
    ]


def problem_size(results: Results, out: Path) -> list[Figure]:
    """Nonzeros of each backend's problem per scenario (log axis), with the paper's
    values where ``claims.json`` states them (claims with unit ``nnz`` or ``nonzeros``)."""
    df = results.summary
    if "qp_nnz" not in df:
        return []
    nnz = pd.to_numeric(df["qp_nnz"], errors="coerce")
    df = df[(df["status"] == "ok") & (nnz > 0)]  # a count of 0: the solver reports none
    if df.empty:
        return []
    first = df.groupby(["scenario", "backend", "solver"], sort=False).first().reset_index()
    labels = [
        "\n".join(str(p) for p in (r.backend, r.solver, r.scenario) if not is_missing(p))
        for r in first.itertuples()
    ]
    values = first["qp_nnz"].astype(float).to_numpy()
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.bar(range(len(values)), values, color="0.6")
    for i, v in enumerate(values):
        ax.text(i, v, f"{v:.0f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(values)), [plain(x) for x in labels], fontsize=8)
    papers = [
        c
        for c in claim_list(results.claims) or []
        if c.unit.lower() in ("nnz", "nonzeros") and isinstance(c.reference, int | float)
    ]
    for c, ls in zip(papers, ("--", "-.", ":", (0, (5, 1)))):
        ax.axhline(float(c.reference), color="tab:red", ls=ls, lw=1, label=plain(f"paper: {c.id}"))
    ax.set_yscale("log")
    ax.set(
        xlabel="backend / solver / scenario",
        ylabel="nonzeros [-]",
        title="problem size (one bar per scenario and backend)",
    )
    if papers:
        ax.legend(fontsize=7)
    return [
        Figure(
            "problem_size",
            "Nonzeros of each backend's problem in the paper's counting (the QP's objective "
            "upper triangle plus the orthogonality row; the MPC's nnz(H)), one bar per "
            "scenario and backend; red lines: the paper's values as claims.json states them.",
            save_figure(fig, figure_path(out, None, "problem_size")),
        )
    ]
