"""The MPC's test reference: App. D's problem *not* condensed (states as variables), in cvxpy.

Same cost and constraints as the condensed QP of :mod:`controllers.anchoring.mpc`, for k
stance toes: decision v_k (N, 2k), the toe forces less a known drift d_k (the passive legs'
share, zero without springs or damping), dynamics y_{k+1} = A y_k + B_U (v_k + d_k) + c (c
the last, constant input column), friction rows |f_x| <= -mu f_z, f_z <= 0 on every toe's
v_k + d_k in the lambda convention of App. D's A_mu, the effort rows
lower <= W_k^T v_k <= upper and the input cost about u*_k (all given, as the backend builds
them). Solved by Clarabel at strict tolerances
(:data:`~controllers.tolerances.CVXPY_REFERENCE_TOL`, the KKT regularizations
:data:`~controllers.tolerances.CVXPY_REFERENCE_STATIC_REGS` tried in order after a stall);
20-50 ms per solve, so a reference for tests, not a solver for the loop.
"""

from __future__ import annotations

import time
import warnings
from typing import NamedTuple

import numpy as np

from controllers.anchoring.mpc_model import LinearModel
from controllers.interface import Status
from controllers.plugins import Entry
from controllers.solvers.daqp_ import BlockRows
from controllers.tolerances import CVXPY_REFERENCE_STATIC_REGS, CVXPY_REFERENCE_TOL

__all__ = ["CVXPY", "ReferenceSolution", "solve_reference"]

#: The optional dependency (``solver="cvxpy"`` of the MPC).
CVXPY = Entry("cvxpy", "cvxpy:Problem", ("cvxpy",), "mpc", "non-condensed MPC reference")


class ReferenceSolution(NamedTuple):
    """Planned forces v (N, 2k) [N] (NaN on failure), status, iterations, solve time [s] and the
    error message of a solver breakdown ('' otherwise)."""

    forces: np.ndarray
    status: Status
    iterations: int
    solve_time_s: float
    error: str


def solve_reference(
    lin: LinearModel,
    y0: np.ndarray,
    reference: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    friction_mu: float | None,
    max_iter: int = 0,
    rows: BlockRows | None = None,
    u_ref: np.ndarray | None = None,
    drift: np.ndarray | None = None,
) -> ReferenceSolution:
    """Solve App. D's problem over the horizon N = len(reference) - 1.

    Parameters
    ----------
    lin : LinearModel
        Discrete (A, B) with B's last column the constant input (2k + 1 columns).
    y0 : ndarray, shape (6,)
        Initial state.
    reference : ndarray, shape (N + 1, 6)
        y*_k.
    Q, R : ndarray
        State weight (also the terminal P = Q) and input weight (its toe-force block is
        used).
    friction_mu : float or None
        Friction coefficient of the rows; None: no friction rows.
    max_iter : int
        Clarabel's iteration limit; 0 keeps its default.
    rows : BlockRows, optional
        Effort rows on v, blocks (N, r, 2k) [-], bounds [N or N m]; None: none.
    u_ref : ndarray, shape (N, 2k), optional
        Forces u*_k the input cost is taken about [N]; None: 0 (App. D).
    drift : ndarray, shape (N, 2k), optional
        Toe forces d_k added to v_k [N]; None: 0.
    """
    import cvxpy as cp

    prob, forces = _problem(lin, y0, reference, Q, R, friction_mu, rows, u_ref, drift)
    settings: dict[str, float | int] = {
        "tol_gap_abs": CVXPY_REFERENCE_TOL,
        "tol_gap_rel": CVXPY_REFERENCE_TOL,
        "tol_feas": CVXPY_REFERENCE_TOL,
    }
    if max_iter:
        settings["max_iter"] = max_iter
    codes = {
        cp.OPTIMAL: Status.OK,
        cp.OPTIMAL_INACCURATE: Status.INACCURATE,
        cp.USER_LIMIT: Status.TIME_LIMIT,
        cp.INFEASIBLE: Status.INFEASIBLE,
        cp.INFEASIBLE_INACCURATE: Status.INFEASIBLE,
    }
    nan = np.full(forces.shape, np.nan)
    start = time.perf_counter()
    for reg in CVXPY_REFERENCE_STATIC_REGS:  # the next one only after a stall
        try:
            with warnings.catch_warnings():  # a stall is reported as INACCURATE, or retried
                warnings.filterwarnings("ignore", "Solution may be inaccurate", UserWarning)
                prob.solve(solver=cp.CLARABEL, static_regularization_constant=reg, **settings)
        except (cp.error.SolverError, ValueError) as err:  # NaN data, solver breakdown
            return ReferenceSolution(
                nan, Status.ERROR, 0, time.perf_counter() - start, f"{type(err).__name__}: {err}"
            )
        status = codes.get(prob.status, Status.ERROR)
        if status is not Status.INACCURATE:
            break
    elapsed = time.perf_counter() - start
    plan = np.asarray(forces.value).reshape(forces.shape) if forces.value is not None else nan
    return ReferenceSolution(plan, status, int(prob.solver_stats.num_iters or 0), elapsed, "")


def _problem(lin: LinearModel, y0, reference, Q, R, friction_mu, rows, u_ref, drift):
    """The cvxpy problem (states and forces as variables) and its force variable (N, 2k)."""
    import cvxpy as cp

    n = len(reference) - 1
    a, b = lin
    nf = b.shape[1] - 1
    d = np.zeros((n, nf)) if drift is None else np.asarray(drift, float)
    ny = cp.Variable((n + 1, 6))
    nu = cp.Variable((n, nf))
    cons = [ny[0] == y0]
    for k in range(n):
        cons.append(ny[k + 1] == a @ ny[k] + b[:, :-1] @ (nu[k] + d[k]) + b[:, -1])
    if friction_mu is not None:
        total = nu + d
        for j in range(0, nf, 2):
            cons += [
                -total[:, j] + friction_mu * total[:, j + 1] <= 0,
                total[:, j] + friction_mu * total[:, j + 1] <= 0,
                total[:, j + 1] <= 0,
            ]
    if rows is not None:
        tau = rows.dense() @ cp.reshape(nu, (nf * n,), order="C")
        finite_lo, finite_up = np.isfinite(rows.lower), np.isfinite(rows.upper)
        cons += [tau[finite_lo] >= rows.lower[finite_lo], tau[finite_up] <= rows.upper[finite_up]]
    err = ny - reference
    cost = sum(cp.quad_form(err[k], Q) for k in range(n)) + cp.quad_form(err[n], Q)
    du = nu if u_ref is None else nu - u_ref
    cost += sum(cp.quad_form(du[k], R[:nf, :nf]) for k in range(n))
    return cp.Problem(cp.Minimize(cost), cons), nu
