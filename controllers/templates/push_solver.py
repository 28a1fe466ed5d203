"""Gauss-Newton SQP for the improved leap's push plan: the NLP of
:mod:`controllers.templates.leap_planner` solved without IPOPT.

The problem (its module docstring): min_z f(z) = sum_i r_i(z)^2 (the effort integral, or in
the least-squares fallback the effort integral plus FALLBACK_WEIGHT |c(z)|^2) subject to the
terminal conditions c(z) = 0 (not in the fallback), the limit rows g(z) <= u and the box
l <= z <= b. r, c, g and their derivatives R, C, G with respect to z come from the compiled
rollout :func:`~controllers.templates.push_kernel.push_rollout`.

Each iteration solves the dense QP (daqp; 9 variables, 3 equalities, 7 to 12 rows per node
of 21, the box as simple bounds)

    min_d  1/2 d^T H d + grad f^T d   s.t.  c + C d = 0,  g + G d <= u,  l <= z + d <= b

with the Gauss-Newton Hessian H = 2 R^T R (+ 2 w C^T C in the fallback; + a regularization
of :data:`REGULARIZATION` times its largest diagonal entry, so that daqp's Cholesky
factorization exists). The Gauss-Newton Hessian omits the curvature of the residuals and
the constraints: the fixed point is the NLP's KKT point all the same (the termination test
is on the exact KKT conditions), the convergence linear instead of quadratic (~12
iterations on the Fig. 4 touchdown).

A QP without a feasible point (far from the solution the linearized target may be out of
reach, or a violated limit row beyond the box) is replaced by its elastic form (Nocedal &
Wright, Numerical Optimization, 2nd ed., Sec. 18.5, the Sl1QP): the terminal conditions and
the violated rows get nonnegative slacks with cost nu each (and a curvature of
:data:`SLACK_CURVATURE`, as daqp needs a positive definite Hessian), nu raised tenfold from
:data:`PENALTY_START` to :data:`PENALTY_MAX` (times max(1, |grad f|)) until the slacks
vanish. Steps z + alpha d take the largest alpha in 1, 1/2, ... that decreases the l1
merit function phi(z) = f(z) + nu (|c(z)|_1 + |max(g(z) - u, 0)|_1) by the Armijo fraction
of its model's decrease grad f^T d - nu (|c|_1 + |max(g - u, 0)|_1 - slacks) (ibid.
Thm. 18.2; nu at least 1.1 times the largest QP multiplier, for which the l1 penalty is
exact, ibid. Thm. 17.3), up to round-off (:data:`ROUNDOFF`). A step that fails the test at
alpha = 1 is retried once with a second-order correction (ibid. (18.51)): the QP again with
the constraint values at z + d, which removes the Maratos effect near the solution.

Termination:

* ``converged`` (:data:`KKT_TOL`, :data:`PRIMAL_TOL`): at z with the QP's multipliers
  lambda (daqp's sign: lambda >= 0 on an upper, <= 0 on a lower bound), stationarity
  |grad f + C^T lambda_c + G^T lambda_g + lambda_box|_inf and complementarity
  max_i |lambda_i| dist_i (dist_i the distance of row or bound i from its limit) below
  KKT_TOL max(1, |grad f|_inf), and max(|c|, g - u) <= PRIMAL_TOL;
* ``infeasible``: the elastic QP keeps slacks at the largest penalty and its step is
  below KKT_TOL in every variable (scaled by :data:`_SCALES`): a stationary point of the
  constraints' l1 violation, i.e. no nearby z meets them (a local statement, as IPOPT's
  ``Infeasible_Problem_Detected``);
* ``line search``, ``iteration limit`` (:data:`MAX_ITERATIONS`), ``QP failed``: no
  statement about the NLP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controllers.templates.push_kernel import BASIS, N_VARIABLES, node_rows, push_rollout
from plants.kernels import compiled

__all__ = ["KKT_TOL", "MAX_ITERATIONS", "PRIMAL_TOL", "PushProblem", "SQPResult", "solve"]

#: Stationarity and complementarity tolerance of the termination test, relative to
#: max(1, |grad f|_inf) [-].
KKT_TOL = 1e-9
#: Primal feasibility tolerance of the termination test [m, m/s, scaled rows]: IPOPT's
#: constr_viol_tol of the reference (leap_planner.FEASIBILITY_TOL).
PRIMAL_TOL = 1e-8
#: Most SQP iterations per solve.
MAX_ITERATIONS = 100
#: Smallest eigenvalue of the QP's Hessian relative to its largest (or to 1) [-].
REGULARIZATION = 1e-10
#: Scale of each variable (T [s], c [m_b g], q [rad]) of the step-size test.
_SCALES = np.array([0.1] + [1.0] * 8)
#: Armijo fraction of the merit function's directional derivative [-].
ARMIJO = 1e-4
#: Relative change of the merit function the line search takes for round-off (100 times the
#: double precision): near the solution the Armijo test compares numbers equal to it.
ROUNDOFF = 100 * 2.2e-16
#: Step halvings before the line search gives up.
MAX_HALVINGS = 30
#: First penalty nu of the elastic QP and the l1 merit function [s / (m, m/s, -)].
PENALTY_START = 10.0
#: Largest penalty: a linearization whose slacks stay nonzero there is infeasible.
PENALTY_MAX = 1e4
#: Curvature of the elastic slacks relative to the Hessian's largest diagonal entry (daqp
#: needs a positive definite Hessian; the slacks end at 0, so it does not move the solution).
SLACK_CURVATURE = 1e-6
#: daqp's infinity and its equality sense.
_INF, _EQUALITY = 1e30, 5


@dataclass(frozen=True)
class SQPResult:
    """What :func:`solve` found.

    Attributes
    ----------
    z : ndarray, shape (9,)
        The last iterate (T [s], c_0..c_4 [m_b g], q_2..q_4 [rad]).
    converged : bool
        The KKT test held there (module docstring).
    status : str
        ``converged``, ``infeasible QP``, ``line search`` or ``iteration limit``.
    iterations : int
        QP solves.
    objective : float
        f(z) [s].
    kkt : float
        The largest of the three KKT residuals at z (inf if no QP was solved there).
    multipliers : ndarray
        The last QP's multipliers: the box (9), then the terminal conditions (3, hard
        problem only), then the limit rows.
    """

    z: np.ndarray
    converged: bool
    status: str
    iterations: int
    objective: float
    kkt: float
    multipliers: np.ndarray


class PushProblem:
    """The NLP at one start state: its parameters, layout, bounds and evaluation buffers.

    Parameters
    ----------
    params : ndarray
        The planner's parameter vector (``PushTask.parameters``).
    speed_line, frictionless : bool
        The row layout (``PushTask.speed_line``, ``PushTask.frictionless``).
    lower, upper : ndarray, shape (9,)
        The box of z.
    row_upper : ndarray
        u, the limit rows' upper bounds (node after node).
    fallback_weight : float
        Weight of |c|^2 in the least-squares objective [1/m^2, s^2/m^2].
    """

    def __init__(
        self,
        params: np.ndarray,
        speed_line: bool,
        frictionless: bool,
        lower: np.ndarray,
        upper: np.ndarray,
        row_upper: np.ndarray,
        fallback_weight: float,
    ) -> None:
        self.params = np.ascontiguousarray(params, dtype=float)
        self.layout = (speed_line, frictionless)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.row_upper = np.asarray(row_upper, float)
        self.weight = fallback_weight
        n, n_rows = N_VARIABLES, self.row_upper.size
        n_nodes = n_rows // node_rows(speed_line, frictionless)
        # (c, g) and (C, G) stacked: the hard problem's QP rows are these buffers as they are
        self.values, self.jacobian = np.empty(3 + n_rows), np.empty((3 + n_rows, n))
        self.terminal, self.dterminal = self.values[:3], self.jacobian[:3]
        self.rows, self.drows = self.values[3:], self.jacobian[3:]
        self.residuals, self.dresiduals = np.empty(2 * n_nodes), np.empty((2 * n_nodes, n))
        self.nodes = np.empty((8, n_nodes))
        self._rollout = (
            push_rollout if compiled() else getattr(push_rollout, "py_func", push_rollout)
        )

    def evaluate(self, z: np.ndarray, tangents: bool) -> None:
        """Fill the buffers at z (with the derivatives if ``tangents``)."""
        self._rollout(
            np.ascontiguousarray(z, dtype=float), self.params, BASIS, *self.layout, tangents,
            self.terminal, self.dterminal, self.rows, self.drows, self.residuals,
            self.dresiduals, self.nodes,
        )  # fmt: skip

    def gradient(self, soft: bool) -> np.ndarray:
        """grad f at the last evaluated z (with derivatives)."""
        grad = 2.0 * self.dresiduals.T @ self.residuals
        if soft:
            grad += 2.0 * self.weight * self.dterminal.T @ self.terminal
        return grad

    def objective(self, soft: bool) -> float:
        """f at the last evaluated z [s]."""
        f = float(self.residuals @ self.residuals)
        return f + self.weight * float(self.terminal @ self.terminal) if soft else f

    def violation(self, soft: bool) -> float:
        """|c|_1 (hard problem only) + |max(g - u, 0)|_1 at the last evaluated z."""
        rows = float(np.sum(np.maximum(self.rows - self.row_upper, 0.0)))
        return rows if soft else rows + float(np.sum(np.abs(self.terminal)))

    def primal(self, soft: bool) -> float:
        """max(|c|, g - u) (c only in the hard problem), 0 if none is positive."""
        worst = max(0.0, float(np.max(self.rows - self.row_upper)))
        return worst if soft else max(worst, float(np.max(np.abs(self.terminal))))


def _gauss_newton(problem: PushProblem, soft: bool) -> np.ndarray:
    """The Gauss-Newton Hessian 2 R^T R (+ 2 w C^T C in the fallback)."""
    jac = problem.dresiduals
    hessian = 2.0 * jac.T @ jac
    if soft:
        hessian += 2.0 * problem.weight * problem.dterminal.T @ problem.dterminal
    hessian[np.diag_indices_from(hessian)] += REGULARIZATION * float(np.max(np.diag(hessian)))
    return hessian


class _Step(NamedTuple):
    """One elastic QP's solution: the step d, the multipliers of the box, the terminal
    conditions (hard problem) and the limit rows, and the elastic slacks' l1 norm."""

    d: np.ndarray
    lam_box: np.ndarray
    lam_terminal: np.ndarray
    lam_rows: np.ndarray
    slack: float


class _Model(NamedTuple):
    """The QP's data at the iterate z: the problem (its buffers evaluated at z), z, the
    Hessian, grad f, and which problem (``soft``: the fallback)."""

    problem: PushProblem
    z: np.ndarray
    hessian: np.ndarray
    grad: np.ndarray
    soft: bool


def _qp(
    model: _Model, nu: float, shift: tuple[np.ndarray, np.ndarray] | None = None
) -> _Step | None:
    """The QP at z (module docstring) with penalty ``nu`` = 0, or, with nu > 0, its
    elastic form; ``shift`` replaces the linearization's constant terms (c, g) by those of
    a second-order correction. None if daqp fails (or finds no feasible point)."""
    import daqp

    problem, z, hessian, grad, soft = model
    n = N_VARIABLES
    terminal, rows = (problem.terminal, problem.rows) if shift is None else shift
    room = problem.row_upper - rows
    n_terminal = 0 if soft else 3
    jacobian = problem.drows if soft else problem.jacobian
    upper = [problem.upper - z, -terminal[:n_terminal], room]
    lower = [problem.lower - z, -terminal[:n_terminal], np.full(rows.size, -_INF)]
    if nu > 0:  # slacks s+, s- of the terminal conditions, t of the violated rows
        violated = np.flatnonzero(room < 0.0)
        n_slack = 2 * n_terminal + violated.size
        size = n + n_slack
        big = np.zeros((size, size))
        big[:n, :n] = hessian
        diagonal = np.arange(n, size)
        big[diagonal, diagonal] = SLACK_CURVATURE * float(np.max(np.diag(hessian)))
        hessian, grad = big, np.concatenate([grad, np.full(n_slack, nu)])
        a = np.zeros((jacobian.shape[0], size))
        a[:, :n] = jacobian
        a[:n_terminal, n : n + n_terminal] = -np.eye(n_terminal)
        a[:n_terminal, n + n_terminal : n + 2 * n_terminal] = np.eye(n_terminal)
        a[n_terminal + violated, n + 2 * n_terminal + np.arange(violated.size)] = -1.0
        jacobian = a
        upper.insert(1, np.full(n_slack, _INF))
        lower.insert(1, np.zeros(n_slack))
    size = jacobian.shape[1]
    sense = np.zeros(size + jacobian.shape[0], dtype=np.int32)
    sense[size : size + n_terminal] = _EQUALITY
    x, _, flag, info = daqp.solve(
        hessian, grad, jacobian, np.concatenate(upper), np.concatenate(lower), sense
    )
    if flag < 1:
        return None
    lam = np.asarray(info["lam"])
    return _Step(
        np.asarray(x[:n]), lam[:n], lam[size : size + n_terminal], lam[size + n_terminal :],
        float(np.sum(x[n:])),
    )  # fmt: skip


def _step(model: _Model, nu: float, nu_max: float) -> tuple[_Step | None, float]:
    """The QP's step, or, without a feasible point, the elastic QP's with the smallest
    penalty in nu, 10 nu, ... up to nu_max whose slacks vanish (the largest if none);
    returns the step and the penalty used (0 for the plain QP)."""
    step = _qp(model, 0.0)
    if step is not None:
        return step, 0.0
    step = _qp(model, nu)
    while step is not None and step.slack > PRIMAL_TOL and nu < nu_max:
        nu *= 10.0
        step = _qp(model, nu)
    return step, nu


def _kkt(problem: PushProblem, z: np.ndarray, grad: np.ndarray, step: _Step, soft: bool) -> float:
    """The largest KKT residual at z with the QP's multipliers (module docstring), relative
    to max(1, |grad f|_inf)."""
    stationarity = grad + step.lam_box + problem.drows.T @ step.lam_rows
    if not soft:
        stationarity += problem.dterminal.T @ step.lam_terminal
    slack = problem.row_upper - problem.rows  # >= 0 when feasible
    comp_rows = float(np.max(np.abs(step.lam_rows) * np.abs(slack), initial=0.0))
    box_dist = np.where(step.lam_box >= 0, problem.upper - z, z - problem.lower)
    comp_box = float(np.max(np.abs(step.lam_box) * np.abs(box_dist), initial=0.0))
    scale = max(1.0, float(np.max(np.abs(grad))))
    return max(float(np.max(np.abs(stationarity))), comp_rows, comp_box) / scale


def solve(problem: PushProblem, z0: np.ndarray, soft: bool) -> SQPResult:
    """SQP from z0 (module docstring): the hard problem (terminal equalities) or, with
    ``soft``, the least-squares fallback."""
    z = np.clip(np.asarray(z0, dtype=float), problem.lower, problem.upper)
    problem.evaluate(z, True)
    nu = 0.0
    step = _Step(np.zeros(N_VARIABLES), np.zeros(N_VARIABLES), np.zeros(3),
                 np.zeros(problem.rows.size), 0.0)  # fmt: skip
    kkt = np.inf
    for iteration in range(1, MAX_ITERATIONS + 1):
        grad = problem.gradient(soft)
        scale = max(1.0, float(np.max(np.abs(grad))))
        model = _Model(problem, z, _gauss_newton(problem, soft), grad, soft)
        new, elastic = _step(model, max(nu, PENALTY_START * scale), PENALTY_MAX * scale)
        if new is None:
            return _result(problem, z, False, "QP failed", iteration, soft, kkt, step)
        step = new
        multipliers = np.concatenate([step.lam_terminal, step.lam_rows])
        nu = max(nu, elastic, 1.1 * float(np.max(np.abs(multipliers), initial=0.0)))
        infeasible = step.slack > PRIMAL_TOL
        if not infeasible:
            kkt = _kkt(problem, z, grad, step, soft)
            if kkt <= KKT_TOL and problem.primal(soft) <= PRIMAL_TOL:
                return _result(problem, z, True, "converged", iteration, soft, kkt, step)
        elif float(np.max(np.abs(step.d) / _SCALES)) <= KKT_TOL:
            return _result(problem, z, False, "infeasible", iteration, soft, kkt, step)
        merit = problem.objective(soft) + nu * problem.violation(soft)
        slope = float(grad @ step.d) - nu * (problem.violation(soft) - step.slack)
        trial = _line_search(model, step.d, merit, slope, nu, elastic)
        if trial is None:
            problem.evaluate(z, True)
            return _result(problem, z, False, "line search", iteration, soft, kkt, step)
        z = trial
        problem.evaluate(z, True)
    return _result(problem, z, False, "iteration limit", MAX_ITERATIONS, soft, kkt, step)


def _line_search(
    model: _Model, d: np.ndarray, merit: float, slope: float, nu: float, elastic: float
) -> np.ndarray | None:
    """The accepted point z + alpha d (or its second-order correction, by the QP of the
    step: elastic with penalty ``elastic`` if > 0), None if none. The derivative buffers
    keep z's (value-only evaluations do not write them)."""
    problem, z, _, _, soft = model
    terminal, rows = problem.terminal.copy(), problem.rows.copy()

    def merit_at(point: np.ndarray) -> float:
        problem.evaluate(point, False)
        return problem.objective(soft) + nu * problem.violation(soft)

    slack = ROUNDOFF * abs(merit)  # merit changes below round-off are no test
    full = z + d
    if merit_at(full) <= merit + ARMIJO * slope + slack:
        return full
    # second-order correction: the QP at z with c(z + d) - C d, g(z + d) - G d
    shift = (problem.terminal - problem.dterminal @ d, problem.rows - problem.drows @ d)
    problem.terminal[:], problem.rows[:] = terminal, rows
    correction = _qp(model, elastic, shift)
    if correction is not None:
        corrected = np.clip(z + correction.d, problem.lower, problem.upper)
        if merit_at(corrected) <= merit + ARMIJO * slope + slack:
            return corrected
    alpha = 0.5
    for _ in range(MAX_HALVINGS):
        point = z + alpha * d
        if merit_at(point) <= merit + ARMIJO * alpha * slope + slack:
            return point
        alpha *= 0.5
    return None


def _result(
    problem: PushProblem,
    z: np.ndarray,
    converged: bool,
    status: str,
    iterations: int,
    soft: bool,
    kkt: float,
    step: _Step,
) -> SQPResult:
    multipliers = np.concatenate([step.lam_box, step.lam_terminal, step.lam_rows])
    return SQPResult(z, converged, status, iterations, problem.objective(soft), kkt, multipliers)
