"""The batch MPC model of App. D: single-toe dynamics, linearization, ZOH, condensing.

Model (App. D, (9) for one toe at a): with the toe force Upsilon = (f_x, f_z) *of the robot on
the ground* (the lambda of (5), not the ground reaction Table 1 names),

    M_x xddot + G(x) = -A_x^T Upsilon,   A_x^T = [I_2; (J (a - p))^T],

state y = (p_x, p_z, phi, pdot_x, pdot_z, phidot) (positions first) and input
u = (Upsilon, 1), the constant third input carrying gravity. CasADi differentiates
f(y, Upsilon) at an operating point (y0, Upsilon0): A_c = df/dy, B_c = [df/dUpsilon, c] with
c = f(y0, U0) - A_c y0 - (df/dU) U0 (App. D prints the last column as -M^{-1}(G + Gamma0 x0);
the affine term has -Gamma0 x0, a sign slip of App. D). With Upsilon0 = 0 the model is three double
integrators. ZOH discretization: [A_d B_d; 0 I] = expm([A_c B_c; 0 0] dt), in closed form
(I + A_c dt, (dt I + A_c dt^2/2) B_c) when A_c^2 = 0.

Batch form (43): Ybar = S_y y0 + S_u Ubar with S_y = [I_6; A; ...; A^N] (App. D prints I_3)
and S_u block lower-triangular Toeplitz of A^i B. The cost
sum_{k<N} |y_k - y*_k|_Q^2 + |u_k - u*|_R^2 + |y_N - y*_N|_P^2 condenses to
1/2 U^T H U + f^T U with H = 2 (S_u^T Qbar S_u + Rbar) and
f = 2 (S_u^T Qbar (S_y y0 - Ybar*) - Rbar Ubar*) (App. D's f has a stray leading R^T).
:func:`condensed_cost` builds H from the Toeplitz structure (block sums of A^l B products,
O(N^2) small blocks) instead of forming S_u^T Qbar S_u, which :func:`batch_matrices` keeps
for validation.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
import scipy.linalg

__all__ = [
    "CondensedCost",
    "LinearModel",
    "batch_matrices",
    "condensed_cost",
    "discretize",
    "linearize",
    "predict",
    "prepare",
]


class LinearModel(NamedTuple):
    """Continuous (A_c, B_c) or discrete (A_d, B_d) affine model; B has 3 columns."""

    A: np.ndarray
    B: np.ndarray


@lru_cache(maxsize=1)
def _symbolic():
    """CasADi functions (y, Upsilon, a, params) -> (f, df/dy, df/dUpsilon)."""
    import casadi as ca

    y = ca.SX.sym("y", 6)
    ups = ca.SX.sym("Upsilon", 2)
    a = ca.SX.sym("a", 2)
    par = ca.SX.sym("par", 3)  # m_b, i_b, g
    m, inertia, g = par[0], par[1], par[2]
    p = y[:2]
    rel = a - p
    j_rel = ca.vertcat(-rel[1], rel[0])  # J (a - p)
    acc_p = -ups / m - ca.vertcat(0, g)
    acc_phi = -ca.dot(j_rel, ups) / inertia
    f = ca.vertcat(y[3:], acc_p, acc_phi)
    return ca.Function(
        "mpc_dynamics", [y, ups, a, par], [f, ca.jacobian(f, y), ca.jacobian(f, ups)]
    )


def prepare() -> None:
    """Build the CasADi functions now (once per process), outside any control loop."""
    _symbolic()


def dynamics(y: np.ndarray, upsilon: np.ndarray, toe: np.ndarray, params) -> np.ndarray:
    """ydot = f(y, Upsilon) of App. D (nonlinear), params = (m_b, i_b, g)."""
    return np.asarray(_symbolic()(y, upsilon, toe, params)[0]).ravel()


def linearize(y0: np.ndarray, upsilon0: np.ndarray, toe: np.ndarray, params) -> LinearModel:
    """(A_c, B_c) of App. D at (y0, Upsilon0), B_c = [df/dUpsilon, affine column]."""
    f, a_c, b_u = (np.asarray(v) for v in _symbolic()(y0, upsilon0, toe, params))
    f = f.ravel()
    affine = f - a_c @ np.asarray(y0, float) - b_u @ np.asarray(upsilon0, float)
    return LinearModel(a_c, np.column_stack((b_u, affine)))


def discretize(model: LinearModel, dt: float) -> LinearModel:
    """Exact ZOH discretization of the augmented system (closed form if A_c^2 = 0)."""
    a_c, b_c = model
    n = a_c.shape[0]
    if not np.any(a_c @ a_c):
        return LinearModel(np.eye(n) + a_c * dt, (np.eye(n) * dt + a_c * (dt * dt / 2)) @ b_c)
    aug = np.zeros((n + b_c.shape[1], n + b_c.shape[1]))
    aug[:n, :n] = a_c
    aug[:n, n:] = b_c
    e = scipy.linalg.expm(aug * dt)
    return LinearModel(e[:n, :n], e[:n, n:])


def predict(model: LinearModel, y0: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Predicted states y_0..y_N of y_{k+1} = A y_k + B_U Upsilon_k + c (c the third,
    constant input column of B) for the planned forces (N, 2) [N]; shape (N + 1, n).

    With A = I + E, E^2 = 0 (Upsilon0 = 0: A^m = I + m E) in closed form,
    y_k = y0 + k E y0 + C1_k + E C2_k with C1_k = sum_{j<k} d_j, C2_k = sum_{m<k} C1_m and
    d_j = B_U Upsilon_j + c (two cumulative sums); otherwise step by step.
    """
    a, b = model
    inc = forces @ b[:, :2].T + b[:, 2]
    nh, n = inc.shape
    e1 = a - np.eye(n)
    out = np.empty((nh + 1, n))
    if not np.any(e1 @ e1):
        c1 = np.zeros((nh + 1, n))
        np.cumsum(inc, axis=0, out=c1[1:])
        c2 = np.zeros((nh + 1, n))
        np.cumsum(c1[:-1], axis=0, out=c2[1:])
        steps = np.arange(nh + 1)[:, None]
        out[:] = y0 + steps * (e1 @ y0) + c1 + c2 @ e1.T
        return out
    out[0] = y0
    for k in range(nh):
        out[k + 1] = a @ out[k] + inc[k]
    return out


def batch_matrices(model: LinearModel, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """S_y ((N+1) n x n) and S_u ((N+1) n x N m) of (43) by matrix powers (reference)."""
    a, b = model
    n, m = b.shape
    s_y = np.zeros(((horizon + 1) * n, n))
    s_u = np.zeros(((horizon + 1) * n, horizon * m))
    power = np.eye(n)
    powers = []
    for k in range(horizon + 1):
        s_y[k * n : (k + 1) * n] = power
        powers.append(power)
        power = a @ power
    for k in range(1, horizon + 1):
        for j in range(k):
            s_u[k * n : (k + 1) * n, j * m : (j + 1) * m] = powers[k - 1 - j] @ b
    return s_y, s_u


class CondensedCost(NamedTuple):
    """1/2 U^T H U + f^T U (+ const) of the batch MPC; ``free`` = S_y y0 predictions."""

    H: np.ndarray
    f: np.ndarray
    free: np.ndarray


def condensed_cost(
    model: LinearModel,
    horizon: int,
    y0: np.ndarray,
    reference: np.ndarray,
    Q: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    u_ref: np.ndarray | None = None,
    affine: np.ndarray | None = None,
) -> CondensedCost:
    """H and f of the condensed QP from the Toeplitz structure of S_u.

    Parameters
    ----------
    model : LinearModel
        Discrete (A_d, B_d), B_d with m columns.
    horizon : int
        N.
    y0 : ndarray, shape (n,)
        Initial state.
    reference : ndarray, shape (N + 1, n)
        y*_k for k = 0..N (a constant target repeated, or a rollout).
    Q, P : ndarray, shape (n, n)
        Stage and terminal state weights (symmetric PSD).
    R : ndarray, shape (m, m)
        Input weight.
    u_ref : ndarray, shape (m,) or (N, m), optional
        u* (App. D: 0), constant or per stage.
    affine : ndarray, shape (n,), optional
        A constant input column added every step, y_{k+1} = A y_k + B u_k + affine (the
        substituted third input u_3 = 1 of the fast form); it joins the free response.
    """
    a, b = model
    n, m = b.shape
    nh = horizon
    e1 = a - np.eye(n)
    nilpotent = not np.any(e1 @ e1)
    c = np.zeros(n) if affine is None else np.asarray(affine, float)
    if nilpotent:  # A^k = I + k E: free_k = y0 + k E y0 + k c + k (k - 1) / 2 E c
        steps = np.arange(nh + 1)[:, None]
        free = y0 + steps * (e1 @ y0) + steps * c + (steps * (steps - 1) / 2) * (e1 @ c)
    else:
        free = np.empty((nh + 1, n))
        free[0] = y0
        for k in range(nh):
            free[k + 1] = a @ free[k] + c
    err = free[1:] - reference[1:]  # k = 1..N
    werr = err @ Q  # Q symmetric: rows Q e_k
    werr[-1] = P @ err[-1]
    if nilpotent:
        hess, grad = _double_integrator_terms(b, e1, Q, P, nh, werr)
    else:
        hess, grad = _generic_terms(a, b, Q, P, nh, werr)
    diag = hess.reshape(nh, m, nh, m)
    idx = np.arange(nh)
    diag[idx, :, idx, :] += R
    if u_ref is not None:
        grad = grad - (np.broadcast_to(np.asarray(u_ref, float), (nh, m)) @ R.T).ravel()
    hess *= 2.0
    return CondensedCost(hess, 2.0 * grad, free)


@lru_cache(maxsize=8)
def _polynomial_coefficients(nh: int) -> tuple[np.ndarray, np.ndarray]:
    """Data-independent sums of the double-integrator condensing, per (i, j) block.

    For i >= j, d = i - j, stage sums over l = 0..L with L = N - 2 - i and the terminal
    l_T = N - 1 - i: H_ij = sum_l (E0 + l E1)^T Q (E0 + (l + d) E1) + (same at l_T with P).
    Returned as (N, N, 4) weights of (E0'WE0, E0'WE1, E1'WE0, E1'WE1) for W = Q and W = P;
    for i < j the middle two swap (H_ij = H_ji^T)."""
    i = np.arange(nh)[:, None]
    j = np.arange(nh)[None, :]
    d = np.abs(i - j).astype(float)
    last = (nh - 2 - np.maximum(i, j)).astype(float)  # may be -1: empty stage sum
    s0 = last + 1
    s1 = last * (last + 1) / 2
    s2 = last * (last + 1) * (2 * last + 1) / 6
    lt = nh - 1 - np.maximum(i, j).astype(float)
    lower = i >= j
    stage = np.stack(
        (s0, np.where(lower, s1 + d * s0, s1), np.where(lower, s1, s1 + d * s0), s2 + d * s1),
        axis=-1,
    )
    term = np.stack(
        (np.ones_like(d), np.where(lower, lt + d, lt), np.where(lower, lt, lt + d), lt * (lt + d)),
        axis=-1,
    )
    return np.concatenate((stage, term), axis=-1).reshape(nh * nh, 8), d


def _double_integrator_terms(b, e1, Q, P, nh, werr):
    """A = I + E with E^2 = 0 (Upsilon0 = 0): G_l = A^l B = E0 + l E1 (E0 = B, E1 = E B),
    so each block of H is a fixed combination of four m x m products (see
    :func:`_polynomial_coefficients`), assembled with one matrix product per block row."""
    m = b.shape[1]
    g0, g1 = b, e1 @ b
    pairs = ((g0, g0), (g0, g1), (g1, g0), (g1, g1))
    blocks = np.stack([x.T @ w @ y for w in (Q, P) for x, y in pairs])  # (8, m, m)
    coef, _ = _polynomial_coefficients(nh)
    hess = np.empty((nh, m, nh, m))
    for a in range(m):
        hess[:, a, :, :] = (coef @ blocks[:, a, :]).reshape(nh, nh, m)
    # f_j = sum_{l} (E0 + l E1)^T werr[l + j]: reverse cumulative sums
    k = np.arange(nh)[:, None]
    w0 = np.cumsum(werr[::-1], axis=0)[::-1]  # sum_{k >= j} werr_k
    wk = np.cumsum((k * werr)[::-1], axis=0)[::-1]  # sum_{k >= j} k werr_k
    w1 = wk - k * w0  # sum_{k >= j} (k - j) werr_k
    grad = (w0 @ g0 + w1 @ g1).ravel()
    return hess.reshape(nh * m, nh * m), grad


def _generic_terms(a, b, Q, P, nh, werr):
    """Any A: G_l = A^l B by recursion, H blocks by cumulative sums over l per offset d."""
    n, m = b.shape
    g = np.empty((nh, n, m))
    g[0] = b
    for step in range(1, nh):
        g[step] = a @ g[step - 1]
    qg = np.einsum("ab,lbc->lac", Q, g)
    h = np.zeros((nh, m, nh, m))
    for d in range(nh):
        prods = np.einsum("lba,lbc->lac", g[: nh - d], qg[d:])
        csum = np.cumsum(prods, axis=0)
        i = np.arange(d, nh)
        upto = nh - 2 - i
        stage = np.where((upto >= 0)[:, None, None], csum[np.maximum(upto, 0)], 0.0)
        term = np.einsum("iba,bc,icd->iad", g[nh - 1 - i], P, g[nh - 1 - i + d])
        block = stage + term  # H_ij for input i (the G_l side) and j = i - d (G_{l+d})
        h[i, :, i - d, :] = block
        if d:
            h[i - d, :, i, :] = np.transpose(block, (0, 2, 1))
    grad = np.zeros((nh, m))
    for j in range(nh):
        grad[j] = np.einsum("lba,lb->a", g[: nh - j], werr[j:])
    return h.reshape(nh * m, nh * m), grad.ravel()
