"""Compiled rollout of the improved leap's push plan with its forward sensitivities.

:func:`push_rollout` evaluates, for one decision vector z = (T, c_0..c_4, q_2..q_4) of
:mod:`controllers.templates.leap_planner`, what its CasADi problem (``_ipopt_solvers``)
states: the 20-step RK4 rollout of the reduced stance dynamics over s = t / T in [0, 1], the
terminal errors (rho(T) - rho_LO, pdot(T) - pdot*), every node's scaled limit rows, and the
effort residuals r with sum r^2 = int (tau_s / S_s)^2 + (tau_h / S_h)^2 dt (trapezoid rule),
and, on request, the exact derivatives of all three with respect to z: forward mode by hand,
each value's formula followed by its tangent's (the tangent of the discrete RK4 map, not of
the ODE, so the derivatives are those of the same numbers IPOPT differentiates).

The profiles come from the constant Bernstein basis values at s = j / (2 STEPS)
(:data:`BASIS`): u_c(s) = m_b g sum c_i b_{i,4}(s); e(s) = sum P_i b_{i,5}(s), edot =
(de/ds) / T, eddot = (d^2e/ds^2) / T^2 with P = (e_0, e_0 + edot_0 T / 5, q_2, q_3, q_4, 0).

``tests/test_push_solver.py`` checks values and derivatives equal to the CasADi graph's (to
round-off) and the compiled and Python paths equal (:func:`push_rollout` ``.py_func``, the
same code run by the interpreter).
"""

from __future__ import annotations

import math
from math import comb

import numpy as np

from plants.kernels import njit

__all__ = ["BASIS", "N_VARIABLES", "PARAMETERS", "node_rows", "push_rollout"]

#: Decision variables (T, five force points, three free pitch points).
N_VARIABLES = 9
#: Leg-model steps of the rollout and the Bernstein degrees (leap_planner's STEPS,
#: FORCE_DEGREE, PITCH_DEGREE; repeated here as literals the kernel compiles in, and checked
#: equal to the planner's by tests/test_push_solver.py).
_STEPS, _FORCE, _PITCH = 20, 4, 5
#: The problem's parameters, in the order of its parameter vector (the kernels index it).
PARAMETERS = (
    "rho0", "rhodot0", "psi0", "ell0", "e0", "edot0",
    "g", "kappa", "m", "i_b", "d_x", "d_z", "phi_t", "mu",
    "lim_s", "lim_h", "inv_q0_s", "inv_q0_h", "scale_s", "scale_h",
    "rho_lo", "vx_t", "vz_t",
)  # fmt: skip


def _basis_table() -> np.ndarray:
    """Rows j = 0..2 STEPS (s = j / (2 STEPS)): b_{i,4}(s) (5), b_{i,5}(s), d/ds b_{i,5},
    d^2/ds^2 b_{i,5} (6 each)."""
    rows = []
    for j in range(2 * _STEPS + 1):
        s = j / (2 * _STEPS)

        def b(n: int, i: int, s: float = s) -> float:
            return comb(n, i) * s**i * (1 - s) ** (n - i) if 0 <= i <= n else 0.0

        n = _PITCH
        d1 = [n * (b(n - 1, i - 1) - b(n - 1, i)) for i in range(n + 1)]
        d2 = [
            n * (n - 1) * (b(n - 2, i - 2) - 2 * b(n - 2, i - 1) + b(n - 2, i))
            for i in range(n + 1)
        ]
        rows.append(
            [b(_FORCE, i) for i in range(_FORCE + 1)] + [b(n, i) for i in range(n + 1)] + d1 + d2
        )
    return np.array(rows)


#: Bernstein basis values at the rollout's nodes and half nodes (:func:`_basis_table`).
BASIS = _basis_table()


@njit
def node_rows(speed_line: bool, frictionless: bool) -> int:
    """Limit rows per node (leap_planner's ``_node_upper``): 4 effort rows, 4 motoring rows
    with a finite torque-speed line, 2 cone rows, f_z >= 0 for mu = 0, the reach."""
    return 4 + (4 if speed_line else 0) + 2 + (1 if frictionless else 0) + 1


@njit
def _profiles(
    basis: np.ndarray, j: int | np.int64, z: np.ndarray, p: np.ndarray, out: np.ndarray
) -> None:
    """u_c, e, edot, eddot at s = j / (2 STEPS) into out[:, 0] and their derivatives with
    respect to z into out[:, 1:] (out: (4, 1 + N_VARIABLES))."""
    duration = z[0]
    weight = p[8] * p[6]
    e0, slope = p[4], p[5] / _PITCH  # P_1 = e0 + slope T
    for r in range(4):  # (element loops: array assignments compile shape checks)
        for c in range(out.shape[1]):
            out[r, c] = 0.0
    u_c = 0.0
    for i in range(_FORCE + 1):
        u_c += z[1 + i] * basis[j, i]
        out[0, 2 + i] = weight * basis[j, i]
    out[0, 0] = weight * u_c
    e = de = dde = 0.0  # e and its first and second s-derivatives
    points = (e0, e0 + slope * duration, z[6], z[7], z[8], 0.0)
    b5, d5, dd5 = _FORCE + 1, _FORCE + _PITCH + 2, _FORCE + 2 * _PITCH + 3
    for i in range(_PITCH + 1):
        e += points[i] * basis[j, b5 + i]
        de += points[i] * basis[j, d5 + i]
        dde += points[i] * basis[j, dd5 + i]
    inv = 1.0 / duration
    out[1, 0], out[2, 0], out[3, 0] = e, de * inv, dde * inv * inv
    out[1, 1] = slope * basis[j, b5 + 1]
    out[2, 1] = (slope * basis[j, d5 + 1] - de * inv) * inv
    out[3, 1] = (slope * basis[j, dd5 + 1] - 2.0 * dde * inv) * inv * inv
    for m in range(3):
        out[1, 7 + m] = basis[j, b5 + 2 + m]
        out[2, 7 + m] = basis[j, d5 + 2 + m] * inv
        out[3, 7 + m] = basis[j, dd5 + 2 + m] * inv * inv


@njit
def _rhs(x: np.ndarray, dx: np.ndarray, prof: np.ndarray, duration: float,
         p: np.ndarray, out: np.ndarray, dout: np.ndarray, tangents: bool) -> None:  # fmt: skip
    """T times the reduced dynamics (leap_planner docstring) at state x with the profiles of
    ``prof`` into out (4,), and, if ``tangents``, its tangent along dx (4, N) into dout."""
    g, kappa, mass = p[6], p[7], p[8]
    rho, rhodot, psi, ell = x[0], x[1], x[2], x[3]
    u_c, edot = prof[0, 0], prof[2, 0]
    c, s = math.cos(psi), math.sin(psi)
    psidot = (ell - kappa * edot) / (rho * rho)
    g1, g2 = rhodot, rho * psidot * psidot - g * s + u_c / mass
    g3, g4 = psidot, -g * rho * c
    out[0], out[1], out[2], out[3] = duration * g1, duration * g2, duration * g3, duration * g4
    if not tangents:
        return
    for j in range(dx.shape[1]):
        drho, drhodot, dpsi, dell = dx[0, j], dx[1, j], dx[2, j], dx[3, j]
        duc, dedot = prof[0, 1 + j], prof[2, 1 + j]
        dpsidot = (dell - kappa * dedot - 2.0 * psidot * rho * drho) / (rho * rho)
        dg2 = drho * psidot * psidot + 2.0 * rho * psidot * dpsidot - g * c * dpsi + duc / mass
        dg4 = -g * (drho * c - rho * s * dpsi)
        dt = 1.0 if j == 0 else 0.0
        dout[0, j] = dt * g1 + duration * drhodot
        dout[1, j] = dt * g2 + duration * dg2
        dout[2, j] = dt * g3 + duration * dpsidot
        dout[3, j] = dt * g4 + duration * dg4


@njit
def _polar_velocity(
    rho: float, rhodot: float, c: float, s: float, psidot: float,
    drho: float, drhodot: float, dpsi: float, dpsidot: float,
) -> tuple[float, float, float, float]:  # fmt: skip
    """The CoM velocity rhodot e_r + rho psidot J e_r about the toe and its tangent."""
    vx = rhodot * c - rho * psidot * s
    vz = rhodot * s + rho * psidot * c
    dvx = drhodot * c - (drho * psidot + rho * dpsidot) * s - vz * dpsi
    dvz = drhodot * s + (drho * psidot + rho * dpsidot) * c + vx * dpsi
    return vx, vz, dvx, dvz


@njit
def _node(x: np.ndarray, dx: np.ndarray, prof: np.ndarray, p: np.ndarray, values: np.ndarray,
          tangent: np.ndarray, tangents: bool) -> None:  # fmt: skip
    """f_x, f_z, tau_s, tau_h, thetadot_s, thetadot_h at one node (leap_planner ``_node``)
    into values (6,) and their derivatives with respect to z into tangent (N, 6): row j
    along z_j (contiguous rows: :func:`_limit_rows` takes them as it takes ``values``)."""
    kappa, inertia, d_x, d_z = p[7], p[9], p[10], p[11]
    rho, rhodot, psi, ell = x[0], x[1], x[2], x[3]
    u_c, e, edot, eddot = prof[0, 0], prof[1, 0], prof[2, 0], prof[3, 0]
    psidot = (ell - kappa * edot) / (rho * rho)
    c, s = math.cos(psi), math.sin(psi)
    a = -inertia * eddot / rho  # u_phi / rho
    fx = u_c * c - a * s  # f = u_c e_r + (u_phi / rho) J e_r
    fz = u_c * s + a * c
    cp, sp = math.cos(p[12] + e), math.sin(p[12] + e)
    hx, hz = cp * d_x - sp * d_z, sp * d_x + cp * d_z  # R(phi) d
    lx, lz = -(rho * c + hx), -(rho * s + hz)  # a - h
    length = math.sqrt(lx * lx + lz * lz)
    tau_s = -(fx * lx + fz * lz) / length
    tau_h = lx * fz - lz * fx
    bx, bz, _, _ = _polar_velocity(rho, rhodot, c, s, psidot, 0.0, 0.0, 0.0, 0.0)
    vx, vz = -(bx - edot * hz), -(bz + edot * hx)  # d(a - h)/dt
    m_s = lx * vx + lz * vz
    q_h = lx * vz - lz * vx
    theta_s = m_s / length
    theta_h = edot - q_h / (length * length)
    values[0], values[1], values[2] = fx, fz, tau_s
    values[3], values[4], values[5] = tau_h, theta_s, theta_h
    if not tangents:
        return
    for j in range(dx.shape[1]):
        drho, drhodot, dpsi, dell = dx[0, j], dx[1, j], dx[2, j], dx[3, j]
        duc, de, dedot, deddot = prof[0, 1 + j], prof[1, 1 + j], prof[2, 1 + j], prof[3, 1 + j]
        dpsidot = (dell - kappa * dedot - 2.0 * psidot * rho * drho) / (rho * rho)
        da = (-inertia * deddot - a * drho) / rho
        dfx = duc * c - da * s - fz * dpsi
        dfz = duc * s + da * c + fx * dpsi
        dhx, dhz = -hz * de, hx * de
        dlx = -(drho * c - rho * s * dpsi + dhx)
        dlz = -(drho * s + rho * c * dpsi + dhz)
        dlength = (lx * dlx + lz * dlz) / length
        dtau_s = -(dfx * lx + fx * dlx + dfz * lz + fz * dlz + tau_s * dlength) / length
        dtau_h = dlx * fz + lx * dfz - dlz * fx - lz * dfx
        _, _, dbx, dbz = _polar_velocity(rho, rhodot, c, s, psidot, drho, drhodot, dpsi, dpsidot)
        dvx = -(dbx - dedot * hz - edot * dhz)
        dvz = -(dbz + dedot * hx + edot * dhx)
        dm_s = dlx * vx + lx * dvx + dlz * vz + lz * dvz
        dq_h = dlx * vz + lx * dvz - dlz * vx - lz * dvx
        tangent[j, 0], tangent[j, 1] = dfx, dfz
        tangent[j, 2], tangent[j, 3] = dtau_s, dtau_h
        tangent[j, 4] = (dm_s - theta_s * dlength) / length
        tangent[j, 5] = dedot - (dq_h - 2.0 * q_h * dlength / length) / (length * length)


@njit
def _limit_rows(
    node: np.ndarray, reach: float, p: np.ndarray, speed_line: bool, frictionless: bool,
    out: np.ndarray,
) -> None:  # fmt: skip
    """One node's scaled limit rows (leap_planner ``_solvers``) into ``out`` (a contiguous
    scratch row: one signature), from its (f_x, f_z, tau_s, tau_h, thetadot_s, thetadot_h)
    ``node`` (contiguous) and reach row ``reach``: the rows are linear in these, so a
    tangent in gives the rows' tangent out."""
    weight = p[8] * p[6]
    mu = p[13]
    fx, fz = node[0], node[1]
    a_s, a_h = node[2] / p[14], node[3] / p[15]
    out[0], out[1], out[2], out[3] = a_s, -a_s, a_h, -a_h
    i = 4
    if speed_line:
        m_s, m_h = a_s + node[4] * p[16], a_h + node[5] * p[17]
        out[4], out[5], out[6], out[7] = m_s, -m_s, m_h, -m_h
        i = 8
    out[i], out[i + 1] = (fx - mu * fz) / weight, (-fx - mu * fz) / weight
    if frictionless:
        out[i + 2] = -fz / weight
        i += 1
    out[i + 2] = reach


@njit
def _rk4_step(
    x: np.ndarray, dx: np.ndarray, prof: np.ndarray, duration: float, p: np.ndarray,
    xs: np.ndarray, dxs: np.ndarray, ks: np.ndarray, dks: np.ndarray, tangents: bool,
) -> None:  # fmt: skip
    """One RK4 step of h = 1 / STEPS in s on x (and its tangent dx) in place, the profiles
    at s, s + h/2, s + h in prof[0..2]; xs, dxs, ks, dks are work arrays."""
    h = 1.0 / _STEPS
    n = dx.shape[1]
    for stage in range(4):  # RK4: k1 at x, k2, k3 at x + h/2 k, k4 at x + h k3
        step = 0.0 if stage == 0 else (h if stage == 3 else 0.5 * h)
        for i in range(4):
            xs[i] = x[i] + step * ks[stage - 1, i] if stage else x[i]
            if tangents:
                for j in range(n):
                    prev = dks[stage - 1, i, j] if stage else 0.0
                    dxs[i, j] = dx[i, j] + step * prev
        at = 0 if stage == 0 else (2 if stage == 3 else 1)
        _rhs(xs, dxs, prof[at], duration, p, ks[stage], dks[stage], tangents)
    for i in range(4):
        x[i] += (h / 6.0) * (ks[0, i] + 2.0 * ks[1, i] + 2.0 * ks[2, i] + ks[3, i])
        if tangents:
            for j in range(n):
                dx[i, j] += (h / 6.0) * (
                    dks[0, i, j] + 2.0 * dks[1, i, j] + 2.0 * dks[2, i, j] + dks[3, i, j]
                )


@njit
def push_rollout(
    z: np.ndarray,
    p: np.ndarray,
    basis: np.ndarray,
    speed_line: bool,
    frictionless: bool,
    tangents: bool,
    terminal: np.ndarray,
    dterminal: np.ndarray,
    rows: np.ndarray,
    drows: np.ndarray,
    residuals: np.ndarray,
    dresiduals: np.ndarray,
    nodes: np.ndarray,
) -> None:
    """Roll the plan z out (module docstring) and write, in place:

    * ``terminal`` (3,): rho(T) - rho_LO [m], pdot(T) - pdot*_LO [m/s];
    * ``rows`` (node_rows * (STEPS + 1),): the scaled limit rows, node after node;
    * ``residuals`` (2 (STEPS + 1),): sqrt(w_k T / STEPS) (tau_s / S_s, tau_h / S_h) of
      node k (w_k the trapezoid weight) [s^0.5];
    * ``nodes`` (8, STEPS + 1): rho, rhodot, psi, ell, f_x, f_z, tau_s, tau_h per node;
    * if ``tangents``: ``dterminal``, ``drows``, ``dresiduals``, their derivatives with
      respect to z (one column per variable).

    ``p`` is the planner's parameter vector (:data:`PARAMETERS`), ``basis`` :data:`BASIS`.
    """
    n = z.shape[0]
    h = 1.0 / _STEPS
    duration = z[0]
    x = np.empty(4)
    dx = np.zeros((4, n))
    for i in range(4):
        x[i] = p[i]
    xs = np.empty(4)
    dxs = np.empty((4, n))
    ks = np.empty((4, 4))
    dks = np.empty((4, 4, n))
    prof = np.empty((3, 4, 1 + n))  # at s, s + h/2, s + h
    values = np.empty(6)
    tangent = np.empty((n, 6))
    scale_s, scale_h = p[18], p[19]
    n_rows = node_rows(speed_line, frictionless)
    limits = np.empty(n_rows)
    _profiles(basis, np.int64(0), z, p, prof[0])  # (not specialized on the literal 0)
    for k in range(_STEPS + 1):
        _node(x, dx, prof[0], p, values, tangent, tangents)
        base = k * n_rows
        _limit_rows(values, x[0] / p[20] - 1.0, p, speed_line, frictionless, limits)
        for i in range(n_rows):
            rows[base + i] = limits[i]
        weight = math.sqrt((0.5 if k == 0 or k == _STEPS else 1.0) * h * duration)
        residuals[2 * k] = weight * values[2] / scale_s
        residuals[2 * k + 1] = weight * values[3] / scale_h
        for i in range(4):
            nodes[i, k] = x[i]
            nodes[4 + i, k] = values[i]
        if tangents:
            for j in range(n):
                _limit_rows(tangent[j], dx[0, j] / p[20], p, speed_line, frictionless, limits)
                for i in range(n_rows):
                    drows[base + i, j] = limits[i]
                dw = 0.5 * weight / duration if j == 0 else 0.0
                dresiduals[2 * k, j] = (weight * tangent[j, 2] + dw * values[2]) / scale_s
                dresiduals[2 * k + 1, j] = (weight * tangent[j, 3] + dw * values[3]) / scale_h
        if k == _STEPS:
            break
        _profiles(basis, 2 * k + 1, z, p, prof[1])
        _profiles(basis, 2 * k + 2, z, p, prof[2])
        _rk4_step(x, dx, prof, duration, p, xs, dxs, ks, dks, tangents)
        for i in range(4):  # prof[0] = prof[2]
            for j in range(1 + n):
                prof[0, i, j] = prof[2, i, j]
    # the terminal velocity with edot(1) = -5 q_4 / T
    kappa = p[7]
    rho, rhodot, psi, ell = x[0], x[1], x[2], x[3]
    edot = prof[0, 2, 0]
    c, s = math.cos(psi), math.sin(psi)
    psidot = (ell - kappa * edot) / (rho * rho)
    vx, vz, _, _ = _polar_velocity(rho, rhodot, c, s, psidot, 0.0, 0.0, 0.0, 0.0)
    terminal[0], terminal[1], terminal[2] = rho - p[20], vx - p[21], vz - p[22]
    if tangents:
        for j in range(n):
            drho, dpsi = dx[0, j], dx[2, j]
            dpsidot = (dx[3, j] - kappa * prof[0, 2, 1 + j] - 2.0 * psidot * rho * drho) / (
                rho * rho
            )
            _, _, dvx, dvz = _polar_velocity(
                rho, rhodot, c, s, psidot, drho, dx[1, j], dpsi, dpsidot
            )
            dterminal[0, j], dterminal[1, j], dterminal[2, j] = drho, dvx, dvz
