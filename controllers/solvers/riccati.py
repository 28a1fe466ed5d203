"""Riccati recursion for stage-structured QPs with input constraints (the MPC fast path).

The problem (App. D's (43) *un-condensed*: states y_k kept, the horizon's stage structure
kept), for a horizon N, state size n and m inputs per stage:

    minimize   sum_{k<N} (1/2 y_k^T Q y_k + q_k^T y_k + 1/2 u_k^T R u_k + r_k^T u_k)
                 + 1/2 y_N^T P y_N + q_N^T y_N
    subject to y_0 given,  y_{k+1} = A y_k + B u_k + c  (c: the affine drift),
               G_k u_k <= h_k  (per-stage input rows; h = +inf: no row).

:func:`eqp_reference` (readable numpy) and :func:`eqp_compiled` (numba, explicit loops) solve
the *equality-constrained* problem (EQP) in which a working set of the rows holds with
equality, D_k u_k = d_k, and nothing else: the rows of stage k are eliminated stage-wise by
a null-space basis, u_k = ubar_k + Z_k v_k with D_k ubar_k = d_k and D_k Z_k = 0 (Householder
QR of D_k^T in the compiled kernel, SVD in the reference), and the reduced problem in v_k is
an ordinary LQ problem solved by the backward Riccati recursion (value function
V_k(y) = 1/2 y^T P_k y + p_k^T y):

    Hvv = Z^T R Z + (BZ)^T P_{k+1} BZ,   Hvy = (BZ)^T P_{k+1} A,
    gv  = Z^T (R ubar + r_k) + (BZ)^T w,   w = P_{k+1} (c + B ubar) + p_{k+1},
    v_k = K_k y_k + kff_k,  K_k = -Hvv^{-1} Hvy,  kff_k = -Hvv^{-1} gv,
    P_k = Q + A^T P_{k+1} A + Hvy^T K_k,   p_k = q_k + A^T w + Hvy^T kff_k,

then the forward pass from y_0. The multipliers of the working rows follow from stationarity
of the Lagrangian J + sum nu_k^T (G_k u_k - h_k): with the costate
lambda_{k+1} = P_{k+1} y_{k+1} + p_{k+1} (the gradient of the cost-to-go), the input
gradient g_k = R u_k + r_k + B^T lambda_{k+1} lies in the row space of D_k at the EQP's
optimum and D_k^T nu_k = -g_k. One EQP costs O(N (nnz(A) n + n^2 m)) flops
(:func:`stage_flops`), against O((N m)^3) for the dense factorization of the condensed QP.

The reduced Hessians Hvv must be positive definite (the QP strictly convex on the working
set's null space, the same condition as the condensed H > 0); a failed Cholesky, or dependent
working rows, returns a nonzero code (:data:`EQP_OK`, :data:`EQP_SINGULAR`,
:data:`EQP_DEPENDENT_ROWS`). Inputs are time-invariant (A, B, c, Q, R, P) with per-stage
linear terms, rows and bounds: App. D's linearization holds over the horizon.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from controllers.errors import ControllerError
from plants.kernels import njit_with

__all__ = [
    "EQP_DEPENDENT_ROWS",
    "EQP_OK",
    "EQP_SINGULAR",
    "EQPSolution",
    "StageQP",
    "Workspace",
    "check_shapes",
    "eqp_compiled",
    "eqp_kernel",
    "eqp_reference",
    "householder_qr",
    "stage_flops",
]

#: Return codes of the EQP solves.
EQP_OK, EQP_SINGULAR, EQP_DEPENDENT_ROWS = 0, 1, 2

#: numba fast-math flags of the kernels: reassociation and fused multiply-add only (sums
#: may vectorize; round-off stays ~eps per operation), not the NaN/inf assumptions (the
#: Cholesky's positivity test must see a NaN). The kernels also use numpy's error model
#: (a division by zero gives inf/NaN, caught by the tests on the result, instead of a
#: per-division check that raises).
FASTMATH = {"reassoc", "contract"}

#: Working rows of a stage count as dependent when a diagonal entry of the R factor of
#: their QR falls below this times the row's norm [-] (the rows of a stage are at most a few
#: physically distinct constraints, at angles far above 1e-10 rad).
DEPENDENT_RTOL = 1e-10


class StageQP(NamedTuple):
    """A stage-structured QP (module docstring).

    Attributes
    ----------
    A : ndarray, shape (n, n)
        State transition.
    B : ndarray, shape (n, m)
        Input matrix.
    c : ndarray, shape (n,)
        Affine drift per step.
    Q, P : ndarray, shape (n, n)
        Stage (k < N) and terminal state weights (symmetric PSD).
    R : ndarray, shape (m, m)
        Input weight (symmetric PSD).
    q : ndarray, shape (N + 1, n)
        Linear state terms q_0..q_N.
    r : ndarray, shape (N, m)
        Linear input terms.
    y0 : ndarray, shape (n,)
        Initial state.
    G : ndarray, shape (N, nc, m)
        Input rows per stage.
    h : ndarray, shape (N, nc)
        Their bounds (+inf: no row).
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    Q: np.ndarray
    P: np.ndarray
    R: np.ndarray
    q: np.ndarray
    r: np.ndarray
    y0: np.ndarray
    G: np.ndarray
    h: np.ndarray


class EQPSolution(NamedTuple):
    """The EQP of a working set: code (:data:`EQP_OK` or a failure), inputs u (N, m),
    states y (N + 1, n) and the multipliers nu (N, nc) of the working rows (0 elsewhere)."""

    code: int
    u: np.ndarray
    y: np.ndarray
    nu: np.ndarray


def check_shapes(qp: StageQP, **extra: np.ndarray) -> None:
    """Raise :class:`~controllers.errors.ControllerError` naming the first array of ``qp``
    (or of ``extra``, arrays of shape (N, m)) whose shape disagrees with N = len(qp.r),
    n = len(qp.y0), m = qp.B.shape[1], nc = qp.G.shape[1] (the kernels do not check
    indices), or that is not float64."""
    nh, m, n = qp.r.shape[0], qp.B.shape[1], len(qp.y0)
    nc = qp.G.shape[1] if qp.G.ndim == 3 else 0
    allowed = {
        "A": (n, n), "B": (n, m), "c": (n,), "Q": (n, n), "P": (n, n), "R": (m, m),
        "q": (nh + 1, n), "r": (nh, m), "y0": (n,), "G": (nh, nc, m), "h": (nh, nc),
    }  # fmt: skip
    arrays = {**qp._asdict(), **extra}
    allowed.update((name, (nh, m)) for name in extra)
    for name, shape in allowed.items():
        value = arrays[name]
        if value.shape != shape:
            raise ControllerError(f"{name} has shape {value.shape}; allowed: {shape}")
        if value.dtype != np.float64:
            raise ControllerError(f"{name} has dtype {value.dtype}; allowed: float64")


def stage_flops(n: int, m: int, free: int, nnz_e: int) -> int:
    """Floating-point operations the compiled kernel spends on one stage of one EQP pass,
    counted from its loops (a multiply-add is 2), with ``free`` = m - (working rows) reduced
    inputs and ``nnz_e`` nonzeros of E = A - I (the products with A run as the identity
    plus E). Backward: P A = P + P E (2 nnz n), P B Z and w (2 n^2 (free + 1) + n), Hvv
    (2 n free^2 + free^2), Hvy = (P B Z)^T A (2 nnz free), gv (2 n free + free), the
    Cholesky and its solves (free^3 / 3 + 2 free^2 (n + 1)), P_k = Q + A^T P A (n^2 +
    2 nnz n), its symmetric rank-free update (n (n + 1) (1 + free)), p_k (2 n + 2 nnz +
    2 n free); a stage with working rows also forms Z and ubar (2 m (n + m + free)
    (free + 1) + rows^2 + 2 m rows) and the QR of its rows (~4 m^3). Forward: the input
    (2 free (n + m)) and the state (2 n m + 2 nnz + 2 n); the multipliers of a stage with
    working rows (2 n^2 + 2 m (n + m) + m^2)."""
    rows = m - free
    backward = (
        2 * nnz_e * n
        + 2 * n * n * (free + 1)
        + n
        + 2 * n * free * free
        + free * free
        + 2 * nnz_e * free
        + 2 * n * free
        + free
        + free**3 // 3
        + 2 * free * free * (n + 1)
        + n * n
        + 2 * nnz_e * n
        + n * (n + 1) * (1 + free)
        + 2 * n
        + 2 * nnz_e
        + 2 * n * free
    )
    if rows:
        backward += 2 * m * (n + m + free) * (free + 1) + rows * rows + 2 * m * rows + 4 * m**3
    forward = 2 * free * (n + m) + 2 * n * m + 2 * nnz_e + 2 * n
    multipliers = (2 * n * n + 2 * m * (n + m) + m * m) if rows else 0
    return backward + forward + multipliers


# --------------------------------------------------------------------------- reference
def eqp_reference(qp: StageQP, active: np.ndarray) -> EQPSolution:
    """The EQP of the working set ``active`` (bool (N, nc)), readable numpy (module
    docstring); the compiled :func:`eqp_compiled` must agree with it to round-off."""
    nh, nc, m = qp.G.shape
    n = qp.A.shape[0]
    a, b, c = qp.A, qp.B, qp.c
    p_mat = np.empty((nh + 1, n, n))
    p_vec = np.empty((nh + 1, n))
    p_mat[nh], p_vec[nh] = qp.P, qp.q[nh]
    basis, offsets, gains, feeds = [], [], [], []
    for k in range(nh - 1, -1, -1):
        d_rows, d = qp.G[k][active[k]], qp.h[k][active[k]]
        if len(d) > m or (len(d) and np.linalg.matrix_rank(d_rows) < len(d)):
            return _failed(EQP_DEPENDENT_ROWS, qp)
        z = scipy.linalg.null_space(d_rows) if len(d) else np.eye(m)
        ubar = np.linalg.lstsq(d_rows, d, rcond=None)[0] if len(d) else np.zeros(m)
        bz = b @ z
        w = p_mat[k + 1] @ (c + b @ ubar) + p_vec[k + 1]
        hvv = z.T @ qp.R @ z + bz.T @ p_mat[k + 1] @ bz
        hvy = bz.T @ p_mat[k + 1] @ a
        gv = z.T @ (qp.R @ ubar + qp.r[k]) + bz.T @ w
        try:
            factor = scipy.linalg.cho_factor(hvv)
        except np.linalg.LinAlgError:
            return _failed(EQP_SINGULAR, qp)
        gain = -scipy.linalg.cho_solve(factor, hvy)
        feed = -scipy.linalg.cho_solve(factor, gv)
        pk = qp.Q + a.T @ p_mat[k + 1] @ a + hvy.T @ gain
        p_mat[k] = (pk + pk.T) / 2
        p_vec[k] = qp.q[k] + a.T @ w + hvy.T @ feed
        basis.append(z)
        offsets.append(ubar)
        gains.append(gain)
        feeds.append(feed)
    basis, offsets, gains, feeds = basis[::-1], offsets[::-1], gains[::-1], feeds[::-1]
    u = np.empty((nh, m))
    y = np.empty((nh + 1, n))
    nu = np.zeros((nh, nc))
    y[0] = qp.y0
    for k in range(nh):
        u[k] = offsets[k] + basis[k] @ (gains[k] @ y[k] + feeds[k])
        y[k + 1] = a @ y[k] + b @ u[k] + c
        if active[k].any():  # D^T nu = -g, g the input gradient (module docstring)
            grad = qp.R @ u[k] + qp.r[k] + b.T @ (p_mat[k + 1] @ y[k + 1] + p_vec[k + 1])
            nu[k, active[k]] = np.linalg.lstsq(qp.G[k][active[k]].T, -grad, rcond=None)[0]
    return EQPSolution(EQP_OK, u, y, nu)


def _failed(code: int, qp: StageQP) -> EQPSolution:
    nh, nc, m = qp.G.shape
    nan = np.nan
    return EQPSolution(
        code, np.full((nh, m), nan), np.full((nh + 1, len(qp.y0)), nan), np.full((nh, nc), nan)
    )


# --------------------------------------------------------------------------- compiled
def eqp_compiled(qp: StageQP, active: np.ndarray) -> EQPSolution:
    """:func:`eqp_reference` by the compiled kernel (numba, cached on disk)."""
    check_shapes(qp)
    nh, nc, m = qp.G.shape
    u = np.empty((nh, m))
    y = np.empty((nh + 1, len(qp.y0)))
    nu = np.zeros((nh, nc))
    work = Workspace.of(qp).arrays
    code = eqp_kernel(*qp, active.astype(np.bool_), work, u, y, nu, nh - 1)
    return EQPSolution(int(code), u, y, nu)


class Workspace(NamedTuple):
    """Scratch arrays of :func:`eqp_kernel` for one problem size: per stage the QR factors
    of the working rows (orthogonal factor, triangular factor), the particular input ubar,
    the feedback K and feed-forward kff, and the value function P_k, p_k."""

    arrays: tuple[np.ndarray, ...]

    @classmethod
    def of(cls, qp: StageQP) -> Workspace:
        nh, _, m = qp.G.shape
        n = qp.A.shape[0]
        return cls(
            (
                np.empty((nh, m, m)),  # orthogonal factor [Y Z] of D_k^T
                np.empty((nh, m, m)),  # its triangular factor
                np.empty((nh, m)),  # ubar
                np.empty((nh, m, n)),  # K (first `free` rows)
                np.empty((nh, m)),  # kff
                np.empty((nh + 1, n, n)),  # P_k
                np.empty((nh + 1, n)),  # p_k
                np.zeros(nh, dtype=np.int64),  # working rows per stage
                np.zeros((nh, m), dtype=np.int64),  # their row indices
            )
        )


@njit_with(fastmath=FASTMATH, error_model="numpy")
def householder_qr(mat, count, qfull, rfac, work, v):
    """QR of the m x count matrix ``mat`` (D_k^T) by Householder reflections: ``qfull``
    (m x m, orthogonal: first ``count`` columns span the rows of D_k, the rest its null
    space) and the upper-triangular ``rfac`` (count x count). Returns False when the rows
    are dependent (DEPENDENT_RTOL). ``work`` (m x m) and ``v`` (m) are scratch."""
    m = qfull.shape[0]
    for i in range(m):
        for j in range(m):
            qfull[i, j] = 1.0 if i == j else 0.0
            work[i, j] = mat[i, j]
    for j in range(count):
        colnorm = 0.0
        for i in range(m):
            colnorm += mat[i, j] * mat[i, j]
        norm = 0.0
        for i in range(j, m):
            norm += work[i, j] * work[i, j]
        norm = np.sqrt(norm)
        if norm <= DEPENDENT_RTOL * np.sqrt(colnorm):
            return False
        alpha = -norm if work[j, j] >= 0.0 else norm
        vv = 0.0
        for i in range(j, m):
            v[i] = work[i, j]
        v[j] -= alpha
        for i in range(j, m):
            vv += v[i] * v[i]
        for col in range(j, count):  # work <- (I - 2 v v^T / vv) work
            s = 0.0
            for i in range(j, m):
                s += v[i] * work[i, col]
            s *= 2.0 / vv
            for i in range(j, m):
                work[i, col] -= s * v[i]
        for row in range(m):  # qfull <- qfull (I - 2 v v^T / vv)
            s = 0.0
            for i in range(j, m):
                s += qfull[row, i] * v[i]
            s *= 2.0 / vv
            for i in range(j, m):
                qfull[row, i] -= s * v[i]
    for i in range(count):
        for j in range(count):
            rfac[i, j] = work[i, j] if j >= i else 0.0
    return True


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _cholesky_solve(hmat, size, rhs, ncols):
    """In place: factor the leading size x size block of ``hmat`` (lower Cholesky, in its
    lower triangle) and overwrite the first ``ncols`` columns of ``rhs`` (size x ncols) with
    hmat^{-1} rhs. Returns False if not positive definite."""
    for j in range(size):
        s = hmat[j, j]
        for k in range(j):
            s -= hmat[j, k] * hmat[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        hmat[j, j] = d
        for i in range(j + 1, size):
            t = hmat[i, j]
            for k in range(j):
                t -= hmat[i, k] * hmat[j, k]
            hmat[i, j] = t / d
    for col in range(ncols):
        for i in range(size):  # L z = rhs
            t = rhs[i, col]
            for k in range(i):
                t -= hmat[i, k] * rhs[k, col]
            rhs[i, col] = t / hmat[i, i]
        for i in range(size - 1, -1, -1):  # L^T x = z
            t = rhs[i, col]
            for k in range(i + 1, size):
                t -= hmat[k, i] * rhs[k, col]
            rhs[i, col] = t / hmat[i, i]
    return True


@njit_with(fastmath=FASTMATH, error_model="numpy")
def _nonzeros(a):
    """(rows, columns, values, count) of the nonzeros of E = A - I: the products with A
    run as the identity plus E (App. D's A = I + E has 3 of 36 at Upsilon0 = 0, 5 else)."""
    n = a.shape[0]
    rows = np.empty(n * n, dtype=np.int64)
    cols = np.empty(n * n, dtype=np.int64)
    vals = np.empty(n * n)
    nnz = 0
    for i in range(n):
        for j in range(n):
            e = a[i, j] - 1.0 if i == j else a[i, j]
            if e != 0.0:
                rows[nnz], cols[nnz], vals[nnz] = i, j, e
                nnz += 1
    return rows, cols, vals, nnz


@njit_with(fastmath=FASTMATH, error_model="numpy")
def eqp_kernel(a, b, c, qs, qt, rw, q, r, y0, g, h, active, work, u, y, nu, top):
    """Compiled EQP (module docstring): fills u, y and nu; returns the code.

    ``work`` is the :class:`Workspace` tuple of the problem size. The backward pass runs
    over stages ``top`` down to 0 only: the factors of the stages above are reused from the
    previous pass of the same problem (a working-set change at stage j leaves P_k, p_k of
    k > j unchanged); ``top`` = N - 1 for a full pass."""
    qfac, rfac, ubar, gain, feed, pm, pv, counts, rows = work
    nh, nc, m = g.shape
    n = a.shape[0]
    a_row, a_col, a_val, nnz = _nonzeros(a)  # of E = A - I
    for i in range(n):
        pv[nh, i] = q[nh, i]
        for j in range(n):
            pm[nh, i, j] = qt[i, j]
    dt_mat = np.empty((m, m))
    hh_work = np.empty((m, m))
    hh_v = np.empty(m)
    bz = np.empty((n, m))
    pa = np.empty((n, n))
    pbz = np.empty((n, m))
    w = np.empty(n)
    cb = np.empty(n)
    hvv = np.empty((m, m))
    rhs = np.empty((m, n + 1))
    s = np.empty(m)
    rz = np.empty((m, m))
    zr = np.empty((m, m))
    zg = np.empty(m)
    ru = np.empty(m)
    pn = np.empty((n, n))  # P_{k+1}, copied: a 2-d local indexes faster than pm[k + 1]
    for k in range(top, -1, -1):
        for i in range(n):
            for j in range(n):
                pn[i, j] = pm[k + 1, i, j]
        cnt = np.int64(0)  # (a literal 0 would compile householder_qr a second time)
        for i in range(nc):
            if active[k, i]:
                if cnt == m:
                    return EQP_DEPENDENT_ROWS
                rows[k, cnt] = i
                for j in range(m):
                    dt_mat[j, cnt] = g[k, i, j]
                cnt += 1
        counts[k] = cnt
        if cnt == 0:  # Z = I (no view: a view costs reference counting per stage)
            for i in range(m):
                for j in range(m):
                    qfac[k, i, j] = 1.0 if i == j else 0.0
        elif not householder_qr(dt_mat, cnt, qfac[k], rfac[k], hh_work, hh_v):
            return EQP_DEPENDENT_ROWS
        free = m - cnt
        if cnt == 0:  # Z = I, ubar = 0
            for i in range(n):
                cb[i] = c[i]
                for j in range(m):
                    bz[i, j] = b[i, j]
            for i in range(m):
                zg[i] = r[k, i]
                ubar[k, i] = 0.0
                for j in range(m):
                    zr[i, j] = rw[i, j]
        else:
            for i in range(cnt):  # s = R1^{-T} d (forward substitution), ubar = Y s
                t = h[k, rows[k, i]]
                for j in range(i):
                    t -= rfac[k, j, i] * s[j]
                s[i] = t / rfac[k, i, i]
            for j in range(m):
                t = 0.0
                for i in range(cnt):
                    t += qfac[k, j, i] * s[i]
                ubar[k, j] = t
            for i in range(n):  # bz = B Z, cb = c + B ubar
                t = c[i]
                for j in range(m):
                    t += b[i, j] * ubar[k, j]
                cb[i] = t
                for col in range(free):
                    t = 0.0
                    for j in range(m):
                        t += b[i, j] * qfac[k, j, cnt + col]
                    bz[i, col] = t
            for ll in range(m):  # rz = R Z, ru = R ubar + r
                ru[ll] = r[k, ll]
                for o in range(m):
                    ru[ll] += rw[ll, o] * ubar[k, o]
                for j in range(free):
                    t = 0.0
                    for o in range(m):
                        t += rw[ll, o] * qfac[k, o, cnt + j]
                    rz[ll, j] = t
            for i in range(free):  # zr = Z^T R Z, zg = Z^T ru
                t = 0.0
                for ll in range(m):
                    t += qfac[k, ll, cnt + i] * ru[ll]
                zg[i] = t
                for j in range(free):
                    t = 0.0
                    for ll in range(m):
                        t += qfac[k, ll, cnt + i] * rz[ll, j]
                    zr[i, j] = t
        for i in range(n):  # pa = P A = P + P E (E = A - I sparse), pbz = P B Z, w = P cb + p
            for j in range(n):
                pa[i, j] = pn[i, j]
        for e in range(nnz):
            ll, j, val = a_row[e], a_col[e], a_val[e]
            for i in range(n):
                pa[i, j] += pn[i, ll] * val
        for i in range(n):
            for col in range(free):
                t = 0.0
                for ll in range(n):
                    t += pn[i, ll] * bz[ll, col]
                pbz[i, col] = t
            t = pv[k + 1, i]
            for ll in range(n):
                t += pn[i, ll] * cb[ll]
            w[i] = t
        for i in range(free):  # Hvv, Hvy (rhs[:, :n]) and gv (rhs[:, n])
            for j in range(free):
                t = zr[i, j]
                for ll in range(n):
                    t += bz[ll, i] * pbz[ll, j]
                hvv[i, j] = t
            for j in range(n):  # Hvy = (P B Z)^T A = pbz^T + pbz^T E
                rhs[i, j] = pbz[j, i]
            for e in range(nnz):
                rhs[i, a_col[e]] += pbz[a_row[e], i] * a_val[e]
            t = zg[i]
            for ll in range(n):
                t += bz[ll, i] * w[ll]
            rhs[i, n] = t
        for i in range(free):  # keep Hvy (rhs is overwritten by the solve)
            for j in range(n):
                gain[k, i, j] = rhs[i, j]
            feed[k, i] = rhs[i, n]
        if not _cholesky_solve(hvv, free, rhs, n + 1):
            return EQP_SINGULAR
        for i in range(n):  # P_k = Q + A^T P A + Hvy^T K, K = -rhs[:, :n]; A^T pa = pa + E^T pa
            pv[k, i] = q[k, i] + w[i]
            for j in range(n):
                pm[k, i, j] = qs[i, j] + pa[i, j]
        for e in range(nnz):
            ll, i, val = a_row[e], a_col[e], a_val[e]
            for j in range(n):
                pm[k, i, j] += val * pa[ll, j]
            pv[k, i] += val * w[ll]
        for i in range(n):
            for j in range(i, n):
                t = 0.5 * (pm[k, i, j] + pm[k, j, i])
                for ll in range(free):
                    t -= gain[k, ll, i] * rhs[ll, j]
                pm[k, i, j] = t
                pm[k, j, i] = t
            t = 0.0
            for ll in range(free):
                t -= gain[k, ll, i] * rhs[ll, n]
            pv[k, i] += t
        for i in range(free):
            for j in range(n):
                gain[k, i, j] = -rhs[i, j]
            feed[k, i] = -rhs[i, n]
    # forward pass, costates and multipliers
    for i in range(n):
        y[0, i] = y0[i]
    v = np.empty(m)
    lam = np.empty(n)
    grad = np.empty(m)
    for k in range(nh):
        cnt = counts[k]
        free = m - cnt
        for i in range(free):
            t = feed[k, i]
            for j in range(n):
                t += gain[k, i, j] * y[k, j]
            v[i] = t
        for j in range(m):
            t = ubar[k, j]
            for i in range(free):
                t += qfac[k, j, cnt + i] * v[i]
            u[k, j] = t
        for i in range(n):
            t = c[i] + y[k, i]
            for j in range(m):
                t += b[i, j] * u[k, j]
            y[k + 1, i] = t
        for e in range(nnz):
            y[k + 1, a_row[e]] += a_val[e] * y[k, a_col[e]]
        for i in range(nc):
            nu[k, i] = 0.0
        if cnt == 0:
            continue
        for i in range(n):
            t = pv[k + 1, i]
            for j in range(n):
                t += pm[k + 1, i, j] * y[k + 1, j]
            lam[i] = t
        for j in range(m):
            t = r[k, j]
            for o in range(m):
                t += rw[j, o] * u[k, o]
            for i in range(n):
                t += b[i, j] * lam[i]
            grad[j] = t
        for i in range(cnt - 1, -1, -1):  # R1 nu = -Y^T grad (back substitution)
            t = 0.0
            for j in range(m):
                t -= qfac[k, j, i] * grad[j]
            for j in range(i + 1, cnt):
                t -= rfac[k, i, j] * s[j]
            s[i] = t / rfac[k, i, i]
            nu[k, rows[k, i]] = s[i]
    return EQP_OK
