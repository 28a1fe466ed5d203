"""Active-set method over the stage input rows, on top of the Riccati recursion.

Solves the :class:`~controllers.solvers.riccati.StageQP` exactly: every iterate solves the
equality-constrained problem (EQP) of a working set W of rows by one O(N) Riccati pass
(:func:`~controllers.solvers.riccati.eqp_kernel`, the working rows as stage equalities).
A few primal-dual guesses of W, then the primal active-set method of Nocedal and Wright
(Numerical Optimization, 2nd ed., Alg. 16.3), all in one compiled call:

1. **Check** (the common case): the EQP of the warm working set (the previous solve's final
   set, shifted with the horizon; empty on a first solve, so the unconstrained Riccati
   solution). If it meets every row (to :data:`PRIMAL_TOL`) and the multipliers of W are
   >= 0 (to :data:`DUAL_RTOL`), it is the QP's optimum (KKT) and one pass was all.
2. **Guesses**: otherwise up to :data:`GUESS_SWEEPS` primal-dual updates of W (drop the
   rows with negative multipliers, add each stage's most violated row; an EQP pass each),
   each checked like step 1: many stages' rows change between re-plans, which the primal
   method below would find one row per pass.
3. **Feasible start**: if no guess was optimal, stage by stage (the rows of different stages are
   independent, so feasibility is stage-wise): a stage whose EQP input meets its rows keeps
   it and its working rows; any other stage starts on the segment from a known feasible
   input of that stage (the previous solution's, shifted, if it meets the new rows, else the
   caller's ``anchor``) toward the EQP input, as far as its rows allow, with the rows active
   there (an independent subset) as its working rows.
4. **Iterate**: solve the EQP of W; step from the iterate toward its solution as far as the
   rows outside W allow (ratio test); a blocking row joins W. After a full step the iterate
   is the EQP optimum: if every multiplier of W is >= 0 it is the QP's optimum, else the
   row with the most negative multiplier leaves W.

Termination: each step lowers the cost or (a zero step) changes W, and a working set does
not repeat while the cost decreases; the QP is strictly convex, so the method ends at its
unique optimum in finitely many iterations (cycling on degenerate zero steps is possible in
theory, hence the limit; the guesses of step 2 are bounded in number and only choose the
start). The iteration limit counts working-set changes (one per EQP solve after the
first); reaching it returns :data:`AS_ITERATION_LIMIT`
(``Status.TIME_LIMIT``), and a singular reduced Hessian, dependent working rows or an
infeasible anchor return failures (``Status.ERROR``): the MPC backend then falls back to
its previous plan.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from controllers.interface import Status
from controllers.solvers.riccati import (
    EQP_DEPENDENT_ROWS,
    EQP_OK,
    EQP_SINGULAR,
    FASTMATH,
    StageQP,
    Workspace,
    check_shapes,
    eqp_kernel,
    householder_qr,
    stage_flops,
)
from controllers.tolerances import DAQP_PRIMAL_TOL
from plants.kernels import njit_with

__all__ = [
    "AS_ANCHOR_INFEASIBLE",
    "AS_ITERATION_LIMIT",
    "DUAL_RTOL",
    "PRIMAL_TOL",
    "RiccatiActiveSet",
    "StageQPSolution",
    "default_iteration_limit",
    "prepare_kernels",
]

#: A row counts as met within this of its bound [row units: N or N m]: daqp's primal
#: tolerance, so the fast path and the dense QP judge feasibility alike.
PRIMAL_TOL = DAQP_PRIMAL_TOL
#: A working row's multiplier counts as >= 0 above -DUAL_RTOL (1 + max |nu|) [-]: the EQP's
#: multipliers carry the round-off of the recursion (~1e-13 relative); 1e-9 keeps a
#: multiplier that is zero in exact arithmetic from being taken as negative.
DUAL_RTOL = 1e-9
#: The ratio test ignores rows whose change along the step is below this times
#: |row| |step| [-]: a row dependent on the working rows of its stage changes by round-off
#: only, and must not block (it would make W dependent).
PIVOT_RTOL = 1e-10
#: Primal-dual working-set guesses (step 2) before the primal method: each drops the
#: working rows with negative multipliers and adds each stage's most violated row, then
#: solves the EQP; a guess that meets the KKT conditions is the optimum. The receding
#: horizon changes many stages' rows at once (a new tail, a turned leg), which the primal
#: method would take one row per pass; the guesses usually find the set in a few passes,
#: and the primal method, started from the last guess, guarantees the end.
GUESS_SWEEPS = 10
#: Leading entries of the kernel's tallies before the stage counts (iterations, EQP passes,
#: final working rows, nonzeros of A - I).
STATS_HEAD = 4
#: Codes of the active-set kernel beyond the EQP's (0 = optimal).
AS_ITERATION_LIMIT, AS_ANCHOR_INFEASIBLE = 3, 4
#: Kernel code -> status.
STATUS = {
    EQP_OK: Status.OK,
    EQP_SINGULAR: Status.ERROR,
    EQP_DEPENDENT_ROWS: Status.ERROR,
    AS_ITERATION_LIMIT: Status.TIME_LIMIT,
    AS_ANCHOR_INFEASIBLE: Status.ERROR,
}
#: Why an ERROR failed (the backend's fallback message; TIME_LIMIT says it all, as the QP
#: solvers' iteration limits do).
REASONS = {
    EQP_SINGULAR: "riccati: a reduced Hessian is not positive definite",
    EQP_DEPENDENT_ROWS: "riccati: dependent working rows",
    AS_ANCHOR_INFEASIBLE: "riccati: the anchor input violates its stage's rows",
}


def default_iteration_limit(stages: int, inputs: int) -> int:
    """Default iteration limit: 3 N m working-set changes. A vertex of the stage rows has at
    most N m independent active rows; the limit allows each to be added, dropped and added
    again, far above the few changes of a warm-started re-plan."""
    return 3 * stages * inputs


def prepare_kernels() -> float:
    """Run the kernels once on a two-stage problem with a binding row, so that numba
    compiles them (first run on a machine) or loads them from its disk cache (``cache=True``)
    before any timed solve; returns the wall time [s]. The problem has the dtypes and
    layouts every :class:`StageQP` has (float64, C order), so no later call recompiles."""
    begin = time.perf_counter()
    eye = np.eye(2)
    qp = StageQP(
        eye,
        eye,
        np.zeros(2),
        eye,
        eye,
        eye,
        np.ones((3, 2)),
        np.zeros((2, 2)),
        np.zeros(2),
        np.ones((2, 1, 2)),
        np.full((2, 1), -1.0),
    )
    RiccatiActiveSet().solve(qp, np.full((2, 2), -1.0), -1)
    return time.perf_counter() - begin


class StageQPSolution(NamedTuple):
    """Outcome of :meth:`RiccatiActiveSet.solve`.

    Attributes
    ----------
    u : ndarray, shape (N, m)
        Inputs (NaN on failure).
    y : ndarray, shape (N + 1, n)
        Their states.
    status : Status
        OK, TIME_LIMIT (iteration limit) or ERROR.
    iterations : int
        Working-set changes (0: the check of step 1 was the optimum).
    eqp_solves : int
        Riccati passes.
    active_rows : int
        Rows in the final working set.
    flops : int
        Floating-point operations of the solve (:func:`stage_flops` per stage and pass,
        plus 4 m per row and pass for the ratio test and the feasibility checks).
    solve_time_s : float
        Wall time of the solve [s].
    error : str
        Why it failed with ERROR ('' otherwise).
    """

    u: np.ndarray
    y: np.ndarray
    status: Status
    iterations: int
    eqp_solves: int
    active_rows: int
    flops: int
    solve_time_s: float
    error: str


class RiccatiActiveSet:
    """The warm-started primal active-set solver of the module docstring, for problems of one
    size (the workspace is kept; a new size starts cold).

    Parameters
    ----------
    max_iter : int
        Iteration limit (working-set changes); 0: :func:`default_iteration_limit`.
    """

    def __init__(self, max_iter: int = 0) -> None:
        self.max_iter = max_iter
        self.shape: tuple[int, ...] = ()
        self.active = np.zeros((0, 0), dtype=np.bool_)
        self.previous = np.zeros((0, 0))
        self.flop_table: dict[tuple[int, int, int], list[int]] = {}

    def _reserve(self, qp: StageQP) -> int:
        """The warm-start shift to use: -1 (cold, with a fresh workspace, an empty working
        set and no previous solution) when the problem's size changed."""
        nh, nc, m = qp.G.shape
        shape = (nh, nc, m, qp.A.shape[0])
        if shape == self.shape:
            return 0
        self.shape, self.work = shape, Workspace.of(qp).arrays
        self.active = np.zeros((nh, nc), dtype=np.bool_)
        self.previous = np.full((nh, m), np.nan)
        self.stats = np.zeros(STATS_HEAD + m + 1, dtype=np.int64)
        return -1

    def _flops(self, qp: StageQP, tallies: list[int]) -> int:
        """Floating-point operations of a solve from the kernel's tallies (``stats``)."""
        nh, nc, m = qp.G.shape
        n = len(qp.y0)
        key = (n, m, tallies[3])
        table = self.flop_table.get(key)
        if table is None:
            table = self.flop_table[key] = [stage_flops(n, m, f, key[2]) for f in range(m + 1)]
        stages = tallies[STATS_HEAD:]
        return sum(c * f for c, f in zip(stages, table)) + 4 * m * nh * nc * tallies[1]

    def solve(
        self, qp: StageQP, anchor: np.ndarray, shift: int, check: bool = True
    ) -> StageQPSolution:
        """Solve ``qp``, warm-started from the previous solve ``shift`` stages earlier.

        Parameters
        ----------
        qp : StageQP
            The problem.
        anchor : ndarray, shape (N, m)
            An input per stage known to meet its rows (the feasible start of step 3).
        shift : int
            Stages between the previous solve's first stage and this one's (>= N or < 0:
            no warm start; the working set and solution are shifted by it, the new tail
            stages repeating the last stage's rows and input, a push staying on its rows).
        check : bool
            Check the shapes and dtypes (:func:`~controllers.solvers.riccati.check_shapes`);
            False for a caller whose arrays were checked once (a problem filled in place).
        """
        begin = time.perf_counter()
        if check:
            check_shapes(qp, anchor=anchor)
        if self._reserve(qp) < 0:
            shift = -1
        nh, nc, m = qp.G.shape
        limit = self.max_iter or default_iteration_limit(nh, m)
        u = np.empty((nh, m))
        y = np.empty((nh + 1, len(qp.y0)))
        nu = np.empty((nh, nc))
        stats = self.stats
        code = active_set_kernel(
            *qp, self.active, self.previous, shift, anchor, limit, self.work, u, y, nu, stats
        )
        status = STATUS[code]
        if status is not Status.OK:
            self.shape = ()  # start cold next time
            u[:] = np.nan
        tallies = stats.tolist()
        return StageQPSolution(
            u,
            y,
            status,
            tallies[0],
            tallies[1],
            tallies[2],
            self._flops(qp, tallies),
            time.perf_counter() - begin,
            REASONS.get(code, ""),
        )


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _stage_feasible(g, h, k, x, tol):
    """Whether input x (m) meets every row of stage k to ``tol``."""
    nc, m = g.shape[1], g.shape[2]
    for i in range(nc):
        t = 0.0
        for j in range(m):
            t += g[k, i, j] * x[j]
        if t > h[k, i] + tol:
            return False
    return True


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _try_add(g, k, i, active, work):
    """Add row i of stage k to the working set if the stage has room (fewer than m rows)
    and the row is independent of the stage's working rows (their QR); returns whether."""
    nc, m = g.shape[1], g.shape[2]
    mat = np.empty((m, m))
    cnt = 0
    for o in range(nc):
        if active[k, o]:
            if cnt == m - 1:
                return False
            for j in range(m):
                mat[j, cnt] = g[k, o, j]
            cnt += 1
    for j in range(m):
        mat[j, cnt] = g[k, i, j]
    if householder_qr(mat, cnt + 1, work[0][k], work[1][k], np.empty((m, m)), np.empty(m)):
        active[k, i] = True
        return True
    return False


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _start_stage(g, h, k, target, base, active, work, tol, x):
    """Step 3 for stage k: the point of the segment base -> target furthest along that
    meets the rows (base meets them) into x (m), with the active rows there (an
    independent subset, by the QR check) as the stage's working rows."""
    nc, m = g.shape[1], g.shape[2]
    theta = 1.0
    for i in range(nc):
        gb, gd = 0.0, 0.0
        for j in range(m):
            gb += g[k, i, j] * base[j]
            gd += g[k, i, j] * (target[j] - base[j])
        if gd > 0.0 and gb + gd > h[k, i]:
            theta = min(theta, max(0.0, (h[k, i] - gb) / gd))
    for j in range(m):
        x[j] = base[j] + theta * (target[j] - base[j])
    for i in range(nc):
        active[k, i] = False
    for i in range(nc):
        t = 0.0
        for j in range(m):
            t += g[k, i, j] * x[j]
        if abs(t - h[k, i]) <= tol:
            _try_add(g, k, i, active, work)


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _guess(g, h, active, work, u, nu):
    """One primal-dual guess (step 2) at the EQP solution u with multipliers nu: drop every
    working row with a negative multiplier, add each stage's most violated row (if it fits,
    :func:`_try_add`). Returns the highest changed stage; if none, -1 when u meets the KKT
    conditions (no row violated, no multiplier negative: the optimum), else -2 (a violated
    row that does not fit: the guesses are stuck)."""
    nh, nc, m = g.shape
    big = 0.0
    for k in range(nh):
        for i in range(nc):
            if active[k, i]:
                big = max(big, abs(nu[k, i]))
    top, stuck = -1, False
    for k in range(nh):
        worst, wi = PRIMAL_TOL, -1
        for i in range(nc):
            if active[k, i]:
                if nu[k, i] < -DUAL_RTOL * (1.0 + big):
                    active[k, i] = False
                    top = k
                continue
            t = -h[k, i]
            for j in range(m):
                t += g[k, i, j] * u[k, j]
            if t > worst:
                worst, wi = t, i
        if wi >= 0:
            if _try_add(g, k, np.int64(wi), active, work):  # (not specialized on wi = -1)
                top = k
            else:
                stuck = True
    return -2 if top < 0 and stuck else top


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _count(counts, stats, top):
    """Tally one EQP pass over stages top..0: passes and the recomputed stages by free
    inputs (for the flop count)."""
    stats[1] += 1
    m = stats.shape[0] - STATS_HEAD - 1
    for k in range(top + 1):
        stats[STATS_HEAD + m - counts[k]] += 1


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _warm_start(active, previous, shift):
    """Shift the previous working set and solution by ``shift`` stages in place (the new
    tail repeats the last stage); no warm start (empty set, no solution: NaN) when shift < 0
    or >= N."""
    nh, nc = active.shape
    m = previous.shape[1]
    cold = not 0 <= shift < nh
    for k in range(nh):  # (element loops: an array assignment compiles a shape check)
        src = min(k + shift, nh - 1)
        for i in range(nc):
            active[k, i] = False if cold else active[src, i]
        for j in range(m):
            previous[k, j] = np.nan if cold else previous[src, j]


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _feasible_start(g, h, u, x, start, anchor, active, work):
    """Step 3 into x; returns the highest stage whose working rows changed (-1: none), or
    -2 when a stage's anchor violates its rows."""
    top = -1
    for k in range(u.shape[0]):
        for j in range(u.shape[1]):
            x[k, j] = u[k, j]
        if not _stage_feasible(g, h, k, u[k], PRIMAL_TOL):
            top = k
            if np.isfinite(start[k, 0]) and _stage_feasible(g, h, k, start[k], PRIMAL_TOL):
                base = start[k]
            elif _stage_feasible(g, h, k, anchor[k], PRIMAL_TOL):
                base = anchor[k]
            else:
                return -2
            _start_stage(g, h, k, u[k], base, active, work, PRIMAL_TOL, x[k])
    return top


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _primal_step(g, h, active, u, x, nu):
    """Step 4 after an EQP solve (u, nu): the ratio test from x toward u, x moved. Returns
    (stage, row, add): the blocking row to add (add True), the row with the most negative
    multiplier to drop (add False), or stage -1 at the optimum."""
    nh, nc, m = g.shape
    alpha, bk, bi = 1.0, -1, -1
    for k in range(nh):  # ratio test over the rows outside W
        pn = 0.0
        for j in range(m):
            pn = max(pn, abs(u[k, j] - x[k, j]))
        if pn == 0.0:
            continue
        for i in range(nc):
            if active[k, i]:
                continue
            gp, gx, gn = 0.0, 0.0, 0.0
            for j in range(m):
                gp += g[k, i, j] * (u[k, j] - x[k, j])
                gx += g[k, i, j] * x[k, j]
                gn += abs(g[k, i, j])
            if gp > PIVOT_RTOL * gn * pn:
                step = max(0.0, h[k, i] - gx) / gp
                if step < alpha:
                    alpha, bk, bi = step, k, i
    if bk >= 0:
        for k in range(nh):
            for j in range(m):
                x[k, j] += alpha * (u[k, j] - x[k, j])
        return bk, bi, True
    for k in range(nh):
        for j in range(m):
            x[k, j] = u[k, j]
    worst, wk, wi, big = 0.0, -1, -1, 0.0
    for k in range(nh):
        for i in range(nc):
            if active[k, i]:
                big = max(big, abs(nu[k, i]))
                if nu[k, i] < worst:
                    worst, wk, wi = nu[k, i], k, i
    if wk < 0 or worst >= -DUAL_RTOL * (1.0 + big):
        return -1, -1, False
    return wk, wi, False


@njit_with(fastmath=FASTMATH, error_model="numpy")
def active_set_kernel(
    a, b, c, qs, qt, rw, q, r, y0, g, h, active, previous, shift, anchor, limit, work, u, y,
    nu, stats
):  # fmt: skip
    """The method of the module docstring, warm-started from ``active`` and ``previous``
    (the last solve's working set and solution, shifted here by ``shift`` stages,
    :func:`_warm_start`); writes the solution into u, y (and the final multipliers into
    nu), the working set into ``active``, the solution into ``previous`` when optimal, and
    [iterations, EQP passes, final working rows, nonzeros of A - I, stages by free inputs
    0..m] into ``stats``; returns a code
    (0: optimal). One EQP call site (the kernel is compiled once into this function)."""
    nh, m = u.shape
    counts = work[7]
    for i in range(stats.shape[0]):
        stats[i] = 0
    for i in range(a.shape[0]):  # nonzeros of E = A - I (the flop count's)
        for j in range(a.shape[1]):
            stats[3] += (a[i, j] - 1.0 if i == j else a[i, j]) != 0.0
    _warm_start(active, previous, shift)
    x = np.empty((0, m))
    top, sweeps, primal = nh - 1, 0, False
    while True:
        if top >= 0:  # u: the EQP solution of the working set
            code = eqp_kernel(a, b, c, qs, qt, rw, q, r, y0, g, h, active, work, u, y, nu, top)
            if code != EQP_OK:
                return code
            _count(counts, stats, top)
            top = -1
        if not primal:
            if sweeps < GUESS_SWEEPS:  # the check of step 1, then the guesses of step 2
                top = _guess(g, h, active, work, u, nu)
                if top == -1:
                    break
            if top < 0:  # guesses stuck or spent: the feasible start of step 3
                primal, x = True, np.empty((nh, m))
                top = _feasible_start(g, h, u, x, previous, anchor, active, work)
                if top == -2:
                    return AS_ANCHOR_INFEASIBLE
                continue
            sweeps += 1
        else:
            bk, bi, add = _primal_step(g, h, active, u, x, nu)
            if bk < 0:
                break
            active[bk, bi] = add
            top = bk
        if stats[0] >= limit:
            return AS_ITERATION_LIMIT
        stats[0] += 1
    for k in range(nh):
        for j in range(m):
            previous[k, j] = u[k, j]
        for i in range(active.shape[1]):
            stats[2] += active[k, i]
    return EQP_OK
