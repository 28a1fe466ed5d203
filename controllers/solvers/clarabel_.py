"""Clarabel adapter: an interior point with in-place data updates (presolve off, zeros kept).

Rows l <= A x <= u become conic rows: equalities in the zero cone, then the finite upper and
lower bounds in the nonnegative cone. Status map keyed on ``clarabel.SolverStatus``.
"""

from __future__ import annotations

import time

import numpy as np

from controllers.interface import Status
from controllers.solvers.base import QPSolution, QPSolver, csc_with_pattern, finite, upper_triangle
from controllers.tolerances import CLARABEL_REDUCED_TOL, CLARABEL_TOL

__all__ = ["ClarabelSolver"]

#: Default iteration limit (Clarabel's own default; an interior point needs ~10-30 here).
CLARABEL_MAX_ITER = 200


def _status_map() -> dict[object, Status]:
    """``clarabel.SolverStatus`` -> our status; anything not listed (insufficient progress,
    numerical error, unsolved, callback) is ERROR."""
    from clarabel import SolverStatus as S

    return {
        S.Solved: Status.OK,
        S.AlmostSolved: Status.INACCURATE,
        S.PrimalInfeasible: Status.INFEASIBLE,
        S.DualInfeasible: Status.INFEASIBLE,
        S.AlmostPrimalInfeasible: Status.INFEASIBLE,
        S.AlmostDualInfeasible: Status.INFEASIBLE,
        S.MaxIterations: Status.TIME_LIMIT,
        S.MaxTime: Status.TIME_LIMIT,
    }


class ClarabelSolver(QPSolver):
    """Clarabel with in-place updates.

    Parameters
    ----------
    tol : float
        tol_gap_abs = tol_gap_rel = tol_feas [-].
    max_iter : int
        Iteration limit.
    reduced_tol : float
        The reduced tolerances "almost solved" (our INACCURATE) is judged against [-].
    """

    name = "clarabel"

    def __init__(
        self,
        tol: float = CLARABEL_TOL,
        max_iter: int = CLARABEL_MAX_ITER,
        reduced_tol: float = CLARABEL_REDUCED_TOL,
    ) -> None:
        import clarabel

        self._clarabel = clarabel
        self._status = _status_map()
        self.tol, self.max_iter, self.reduced_tol = tol, max_iter, reduced_tol

    @staticmethod
    def _rows(lower: np.ndarray, upper: np.ndarray):
        """Conic rows: equalities (zero cone), then upper and lower bounds (nonnegative)."""
        eq = np.flatnonzero(lower == upper)
        up = np.flatnonzero((lower != upper) & np.isfinite(upper))
        lo = np.flatnonzero((lower != upper) & np.isfinite(lower))
        return eq, up, lo

    def _stack(self, A, lower, upper):
        eq, up, lo = self.rows
        mat = np.vstack((A[eq], A[up], -A[lo]))
        b = np.concatenate((upper[eq], upper[up], -lower[lo]))
        return mat, b

    def _settings(self):
        settings = self._clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        settings.tol_gap_abs = settings.tol_gap_rel = self.tol
        settings.tol_feas = self.tol
        settings.reduced_tol_gap_abs = settings.reduced_tol_gap_rel = self.reduced_tol
        settings.reduced_tol_feas = self.reduced_tol
        settings.max_iter = self.max_iter
        return settings

    def setup(self, H, f, A, lower, upper, pattern=None) -> None:
        cl = self._clarabel
        A = np.asarray(A, dtype=float)
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        self.rows = self._rows(lower, upper)
        self.lower, self.upper = lower.copy(), upper.copy()
        self.A = A.copy()
        mat, b = self._stack(A, lower, upper)
        base = (A != 0) if pattern is None else np.asarray(pattern, dtype=bool)
        eq, up, lo = self.rows
        mask = np.vstack((base[eq], base[up], base[lo]))
        self.P, self.p_idx = upper_triangle(H)
        self.Am, self.a_idx = csc_with_pattern(mat, mask)
        cones = []
        if len(eq):
            cones.append(cl.ZeroConeT(len(eq)))
        if len(up) + len(lo):
            cones.append(cl.NonnegativeConeT(len(up) + len(lo)))
        self.solver = cl.DefaultSolver(
            self.P, np.array(f, dtype=float), self.Am, b, cones, self._settings()
        )

    def update(self, H=None, f=None, A=None, lower=None, upper=None) -> None:
        kw = {}
        if H is not None:
            kw["P"] = np.triu(np.asarray(H, dtype=float)).ravel()[self.p_idx]
        if f is not None:
            kw["q"] = np.array(f, dtype=float)
        if A is not None:
            self.A[...] = A
        if lower is not None:
            self.lower[...] = lower
        if upper is not None:
            self.upper[...] = upper
        if A is not None or lower is not None or upper is not None:
            mat, b = self._stack(self.A, self.lower, self.upper)
            if A is not None:
                kw["A"] = mat.ravel()[self.a_idx]
            kw["b"] = b
        if kw:
            self.solver.update(**kw)

    def solve(self) -> QPSolution:
        start = time.perf_counter()
        sol = self.solver.solve()
        elapsed = time.perf_counter() - start
        status = self._status.get(sol.status, Status.ERROR)
        x = np.asarray(sol.x, dtype=float)
        if status in (Status.OK, Status.INACCURATE) and not finite(x):
            status = Status.ERROR
        return QPSolution(x, status, int(sol.iterations), elapsed)
