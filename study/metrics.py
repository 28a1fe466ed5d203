"""Summary metrics of a trial and the trajectory table (the stable output schema).

Columns of ``summary.csv`` (units; NaN where a column does not apply):

=============================  ==========================================================
scenario, backend, solver,     what ran (solver '' for backends without one)
variant
draw, start                    the starting condition: its index among the variant's
                               draws and the drawn config values (``key=value``; '' and
                               draw 0 for a scenario without draws)
status                         ``ok`` (simulated: the controller ran), ``skipped``
                               (unsupported pairing), ``failed`` (the trial ended on an
                               error the project checks for: a refusal or bad input found
                               while building it, a controller or plant error event, or a
                               trial that ended before its first control step), ``error``
                               (an unexpected exception inside the trial, recorded as
                               ``Type: message``; the study goes on)
success                        task met: liftoff with |v - v*| <= success_velocity_tol and
                               |phi - phi*| <= success_pitch_tol (hopper: pitch only), at
                               most :data:`MAX_DEGRADED_FRACTION` of the solves inaccurate
                               or fallen back, and physically realizable
                               (:mod:`study.realizable`: no slip, no pull, no contact
                               violation, no clipped effort)
failure_reason                 why not (terminal event, skip reason, the missed bound, the
                               solver's degraded solves, or the exception)
liftoff_time_s                 [s]
liftoff_vx, liftoff_vz         CoM velocity at liftoff [m/s]
target_vx, target_vz           target liftoff velocity [m/s]
liftoff_velocity_error         |v - v*| [m/s]
pitch_at_liftoff, pitch_target [rad]
pitch_error_at_liftoff         |phi - phi*| [rad]
pitch_rate_at_liftoff          [rad/s]
alpha_touchdown/_liftoff/_std  angular momentum about the virtual toe per unit mass,
                               (31) on the virtual CoM r [m^2/s]: first and last stance
                               step and its standard deviation over the stance
virtual_vs_template_rms_m      RMS distance between the virtual CoM and its template model
                               rolled out from the touchdown state with the commanded
                               template forces (hopper: SLIP (26)) [m]
contact and effort columns     ``contact_model``, ``min_normal_force``,
                               ``min_friction_margin``, ``max_friction_ratio``,
                               ``cone_violations``, ``slip_events``, ``peak_shank_force``,
                               ``peak_hip_torque``, ``peak_power_w``, ``positive_work_j``,
                               ``energy_j``, ``saturated_steps``,
                               ``controller_saturated_steps``: :mod:`study.realizable`
step_time_*_us                 controller time per control step (template + anchoring):
                               median, p90, p99, max [us]
deadline_misses                control steps longer than the deadline (1 ms)
applied_delay_median_periods,  with a compute delay in the loop (``compute_delay`` of the
applied_delay_max_periods      scenario, :mod:`controllers.latency`): median and largest
                               delay applied to the commands computed at the trial's steps
                               (from the computation to the plant, in order) [control
                               periods]; NaN without a compute delay. With ``measured``
                               delays they depend on the machine and its load.
solves                         QP solves (traction QP: per stance step; MPC: re-plans)
solve_time_median_us           median solver time per solve [us]
qp_variables, qp_constraints,  the backend's problem size; qp_nnz in the paper's counting
qp_nnz                         (QP: objective upper triangle + orthogonality row; MPC: nnz H)
solves_ok, solves_inaccurate,  solves by the backend's status (:class:`controllers.Status`;
solves_time_limit,             time_limit: an iteration or time limit); every stance step of
solves_infeasible,             a pointwise solver backend is one solve, a horizon backend's
solves_error                   re-plans are its solves; 0 without a solver
fallbacks                      solves whose result the backend did not use (status
                               infeasible, time_limit or error): it applied its fallback
                               instead (traction_qp: zero toe force; mpc: the previous plan
                               or zero force). An inaccurate solution that was used counts
                               in ``solves_inaccurate`` only.
=============================  ==========================================================

The trajectory's ``status`` column holds the status name of each stance step (``ok``,
``inaccurate``, ...; empty in flight), not its code.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers import Status
from controllers.stack import MODE_CODES
from controllers.templates.models import Rollout
from controllers.templates.state import template_state
from plants import HybridState
from study.realizable import (
    REALIZABLE_COLUMNS,
    contact_metrics,
    effort_metrics,
    realizability_failures,
)
from study.scenarios import ScenarioRun, get_scenario

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "MAX_DEGRADED_FRACTION",
    "SUMMARY_COLUMNS",
    "TIMING_COLUMNS",
    "horizon_table",
    "skipped_row",
    "summary_row",
    "trajectory_table",
    "virtual_com_series",
]

SUMMARY_COLUMNS = [
    "scenario", "backend", "solver", "variant", "draw", "start", "status", "success",
    "failure_reason",
    "liftoff_time_s", "liftoff_vx", "liftoff_vz", "target_vx", "target_vz",
    "liftoff_velocity_error", "pitch_at_liftoff", "pitch_target", "pitch_error_at_liftoff",
    "pitch_rate_at_liftoff", "alpha_touchdown", "alpha_liftoff", "alpha_std",
    "virtual_vs_template_rms_m", *REALIZABLE_COLUMNS,
    "step_time_median_us", "step_time_p90_us", "step_time_p99_us", "step_time_max_us",
    "deadline_misses", "applied_delay_median_periods", "applied_delay_max_periods",
    "solves", "solve_time_median_us", "qp_variables", "qp_constraints",
    "qp_nnz", "solves_ok", "solves_inaccurate", "solves_time_limit", "solves_infeasible",
    "solves_error", "fallbacks",
]  # fmt: skip

#: Columns that hold wall-clock measurements (they differ between identical runs), named
#: one by one (a new column is a measurement only if it is listed here).
TIMING_COLUMNS = [
    "step_time_median_us",
    "step_time_p90_us",
    "step_time_p99_us",
    "step_time_max_us",
    "solve_time_median_us",
    "deadline_misses",
]

NAN = math.nan
_MODE_NAMES = {v: k for k, v in MODE_CODES.items()}

#: Largest fraction of a trial's solves that may be inaccurate or fallen back (``fallbacks``)
#: for the trial to count as a success: beyond it the task was met on something other than
#: the backend's own solutions, and the failure reason says so.
MAX_DEGRADED_FRACTION = 0.05

#: The status names in the order of their codes (the stack logs the index in ``Status``).
_STATUS_NAMES = [s.value for s in Status]
#: Statuses whose solution the backend replaced by its fallback.
_FALLBACK_STATUSES = ("infeasible", "time_limit", "error")


def virtual_com_series(run: ScenarioRun) -> dict[str, np.ndarray]:
    """Virtual CoM r, rdot (relative to the toe centroid) and alpha (31) per logged step,
    from the controller's model (exact map); NaN in flight."""
    tr = run.trajectory
    n = len(tr)
    out = {k: np.full(n, NAN) for k in ("rx", "rz", "rvx", "rvz", "alpha")}
    for i in range(n):
        legs = tuple(int(j) for j in np.flatnonzero(tr.contact[i]))
        if not legs:
            continue
        state = HybridState(
            tr.t[i],
            tr.x[i],
            tr.xdot[i],
            tuple(tr.contact[i]),
            tr.toes[i],
            np.zeros((tr.toes.shape[1], 2)),
        )
        ts = template_state(run.controller_model, state, run.phi_target, legs=legs)
        out["rx"][i], out["rz"][i] = ts.r
        out["rvx"][i], out["rvz"][i] = ts.rdot
        out["alpha"][i] = ts.alpha
    return out


def horizon_table(run: ScenarioRun) -> pd.DataFrame | None:
    """The horizons a horizon backend predicted (``horizons/<trial>.csv``; None without
    any): one row per predicted state, columns ``t_plan`` (the re-plan) [s], ``t`` [s] and
    ``px, pz`` [m], ``phi`` [rad], ``vx, vz`` [m/s], ``phidot`` [rad/s]."""
    import pandas as pd

    if not run.horizons:
        return None
    frames = [
        pd.DataFrame(h.states, columns=["px", "pz", "phi", "vx", "vz", "phidot"]).assign(
            t=h.t, t_plan=h.t_plan
        )
        for h in run.horizons
    ]
    columns = ["t_plan", "t", "px", "pz", "phi", "vx", "vz", "phidot"]
    return pd.concat(frames, ignore_index=True)[columns]


def trajectory_table(
    run: ScenarioRun, virtual: dict[str, np.ndarray] | None = None
) -> pd.DataFrame:
    """The per-step trajectory (pandas DataFrame): the ``Trajectory`` columns plus ``mode``
    (template mode), ``rx, rz, rvx, rvz`` (virtual CoM rel. to the toe centroid),
    ``u_phi``, ``u_c``, ``step_time_us``, hip positions ``hip{j}_x, hip{j}_z`` and, when the
    scenario has a template reference (``hopper_slip``: SLIP), ``<name>_x, <name>_z``
    (rel. to the toe; ``reference_name`` of the scenario)."""
    df = run.trajectory.to_dataframe()
    diag = run.trajectory.diagnostics
    codes = diag.get("template_mode", np.full(len(df), NAN))
    df.insert(1, "contact_mode", df["mode"])
    df["mode"] = [_MODE_NAMES.get(int(c), "flight") if math.isfinite(c) else "" for c in codes]
    virtual = virtual if virtual is not None else virtual_com_series(run)
    for key in ("rx", "rz", "rvx", "rvz"):
        df[key] = virtual[key]
    df["step_time_us"] = diag.get("controller_time_s", np.full(len(df), NAN)) * 1e6
    if "status" in df:
        df["status"] = _status_names(df["status"].to_numpy())
    tr = run.trajectory
    c, s = np.cos(tr.x[:, 2]), np.sin(tr.x[:, 2])
    for j, leg in enumerate(run.plant.legs):  # hip positions, for drawing the robot
        dx, dz = leg.hip_offset
        df[f"hip{j}_x"] = tr.x[:, 0] + c * dx - s * dz
        df[f"hip{j}_z"] = tr.x[:, 1] + s * dx + c * dz
    if run.reference is not None:
        name = get_scenario(run.scenario).reference_name
        ref = run.reference.r
        k = min(len(ref), len(df))
        df[f"{name}_x"], df[f"{name}_z"] = np.nan, np.nan
        df.loc[: k - 1, f"{name}_x"] = ref[:k, 0]
        df.loc[: k - 1, f"{name}_z"] = ref[:k, 1]
    drop = [c for c in ("template_mode", "controller_time_s") if c in df.columns]
    return df.drop(columns=drop)


def _reference_rms(run: ScenarioRun, reference: Rollout, virtual: dict[str, np.ndarray]) -> float:
    """RMS gap between the virtual CoM and the scenario's template reference [m]."""
    k = min(len(reference.r), len(run.trajectory.t))
    gap = np.column_stack((virtual["rx"][:k], virtual["rz"][:k])) - reference.r[:k]
    return float(np.sqrt(np.nanmean(np.sum(gap**2, axis=1))))


def _point_mass_rms(run: ScenarioRun, virtual: dict[str, np.ndarray]) -> float:
    """RMS gap between the virtual CoM and the template point mass m rddot = -m g e_z + F_T
    rolled out from the first stance step under the same held (ZOH) template forces,
    propagated exactly interval by interval [m]."""
    tr = run.trajectory
    idx = np.flatnonzero(tr.contact.any(axis=1))
    fx = tr.diagnostics.get("force_x")
    fz = tr.diagnostics.get("force_z")
    if fx is None or fz is None:
        return NAN
    i0 = idx[0]
    r0 = np.array([virtual["rx"][i0], virtual["rz"][i0]])
    v = np.array([virtual["rvx"][i0], virtual["rvz"][i0]])
    model = run.controller_model
    acc = np.column_stack((fx[idx], fz[idx])) / model.mass - np.array([0.0, model.gravity])
    acc = np.nan_to_num(acc)
    t = tr.t[idx]
    h = np.diff(t, append=t[-1])
    r = np.empty((len(idx), 2))
    r[0] = r0
    for i in range(len(idx) - 1):
        r[i + 1] = r[i] + v * h[i] + 0.5 * acc[i] * h[i] ** 2
        v = v + acc[i] * h[i]
    gap = np.column_stack((virtual["rx"][idx], virtual["rz"][idx])) - r
    return float(np.sqrt(np.mean(np.sum(gap**2, axis=1))))


def _template_rms(run: ScenarioRun, virtual: dict[str, np.ndarray]) -> float:
    """``virtual_vs_template_rms_m``: against the scenario's template reference if it has
    one, else against the point mass under the commanded template forces (NaN for fewer
    than 3 stance steps)."""
    if np.count_nonzero(run.trajectory.contact.any(axis=1)) < 3:
        return NAN
    if run.reference is not None:
        return _reference_rms(run, run.reference, virtual)
    return _point_mass_rms(run, virtual)


def _percentiles(values: np.ndarray) -> tuple[float, float, float, float]:
    if values.size == 0:
        return NAN, NAN, NAN, NAN
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return float(p50), float(p90), float(p99), float(values.max())


def _blank_row(scenario: str, backend: str, solver: str, variant: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(SUMMARY_COLUMNS, NAN)
    row.update(scenario=scenario, backend=backend, solver=solver, variant=variant, draw=0, start="")
    return row


def _liftoff_metrics(run: ScenarioRun) -> dict[str, Any]:
    """The body state at the first liftoff (nothing without one)."""
    lo = run.liftoff
    if lo is None or lo.x is None or lo.xdot is None:
        return {}
    return {
        "liftoff_time_s": lo.t,
        "liftoff_vx": lo.xdot[0],
        "liftoff_vz": lo.xdot[1],
        "pitch_at_liftoff": lo.x[2],
        "pitch_rate_at_liftoff": lo.xdot[2],
        "pitch_error_at_liftoff": abs(lo.x[2] - run.phi_target),
    }


def _outcome(
    run: ScenarioRun, row: dict[str, Any], velocity_tol: float, pitch_tol: float
) -> dict[str, Any]:
    """``status``, ``success`` and ``failure_reason`` from the events, the liftoff metrics
    and the contact and effort metrics already in ``row``."""
    tr = run.trajectory
    status = "ok"
    reasons = []
    terminal = [e for e in tr.events if e.terminal and e.name != "liftoff"]
    if terminal:
        reasons.append(f"{terminal[0].name}: {terminal[0].cause}")
        if terminal[0].name in ("controller_error", "invalid_input", "singular"):
            status = "failed"
    lo = run.liftoff
    if (lo is None or lo.x is None or lo.xdot is None) and not terminal:
        end = tr.final_state.t if tr.final_state is not None else tr.t[-1]
        reasons.append(f"no liftoff before t = {end:.3f} s")
    if lo is not None:
        if row["pitch_error_at_liftoff"] > pitch_tol:
            reasons.append(f"pitch error {row['pitch_error_at_liftoff']:.3f} rad > {pitch_tol:g}")
        v_err = row["liftoff_velocity_error"]
        if math.isfinite(v_err) and v_err > velocity_tol:
            reasons.append(f"liftoff velocity error {v_err:.3f} m/s > {velocity_tol:g}")
    reasons += realizability_failures(run, row)
    return {"status": status, "success": not reasons, "failure_reason": "; ".join(reasons)}


def _stance_metrics(run: ScenarioRun, virtual: dict[str, np.ndarray]) -> dict[str, Any]:
    """alpha (31) over the stance and the virtual CoM's gap to its template."""
    out: dict[str, Any] = {}
    alpha = virtual["alpha"][run.trajectory.contact.any(axis=1)]
    if alpha.size:
        out["alpha_touchdown"], out["alpha_liftoff"] = float(alpha[0]), float(alpha[-1])
        out["alpha_std"] = float(np.std(alpha))
    out["virtual_vs_template_rms_m"] = _template_rms(run, virtual)
    return out


def _timing_metrics(run: ScenarioRun, deadline: float) -> dict[str, Any]:
    """Controller time per step (percentiles) and deadline misses."""
    times = run.trajectory.diagnostics.get("controller_time_s", np.zeros(0))
    p50, p90, p99, pmax = _percentiles(times * 1e6)
    return {
        "step_time_median_us": p50,
        "step_time_p90_us": p90,
        "step_time_p99_us": p99,
        "step_time_max_us": pmax,
        "deadline_misses": int(np.sum(times > deadline)),
    }


def _latency_metrics(run: ScenarioRun) -> dict[str, Any]:
    """Median and largest delay applied to the computed commands [control periods] ({}
    without a compute delay)."""
    delay = run.trajectory.diagnostics.get("applied_delay_periods")
    if delay is None:
        return {}
    return {
        "applied_delay_median_periods": float(np.median(delay)),
        "applied_delay_max_periods": float(delay.max()),
    }


def _solver_metrics(run: ScenarioRun) -> dict[str, Any]:
    """Solves (a horizon backend's re-plans, else the steps with a solver time), the median
    solver time and the problem size; ``solves = 0`` for a backend without a solver."""
    tr = run.trajectory
    out: dict[str, Any] = {}
    solve = tr.diagnostics.get("solve_time_s")
    if run.capabilities.horizon:
        mask = tr.diagnostics.get("replanned", np.zeros(len(tr))) == 1
    elif solve is not None:
        mask = np.isfinite(solve) & (solve > 0)
    else:
        mask = np.zeros(len(tr), dtype=bool)
    if mask.any() and solve is not None:
        out["solves"] = int(mask.sum())
        out["solve_time_median_us"] = float(np.median(solve[mask]) * 1e6)
    elif not run.solver:
        out["solves"] = 0
    if run.problem is not None:
        out["qp_variables"] = run.problem.variables
        out["qp_constraints"] = run.problem.constraints
        out["qp_nnz"] = run.problem.nnz_paper
    return out


# ----------------------------------------------------------------------------- solver status
def _status_names(codes: np.ndarray) -> list[str]:
    """The status name of each logged code ('' where no status was logged: flight)."""
    return [
        _STATUS_NAMES[int(c)] if math.isfinite(c) and 0 <= c < len(_STATUS_NAMES) else ""
        for c in codes
    ]


def _solve_mask(run: ScenarioRun) -> np.ndarray:
    """The steps that were solves: a horizon backend's re-plans, every stance step of a
    pointwise backend with a solver; none without a solver."""
    tr = run.trajectory
    status = tr.diagnostics.get("status")
    if status is None or not run.solver:
        return np.zeros(len(tr), dtype=bool)
    if run.capabilities.horizon:
        return tr.diagnostics.get("replanned", np.zeros(len(tr))) == 1
    return np.isfinite(status)


def _status_metrics(run: ScenarioRun) -> dict[str, int]:
    """``solves_<status>`` for every status and ``fallbacks`` (module docstring)."""
    mask = _solve_mask(run)
    names = _status_names(run.trajectory.diagnostics["status"][mask]) if mask.any() else []
    out = {f"solves_{name}": names.count(name) for name in _STATUS_NAMES}
    out["fallbacks"] = sum(names.count(name) for name in _FALLBACK_STATUSES)
    return out


def _degraded_outcome(row: dict[str, Any]) -> dict[str, Any]:
    """Not a success when more than :data:`MAX_DEGRADED_FRACTION` of the solves were
    inaccurate or fell back; the reason names the counts ({} when within the bound)."""
    solved = sum(row[f"solves_{name}"] for name in _STATUS_NAMES)
    degraded = row["solves_inaccurate"] + row["fallbacks"]
    if not solved or degraded <= MAX_DEGRADED_FRACTION * solved:
        return {}
    reason = (
        f"solver: {degraded} of {solved} solves degraded ({row['solves_inaccurate']} "
        f"inaccurate, {row['fallbacks']} fell back; allowed: "
        f"{MAX_DEGRADED_FRACTION:.0%})"
    )
    earlier = row["failure_reason"]
    return {"success": False, "failure_reason": f"{earlier}; {reason}" if earlier else reason}


# ----------------------------------------------------------------------------- no control step
def _empty_trial_outcome(run: ScenarioRun) -> dict[str, Any]:
    """A trial that logged no control step (it ended at its start: a fall, a slip or a
    release in the initial state) is ``failed``, its reason the events at t = 0."""
    events = "; ".join(f"{e.name} ({e.cause})" for e in run.trajectory.events) or "no event"
    return {
        "status": "failed",
        "success": False,
        "failure_reason": f"ended at its start, before the first control step: {events}",
    }


def summary_row(
    run: ScenarioRun,
    success_velocity_tol: float,
    success_pitch_tol: float,
    deadline: float,
    virtual: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """One ``summary.csv`` row for a simulated trial (see the module docstring): the
    liftoff state, the scenario's own metrics (:meth:`Scenario.metrics`), the outcome
    against the tolerances [m/s, rad], stance, traction, timing (``deadline`` [s]), solver
    metrics and the solver status counts (a trial with too many degraded solves is not a
    success). A trial that logged no control step is ``failed``."""
    row = _blank_row(run.scenario, run.backend, run.solver, run.variant)
    row["pitch_target"] = run.phi_target
    if not len(run.trajectory):
        row.update(_empty_trial_outcome(run))
        return row
    virtual = virtual if virtual is not None else virtual_com_series(run)
    row.update(_liftoff_metrics(run))
    row.update(get_scenario(run.scenario).metrics(run))
    row.update(contact_metrics(run))
    row.update(effort_metrics(run))
    row.update(_outcome(run, row, success_velocity_tol, success_pitch_tol))
    row.update(_stance_metrics(run, virtual))
    row.update(_timing_metrics(run, deadline))
    row.update(_latency_metrics(run))
    row.update(_solver_metrics(run))
    row.update(_status_metrics(run))
    row.update(_degraded_outcome(row))
    return row


def skipped_row(
    scenario: str, backend: str, solver: str, variant: str, reason: str, status: str = "skipped"
) -> dict[str, Any]:
    """A row for a pairing that did not run (unsupported) or failed before simulating."""
    row = _blank_row(scenario, backend, solver, variant)
    row.update(status=status, success=False, failure_reason=reason)
    return row
