"""OSQP adapter: ADMM with a persistent workspace, tight tolerances, polishing, warm start.

OSQP 1.x writes into the matrices passed to ``setup`` on later updates, so copies are passed
(osqp 1.x behaviour). Status map keyed on ``osqp.SolverStatus``.
"""

from __future__ import annotations

import time

import numpy as np

from controllers.interface import Status
from controllers.solvers.base import QPSolution, QPSolver, csc_with_pattern, finite, upper_triangle
from controllers.tolerances import OSQP_EPS

__all__ = ["OsqpSolver"]

#: Default iteration limit: ADMM at eps 1e-9 on the pointwise QP needs up to a few thousand.
OSQP_MAX_ITER = 20000


def _status_map() -> dict[int, Status]:
    """``osqp.SolverStatus`` -> our status; anything not listed (non-convex, interrupted,
    unsolved) is ERROR. An *inaccurate* infeasibility certificate is still INFEASIBLE: its
    iterate is no solution."""
    from osqp import SolverStatus as S

    return {
        S.OSQP_SOLVED: Status.OK,
        S.OSQP_SOLVED_INACCURATE: Status.INACCURATE,
        S.OSQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
        S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: Status.INFEASIBLE,
        S.OSQP_DUAL_INFEASIBLE: Status.INFEASIBLE,
        S.OSQP_DUAL_INFEASIBLE_INACCURATE: Status.INFEASIBLE,
        S.OSQP_MAX_ITER_REACHED: Status.TIME_LIMIT,
        S.OSQP_TIME_LIMIT_REACHED: Status.TIME_LIMIT,
    }


class OsqpSolver(QPSolver):
    """OSQP with persistent workspace.

    Parameters
    ----------
    eps_abs, eps_rel : float
        Absolute and relative stopping tolerances [-].
    max_iter : int
        Iteration limit.
    polish : bool
        Polish the ADMM iterate on its active set (exact when it succeeds).
    """

    name = "osqp"

    def __init__(
        self,
        eps_abs: float = OSQP_EPS,
        eps_rel: float = OSQP_EPS,
        max_iter: int = OSQP_MAX_ITER,
        polish: bool = True,
    ) -> None:
        import osqp

        self._osqp = osqp
        self._status = _status_map()
        self.settings = {
            "eps_abs": eps_abs,
            "eps_rel": eps_rel,
            "max_iter": max_iter,
            "polishing": polish,
            "warm_starting": True,
            "verbose": False,
        }

    def setup(self, H, f, A, lower, upper, pattern=None) -> None:
        A = np.asarray(A, dtype=float)
        amask = (A != 0) if pattern is None else np.asarray(pattern, dtype=bool)
        self.P, self.p_idx = upper_triangle(H)
        self.Am, self.a_idx = csc_with_pattern(A, amask)
        self.lower = np.where(np.isfinite(lower), lower, -np.inf)
        self.upper = np.where(np.isfinite(upper), upper, np.inf)
        self.solver = self._osqp.OSQP()
        # OSQP 1.x writes into the matrices it was given on update(): hand it copies
        self.solver.setup(
            self.P.copy(),
            np.array(f, dtype=float),
            self.Am.copy(),
            self.lower.copy(),
            self.upper.copy(),
            **self.settings,
        )

    def update(self, H=None, f=None, A=None, lower=None, upper=None) -> None:
        kw = {}
        if H is not None:
            kw["Px"] = np.triu(np.asarray(H, dtype=float)).ravel()[self.p_idx]
        if A is not None:
            kw["Ax"] = np.asarray(A, dtype=float).ravel()[self.a_idx]
        if f is not None:
            kw["q"] = np.array(f, dtype=float)
        if lower is not None:
            self.lower = np.where(np.isfinite(lower), lower, -np.inf)
            kw["l"] = self.lower.copy()
        if upper is not None:
            self.upper = np.where(np.isfinite(upper), upper, np.inf)
            kw["u"] = self.upper.copy()
        if kw:
            self.solver.update(**kw)

    def solve(self) -> QPSolution:
        start = time.perf_counter()
        res = self.solver.solve(raise_error=False)
        elapsed = time.perf_counter() - start
        status = self._status.get(res.info.status_val, Status.ERROR)
        x = np.asarray(res.x, dtype=float)
        if status in (Status.OK, Status.INACCURATE) and not finite(x):
            status = Status.ERROR
        if not (finite(x) and finite(res.y)):
            # never warm-start the next solve from a non-finite iterate
            self.solver.warm_start(x=np.zeros(len(x)), y=np.zeros(len(res.y)))
        return QPSolution(x, status, int(res.info.iter), elapsed)
