"""Persistent QP solvers behind one small interface (daqp, osqp, clarabel).

Problem form (OSQP's): minimize 1/2 x^T H x + f^T x subject to l <= A x <= u, with
l_i = u_i for equality rows and +-inf for absent bounds. A solver is set up once for a fixed
size and sparsity pattern, then :meth:`QPSolver.update` writes new values in place and
:meth:`QPSolver.solve` solves warm. Statuses are mapped onto :class:`~controllers.interface.Status`.

Tolerances (strict by default, DESIGN.md section 5): OSQP runs with eps_abs = eps_rel = 1e-9,
polishing and warm start (its default 1e-3 gives newton-sized force errors here); Clarabel with
tol 1e-10 and "almost solved" judged at 1e-6 (its default 1e-4 would pass
newton-sized errors); daqp is an exact active-set method (primal_tol 1e-9).
OSQP 1.x writes into the matrices passed to ``setup`` on later updates, so copies are passed.
"""

from __future__ import annotations

import importlib.util
import math
import time
from abc import ABC, abstractmethod
from typing import Any, ClassVar, NamedTuple

import numpy as np
import scipy.sparse as sp

from controllers.errors import BackendUnavailable, UnknownBackend
from controllers.interface import Status

__all__ = ["SOLVERS", "DaqpBoxSolver", "QPSolution", "QPSolver", "make_solver"]

INF = 1e30  # what "no bound" becomes for daqp


class QPSolution(NamedTuple):
    """Result of one solve: primal x, status, iterations, solve time [s], duals (if any)."""

    x: np.ndarray
    status: Status
    iterations: int
    solve_time_s: float
    duals: np.ndarray | None = None


class QPSolver(ABC):
    """A persistent QP solver for problems of one size and sparsity pattern."""

    name: str

    @abstractmethod
    def setup(
        self,
        H: np.ndarray,
        f: np.ndarray,
        A: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        pattern: np.ndarray | None = None,
    ) -> None:
        """Allocate the solver. ``pattern`` (bool, like A) marks entries that may ever be
        nonzero; by default the nonzeros of ``A``. H keeps its initial pattern."""

    @abstractmethod
    def update(
        self,
        H: np.ndarray | None = None,
        f: np.ndarray | None = None,
        A: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
    ) -> None:
        """Write new values (same size and pattern)."""

    @abstractmethod
    def solve(self) -> QPSolution:
        """Solve the current problem (warm-started from the previous solution)."""


def _contiguous(a: object) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous


def _finite(v: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(v)))


class DaqpSolver(QPSolver):
    """daqp's dense active-set solver with a persistent ``daqp.Model`` (fast for small QPs)."""

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9, iter_limit: int = 1000) -> None:
        import daqp

        self._daqp = daqp
        self.settings = {"primal_tol": primal_tol, "iter_limit": iter_limit}

    def _bounds(self, lower: np.ndarray, upper: np.ndarray):
        lo = np.where(np.isfinite(lower), lower, -INF)
        up = np.where(np.isfinite(upper), upper, INF)
        sense = np.where(lower == upper, 5, 0).astype(np.int32)  # 5: equality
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
            raise ValueError(f"daqp setup failed with exit flag {exitflag}")
        for key, value in self.settings.items():
            self.model.settings = {key: value}
        self._fresh = True

    def update(self, H=None, f=None, A=None, lower=None, upper=None) -> None:
        kw = {}
        if H is not None:
            if H is not self.H:
                self.H[...] = H
            kw["H"] = self.H
        if f is not None:
            if f is not self.f:
                self.f[...] = f
            kw["f"] = self.f
        if A is not None:
            if A is not self.A:
                self.A[...] = A
            kw["A"] = self.A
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

    # daqp exit flags: 1 optimal, 2 soft optimal, -1 infeasible, -2 cycling, -3 unbounded,
    # -4 iteration limit, -5 nonconvex, -6 overdetermined initial set, -7 time limit
    _STATUS: ClassVar[dict[int, Status]] = {
        1: Status.OK,
        2: Status.OK,
        -1: Status.INFEASIBLE,
        -4: Status.TIME_LIMIT,
        -7: Status.TIME_LIMIT,
    }

    def solve(self) -> QPSolution:
        start = time.perf_counter()
        x, _fval, exitflag, info = self.model.solve()
        elapsed = time.perf_counter() - start
        status = self._STATUS.get(exitflag, Status.ERROR)
        if status is Status.OK and not math.isfinite(sum(x.tolist())):
            status = Status.ERROR
        return QPSolution(x, status, info["iterations"], elapsed, info["lam"])


def _csc_with_pattern(values: np.ndarray, mask: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """CSC matrix of the ``mask`` entries of ``values`` (explicit zeros kept) and, for
    updates, the flat indices into ``values`` of its ``data`` in CSC order."""
    cols, rows = np.nonzero(mask.T)  # column-major: sorted by column, then row
    indptr = np.concatenate(([0], np.cumsum(np.bincount(cols, minlength=mask.shape[1]))))
    data = np.asarray(values, dtype=float)[rows, cols]
    mat = sp.csc_matrix((data, rows, indptr), shape=mask.shape)
    return mat, np.ravel_multi_index((rows, cols), mask.shape)


class OsqpSolver(QPSolver):
    """OSQP (ADMM) with persistent workspace, tight tolerances, polishing and warm start."""

    name = "osqp"

    def __init__(
        self,
        eps_abs: float = 1e-9,
        eps_rel: float = 1e-9,
        max_iter: int = 20000,
        polish: bool = True,
    ) -> None:
        import osqp

        self._osqp = osqp
        self.settings = {
            "eps_abs": eps_abs,
            "eps_rel": eps_rel,
            "max_iter": max_iter,
            "polishing": polish,
            "warm_starting": True,
            "verbose": False,
        }

    def setup(self, H, f, A, lower, upper, pattern=None) -> None:
        H = np.asarray(H, dtype=float)
        A = np.asarray(A, dtype=float)
        hmask = np.triu(H != 0) | np.eye(H.shape[0], dtype=bool)
        amask = (A != 0) if pattern is None else np.asarray(pattern, dtype=bool)
        self.P, self.p_idx = _csc_with_pattern(np.triu(H), hmask)
        self.Am, self.a_idx = _csc_with_pattern(A, amask)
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
        name = str(res.info.status).lower()
        if "inaccurate" in name:
            status = Status.INACCURATE
        elif name == "solved":
            status = Status.OK
        elif "infeasible" in name:
            status = Status.INFEASIBLE
        elif "maximum iterations" in name or "time limit" in name:
            status = Status.TIME_LIMIT
        else:
            status = Status.ERROR
        x = np.asarray(res.x, dtype=float)
        if status in (Status.OK, Status.INACCURATE) and not _finite(x):
            status = Status.ERROR
        if not (_finite(x) and _finite(res.y)):
            # never warm-start the next solve from a non-finite iterate
            self.solver.warm_start(x=np.zeros(len(x)), y=np.zeros(len(res.y)))
        return QPSolution(x, status, int(res.info.iter), elapsed, np.asarray(res.y))


class ClarabelSolver(QPSolver):
    """Clarabel (interior point) with in-place data updates (presolve off, zeros kept)."""

    name = "clarabel"

    def __init__(self, tol: float = 1e-10, max_iter: int = 200, reduced_tol: float = 1e-6) -> None:
        import clarabel

        self._clarabel = clarabel
        self.tol, self.max_iter, self.reduced_tol = tol, max_iter, reduced_tol

    def _rows(self, A: np.ndarray, lower: np.ndarray, upper: np.ndarray):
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

    def setup(self, H, f, A, lower, upper, pattern=None) -> None:
        cl = self._clarabel
        A = np.asarray(A, dtype=float)
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        self.rows = self._rows(A, lower, upper)
        self.lower, self.upper = lower.copy(), upper.copy()
        self.A = A.copy()
        mat, b = self._stack(A, lower, upper)
        base = (A != 0) if pattern is None else np.asarray(pattern, dtype=bool)
        eq, up, lo = self.rows
        mask = np.vstack((base[eq], base[up], base[lo]))
        H = np.asarray(H, dtype=float)
        hmask = np.triu(H != 0) | np.eye(H.shape[0], dtype=bool)
        self.P, self.p_idx = _csc_with_pattern(np.triu(H), hmask)
        self.Am, self.a_idx = _csc_with_pattern(mat, mask)
        settings = cl.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        settings.tol_gap_abs = settings.tol_gap_rel = self.tol
        settings.tol_feas = self.tol
        # "almost solved" is judged against the reduced tolerances: keep them strict too
        settings.reduced_tol_gap_abs = settings.reduced_tol_gap_rel = self.reduced_tol
        settings.reduced_tol_feas = self.reduced_tol
        settings.max_iter = self.max_iter
        cones = []
        if len(eq):
            cones.append(cl.ZeroConeT(len(eq)))
        if len(up) + len(lo):
            cones.append(cl.NonnegativeConeT(len(up) + len(lo)))
        self.solver = cl.DefaultSolver(
            self.P, np.array(f, dtype=float), self.Am, b, cones, settings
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
        name = str(sol.status)
        if name.endswith("AlmostSolved"):
            status = Status.INACCURATE
        elif name.endswith("Solved"):
            status = Status.OK
        elif "Infeasible" in name:
            status = Status.INFEASIBLE
        elif "MaxIterations" in name or "MaxTime" in name:
            status = Status.TIME_LIMIT
        else:
            status = Status.ERROR
        x = np.asarray(sol.x, dtype=float)
        if status in (Status.OK, Status.INACCURATE) and not _finite(x):
            status = Status.ERROR
        return QPSolution(x, status, int(sol.iterations), elapsed, None)


class DaqpBoxSolver:
    """Bound-constrained QP  min 1/2 w^T H w + f^T w  s.t. w >= lower, for a dense H that
    changes every solve (the MPC in cone coordinates), built on daqp.

    daqp refactorizes H in its own (unblocked) dense code on every ``update(H=...)``, ~8 ms at
    n = 200 here. Instead: (1) factor H = L L^T with LAPACK (dpotrf) and take the
    unconstrained minimizer; if it satisfies the bounds it is the QP optimum (KKT with no
    active bound) and daqp is not called; (2) otherwise hand daqp the equivalent least-
    distance problem min 1/2 |z|^2 + (L^{-1} f)^T z s.t. L^{-T} z >= lower (w = L^{-T} z),
    with a persistent model whose Hessian (I) never changes, warm-started from its previous
    working set.
    """

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9, iter_limit: int = 1000) -> None:
        import daqp
        from scipy.linalg import lapack

        self._daqp, self._lapack = daqp, lapack
        self.settings = {"primal_tol": primal_tol, "iter_limit": iter_limit}
        self.model: Any = None  # a daqp.Model once the first LDP is set up
        self.active: np.ndarray | None = None

    def solve(
        self,
        H: np.ndarray,
        f: np.ndarray,
        lower: np.ndarray,
        guess: np.ndarray | None = None,
    ) -> tuple[QPSolution, str]:
        """Solve; returns the solution and the path taken: ``unconstrained`` (no bound
        active), ``warm`` (the guessed active set ``guess`` verified by the KKT conditions)
        or ``ldp`` (daqp). The active set of the result is kept in :attr:`active`."""
        start = time.perf_counter()
        lp = self._lapack
        tol = self.settings["primal_tol"]
        lower = np.asarray(lower, dtype=float)
        chol, info = lp.dpotrf(H, lower=1, clean=1)
        if info != 0:
            nan = np.full(len(f), np.nan)
            return QPSolution(nan, Status.ERROR, 0, time.perf_counter() - start), "factorization"
        x, _ = lp.dpotrs(chol, -f, lower=1)
        if np.all(x >= lower - tol):
            self.active = np.zeros(len(f), dtype=bool)
            return QPSolution(x, Status.OK, 0, time.perf_counter() - start), "unconstrained"
        if guess is not None and guess.any():
            x = self._verify(H, f, lower, guess, tol)
            if x is not None:
                self.active = guess.copy()
                return QPSolution(x, Status.OK, 0, time.perf_counter() - start), "warm"
        linv, _ = lp.dtrtri(chol, lower=1)
        a = np.ascontiguousarray(linv.T)  # w = L^{-T} z
        q = linv @ f
        n = len(f)
        up = np.full(n, INF)
        if self.model is None:
            self.model = self._daqp.Model()
            self.model.setup(np.eye(n), q, a, up, lower.copy(), np.zeros(n, dtype=np.int32))
            for key, value in self.settings.items():
                self.model.settings = {key: value}
        else:
            self.model.update(f=q, A=a, bupper=up, blower=lower.copy())
        z, _fval, exitflag, info = self.model.solve()
        status = DaqpSolver._STATUS.get(exitflag, Status.ERROR)
        w = a @ z
        if status is Status.OK and not _finite(w):
            status = Status.ERROR
        self.active = np.asarray(info["lam"]) != 0
        return QPSolution(w, status, info["iterations"], time.perf_counter() - start), "ldp"

    def _verify(self, H, f, lower, active, tol) -> np.ndarray | None:
        """The minimizer with ``active`` bounds held at ``lower`` if it satisfies the KKT
        conditions of the bound-constrained QP (free part feasible, active multipliers
        H x + f >= 0), else None."""
        free = ~active
        x = lower.copy()
        rhs = -f[free] - H[np.ix_(free, active)] @ lower[active]
        chol, info = self._lapack.dpotrf(H[np.ix_(free, free)], lower=1, clean=1)
        if info != 0:
            return None
        x[free], _ = self._lapack.dpotrs(chol, rhs, lower=1)
        grad = H @ x + f
        scale = 1.0 + float(np.abs(f).max())
        if np.all(x[free] >= lower[free] - tol) and np.all(grad[active] >= -tol * scale):
            return x
        return None


#: Solver name -> (class, importable module, extra that provides it).
SOLVERS: dict[str, tuple[type[QPSolver], str, str]] = {
    "daqp": (DaqpSolver, "daqp", "qp"),
    "osqp": (OsqpSolver, "osqp", "qp"),
    "clarabel": (ClarabelSolver, "clarabel", "qp"),
}


def make_solver(name: str, **settings) -> QPSolver:
    """Build solver ``name``; unknown names get a suggestion, missing packages the extra."""
    import difflib

    if name not in SOLVERS:
        close = difflib.get_close_matches(str(name), list(SOLVERS), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownBackend(f"unknown solver {name!r}{hint} (allowed: {', '.join(SOLVERS)})")
    cls, module, extra = SOLVERS[name]
    if importlib.util.find_spec(module) is None:
        raise BackendUnavailable(
            f"solver {name!r} needs {module}: pip install 'anchoring-study[{extra}]'"
        )
    return cls(**settings)
