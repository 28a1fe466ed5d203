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
template's own rollout over the horizon (``reference="rollout"``). On a solver failure the
previous plan, shifted, is used (``fallback="previous plan"``) or zero force if none.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.linalg

from common.errors import check_range
from controllers.anchoring.mpc_model import LinearModel, condensed_cost, discretize, linearize
from controllers.errors import ControllerError, UnknownBackend
from controllers.interface import (
    AnchoringBackend,
    Capabilities,
    ControlResult,
    ProblemSize,
    Status,
    Support,
    TemplateCommand,
)
from controllers.solvers.qp import DaqpBoxSolver, make_solver
from plants import FloatingTorsoModel, HybridState

__all__ = ["PAPER_WEIGHTS", "MPCBackend"]

#: App. D's diagonal weights (Q = P) on y = (p_x, p_z, phi, pdot_x, pdot_z, phidot) and R on
#: u = (f_x, f_z, 1), for the wait and push modes of Fig. 4.
PAPER_WEIGHTS = {
    "wait": ((0.0, 5000.0, 2000.0, 0.0, 50.0, 2.0), (0.01, 0.01, 0.0)),
    "push": ((0.0, 0.0, 10.0, 500.0, 500.0, 10.0), (0.01, 0.01, 0.0)),
}

_SOLVERS = ("daqp", "osqp", "clarabel", "cvxpy")
#: Codes of ``qp_path`` in the diagnostics: which way the QP was solved.
_QP_PATHS = {
    "unconstrained": 0.0,
    "warm": 1.0,
    "ldp": 2.0,
    "daqp": 3.0,
    "osqp": 4.0,
    "clarabel": 5.0,
    "cvxpy": 6.0,
}


def _check_psd(name: str, m: np.ndarray) -> np.ndarray:
    if m.ndim != 2 or m.shape[0] != m.shape[1] or not np.allclose(m, m.T, atol=1e-12):
        raise ControllerError(f"{name} must be a symmetric square matrix; got shape {m.shape}")
    low = float(np.linalg.eigvalsh(m).min())
    if low < -1e-12 * max(1.0, float(np.abs(m).max())):
        raise ControllerError(f"{name} has eigenvalue {low:.3g}; allowed: >= 0 (PSD)")
    return m


class MPCBackend(AnchoringBackend):
    """App. D batch MPC. See the module docstring.

    Parameters
    ----------
    horizon : int
        N >= 1 (paper: 100).
    dt : float
        MPC time step [s], > 0 (paper: 1 ms).
    recompute_period : float
        Re-solve every this long [s]; a positive multiple of ``control_period`` (paper: 10 ms).
    control_period : float
        The loop's control period [s] (1 kHz: 1e-3).
    friction : bool
        Include the friction rows (paper: on).
    mu : float, optional
        Friction coefficient; the controller's model's by default.
    form : {"fast", "paper"}
        QP form (module docstring).
    cone : bool
        Fast form in cone coordinates (bound-constrained); needs mu > 0.
    solver : {"daqp", "osqp", "clarabel", "cvxpy"}
        QP solver; ``cvxpy`` solves the non-condensed problem (states as variables) - slow,
        the reference in tests.
    reference : {"constant", "rollout"}
        Reading of y* (module docstring).
    weights : dict, optional
        ``{"wait": (Q_diag, R_diag), "push": (...)}`` or full matrices; App. D's by default.
    relinearize_upsilon : bool
        Linearize about the previous plan's first force instead of Upsilon0 = 0.
    recompute_on_mode_change : bool
        Also re-solve when the template mode changes (new weights at once).
    warm_start : bool
        daqp (fast form): start from the previous active set shifted by one recompute
        period; OSQP warm-starts from its own previous iterate (``warm_starting``).
    solver_options : dict, optional
        Passed to the solver.
    """

    name = "mpc"
    capabilities = Capabilities(
        templates=frozenset({"CFA"}),
        max_contacts=1,
        needs_prop1=False,
        needs_prop3=False,
        horizon=True,
        template_coordinates="physical",
    )

    def __init__(
        self,
        horizon: int = 100,
        dt: float = 1e-3,
        recompute_period: float = 0.01,
        control_period: float = 1e-3,
        friction: bool = True,
        mu: float | None = None,
        form: str = "fast",
        cone: bool = True,
        solver: str = "daqp",
        reference: str = "constant",
        weights: dict | None = None,
        relinearize_upsilon: bool = False,
        recompute_on_mode_change: bool = True,
        warm_start: bool = True,
        solver_options: dict | None = None,
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ControllerError(f"horizon = {horizon!r}; allowed: an integer N >= 1")
        self.N = horizon
        self.dt = check_range("dt", dt, low=0.0, unit="s")
        self.control_period = check_range("control_period", control_period, low=0.0, unit="s")
        self.period = check_range("recompute_period", recompute_period, low=0.0, unit="s")
        ratio = self.period / self.control_period
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ControllerError(
                f"recompute_period = {recompute_period:g} s is not a positive multiple of the "
                f"control period {control_period:g} s"
            )
        self.friction = bool(friction)
        self.mu_option = None if mu is None else check_range("mu", mu, low=0.0, low_inclusive=True)
        if form not in ("fast", "paper"):
            raise ControllerError(f"form = {form!r}; allowed: fast, paper")
        self.form = form
        self.cone = bool(cone)
        if solver not in _SOLVERS:
            import difflib

            close = difflib.get_close_matches(str(solver), _SOLVERS, n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UnknownBackend(
                f"unknown solver {solver!r}{hint} (allowed: {', '.join(_SOLVERS)})"
            )
        self.solver_name = solver
        self.solver_options = dict(solver_options or {})
        if solver != "cvxpy":
            make_solver(solver, **self.solver_options)  # availability now, not mid-trial
        if reference not in ("constant", "rollout"):
            raise ControllerError(f"reference = {reference!r}; allowed: constant, rollout")
        self.reference_kind = reference
        self.weights = {}
        for mode, (q, r) in (weights or PAPER_WEIGHTS).items():
            qm = np.diag(q) if np.ndim(q) == 1 else np.asarray(q, float)
            rm = np.diag(r) if np.ndim(r) == 1 else np.asarray(r, float)
            if qm.shape != (6, 6) or rm.shape != (3, 3):
                raise ControllerError(
                    f"weights[{mode!r}]: Q must be 6x6 and R 3x3; got {qm.shape}, {rm.shape}"
                )
            self.weights[mode] = (_check_psd(f"Q[{mode}]", qm), _check_psd(f"R[{mode}]", rm))
        if "wait" not in self.weights or "push" not in self.weights:
            raise ControllerError("weights need both 'wait' and 'push' entries")
        self.relinearize_upsilon = bool(relinearize_upsilon)
        self.recompute_on_mode_change = bool(recompute_on_mode_change)
        self.warm = bool(warm_start)
        self.model: FloatingTorsoModel | None = None
        from controllers.anchoring.mpc_model import _symbolic

        _symbolic()  # build the CasADi model once, outside the control loop

    # ------------------------------------------------------------------ lifecycle
    def supports(self, model: FloatingTorsoModel, legs: tuple[int, ...], template: str) -> Support:
        base = super().supports(model, legs, template)
        if not base:
            return base
        leg = model.legs[legs[0]]
        if not all(leg.actuated):
            return Support(
                False, "mpc applies arbitrary toe forces: the stance leg needs both joints actuated"
            )
        return Support(True)

    def reset(self, model: FloatingTorsoModel, legs: tuple[int, ...]) -> None:
        if len(legs) != 1:
            raise ControllerError(f"mpc is a single-toe MPC (App. D); stance legs: {list(legs)}")
        self.full_model = model
        self.model = model.restrict(legs)
        self.legs = tuple(legs)
        self.actuators = model.actuator_slice(legs)
        self.mu = self.model.friction if self.mu_option is None else self.mu_option
        if self.form == "fast" and self.cone and self.friction and self.mu <= 0:
            raise ControllerError("cone coordinates need mu > 0; use cone=False for mu = 0")
        self.params = (self.model.mass, self.model.inertia, self.model.gravity)
        self.plan: np.ndarray | None = None  # (N, 2) toe forces Upsilon
        self.t_plan = -math.inf
        self.mode: str | None = None
        self.solver = None
        self.active: np.ndarray | None = None
        self.size: ProblemSize | None = None
        self.sizes: dict[str, ProblemSize] = {}
        self.solver_error = ""  # an exception message from the cvxpy reference, if any
        self.solves = 0

    # ------------------------------------------------------------------ QP assembly
    def _reference(self, command: TemplateCommand, y0: np.ndarray) -> np.ndarray:
        ref = command.reference
        if ref is None:
            raise ControllerError("mpc needs TemplateCommand.reference (a horizon target)")
        if self.reference_kind == "rollout" and ref.rollout_fn is not None:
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
        :class:`~controllers.solvers.qp.DaqpBoxSolver`; other solvers get A = I for the bounds. The
        solver update (new H, f, bounds) is timed apart from the solve.
        """
        nv = h.shape[0]
        bounds_only = a.shape[0] == 0 and np.any(np.isfinite(lower) | np.isfinite(upper))
        if a.shape[0] == 0 and not bounds_only:  # unconstrained: one Cholesky solve
            start = time.perf_counter()
            x = scipy.linalg.cho_solve(scipy.linalg.cho_factor(h), -f)
            status = Status.OK if np.all(np.isfinite(x)) else Status.ERROR
            return x, status, 0, 0.0, time.perf_counter() - start, "unconstrained"
        if bounds_only and self.solver_name == "daqp":
            if self.solver is None:
                self.solver = DaqpBoxSolver(**self.solver_options)
            guess = None
            if self.warm and self.solver.active is not None:
                guess = self._shift(self.solver.active)
            sol, path = self.solver.solve(h, f, lower, guess)
            return sol.x, sol.status, sol.iterations, 0.0, sol.solve_time_s, path
        if bounds_only:
            a = np.eye(nv)
        start = time.perf_counter()
        if self.solver is None:
            self.solver = make_solver(self.solver_name, **self.solver_options)
            self.solver.setup(h, f, a, lower, upper, pattern=a != 0)
        else:
            self.solver.update(H=h, f=f, lower=lower, upper=upper)
        update = time.perf_counter() - start
        sol = self.solver.solve()
        return sol.x, sol.status, sol.iterations, update, sol.solve_time_s, self.solver_name

    def _solve_cvxpy(self, lin: LinearModel, y0: np.ndarray, ref: np.ndarray, q, p, r):
        """Non-condensed reference: states as variables, the same cost and constraints."""
        import cvxpy as cp

        n = self.N
        a, b = lin
        ny = cp.Variable((n + 1, 6))
        nu = cp.Variable((n, 2))
        cons = [ny[0] == y0]
        for k in range(n):
            cons.append(ny[k + 1] == a @ ny[k] + b[:, :2] @ nu[k] + b[:, 2])
        if self.friction:
            cons += [
                -nu[:, 0] + self.mu * nu[:, 1] <= 0,
                nu[:, 0] + self.mu * nu[:, 1] <= 0,
                nu[:, 1] <= 0,
            ]
        err = ny - ref
        cost = sum(cp.quad_form(err[k], q) for k in range(n)) + cp.quad_form(err[n], p)
        cost += sum(cp.quad_form(nu[k], r[:2, :2]) for k in range(n))
        prob = cp.Problem(cp.Minimize(cost), cons)
        # a reference must be strict: Clarabel's default 1e-8 leaves ~1e-4 force errors here
        settings = {
            "tol_gap_abs": 1e-12,
            "tol_gap_rel": 1e-12,
            "tol_feas": 1e-12,
            "static_regularization_constant": 1e-10,
            **self.solver_options,
        }
        start = time.perf_counter()
        try:
            prob.solve(solver=cp.CLARABEL, **settings)
        except (cp.error.SolverError, ValueError) as err:  # NaN data, solver breakdown
            self.solver_error = f"{type(err).__name__}: {err}"
            return np.full(2 * n, np.nan), Status.ERROR, 0, time.perf_counter() - start
        elapsed = time.perf_counter() - start
        status = {
            "optimal": Status.OK,
            "optimal_inaccurate": Status.INACCURATE,
            "user_limit": Status.TIME_LIMIT,
            "infeasible": Status.INFEASIBLE,
            "infeasible_inaccurate": Status.INFEASIBLE,
        }.get(prob.status, Status.ERROR)
        x = np.asarray(nu.value).ravel() if nu.value is not None else np.full(2 * n, np.nan)
        return x, status, int(prob.solver_stats.num_iters or 0), elapsed

    def replan(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        """Relinearize, condense, solve; store the plan. Returns the timing/status record."""
        start = time.perf_counter()
        y0 = np.concatenate((state.x, state.xdot))
        toe = state.toes[self.legs[0]]
        ups0 = self.plan[0] if (self.relinearize_upsilon and self.plan is not None) else np.zeros(2)
        lin = discretize(linearize(y0, ups0, toe, self.params), self.dt)
        mode = command.mode if command.mode in self.weights else "push"
        q, r = self.weights[mode]
        ref = self._reference(command, y0)
        if self.solver_name == "cvxpy":
            build = time.perf_counter() - start
            x, status, iters, solve_time = self._solve_cvxpy(lin, y0, ref, q, q, r)
            path = "cvxpy"
            ups = x.reshape(self.N, 2)
            size = self._size(8 * self.N + 6, 9 * self.N + 6, 8 * self.N, 0, 0)
        else:
            if self.form == "paper":
                cost = condensed_cost(lin, self.N, y0, ref, q, q, r)
            else:
                # third input substituted (affine column); in cone coordinates the inputs are
                # w_k = T Upsilon_k, so condense with B T^-1 and R' = T^-T R T^-1 directly
                b_u, r_u = lin.B[:, :2], r[:2, :2]
                if self.friction and self.cone:
                    tinv = self._transform()
                    b_u, r_u = b_u @ tinv, tinv.T @ r_u @ tinv
                cost = condensed_cost(
                    LinearModel(lin.A, b_u), self.N, y0, ref, q, q, r_u, affine=lin.B[:, 2]
                )
            h, f, a, lower, upper = self._qp(cost)
            build = time.perf_counter() - start
            x, status, iters, update, solve_time, path = self._solve_dense(h, f, a, lower, upper)
            build += update
            if self.form == "paper":
                ups = x.reshape(self.N, 3)[:, :2]
            elif self.friction and self.cone:
                ups = x.reshape(self.N, 2) @ self._transform().T  # Upsilon = T^-1 w
            else:
                ups = x.reshape(self.N, 2)
            cached = self.sizes.get(mode)
            if cached is not None:
                size = cached
            else:  # structural: count once per mode and stance
                bounds = h.shape[0] if (self.friction and a.shape[0] == 0) else 0
                size = self.sizes[mode] = self._size(
                    h.shape[0],
                    a.shape[0] + bounds,
                    int(np.count_nonzero(np.triu(cost.H))),
                    int(np.count_nonzero(a)) + bounds,
                    int(np.count_nonzero(cost.H)),
                )
        fallback = ""
        ok = status in (Status.OK, Status.INACCURATE) and np.all(np.isfinite(ups))
        if ok:
            self.plan = ups
            self.t_plan = t
        else:
            fallback = "previous plan" if self.plan is not None else "zero toe force"
            if self.solver_error:
                fallback += f" ({self.solver_error})"
                self.solver_error = ""
            if self.plan is None:
                self.plan = np.zeros((self.N, 2))
                self.t_plan = t
        self.size = size
        self.solves += 1
        return ControlResult(
            tau=np.zeros(0),
            status=status,
            build_time_s=build,
            solve_time_s=solve_time,
            problem=size,
            iterations=iters,
            fallback=fallback,
            extras={"qp_path": _QP_PATHS.get(path, -1.0)},
        )

    def _shift(self, x: np.ndarray) -> np.ndarray:
        """Per-input data (e.g. the active set) shifted by one recompute period, the last
        input repeated: the warm start of the next solve."""
        per = 3 if self.form == "paper" else 2
        s = min(round(self.period / self.dt), self.N - 1) * per
        return np.concatenate((x[s:], np.repeat(x[-per:], s // per)))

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
        due = t - self.t_plan >= self.period - 1e-9 * self.period
        changed = self.recompute_on_mode_change and command.mode != self.mode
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
