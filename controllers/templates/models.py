"""Template models (Fig. 2A) that can be rolled out from a state: SLIP (26), CFA and FA.

All are a point mass m_b at r (relative to the virtual toe) under gravity and a leg force:

    m_b rddot = -m_b g e_z + F(t, r, rdot)

* UA with a radial spring, SLIP (26): F = -k (|r| - rho0) rhat;
* CFA: F = u_c(t, r, rdot) rhat (central force);
* FA: any planar F(t, r, rdot).

Rollouts use scipy's DOP853 with tight tolerances (rtol 1e-12, atol 1e-12 by default) so they
serve as references for the simulator (whose RK4 error is far larger).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["Rollout", "cfa_force", "rollout", "slip_force"]

Force = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


class Rollout(NamedTuple):
    """Template trajectory: times [s], r (N, 2) [m], rdot (N, 2) [m/s]."""

    t: np.ndarray
    r: np.ndarray
    rdot: np.ndarray


def slip_force(stiffness: float, rest_length: float) -> Force:
    """The SLIP leg force of (26): -k (|r| - rho0) rhat [N]."""

    def force(t: float, r: np.ndarray, rdot: np.ndarray) -> np.ndarray:
        rho = math.hypot(r[0], r[1])
        return -stiffness * (rho - rest_length) * r / rho

    return force


def cfa_force(u_c: Callable[[float, np.ndarray, np.ndarray], float]) -> Force:
    """A central force u_c(t, r, rdot) rhat [N] (CFA template)."""

    def force(t: float, r: np.ndarray, rdot: np.ndarray) -> np.ndarray:
        return u_c(t, r, rdot) * r / math.hypot(r[0], r[1])

    return force


def rollout(
    r0: np.ndarray,
    rdot0: np.ndarray,
    times: np.ndarray,
    mass: float,
    gravity: float,
    force: Force,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> Rollout:
    """Integrate m rddot = -m g e_z + F from (r0, rdot0) and sample at ``times`` [s]."""
    times = np.asarray(times, dtype=float)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        acc = force(t, y[:2], y[2:]) / mass
        return np.array([y[2], y[3], acc[0], acc[1] - gravity])

    y0 = np.concatenate((np.asarray(r0, float), np.asarray(rdot0, float)))
    sol = solve_ivp(
        rhs, (times[0], times[-1]), y0, method="DOP853", t_eval=times, rtol=rtol, atol=atol
    )
    return Rollout(sol.t, sol.y[:2].T, sol.y[2:].T)
