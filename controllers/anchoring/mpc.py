"""``mpc``: the batch (condensed) MPC whole-body controller of App. D, (43)-(44).

Every ``recompute_period`` (10 ms as in the paper) the backend relinearizes the single-toe
model of :mod:`controllers.anchoring.mpc_model` at the measured state (Upsilon0 = 0 by default),
discretizes it (ZOH, dt = 1 ms), condenses the horizon (N = 100) and solves the QP for the toe
force plan; every control step it applies the planned toe force of the current step through
the controller's own model (B tau = A_theta^T Upsilon, Sec. II).

Two QP forms with the same optimum:
* ``form="paper"``: the 3N inputs u_k = (Upsilon_k, 1) with the equality A_g u_k = 1 and the
  friction rows A_mu u_k <= 0 for *every* input k = 0..N-1 (App. D writes 1..N-1). Kept for
  validation and the paper's problem size (nnz(H) = 70000 at N = 100, Upsilon0 = 0).
* ``form="fast"``: u_3 = 1 substituted (2N inputs), and with ``cone=True`` cone coordinates
  w_k = T Upsilon_k >= 0, T = [[-1, -mu], [1, -mu]] (w >= 0 is |f_x| <= -mu f_z with the
  lambda convention of App. D's A_mu), so the QP is bound-constrained.

Mode weights Q = P and R for ``wait`` and ``push`` are App. D's; the target y* comes from the
template controller's command: a constant per-mode target (``reference="constant"``) or the
template's own rollout over the horizon (``reference="rollout"``). On a solver failure (a
failed status, or an exception from the solver or LAPACK, reported as status ERROR with its
message) the previous plan, shifted, is used (``fallback="previous plan"``) or zero force if
none; a solver that raised is set up afresh at the next re-plan.

The control period comes with every stance's :class:`~controllers.interface.AnchoringTask`;
the re-plan period must be a multiple of it. The friction coefficient mu of the rows is the
controller's model's. The pitch gains of the task are not used (the weights steer the pitch).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg

from controllers.anchoring.mpc_model import (
    CondensedCost,
    LinearModel,
    condensed_cost,
    discretize,
    linearize,
    prepare,
)
from controllers.anchoring.mpc_reference import CVXPY, solve_reference
from controllers.errors import (
    ControllerError,
    UnknownSolver,
    check_option_bool,
    check_option_choice,
    check_option_floats,
    check_option_int,
    check_option_range,
)
from controllers.interface import (
    AnchoringBackend,
    AnchoringTask,
    Capabilities,
    ControlResult,
    ProblemSize,
    Status,
    TemplateCommand,
)
from controllers.solvers import QPSolver, make_solver, solver_class
from controllers.solvers.daqp_ import DaqpBoxSolver
from controllers.tolerances import PERIOD_MULTIPLE_RTOL, REPLAN_DUE_RTOL
from plants import FloatingTorsoModel, HybridState

__all__ = ["MAX_HORIZON", "PAPER_WEIGHTS", "SOLVERS", "MPCBackend", "MPCOptions"]

#: App. D's diagonal weights (Q = P) on y = (p_x, p_z, phi, pdot_x, pdot_z, phidot) and R on
#: u = (f_x, f_z, 1), for the wait and push modes of Fig. 4.
PAPER_WEIGHTS = {
    "wait": ((0.0, 5000.0, 2000.0, 0.0, 50.0, 2.0), (0.01, 0.01, 0.0)),
    "push": ((0.0, 0.0, 10.0, 500.0, 500.0, 10.0), (0.01, 0.01, 0.0)),
}

#: Accepted values of the ``solver`` option: the QP solvers and the cvxpy reference.
SOLVERS = ("daqp", "osqp", "clarabel", CVXPY.name)

#: Largest horizon N: the condensed H is (3N)^2 doubles in the paper form (72 MB at
#: N = 1000), the double-integrator condensing keeps an (N^2, 8) coefficient table (64 MB)
#: and a dense Cholesky of H costs (2N)^3 / 3 flops (~3 Gflop, seconds per re-plan): 10x the
#: paper's N = 100 fits a 2-core laptop, more does not run at any useful rate.
MAX_HORIZON = 1000
#: Largest ``max_iter`` accepted (0 keeps the solver's default).
MAX_ITER_LIMIT = 1_000_000

#: Codes of ``qp_path`` in the diagnostics: which way the QP was solved.
_QP_PATHS = {
    "unconstrained": 0.0,
    "ldp": 2.0,
    "daqp": 3.0,
    "osqp": 4.0,
    "clarabel": 5.0,
    "cvxpy": 6.0,
}


@dataclass(frozen=True)
class MPCOptions:
    """Options of ``mpc`` (App. D).

    Attributes
    ----------
    horizon : int
        N, 1 to 1000 (:data:`MAX_HORIZON`; paper: 100).
    dt : float
        MPC time step [s], > 0 (paper: 1 ms).
    recompute_period : float
        Re-solve every this long [s], > 0; a multiple of the control period (paper: 10 ms).
    friction : bool
        Include the friction rows (paper: on), with the controller's model's mu.
    form : {"fast", "paper"}
        QP form (module docstring).
    cone : bool
        Fast form in cone coordinates (bound-constrained); needs mu > 0.
    solver : {"daqp", "osqp", "clarabel", "cvxpy"}
        QP solver; ``cvxpy`` solves the non-condensed problem (states as variables) - slow,
        the reference in tests (:mod:`controllers.anchoring.mpc_reference`).
    reference : {"constant", "rollout"}
        Reading of y* (module docstring).
    q_wait, q_push : tuple of 6 float
        Diagonal of Q = P in the wait / push mode on (p_x [1/m^2], p_z [1/m^2], phi
        [1/rad^2], pdot_x, pdot_z [s^2/m^2], phidot [s^2/rad^2]), each >= 0; App. D's.
    r_wait, r_push : tuple of 3 float
        Diagonal of R on (f_x, f_z [1/N^2], u_3 [-]), each >= 0; App. D's.
    relinearize_upsilon : bool
        Linearize about the previous plan's first force instead of Upsilon0 = 0.
    recompute_on_mode_change : bool
        Also re-solve when the template mode changes (new weights at once).
    max_iter : int
        Iteration limit of the solver, 0 to 1000000; 0 keeps the solver's default.
    """

    horizon: int = 100
    dt: float = 1e-3
    recompute_period: float = 0.01
    friction: bool = True
    form: str = "fast"
    cone: bool = True
    solver: str = "daqp"
    reference: str = "constant"
    q_wait: tuple[float, ...] = PAPER_WEIGHTS["wait"][0]
    r_wait: tuple[float, ...] = PAPER_WEIGHTS["wait"][1]
    q_push: tuple[float, ...] = PAPER_WEIGHTS["push"][0]
    r_push: tuple[float, ...] = PAPER_WEIGHTS["push"][1]
    relinearize_upsilon: bool = False
    recompute_on_mode_change: bool = True
    max_iter: int = 0

    def __post_init__(self) -> None:
        check_option_int("horizon", self.horizon, 1, MAX_HORIZON)
        check_option_range("dt", self.dt, low=0.0, unit="s")
        check_option_range("recompute_period", self.recompute_period, low=0.0, unit="s")
        for name in ("friction", "cone", "relinearize_upsilon", "recompute_on_mode_change"):
            check_option_bool(name, getattr(self, name))
        check_option_choice("form", self.form, ("fast", "paper"))
        check_option_choice("solver", self.solver, SOLVERS, UnknownSolver)
        check_option_choice("reference", self.reference, ("constant", "rollout"))
        for name, size in (("q_wait", 6), ("r_wait", 3), ("q_push", 6), ("r_push", 3)):
            object.__setattr__(
                self, name, check_option_floats(name, getattr(self, name), size=size)
            )
        check_option_int("max_iter", self.max_iter, 0, MAX_ITER_LIMIT)


class _Plan(NamedTuple):
    """One re-plan's outcome: forces (N, 2) [N], status, iterations, build and solve times
    [s], problem size, the QP path taken and a solver error message ('' if none)."""

    forces: np.ndarray
    status: Status
    iterations: int
    build_time_s: float
    solve_time_s: float
    size: ProblemSize
    path: str
    error: str = ""


class MPCBackend(AnchoringBackend):
    """App. D batch MPC. See the module docstring and :class:`MPCOptions`."""

    name = "mpc"
    capabilities = Capabilities(
        templates=frozenset({"CFA"}),
        max_contacts=1,
        needs_full_actuation=True,
        horizon=True,
        template_coordinates="physical",
    )
    Options = MPCOptions
    solvers = SOLVERS
    study_solvers = ("daqp",)
    options: MPCOptions

    def __init__(self, options: MPCOptions | None = None) -> None:
        super().__init__(options)
        opts = self.options
        if opts.solver == CVXPY.name:
            CVXPY.load("solver")  # availability now, not mid-trial
        else:
            solver_class(opts.solver)
        self._solver_settings = {"max_iter": opts.max_iter} if opts.max_iter else {}
        self.N, self.dt, self.period = opts.horizon, opts.dt, opts.recompute_period
        self.on_mode_change = opts.recompute_on_mode_change
        self.friction, self.form, self.cone = opts.friction, opts.form, opts.cone
        self.weights = {
            "wait": (np.diag(opts.q_wait), np.diag(opts.r_wait)),
            "push": (np.diag(opts.q_push), np.diag(opts.r_push)),
        }
        self.model: FloatingTorsoModel | None = None
        prepare()  # build the CasADi model once, outside the control loop

    # ------------------------------------------------------------------ lifecycle
    def reset(self, model: FloatingTorsoModel, task: AnchoringTask) -> None:
        legs = task.legs
        if len(legs) != 1:
            raise ControllerError(f"mpc is a single-toe MPC (App. D); stance legs: {list(legs)}")
        ratio = self.period / task.control_period
        if abs(ratio - round(ratio)) > PERIOD_MULTIPLE_RTOL * max(1.0, ratio) or round(ratio) < 1:
            raise ControllerError(
                f"recompute_period = {self.period:g} s is not a positive multiple of the "
                f"control period {task.control_period:g} s"
            )
        self.task = task
        self.full_model = model
        self.model = model.restrict(legs)
        self.legs = legs
        self.actuators = model.actuator_slice(legs)
        self.mu = self.model.friction
        if self.form == "fast" and self.cone and self.friction and self.mu <= 0:
            raise ControllerError("cone coordinates need mu > 0; use cone=False for mu = 0")
        self.params = (self.model.mass, self.model.inertia, self.model.gravity)
        self.plan: np.ndarray | None = None  # (N, 2) toe forces Upsilon
        self.t_plan = -math.inf
        self.mode: str | None = None
        self.solver: QPSolver | None = None
        self.box: DaqpBoxSolver | None = None
        self.size: ProblemSize | None = None
        self.sizes: dict[str, ProblemSize] = {}

    # ------------------------------------------------------------------ QP assembly
    def _reference(self, command: TemplateCommand, y0: np.ndarray) -> np.ndarray:
        ref = command.reference
        if ref is None:
            raise ControllerError("mpc needs TemplateCommand.reference (a horizon target)")
        if self.options.reference == "rollout" and ref.rollout_fn is not None:
            return np.asarray(ref.rollout_fn(y0, self.N, self.dt), float)
        return np.tile(np.asarray(ref.target, float), (self.N + 1, 1))

    def _transform(self) -> np.ndarray:
        """T^{-1} of the cone coordinates (Upsilon = T^{-1} w), T = [[-1, -mu], [1, -mu]]."""
        mu = self.mu
        return np.array([[-0.5, 0.5], [-0.5 / mu, -0.5 / mu]])

    def _qp(self, cost):
        """(H, f, A, lower, upper) of the QP in the decision variables of the form."""
        n = self.N
        h, f = cost.H, cost.f
        if self.form == "paper":
            rows: list[np.ndarray] = [np.zeros((n, 3 * n))]
            lower, upper = [np.ones(n)], [np.ones(n)]
            rows[0][np.arange(n), 3 * np.arange(n) + 2] = 1.0  # A_g u_k = 1 for every k
            if self.friction:
                a_mu = np.array([[-1.0, self.mu, 0.0], [1.0, self.mu, 0.0], [0.0, 1.0, 0.0]])
                rows.append(np.kron(np.eye(n), a_mu))
                lower.append(np.full(3 * n, -np.inf))
                upper.append(np.zeros(3 * n))
            return h, f, np.vstack(rows), np.concatenate(lower), np.concatenate(upper)
        if not self.friction:
            return h, f, np.zeros((0, 2 * n)), np.zeros(0), np.zeros(0)
        if self.cone:  # condensed directly in w (see replan): only the bounds w >= 0 remain
            return h, f, np.zeros((0, 2 * n)), np.zeros(2 * n), np.full(2 * n, np.inf)
        per_step = np.array(
            [[-1.0, self.mu], [1.0, self.mu]] + ([[0.0, 1.0]] if self.mu == 0 else [])
        )
        a = np.kron(np.eye(n), per_step)
        return h, f, a, np.full(a.shape[0], -np.inf), np.zeros(a.shape[0])

    def _solve_dense(self, h, f, a, lower, upper):
        """Solve the QP; returns (x, status, iterations, update time, solve time, path).

        Bounds-only problems (cone coordinates) with daqp go through
        :class:`~controllers.solvers.daqp_.DaqpBoxSolver`; other solvers get A = I for the
        bounds. The solver update (new H, f, bounds) is timed apart from the solve.
        """
        nv = h.shape[0]
        bounds_only = a.shape[0] == 0 and np.any(np.isfinite(lower) | np.isfinite(upper))
        if a.shape[0] == 0 and not bounds_only:  # unconstrained: one Cholesky solve
            start = time.perf_counter()
            x = scipy.linalg.cho_solve(scipy.linalg.cho_factor(h), -f)
            status = Status.OK if np.all(np.isfinite(x)) else Status.ERROR
            return x, status, 0, 0.0, time.perf_counter() - start, "unconstrained"
        if bounds_only and self.options.solver == "daqp":
            if self.box is None:
                self.box = DaqpBoxSolver(**self._solver_settings)
            sol, path = self.box.solve(h, f, lower)
            return sol.x, sol.status, sol.iterations, 0.0, sol.solve_time_s, path
        if bounds_only:
            a = np.eye(nv)
        start = time.perf_counter()
        if self.solver is None:
            self.solver = make_solver(self.options.solver, **self._solver_settings)
            self.solver.setup(h, f, a, lower, upper, pattern=a != 0)
        else:
            self.solver.update(H=h, f=f, lower=lower, upper=upper)
        update = time.perf_counter() - start
        sol = self.solver.solve()
        return sol.x, sol.status, sol.iterations, update, sol.solve_time_s, self.options.solver

    def _condense(self, lin: LinearModel, y0, ref, q, r) -> CondensedCost:
        """The condensed cost of the form: the paper's 3 inputs, or u_3 = 1 substituted (an
        affine column), in cone coordinates w_k = T Upsilon_k condensed with B T^-1 and
        R' = T^-T R T^-1 directly."""
        if self.form == "paper":
            return condensed_cost(lin, self.N, y0, ref, q, q, r)
        b_u, r_u = lin.B[:, :2], r[:2, :2]
        if self.friction and self.cone:
            tinv = self._transform()
            b_u, r_u = b_u @ tinv, tinv.T @ r_u @ tinv
        return condensed_cost(
            LinearModel(lin.A, b_u), self.N, y0, ref, q, q, r_u, affine=lin.B[:, 2]
        )

    def _forces(self, x: np.ndarray) -> np.ndarray:
        """The planned toe forces Upsilon (N, 2) [N] from the QP's decision vector."""
        if self.form == "paper":
            return x.reshape(self.N, 3)[:, :2]
        if self.friction and self.cone:
            return x.reshape(self.N, 2) @ self._transform().T  # Upsilon = T^-1 w
        return x.reshape(self.N, 2)

    def _structural_size(self, mode: str, cost: CondensedCost, h, a) -> ProblemSize:
        """Problem size, counted once per mode and stance (the pattern does not change)."""
        cached = self.sizes.get(mode)
        if cached is not None:
            return cached
        bounds = h.shape[0] if (self.friction and a.shape[0] == 0) else 0
        size = self.sizes[mode] = self._size(
            h.shape[0],
            a.shape[0] + bounds,
            int(np.count_nonzero(np.triu(cost.H))),
            int(np.count_nonzero(a)) + bounds,
            int(np.count_nonzero(cost.H)),
        )
        return size

    def _plan_condensed(self, start: float, lin, y0, ref, q, r, mode: str) -> _Plan:
        """Condense, assemble and solve the QP of the form."""
        cost = self._condense(lin, y0, ref, q, r)
        h, f, a, lower, upper = self._qp(cost)
        build = time.perf_counter() - start
        size = self._structural_size(mode, cost, h, a)
        try:
            x, status, iters, update, solve_time, path = self._solve_dense(h, f, a, lower, upper)
        except Exception as err:  # a solver or LAPACK failure: fall back (see _store)
            self.solver = self.box = None  # set up afresh at the next re-plan
            nan = np.full((self.N, 2), np.nan)
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            return _Plan(nan, Status.ERROR, 0, build, 0.0, size, self.options.solver, reason)
        return _Plan(self._forces(x), status, iters, build + update, solve_time, size, path)

    def _plan_reference(self, start: float, lin, y0, ref, q, r) -> _Plan:
        """The non-condensed cvxpy reference (:mod:`controllers.anchoring.mpc_reference`)."""
        build = time.perf_counter() - start
        sol = solve_reference(
            lin, y0, ref, q, r, self.mu if self.friction else None, self.options.max_iter
        )
        n = self.N
        size = self._size(8 * n + 6, 9 * n + 6, 8 * n, 0, 0)
        return _Plan(
            sol.forces,
            sol.status,
            sol.iterations,
            build,
            sol.solve_time_s,
            size,
            "cvxpy",
            sol.error,
        )

    def _store(self, t: float, plan: _Plan) -> str:
        """Keep a successful plan; otherwise keep the previous one (or zero force) and
        return the fallback taken."""
        ok = plan.status in (Status.OK, Status.INACCURATE) and np.all(np.isfinite(plan.forces))
        if ok:
            self.plan = plan.forces
            self.t_plan = t
            return ""
        fallback = "previous plan" if self.plan is not None else "zero toe force"
        if plan.error:
            fallback += f" ({plan.error})"
        if self.plan is None:
            self.plan = np.zeros((self.N, 2))
            self.t_plan = t
        return fallback

    def replan(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        """Relinearize, condense, solve; store the plan. Returns the timing/status record."""
        start = time.perf_counter()
        y0 = np.concatenate((state.x, state.xdot))
        toe = state.toes[self.legs[0]]
        previous = self.plan if self.options.relinearize_upsilon else None
        ups0 = previous[0] if previous is not None else np.zeros(2)
        lin = discretize(linearize(y0, ups0, toe, self.params), self.dt)
        mode = command.mode if command.mode in self.weights else "push"
        q, r = self.weights[mode]
        ref = self._reference(command, y0)
        if self.options.solver == CVXPY.name:
            plan = self._plan_reference(start, lin, y0, ref, q, r)
        else:
            plan = self._plan_condensed(start, lin, y0, ref, q, r, mode)
        fallback = self._store(t, plan)
        self.size = plan.size
        return ControlResult(
            tau=np.zeros(0),
            status=plan.status,
            build_time_s=plan.build_time_s,
            solve_time_s=plan.solve_time_s,
            problem=plan.size,
            iterations=plan.iterations,
            fallback=fallback,
            extras={"qp_path": _QP_PATHS.get(plan.path, -1.0)},
        )

    @staticmethod
    def _size(nv, nc, nnz_upper, nnz_a, nnz_full) -> ProblemSize:
        """Problem size; ``nnz_paper`` is nnz of the full H, the paper's count (~70000)."""
        return ProblemSize(
            variables=int(nv),
            constraints=int(nc),
            nnz_objective=int(nnz_upper),
            nnz_constraints=int(nnz_a),
            nnz_paper=int(nnz_full),
        )

    # ------------------------------------------------------------------ per step
    def compute(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        start = time.perf_counter()
        if self.model is None:
            raise ControllerError("mpc: compute() called before reset()")
        if not math.isfinite(command.phi_target):
            raise ControllerError(
                f"phi_target = {command.phi_target} is not finite; allowed: a finite angle"
            )
        due = t - self.t_plan >= self.period - REPLAN_DUE_RTOL * self.period
        changed = self.on_mode_change and command.mode != self.mode
        record = None
        if self.plan is None or due or changed:
            record = self.replan(t, state, command)
            self.mode = command.mode
        plan = self.plan
        assert plan is not None  # replan() always leaves a plan (the fallback is zero force)
        k = min(round((t - self.t_plan) / self.dt), self.N - 1)
        lam = plan[k]  # Upsilon: force of the robot on the ground
        toes = state.toes[self.legs[0] : self.legs[0] + 1]
        jac = self.model.leg_jacobians(state.x, toes)[0]
        tau_leg = jac.T @ lam  # B tau = A_theta^T Upsilon (Sec. II)
        tau = np.zeros(self.full_model.m)
        tau[self.actuators] = tau_leg
        total = time.perf_counter() - start
        extras = {"replanned": float(record is not None), "plan_index": float(k)}
        if record is not None:
            extras.update(record.extras)
        if record is None:
            return ControlResult(
                tau=tau,
                total_time_s=total,
                u_T=lam.copy(),
                toe_forces=-lam[None, :],
                problem=self.size,
                extras=extras,
            )
        return record._replace(
            tau=tau, total_time_s=total, u_T=lam.copy(), toe_forces=-lam[None, :], extras=extras
        )
