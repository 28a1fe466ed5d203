"""The trajectory-optimization oracle: the best liftoff any controller could reach from a state.

:func:`solve_oracle` chooses the held efforts tau_k (one per control period, zero-order hold
exactly as ``plants.simulate`` applies them) and the stance duration T = N * control_period
that minimize the :class:`~controllers.oracle.task.OracleTask` objective subject to the
stance dynamics (11) of the given model, integrated by the simulator's RK4, the friction
cone with mu_ctrl and f_z >= 0 at every state the simulator checks, the actuator limits and
the task's geometric limits (:mod:`controllers.oracle.transcription`).

How N is chosen (a discrete choice):

1. *locate*: a free-time multiple-shooting solve on a coarse grid (``COARSE_PERIODS``
   periods of T / COARSE_PERIODS, ``COARSE_SUBSTEPS`` RK4 steps each) with T free in the
   task's duration range, from a guess that blends the touchdown and target velocities;
2. *fix*: N = round(T / control_period), solved on the control grid with the task's substeps,
   warm-started from the coarse solution resampled;
3. *refine* (only if the task error at that N exceeds ``REFINE_FLOOR``, i.e. the target is
   not met): the same N periods with T free (the RK4 step stretched), warm-started from
   step 2, gives the continuous-time optimum T_r; N_r = round(T_r / control_period) is
   solved on the control grid (if new) and the better of the two plans is returned (the
   stretched step makes the relaxed dynamics differ slightly from the control grid's, so the
   rounded N can be the worse of its two neighbours by a fraction of the error's change over
   one period; both are kept).

Every stage warm-starts from the one before, so a met target costs two solves and an unmet
one four; ``OraclePlan.steps_tried`` lists the N solved on the control grid.

A replay of the plan in the simulator (``OpenLoopReplay``) repeats its RK4 arithmetic, so it
reproduces the predicted states up to the shooting defects (each <= IPOPT's
``constr_viol_tol`` = 1e-10; ``OraclePlan.max_defect`` reports the realized one) carried to
liftoff by the stance's transition matrices: ``OraclePlan.replay_bound`` is that first-order
bound, ~1e-11 on the paper's monoped leap, where the replay agrees to ~1e-13.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from controllers.errors import ControllerError
from controllers.oracle.task import OracleTask
from controllers.oracle.transcription import Transcription, effort_scales, transcription
from plants import FloatingTorsoModel, HybridState, PlantError

__all__ = ["COARSE_PERIODS", "OraclePlan", "solve_oracle"]

#: Periods of the coarse free-time grid of the *locate* stage.
COARSE_PERIODS = 20
#: RK4 steps per coarse period.
COARSE_SUBSTEPS = 2
#: Task error [objective units, e.g. (m/s)^2] above which the duration is refined: below it
#: (1e-4 m/s or rad) the target is met and no other N could do measurably better.
REFINE_FLOOR = 1e-8
#: IPOPT exits that count as converged.
_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True, eq=False)
class OraclePlan:
    """The oracle's best plan from one stance state.

    Attributes
    ----------
    start_time : float
        Time of the state the plan starts from [s]; period k holds from
        start_time + k * control_period.
    control_period : float
        [s].
    stance_legs : tuple of int
        The legs in stance; all are released after the last period.
    tau : ndarray, shape (N, m)
        Held efforts of every actuator of the model [N or N m] (0 for legs in flight).
    states : ndarray, shape (N + 1, 6)
        Predicted (x, xdot) at every period boundary; the last row is the liftoff state.
    toe_forces : ndarray, shape (N + 1, k, 2)
        Predicted force of the ground on each toe at every boundary under the effort held
        from it (the last row: under tau_{N-1}) [N]; 0 for legs in flight.
    liftoff_velocity : ndarray, shape (2,)
        Predicted CoM velocity at liftoff [m/s].
    liftoff_pitch, liftoff_pitch_rate : float
        Predicted phi [rad] and phidot [rad/s] at liftoff.
    velocity_error : float
        |v(T) - v*| [m/s]; NaN if the task scores no velocity.
    pitch_error : float
        phi(T) - phi* [rad].
    objective : float
        The task objective at the plan.
    min_normal_force : float
        Smallest predicted f_z over every checked state (period starts and RK4 steps) [N].
    min_friction_margin : float
        Smallest predicted mu f_z - |f_x| with the model's own mu [N].
    peak_efforts : ndarray, shape (m,)
        max_k |tau_k| per actuator [N or N m].
    max_defect : float
        Largest shooting defect |X_{k+1} - RK4(X_k, tau_k)| of the returned solution.
    replay_bound : float
        First-order bound on |x_sim(T) - X_N| (2-norm, state units) of a replay in the
        simulator: the defects carried to liftoff by the plan's transition matrices,
        sum_k |Phi_{N-1} ... Phi_{k+1}|_2 |d_k|. The replay repeats the plan's RK4
        arithmetic, so only round-off adds to it.
    status : str
        IPOPT's return status of the returned solve.
    iterations : int
        IPOPT iterations over every stage.
    solve_time : float
        Wall time of :func:`solve_oracle`, builds included [s].
    converged : bool
        IPOPT converged (``status`` is a success) with every constraint met to 1e-8.
    steps_tried : dict of int to float
        Objective of every N solved on the control grid (the duration search).
    """

    start_time: float
    control_period: float
    stance_legs: tuple[int, ...]
    tau: np.ndarray
    states: np.ndarray
    toe_forces: np.ndarray
    liftoff_velocity: np.ndarray
    liftoff_pitch: float
    liftoff_pitch_rate: float
    velocity_error: float
    pitch_error: float
    objective: float
    min_normal_force: float
    min_friction_margin: float
    peak_efforts: np.ndarray
    max_defect: float
    replay_bound: float
    status: str
    iterations: int
    solve_time: float
    converged: bool
    steps_tried: dict[int, float]

    @property
    def steps(self) -> int:
        """N, the number of held efforts."""
        return len(self.tau)

    @property
    def duration(self) -> float:
        """T = N * control_period [s]."""
        return self.steps * self.control_period

    @property
    def times(self) -> np.ndarray:
        """Times of the N + 1 period boundaries [s], shape (N + 1,)."""
        return self.start_time + self.control_period * np.arange(self.steps + 1)


@dataclass(frozen=True, eq=False)
class _Solved:
    """One IPOPT solve: its transcription, solution and verdict."""

    problem: Transcription
    w: np.ndarray
    objective: float
    status: str
    violation: float


class _Stance:
    """The problem data of one call: the stance sub-model, toes, parameters and bounds."""

    def __init__(self, model: FloatingTorsoModel, state: HybridState, task: OracleTask) -> None:
        self.legs = _check_input(model, state, task)
        self.model, self.task = model, task
        self.sub = model.restrict(self.legs)
        self.actuators = model.actuator_slice(self.legs)
        self.toes = np.asarray(state.toes, dtype=float)[list(self.legs)]
        self.x0 = np.concatenate((state.x, state.xdot)).astype(float)
        self.start_time = float(state.t)
        self.scale = effort_scales(self.sub)
        self.mu_ctrl = (1.0 - task.friction_margin) * model.friction
        self.iterations = 0

    def parameters(self, h: float) -> np.ndarray:
        """The parameter vector p (``transcription._P_NAMES``) for RK4 step ``h``."""
        task = self.task
        v = task.target_velocity
        w_v = task.velocity_weight if v is not None else 0.0
        vx, vz = v if v is not None else (0.0, 0.0)
        return np.concatenate(
            (
                self.toes.ravel(),
                [h, vx, vz, task.phi_target, w_v, task.pitch_weight],
                [task.pitch_rate_weight, task.effort_weight, self.mu_ctrl],
            )
        )

    def solve(
        self, problem: Transcription, w0: np.ndarray, t_range: tuple[float, float] | None = None
    ) -> _Solved:
        """Run IPOPT on ``problem`` from ``w0``; X_0 is fixed to the state by its bounds and
        T (free-time problems) to ``t_range`` [s]."""
        lbx = np.full(problem.n_w, -np.inf)
        ubx = np.full(problem.n_w, np.inf)
        i0 = int(problem.free_time)
        limited = np.isfinite(self.sub.effort_limits)
        lo = np.where(limited, -1.0, -np.inf)
        lbx[i0 : i0 + problem.m * problem.n] = np.tile(lo, problem.n)
        ubx[i0 : i0 + problem.m * problem.n] = np.tile(-lo, problem.n)
        x_at = i0 + problem.m * problem.n
        lbx[x_at : x_at + 6] = ubx[x_at : x_at + 6] = self.x0
        if t_range is not None:
            lbx[0], ubx[0] = t_range
        task = self.task
        lbg, ubg = problem.bounds(task.max_reach, (task.min_shank_length, task.max_shank_length))
        h = task.control_period / task.substeps
        p = self.parameters(h)
        w0 = np.clip(w0, lbx, ubx)
        out = problem.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = problem.solver.stats()
        self.iterations += int(stats.get("iter_count", 0))
        w = np.array(out["x"]).ravel()
        g = np.array(out["g"]).ravel()
        violation = float(np.max(np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)))
        if not (np.all(np.isfinite(w)) and math.isfinite(violation)):
            violation = math.inf
        return _Solved(problem, w, float(out["f"]), str(stats["return_status"]), violation)


def _check_input(
    model: FloatingTorsoModel, state: HybridState, task: OracleTask
) -> tuple[int, ...]:
    """The stance legs of ``state``, or a :class:`ControllerError` naming the bad input."""
    if not isinstance(model, FloatingTorsoModel):
        raise ControllerError(f"model = {model!r} is not a plants.FloatingTorsoModel")
    if not isinstance(task, OracleTask):
        raise ControllerError(f"task = {task!r} is not an OracleTask")
    if not isinstance(state, HybridState):
        raise ControllerError(f"state = {type(state).__name__}; expected a plants.HybridState")
    if len(state.contact) != model.k or np.shape(state.toes) != (model.k, 2):
        raise ControllerError(
            f"state has {len(state.contact)} contact flags and toes of shape "
            f"{np.shape(state.toes)}; the model has {model.k} legs"
        )
    values = np.concatenate((state.x, state.xdot, np.ravel(state.toes)))
    if values.shape != (6 + 2 * model.k,) or not np.all(np.isfinite(values)):
        raise ControllerError(f"state x, xdot, toes must be finite; got {values.tolist()}")
    legs = state.stance_legs
    if not legs:
        raise ControllerError(
            "state is a flight state (no toe in contact); the oracle plans a stance"
        )
    sub = model.restrict(legs)
    toes = np.asarray(state.toes, dtype=float)[list(legs)]
    try:
        sub.joint_angles(state.x, toes)
    except PlantError as err:
        raise ControllerError(f"the stance state is singular: {err}") from None
    shank = np.linalg.norm(sub.hip_to_toe(state.x, toes), axis=1)
    reach = np.linalg.norm(toes - np.asarray(state.x)[:2], axis=1)
    limits = (
        ("max_reach", reach, task.max_reach, 1.0),
        ("max_shank_length", shank, task.max_shank_length, 1.0),
        ("min_shank_length", shank, task.min_shank_length, -1.0),
    )
    for name, value, limit, sign in limits:
        if limit is not None and np.any(sign * (value - limit) > 0):
            raise ControllerError(
                f"{name} = {limit:g} m is already violated at the start "
                f"(lengths {np.round(value, 6).tolist()} m)"
            )
    return legs


def _duration_guess(st: _Stance) -> float:
    """Initial T [s]: the time the velocity change takes at one g of net acceleration, in the
    task's range (the geometric mean of the range when no velocity is scored)."""
    task = st.task
    lo, hi = task.duration
    if task.target_velocity is None:
        return math.sqrt(lo * hi)
    dv = np.hypot(*(np.asarray(task.target_velocity) - st.x0[3:5]))
    return float(np.clip(dv / max(st.model.gravity, 1e-9), lo, hi))


def _guess(st: _Stance, n: int, t_total: float) -> tuple[np.ndarray, np.ndarray]:
    """(u (n, m), X (n + 1, 6)): the velocity blended linearly from touchdown to target, the
    pitch linearly to phi*, and the efforts that make the toes push with the mean force
    that blend needs (shared equally by the stance legs)."""
    task, x0 = st.task, st.x0
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    t = s * t_total
    v0 = x0[3:5]
    v1 = np.asarray(task.target_velocity) if task.target_velocity is not None else v0
    x = np.empty((n + 1, 6))
    x[:, :2] = x0[:2] + v0 * t + 0.5 * (v1 - v0) * t * s
    x[:, 2] = x0[2] + (task.phi_target - x0[2]) * s[:, 0]
    x[:, 3:5] = v0 + (v1 - v0) * s
    x[:, 5] = (task.phi_target - x0[2]) / t_total
    x[0] = x0
    sub = st.sub
    force = sub.mass * ((v1 - v0) / t_total + np.array([0.0, sub.gravity])) / sub.k
    forces = np.tile(force, (sub.k, 1))
    u = np.empty((n, sub.m))
    for i in range(n):
        try:
            need = sub.joint_forces_for_toe_forces(x[i, :3], st.toes, forces)
            u[i] = need[sub.actuator_joints] / st.scale
        except ValueError:  # the blend left the legs' workspace: keep the last effort
            u[i] = u[i - 1] if i else 0.0
    limited = np.isfinite(sub.effort_limits)
    u[:, limited] = np.clip(u[:, limited], -1.0, 1.0)
    return u, x


def _resample(
    u: np.ndarray, x: np.ndarray, n: int, x0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A solution on ``len(u)`` periods stretched to ``n`` periods of the same total time
    fraction: states interpolated linearly, efforts held piecewise constant."""
    n_a = len(u)
    s_a = np.linspace(0.0, 1.0, n_a + 1)
    s_b = np.linspace(0.0, 1.0, n + 1)
    x_b = np.column_stack([np.interp(s_b, s_a, x[:, i]) for i in range(6)])
    x_b[0] = x0
    idx = np.minimum(((np.arange(n) + 0.5) / n * n_a).astype(int), n_a - 1)
    return u[idx].copy(), x_b


#: Constraint violation [scaled units] above which a solution counts as infeasible.
FEASIBILITY_TOL = 1e-8


def _score(st: _Stance, solved: _Solved) -> tuple[bool, float]:
    """Ranking key of a solve: feasible first, then the task error (objective without the
    effort regularization); infeasible ones by their violation."""
    if solved.violation > FEASIBILITY_TOL:
        return True, solved.violation
    t_total, u, _ = solved.problem.split(solved.w)
    task = st.task
    if t_total is None:
        t_total = len(u) * task.control_period
    return False, solved.objective - task.effort_weight * float(np.sum(u**2)) * t_total / len(u)


def _fixed(st: _Stance, n: int, u: np.ndarray, x: np.ndarray) -> _Solved:
    """Solve on the control grid with ``n`` periods from the solution (u, X) resampled."""
    problem = transcription(st.sub, n, st.task.substeps, False)
    u_n, x_n = _resample(u, x, n, st.x0)
    return st.solve(problem, problem.join(None, u_n, x_n))


def solve_oracle(model: FloatingTorsoModel, state: HybridState, task: OracleTask) -> OraclePlan:
    """The best liftoff reachable from a stance state under the limits (module docstring).

    Parameters
    ----------
    model : FloatingTorsoModel
        The controller's own model (its friction, actuator limits and legs).
    state : HybridState
        A stance state at a control instant: one or more toes pinned.
    task : OracleTask
        Target, weights, control grid and geometric limits.

    Returns
    -------
    OraclePlan
        The best plan found. An infeasible target is no error: the plan carries the best
        error and the caller decides.

    Raises
    ------
    ControllerError
        Bad input: a flight state, mismatched shapes, non-finite values, a geometric limit
        violated at the start, or leg kinematics without a symbolic port.
    """
    start = time.perf_counter()
    st = _Stance(model, state, task)
    n_lo, n_hi = task.steps_range
    dt = task.control_period
    # 1. locate T with a coarse free-time solve
    n_c = min(COARSE_PERIODS, n_hi)
    coarse = transcription(st.sub, n_c, COARSE_SUBSTEPS, True)
    t_guess = _duration_guess(st)
    located = st.solve(
        coarse, coarse.join(t_guess, *_guess(st, n_c, t_guess)), (n_lo * dt, n_hi * dt)
    )
    t_c, u_c, x_c = coarse.split(located.w)
    if t_c is None or not math.isfinite(located.violation):  # a numerical failure
        t_c, (u_c, x_c) = t_guess, _guess(st, n_c, t_guess)
    # 2. fix N on the control grid
    n = int(np.clip(round(t_c / dt), n_lo, n_hi))
    best = _fixed(st, n, u_c, x_c)
    tried = {n: best}
    if _score(st, best)[1] > REFINE_FLOOR:
        # 3. refine: T free on this grid (the step stretched), then fix the nearest N
        _, u_b, x_b = best.problem.split(best.w)
        stretched = transcription(st.sub, n, task.substeps, True)
        refined = st.solve(stretched, stretched.join(n * dt, u_b, x_b), (n_lo * dt, n_hi * dt))
        t_r, u_r, x_r = stretched.split(refined.w)
        n_r = n if t_r is None or not math.isfinite(refined.violation) else round(t_r / dt)
        n_r = int(np.clip(n_r, n_lo, n_hi))
        if n_r not in tried:
            tried[n_r] = _fixed(st, n_r, u_r, x_r)
            best = min(tried.values(), key=lambda s: _score(st, s))
    return _plan(st, best, tried, time.perf_counter() - start)


def _plan(st: _Stance, solved: _Solved, tried: dict[int, _Solved], elapsed: float) -> OraclePlan:
    """The :class:`OraclePlan` of a solve, with its forces and margins evaluated."""
    problem, task, model = solved.problem, st.task, st.model
    _, u, x = problem.split(solved.w)
    n = problem.n
    tau = np.zeros((n, model.m))
    tau[:, st.actuators] = u * st.scale
    g, sampled, jacobians = problem.evaluate(
        solved.w, st.parameters(task.control_period / task.substeps)
    )
    defects = np.array(g)[:6].T
    transitions = np.array(jacobians).reshape(6, n, 6).transpose(1, 0, 2)
    per = np.array(sampled).T.reshape(n, task.substeps + 1, problem.k, 2)
    forces = np.zeros((n + 1, model.k, 2))
    forces[:n, list(st.legs)] = per[:, 0]
    forces[n, list(st.legs)] = per[-1, -1]
    fx, fz = per[..., 0], per[..., 1]
    end = x[-1]
    v = task.target_velocity
    return OraclePlan(
        start_time=float(st.start_time),
        control_period=task.control_period,
        stance_legs=st.legs,
        tau=tau,
        states=x,
        toe_forces=forces,
        liftoff_velocity=end[3:5].copy(),
        liftoff_pitch=float(end[2]),
        liftoff_pitch_rate=float(end[5]),
        velocity_error=float(np.hypot(*(end[3:5] - v))) if v is not None else math.nan,
        pitch_error=float(end[2] - task.phi_target),
        objective=solved.objective,
        min_normal_force=float(fz.min()),
        min_friction_margin=float((model.friction * fz - np.abs(fx)).min()),
        peak_efforts=np.abs(tau).max(axis=0),
        max_defect=float(np.max(np.abs(defects))),
        replay_bound=_replay_bound(defects, transitions),
        status=solved.status,
        iterations=st.iterations,
        solve_time=elapsed,
        converged=solved.status in _SUCCESS and solved.violation <= FEASIBILITY_TOL,
        steps_tried={k: s.objective for k, s in sorted(tried.items())},
    )


def _replay_bound(defects: np.ndarray, transitions: np.ndarray) -> float:
    """sum_k |Phi_{N-1} ... Phi_{k+1}|_2 |d_k|_2 for defects d_k (N, 6) and transition
    matrices Phi_k = dX_{k+1}/dX_k (N, 6, 6): how far the defects can move the liftoff state."""
    carry, bound = np.eye(6), 0.0
    for d, phi in zip(defects[::-1], transitions[::-1]):
        bound += float(np.linalg.norm(carry, 2) * np.linalg.norm(d))
        carry = carry @ phi
    return bound
