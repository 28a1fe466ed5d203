"""The virtual CoM h(p, phi) of (12), (19), (37), (41): exact map and the Lemma 2 series.

With kappa = i_b / m_b and the pitch error e = phi - phi* (docs/errata.md E1: grad zeta := e),
Lemma 1 needs h with h_phi + H_p c~(p) = 0 (37), c~(p) = kappa I_bar c_phi^dagger(p) and
h = p on e = 0. Since I_bar c_phi = sum_j J (a_j - p) = k J (abar - p), with abar the toe
centroid and |c_phi|^2 = k |p - abar|^2 + S, S = sum_j |a_j - abar|^2,

    c~(p) = -omega(|p - abar|) J (p - abar),   omega(rho) = kappa / (rho^2 + S / k),

a rotation field about abar whose speed is constant on circles. (37) is solved by the flow of
dp/ds = c~(p) run for "time" -e (it commutes with its own vector field), so exactly

    h(p, phi) = abar + R(omega e) (p - abar)                                          (exact)

For one leg this is the CoM rotated about the toe by kappa e / |p - a|^2 (docs/errata.md E6).
The Lemma 2 series of order K is the Taylor polynomial of the same flow,
h_K = sum_{j <= K} (-e)^j / j! L^j p with L^0 p = p, L^{j+1} p = D(L^j p) c~, whose residual in
(37) is (-e)^K / K! L^{K+1} p = O(e^K) (Lemma 2). ``method="flow"`` integrates the flow
numerically (RK4) as an independent check of the closed form.

Every function returns the template coordinates r = h - abar (12) relative to the toe
centroid and their rate rdot = H_p pdot + h_phi phidot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from controllers.errors import ControllerError

__all__ = ["METHODS", "Method", "VirtualCoM", "c_tilde", "virtual_com"]

Method = Literal["exact", "series", "flow"]
#: The values of :data:`Method`.
METHODS: tuple[Method, ...] = ("exact", "series", "flow")


@dataclass(frozen=True)
class VirtualCoM:
    """Virtual leg r (12) and its rate, with the pieces of (37).

    Attributes
    ----------
    r, rdot : ndarray, shape (2,)
        Virtual CoM relative to the toe centroid [m] and its velocity [m/s]; the map's
        value in the world frame is h = abar + r.
    H_p : ndarray, shape (2, 2)
        D_p h.
    h_phi : ndarray, shape (2,)
        D_phi h [m/rad].
    """

    r: np.ndarray
    rdot: np.ndarray
    H_p: np.ndarray
    h_phi: np.ndarray


def c_tilde(p: np.ndarray, toes: np.ndarray, kappa: float) -> np.ndarray:
    """c~(p) = kappa I_bar c_phi^dagger(p) of Lemma 2 [m/rad], shape (2,)."""
    toes = np.asarray(toes, dtype=float)
    rel = toes - p
    cphi_sq = float(np.sum(rel * rel))
    s = rel.sum(axis=0)  # sum_j (a_j - p)
    return kappa * np.array([-s[1], s[0]]) / cphi_sq


def _exact(p, phi, phi_target, pdot, phidot, toes, kappa) -> VirtualCoM:
    k = len(toes)
    abar = toes.mean(axis=0)
    spread = float(np.sum((toes - abar) ** 2)) / k  # S / k
    d = p - abar
    rho2 = float(d @ d)
    den = rho2 + spread
    omega = kappa / den
    e = phi - phi_target
    th = omega * e
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, -s], [s, c]])
    r = rot @ d
    jr = np.array([-r[1], r[0]])  # J R d
    grad_th = -2.0 * e * kappa * d / (den * den)  # d theta / d p
    h_p = rot + np.outer(jr, grad_th)
    h_phi = omega * jr
    rdot = h_p @ pdot + h_phi * phidot
    return VirtualCoM(r, rdot, h_p, h_phi)


def _flow(p, phi, phi_target, pdot, phidot, toes, kappa, steps: int = 200) -> VirtualCoM:
    """Integrate dp/ds = c~(p) from s = 0 to s = -e with RK4, with central differences."""

    def flow(p0: np.ndarray, e: float) -> np.ndarray:
        q = p0.copy()
        h = -e / steps
        for _ in range(steps):
            k1 = c_tilde(q, toes, kappa)
            k2 = c_tilde(q + 0.5 * h * k1, toes, kappa)
            k3 = c_tilde(q + 0.5 * h * k2, toes, kappa)
            k4 = c_tilde(q + h * k3, toes, kappa)
            q = q + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        return q

    e = phi - phi_target
    hh = flow(p, e)
    eps = 1e-6
    h_p = np.column_stack(
        [(flow(p + eps * u, e) - flow(p - eps * u, e)) / (2 * eps) for u in np.eye(2)]
    )
    h_phi = (flow(p, e + eps) - flow(p, e - eps)) / (2 * eps)
    abar = toes.mean(axis=0)
    return VirtualCoM(hh - abar, h_p @ pdot + h_phi * phidot, h_p, h_phi)


@lru_cache(maxsize=32)
def _series_function(order: int, legs: int):
    """CasADi function (p, e, toes, kappa) -> (h, H_p, h_phi) of the order-K series (41)."""
    import casadi as ca

    p = ca.SX.sym("p", 2)
    e = ca.SX.sym("e")
    kappa = ca.SX.sym("kappa")
    toes = ca.SX.sym("toes", 2, legs)
    sx = sum(toes[0, j] - p[0] for j in range(legs))
    sz = sum(toes[1, j] - p[1] for j in range(legs))
    cphi_sq = sum((toes[0, j] - p[0]) ** 2 + (toes[1, j] - p[1]) ** 2 for j in range(legs))
    ct = kappa * ca.vertcat(-sz, sx) / cphi_sq
    term = p
    h = p
    for j in range(1, order + 1):
        term = ca.mtimes(ca.jacobian(term, p), ct)  # L^j p
        h = h + (-e) ** j / math.factorial(j) * term
    return ca.Function(
        "virtual_com_series",
        [p, e, ca.vec(toes), kappa],
        [h, ca.jacobian(h, p), ca.jacobian(h, e)],
    )


def _series(p, phi, phi_target, pdot, phidot, toes, kappa, order: int) -> VirtualCoM:
    fn = _series_function(order, len(toes))
    hh, h_p, h_e = fn(p, phi - phi_target, toes.ravel(), kappa)
    hh = np.asarray(hh).ravel()
    h_p = np.asarray(h_p)
    h_phi = np.asarray(h_e).ravel()
    abar = toes.mean(axis=0)
    return VirtualCoM(hh - abar, h_p @ pdot + h_phi * phidot, h_p, h_phi)


def virtual_com(
    x: np.ndarray,
    xdot: np.ndarray,
    toes: np.ndarray,
    kappa: float,
    phi_target: float,
    method: Method = "exact",
    order: int = 2,
) -> VirtualCoM:
    """Virtual leg r (12) and rdot for a body state with the stance toes ``toes``.

    Parameters
    ----------
    x, xdot : ndarray, shape (3,)
        Body configuration and velocity.
    toes : ndarray, shape (k, 2)
        Stance toe positions [m].
    kappa : float
        i_b / m_b [m^2] of the controller's model.
    phi_target : float
        Pitch target phi* [rad]; e = phi - phi*.
    method : {"exact", "series", "flow"}
        Closed-form flow, the Lemma 2 series (41) of ``order``, or numerical integration.
    order : int
        Series order K >= 0 (``method="series"``); K = 1 is (19).
    """
    x = np.asarray(x, dtype=float)
    xdot = np.asarray(xdot, dtype=float)
    toes = np.asarray(toes, dtype=float).reshape(-1, 2)
    args = (x[:2], float(x[2]), float(phi_target), xdot[:2], float(xdot[2]), toes, float(kappa))
    if method == "exact":
        return _exact(*args)
    if method == "flow":
        return _flow(*args)
    if method == "series":
        if not isinstance(order, int) or order < 0:
            raise ControllerError(f"order = {order!r} is out of range; allowed: integer >= 0")
        return _series(*args, order=order)
    raise ControllerError(f"method = {method!r}; allowed: exact, series, flow")
