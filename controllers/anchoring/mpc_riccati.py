"""The MPC fast path (``solver="riccati"``): App. D's problem on its stage structure.

Instead of condensing the horizon into a dense QP (:mod:`controllers.anchoring.mpc`), the
re-plan keeps the states and solves the same problem stage by stage
(:mod:`controllers.solvers.riccati`: a Riccati recursion, O(N); exact under the friction
and effort rows by the primal active-set method of
:mod:`controllers.solvers.riccati_active_set`, warm-started from the previous re-plan's
active rows shifted with the horizon). The stage data, in the toe forces u_k = Upsilon_k [N]
(the fast form's inputs, u_3 = 1 substituted as the drift c = B_d's third column):

* dynamics y_{k+1} = A y_k + B_U u_k + c, (A, [B_U c]) = ZOH of the linearization (App. D);
* cost (43) halved (same minimizer): Q at k = 1..N - 1, P = Q at N, q_k = -Q y*_k,
  R on (f_x, f_z), r_k = -R u*_k (u*_k the reference force, 0 for App. D's constant target);
* rows per stage: friction -T Upsilon <= 0 with T = [[-1, -mu_c], [1, -mu_c]] (App. D's A_mu
  in the lambda convention; mu_c = 0 adds f_z <= 0, as the fast form's rows do), then the
  effort rows W_k^T Upsilon_k <= upper_k and -W_k^T Upsilon_k <= -lower_k
  (:class:`~controllers.solvers.daqp_.BlockRows` of the backend);
* the feasible anchor of the active set: zero force, which meets every row (0 is in the
  cone, and the effort bounds have lower <= 0 <= upper: :func:`plants.effort_bounds`).

Needs numba (the ``fast`` extra); the kernels are compiled once and cached on disk.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from controllers.anchoring.mpc_model import LinearModel
from controllers.interface import ProblemSize, Status
from controllers.plugins import Entry
from controllers.solvers.daqp_ import BlockRows

if TYPE_CHECKING:
    from controllers.solvers.riccati import StageQP
    from controllers.solvers.riccati_active_set import StageQPSolution

__all__ = ["RICCATI", "RiccatiPlan", "RiccatiPlanner", "problem_size", "stage_problem"]

#: The optional dependency of ``solver="riccati"``.
RICCATI = Entry(
    "riccati",
    "controllers.anchoring.mpc_riccati:RiccatiPlanner",
    ("numba",),
    "fast",
    "Riccati recursion + primal active set on App. D's stage structure (compiled)",
)


class RiccatiPlan(NamedTuple):
    """One fast-path re-plan: the active set's outcome (forces ``solution.u`` (N, 2) [N],
    NaN on failure), the solve time [s] and the problem size."""

    solution: StageQPSolution
    solve_time_s: float
    size: ProblemSize


def stage_problem(
    lin: LinearModel,
    y0: np.ndarray,
    reference: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    mu: float | None,
    rows: BlockRows | None,
    u_ref: np.ndarray | None,
    toes: int = 1,
) -> StageQP:
    """App. D's re-plan as a :class:`~controllers.solvers.riccati.StageQP` (module docstring);
    the arguments as :func:`~controllers.anchoring.mpc_reference.solve_reference`'s (``mu``:
    mu_c of the friction rows, None: none), with ``toes`` stance toes (2 inputs each, the
    friction rows per toe)."""
    from controllers.solvers.riccati import StageQP

    n = len(reference) - 1
    a, b = lin
    nf = 2 * toes
    r_u = R[:nf, :nf]
    stage_rows = []
    bounds = []
    if mu is not None:
        per = np.array([[1.0, mu], [-1.0, mu]] + ([[0.0, 1.0]] if mu == 0 else []))
        cone = np.kron(np.eye(toes), per)  # block-diagonal over the toes
        stage_rows.append(np.broadcast_to(cone, (n, *cone.shape)))
        bounds.append(np.zeros((n, cone.shape[0])))
    if rows is not None:
        r = rows.blocks.shape[1]
        stage_rows += [rows.blocks, -rows.blocks]
        bounds += [rows.upper.reshape(n, r), -rows.lower.reshape(n, r)]
    g = np.concatenate(stage_rows, axis=1) if stage_rows else np.zeros((n, 0, nf))
    h = np.concatenate(bounds, axis=1) if bounds else np.zeros((n, 0))
    lin_u = np.zeros((n, nf)) if u_ref is None else -np.asarray(u_ref, float) @ r_u.T
    data = (a, b[:, :nf], b[:, nf], Q, Q, r_u, -reference @ Q, lin_u, y0, g, h)
    # one memory layout and dtype always: the compiled kernels are specialized on them
    return StageQP(*(np.ascontiguousarray(x, dtype=float) for x in data))


def problem_size(qp: StageQP) -> ProblemSize:
    """Size of the un-condensed problem: inputs and states as variables, the dynamics and
    the stage rows as constraints; ``nnz_paper`` is the un-condensed Hessian's upper
    triangle (the paper's 70000 is the condensed H's, which this path never forms)."""
    nh, nc, m = qp.G.shape
    n = len(qp.y0)
    upper = int(np.count_nonzero(np.triu(qp.Q))) * nh + int(np.count_nonzero(np.triu(qp.R))) * nh
    dyn = nh * (np.count_nonzero(qp.A) + np.count_nonzero(qp.B) + n) + n
    return ProblemSize(
        variables=nh * m + (nh + 1) * n,
        constraints=(nh + 1) * n + nh * nc,
        nnz_objective=upper,
        nnz_constraints=int(dyn + np.count_nonzero(qp.G)),
        nnz_paper=upper,
    )


class RiccatiPlanner:
    """The fast path of one MPC backend: keeps the active-set solver (its warm start) and
    the time of its last solve.

    Parameters
    ----------
    max_iter : int
        Active-set iteration limit; 0: the solver's default (3 N m).
    """

    def __init__(self, max_iter: int = 0) -> None:
        from controllers.solvers.riccati_active_set import RiccatiActiveSet

        self.solver = RiccatiActiveSet(max_iter)
        self.t_last = -math.inf
        self.sizes: dict[tuple[int, ...], ProblemSize] = {}  # by the problem's shape

    @staticmethod
    def prepare() -> float:
        """Compile the kernels, or load them from numba's disk cache, now (once per
        process, outside any control loop); returns the time it took [s]."""
        from controllers.solvers.riccati_active_set import prepare_kernels

        return prepare_kernels()

    def plan(self, t: float, dt: float, qp: StageQP) -> RiccatiPlan:
        """Solve the re-plan at time t [s] (horizon step dt [s]) warm-started from the last
        one (shifted by the stages between them)."""
        shift = round((t - self.t_last) / dt) if math.isfinite(self.t_last) else -1
        start = time.perf_counter()
        sol = self.solver.solve(qp, np.zeros(qp.r.shape), shift)
        elapsed = time.perf_counter() - start
        if sol.status is Status.OK:
            self.t_last = t
        key = (*qp.G.shape, len(qp.y0))
        size = self.sizes.get(key)
        if size is None:  # counted once per shape (the pattern does not change)
            size = self.sizes[key] = problem_size(qp)
        return RiccatiPlan(sol, elapsed, size)
