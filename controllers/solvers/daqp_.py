"""daqp adapters: the dense active-set solver with a persistent ``daqp.Model`` (fast for the
small pointwise QP), and the bound-constrained solver of the MPC in cone coordinates (with
the actuator limits as block-diagonal rows).

Status map keyed on daqp's exit flags (``EXIT_*`` of daqp's ``constants.h``; the Python
package exports no enum).
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import numpy as np

from controllers.errors import SolverError
from controllers.interface import Status
from controllers.solvers.base import QPSolution, QPSolver, finite
from controllers.tolerances import DAQP_PRIMAL_TOL

__all__ = ["BlockRows", "DaqpBoxSolver", "DaqpSolver"]

#: What "no bound" becomes for daqp (its DAQP_INF).
DAQP_INF = 1e30
#: Default iteration limit (daqp's own DEFAULT_ITER_LIMIT).
DAQP_ITER_LIMIT = 1000
#: daqp's ``sense`` code of an equality row.
_EQUALITY = 5

# daqp exit flags (constants.h)
EXIT_OPTIMAL = 1
EXIT_SOFT_OPTIMAL = 2
EXIT_INFEASIBLE = -1
EXIT_CYCLE = -2
EXIT_UNBOUNDED = -3
EXIT_ITERLIMIT = -4
EXIT_NONCONVEX = -5
EXIT_OVERDETERMINED_INITIAL = -6
EXIT_TIMELIMIT = -7

#: Exit flag -> our status; a flag not listed (cycling, unbounded, nonconvex, ...) is ERROR.
STATUS: dict[int, Status] = {
    EXIT_OPTIMAL: Status.OK,
    EXIT_SOFT_OPTIMAL: Status.OK,
    EXIT_INFEASIBLE: Status.INFEASIBLE,
    EXIT_ITERLIMIT: Status.TIME_LIMIT,
    EXIT_TIMELIMIT: Status.TIME_LIMIT,
}


def _settings(model: Any, primal_tol: float, max_iter: int) -> None:
    """Write the settings onto a daqp.Model (one key per call, as daqp's setter wants)."""
    for key, value in (("primal_tol", primal_tol), ("iter_limit", max_iter)):
        model.settings = {key: value}


def _contiguous(a: object) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous


class DaqpSolver(QPSolver):
    """daqp's dense active-set solver with a persistent ``daqp.Model``.

    Parameters
    ----------
    primal_tol : float
        Primal feasibility tolerance [problem units].
    max_iter : int
        Iteration limit (daqp's ``iter_limit``).
    """

    name = "daqp"

    def __init__(self, primal_tol: float = DAQP_PRIMAL_TOL, max_iter: int = DAQP_ITER_LIMIT):
        import daqp

        self._daqp = daqp
        self.primal_tol, self.max_iter = primal_tol, max_iter

    @staticmethod
    def _bounds(lower: np.ndarray, upper: np.ndarray):
        lo = np.where(np.isfinite(lower), lower, -DAQP_INF)
        up = np.where(np.isfinite(upper), upper, DAQP_INF)
        sense = np.where(lower == upper, _EQUALITY, 0).astype(np.int32)
        return lo, up, sense

    def setup(self, H, f, A, lower, upper, pattern=None) -> None:
        self.model = self._daqp.Model()
        lo, up, self.sense = self._bounds(lower, upper)
        # keep the caller's arrays when they fit (callers that update in place pass them back)
        self.A = A if _contiguous(A) else np.array(A, dtype=float, order="C")
        self.H = H if _contiguous(H) else np.array(H, dtype=float, order="C")
        self.f = f if _contiguous(f) else np.array(f, dtype=float)
        self.lo, self.up = lo, up
        flag = self.model.setup(self.H, self.f, self.A, self.up, self.lo, self.sense)
        exitflag = flag[0] if isinstance(flag, tuple) else flag
        if exitflag < 0:
            raise SolverError(f"daqp setup failed with exit flag {exitflag}")
        _settings(self.model, self.primal_tol, self.max_iter)

    def update(self, H=None, f=None, A=None, lower=None, upper=None) -> None:
        kw = {}
        for key, new, own in (("H", H, self.H), ("f", f, self.f), ("A", A, self.A)):
            if new is not None:
                if new is not own:
                    own[...] = new
                kw[key] = own
        if lower is not None or upper is not None:
            lo, up, _ = self._bounds(
                lower if lower is not None else self.lo, upper if upper is not None else self.up
            )
            self.lo[...] = lo
            self.up[...] = up
            kw["bupper"] = self.up
            kw["blower"] = self.lo
            kw["sense"] = self.sense
        if kw:
            self.model.update(**kw)

    def solve(self) -> QPSolution:
        start = time.perf_counter()
        x, _fval, exitflag, info = self.model.solve()
        elapsed = time.perf_counter() - start
        status = STATUS.get(exitflag, Status.ERROR)
        if status is Status.OK and not math.isfinite(sum(x.tolist())):
            status = Status.ERROR
        return QPSolution(x, status, info["iterations"], elapsed)


class BlockRows(NamedTuple):
    """General rows ``lower <= C w <= upper`` with a block-diagonal C: block k (r x b) acts on
    the k-th chunk w[k b : (k + 1) b] of the decision vector (e.g. the joint efforts
    tau_k = W_k^T Upsilon_k of one MPC stage).

    Attributes
    ----------
    blocks : ndarray, shape (N, r, b)
        The diagonal blocks of C.
    lower, upper : ndarray, shape (N r,)
        Row bounds (+-inf where absent) [row units].
    """

    blocks: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def apply(self, w: np.ndarray) -> np.ndarray:
        """C w, shape (N r,)."""
        n, _, b = self.blocks.shape
        return (self.blocks @ w.reshape(n, b, 1)).ravel()

    def feasible(self, w: np.ndarray, tol: float) -> bool:
        """Whether every row of C w is within its bounds up to ``tol``."""
        c = self.apply(w)
        return bool(np.all(c >= self.lower - tol) and np.all(c <= self.upper + tol))

    def dense(self) -> np.ndarray:
        """C as a dense (N r, N b) matrix (for the general solvers)."""
        n, r, b = self.blocks.shape
        out = np.zeros((n, r, n, b))
        out[np.arange(n), :, np.arange(n), :] = self.blocks
        return out.reshape(n * r, n * b)

    def pattern(self) -> np.ndarray:
        """Entries of :meth:`dense` that may ever be nonzero (every block entry)."""
        n, r, b = self.blocks.shape
        return np.kron(np.eye(n, dtype=bool), np.ones((r, b), dtype=bool))


def _roll(
    a: np.ndarray, lower: np.ndarray, upper: np.ndarray, stages: int, rotation: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows (and their bounds) in ``stages`` equal blocks, block k moved to block
    (k + rotation) mod stages; C-contiguous."""
    if rotation % stages == 0:
        return np.ascontiguousarray(a), lower, upper
    n = a.shape[1]
    a = np.roll(a.reshape(stages, -1, n), rotation, axis=0).reshape(-1, n)
    lower = np.roll(lower.reshape(stages, -1), rotation, axis=0).ravel()
    upper = np.roll(upper.reshape(stages, -1), rotation, axis=0).ravel()
    return a, lower, upper


class DaqpBoxSolver:
    """The QP  min 1/2 w^T H w + f^T w  s.t. w >= lower and optional block-diagonal rows
    ``rows.lower <= C w <= rows.upper`` (:class:`BlockRows`), for a dense H that changes
    every solve (the MPC in cone coordinates, with the actuator limits as rows), built on daqp.

    daqp refactorizes H in its own (unblocked) dense code on every ``update(H=...)``, ~8 ms at
    n = 200 here. Instead: (1) factor H = L L^T with LAPACK (dpotrf) and take the
    unconstrained minimizer; if it satisfies the bounds and the rows (to ``primal_tol``) it is
    the QP optimum (KKT with no active constraint) and daqp is not called; (2) otherwise daqp
    solves the equivalent least-distance problem min 1/2 |z|^2 + (L^{-1} f)^T z s.t.
    L^{-T} z >= lower, rows.lower <= C L^{-T} z <= rows.upper (w = L^{-T} z), with a
    persistent model whose Hessian (I) never changes. C L^{-T} is formed block row by block
    row (N r b n flops, 8e4 for the MPC at N = 100), never as a dense product.

    Parameters
    ----------
    primal_tol : float
        Primal feasibility tolerance [problem units], also of the check (1).
    max_iter : int
        daqp's iteration limit.
    """

    name = "daqp"

    def __init__(self, primal_tol: float = DAQP_PRIMAL_TOL, max_iter: int = DAQP_ITER_LIMIT):
        import daqp
        from scipy.linalg import lapack

        self._daqp, self._lapack = daqp, lapack
        self.primal_tol, self.max_iter = primal_tol, max_iter
        self.model: Any = None  # a daqp.Model once the first LDP is set up

    def solve(
        self,
        H: np.ndarray,
        f: np.ndarray,
        lower: np.ndarray,
        rows: BlockRows | None = None,
        stages: int = 1,
        rotation: int = 0,
    ) -> tuple[QPSolution, str]:
        """Solve; returns the solution and the path taken: ``unconstrained`` (no bound or row
        active) or ``ldp`` (daqp).

        ``stages`` and ``rotation``: the decision vector is ``stages`` equal chunks (the
        horizon's stages, as the rows' blocks), and the LDP's constraints are ordered with
        the stage blocks rolled by ``rotation`` (a horizon that starts ``rotation`` stages
        later keeps each absolute stage's constraints at the same index). daqp starts from
        its last working set, so aligned indices carry the active set of the previous plan
        over to the shifted one instead of a misaligned guess."""
        start = time.perf_counter()
        lp = self._lapack
        tol = self.primal_tol
        lower = np.asarray(lower, dtype=float)
        chol, info = lp.dpotrf(H, lower=1, clean=1)
        if info != 0:
            nan = np.full(len(f), np.nan)
            return QPSolution(nan, Status.ERROR, 0, time.perf_counter() - start), "factorization"
        x, _ = lp.dpotrs(chol, -f, lower=1)
        if np.all(x >= lower - tol) and (rows is None or rows.feasible(x, tol)):
            return QPSolution(x, Status.OK, 0, time.perf_counter() - start), "unconstrained"
        linv, _ = lp.dtrtri(chol, lower=1)
        linv_t = linv.T  # w = L^{-T} z
        q = linv @ f
        n = len(f)
        lo = np.where(np.isfinite(lower), lower, -DAQP_INF)
        up = np.full(n, DAQP_INF)
        a, lo, up = _roll(linv_t, lo, up, stages, rotation)
        if rows is not None:
            nb, r, b = rows.blocks.shape
            a_rows = (rows.blocks @ linv_t.reshape(nb, b, n)).reshape(nb * r, n)
            lo_r = np.where(np.isfinite(rows.lower), rows.lower, -DAQP_INF)
            up_r = np.where(np.isfinite(rows.upper), rows.upper, DAQP_INF)
            a_rows, lo_r, up_r = _roll(a_rows, lo_r, up_r, nb, rotation)
            a = np.vstack((a, a_rows))
            lo = np.concatenate((lo, lo_r))
            up = np.concatenate((up, up_r))
        if self.model is None:
            self.model = self._daqp.Model()
            self.model.setup(np.eye(n), q, a, up, lo, np.zeros(len(lo), dtype=np.int32))
            _settings(self.model, self.primal_tol, self.max_iter)
        else:
            self.model.update(f=q, A=a, bupper=up, blower=lo)
        z, _fval, exitflag, info = self.model.solve()
        status = STATUS.get(exitflag, Status.ERROR)
        w = linv_t @ z
        if status is Status.OK and not finite(w):
            status = Status.ERROR
        return QPSolution(w, status, info["iterations"], time.perf_counter() - start), "ldp"
