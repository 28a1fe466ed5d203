"""The batch MPC model of App. D: the stance dynamics with one force per toe, its closed-form
linearization, ZOH, condensing.

Model (App. D, (5) and (11) with the toes pinned and massless legs) for k stance toes at a_j:
with the toe forces Upsilon_j = (f_x, f_z) *of the robot on the ground* (the lambda of (5),
not the ground reaction Table 1 names),

    M_x xddot + G(x) = -sum_j A_j^T Upsilon_j,   A_j^T = [I_2; (J (a_j - p))^T],

state y = (p_x, p_z, phi, pdot_x, pdot_z, phidot) (positions first) and input
u = (Upsilon_1, ..., Upsilon_k, 1), the constant last input carrying gravity; k = 1 is App. D's
single-toe form. Written out, with c_j = J (a_j - p) = (p_z - a_jz, a_jx - p_x):

    pddot = -sum_j Upsilon_j / m_b - g e_z,   phiddot = -sum_j c_j . Upsilon_j / i_b,

so at an operating point (y0, Upsilon0) (:func:`linearize`, closed form; CasADi's
:func:`linearize_casadi` is the reference the tests hold it to):

    A_c = [[0, I_3], [K, 0]],   K = row phi: (sum_j f_zj, -sum_j f_xj, 0) / i_b at Upsilon0,
    B_c = [df/dUpsilon, c],     df/dUpsilon_j = [0_{3x2}; -I_2 / m_b; -c_j^T / i_b],

c = f(y0, U0) - A_c y0 - (df/dU) U0 (App. D prints the last column as -M^{-1}(G + Gamma0 x0);
the affine term has -Gamma0 x0, a sign slip of App. D). With Upsilon0 = 0 the model is three
double integrators. K has one nonzero row whose nonzero columns are p's, so K^2 = 0 and A_c is
nilpotent, A_c^4 = 0 (A_c^2 = 0 when Upsilon0 = 0): the ZOH discretization
[A_d B_d; 0 I] = expm([A_c B_c; 0 0] dt) is the finite series
A_d = sum_{i<4} (A_c dt)^i / i!, B_d = sum_{i<4} A_c^i dt^{i+1} / (i+1)! B_c (:func:`discretize`;
the fast path's compiled stage assembly repeats both, :mod:`controllers.anchoring.mpc_riccati`).

Batch form (43): Ybar = S_y y0 + S_u Ubar with S_y = [I_6; A; ...; A^N] (App. D prints I_3)
and S_u block lower-triangular Toeplitz of A^i B. The cost
sum_{k<N} |y_k - y*_k|_Q^2 + |u_k - u*|_R^2 + |y_N - y*_N|_P^2 condenses to
1/2 U^T H U + f^T U with H = 2 (S_u^T Qbar S_u + Rbar) and
f = 2 (S_u^T Qbar (S_y y0 - Ybar*) - Rbar Ubar*) (App. D's f has a stray leading R^T).
:func:`condensed_cost` builds H from the Toeplitz structure (block sums of A^l B products,
O(N^2) small blocks) instead of forming S_u^T Qbar S_u, which :func:`batch_matrices` keeps
for validation. A per-stage affine input (a known drift such as a passive leg spring's toe
force, held along the horizon) joins the free response.
"""

from __future__ import annotations

import math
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
    "dynamics",
    "linearize",
    "linearize_casadi",
    "predict",
    "prepare",
]


class LinearModel(NamedTuple):
    """Continuous (A_c, B_c) or discrete (A_d, B_d) affine model; B has 2k + 1 columns (the
    k toe forces, then the constant input)."""

    A: np.ndarray
    B: np.ndarray


def _toes(toes: np.ndarray) -> np.ndarray:
    """The stance toes as a (k, 2) array [m] (one toe may be given as (2,))."""
    return np.atleast_2d(np.asarray(toes, dtype=float))


@lru_cache(maxsize=4)
def _symbolic(k: int):
    """CasADi functions (y, Upsilon (2k), toes (2k), params) -> (f, df/dy, df/dUpsilon)."""
    import casadi as ca

    y = ca.SX.sym("y", 6)
    ups = ca.SX.sym("Upsilon", 2 * k)
    a = ca.SX.sym("a", 2 * k)
    par = ca.SX.sym("par", 3)  # m_b, i_b, g
    m, inertia, g = par[0], par[1], par[2]
    p = y[:2]
    acc_p = -ca.vertcat(0, g)
    acc_phi = ca.SX(0)
    for j in range(k):
        rel = a[2 * j : 2 * j + 2] - p
        j_rel = ca.vertcat(-rel[1], rel[0])  # J (a_j - p)
        acc_p = acc_p - ups[2 * j : 2 * j + 2] / m
        acc_phi = acc_phi - ca.dot(j_rel, ups[2 * j : 2 * j + 2]) / inertia
    f = ca.vertcat(y[3:], acc_p, acc_phi)
    return ca.Function(
        "mpc_dynamics", [y, ups, a, par], [f, ca.jacobian(f, y), ca.jacobian(f, ups)]
    )


def prepare(k: int = 1) -> None:
    """Build the CasADi reference functions for k toes now (once per process)."""
    _symbolic(k)


def dynamics(y: np.ndarray, upsilon: np.ndarray, toe: np.ndarray, params) -> np.ndarray:
    """ydot = f(y, Upsilon) of App. D (nonlinear, CasADi), params = (m_b, i_b, g);
    ``toe`` (2,) or (k, 2) [m], ``upsilon`` (2k,) [N]."""
    toes = _toes(toe)
    return np.asarray(_symbolic(len(toes))(y, upsilon, toes.ravel(), params)[0]).ravel()


def linearize_casadi(y0: np.ndarray, upsilon0: np.ndarray, toe: np.ndarray, params) -> LinearModel:
    """(A_c, B_c) of App. D at (y0, Upsilon0) by CasADi's Jacobians: the model's reference
    (the tests' oracle for :func:`linearize`)."""
    toes = _toes(toe)
    out = _symbolic(len(toes))(y0, upsilon0, toes.ravel(), params)
    f, a_c, b_u = (np.asarray(v) for v in out)
    affine = f.ravel() - a_c @ np.asarray(y0, float) - b_u @ np.asarray(upsilon0, float)
    return LinearModel(a_c, np.column_stack((b_u, affine)))


def linearize(y0: np.ndarray, upsilon0: np.ndarray, toe: np.ndarray, params) -> LinearModel:
    """(A_c, B_c) of App. D at (y0, Upsilon0) in closed form (module docstring), params =
    (m_b [kg], i_b [kg m^2], g [m/s^2]), ``toe`` (2,) or (k, 2) [m], ``upsilon0`` (2k,) [N]:
    B_c = [df/dUpsilon, affine column]."""
    mass, inertia, g = (float(v) for v in params)
    toes = _toes(toe)
    k = len(toes)
    y0 = np.asarray(y0, dtype=float)
    ups = np.asarray(upsilon0, dtype=float).reshape(k, 2)
    c = np.column_stack((y0[1] - toes[:, 1], toes[:, 0] - y0[0]))  # c_j = J (a_j - p)
    total = ups.sum(axis=0)
    a_c = np.zeros((6, 6))
    a_c[:3, 3:] = np.eye(3)
    a_c[5, 0], a_c[5, 1] = total[1] / inertia, -total[0] / inertia  # d phiddot / dp
    b_c = np.zeros((6, 2 * k + 1))
    b_c[3, 0 : 2 * k : 2] = b_c[4, 1 : 2 * k : 2] = -1.0 / mass
    b_c[5, : 2 * k] = -c.ravel() / inertia
    f = np.concatenate((y0[3:], -total / mass - (0.0, g), [-float(np.sum(c * ups)) / inertia]))
    b_c[:, -1] = f - a_c @ y0 - b_c[:, :-1] @ ups.ravel()
    return LinearModel(a_c, b_c)


def discretize(model: LinearModel, dt: float) -> LinearModel:
    """Exact ZOH discretization of the augmented system: the finite series when A_c is
    nilpotent (this model: A_c^4 = 0, module docstring), expm otherwise."""
    a_c, b_c = model
    n = a_c.shape[0]
    a_d, s_d = np.eye(n), np.eye(n) * dt  # sum (A dt)^i / i!, sum A^i dt^(i+1) / (i+1)!
    term = np.eye(n)
    for i in range(1, n + 1):
        term = term @ a_c
        if not np.any(term):
            return LinearModel(a_d, s_d @ b_c)
        a_d = a_d + term * (dt**i / math.factorial(i))
        s_d = s_d + term * (dt ** (i + 1) / math.factorial(i + 1))
    aug = np.zeros((n + b_c.shape[1], n + b_c.shape[1]))
    aug[:n, :n] = a_c
    aug[:n, n:] = b_c
    e = scipy.linalg.expm(aug * dt)
    return LinearModel(e[:n, :n], e[:n, n:])


def _free_response(a: np.ndarray, y0: np.ndarray, inc: np.ndarray) -> np.ndarray:
    """y_0..y_N of y_{k+1} = A y_k + inc_k (inc (N, n)); shape (N + 1, n).

    With A = I + E, E^2 = 0 (Upsilon0 = 0: A^m = I + m E) in closed form,
    y_k = y0 + k E y0 + C1_k + E C2_k with C1_k = sum_{j<k} inc_j, C2_k = sum_{m<k} C1_m
    (two cumulative sums); otherwise step by step."""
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


def predict(model: LinearModel, y0: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Predicted states y_0..y_N of y_{k+1} = A y_k + B_U Upsilon_k + c (c the last,
    constant input column of B) for the planned toe forces (N, 2k) [N]; shape (N + 1, n)."""
    a, b = model
    return _free_response(a, y0, forces @ b[:, :-1].T + b[:, -1])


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
    affine : ndarray, shape (n,) or (N, n), optional
        An input added every step, y_{k+1} = A y_k + B u_k + affine_k (the substituted
        constant input u_3 = 1 of the fast form, plus a drift); it joins the free response.
    """
    a, b = model
    n, m = b.shape
    nh = horizon
    e1 = a - np.eye(n)
    nilpotent = not np.any(e1 @ e1)
    c = np.zeros(n) if affine is None else np.asarray(affine, float)
    free = _free_response(a, y0, np.broadcast_to(c, (nh, n)))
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
