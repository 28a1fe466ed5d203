"""Compiled stance step of :class:`~controllers.templates.leap.ImprovedLeap`.

:func:`leap_stance_kernel` evaluates, in one call, what ``ImprovedLeap.stance`` does every
control step in Python (the readable reference; ``tests/test_compiled.py`` checks the two
equal): the plan's force profile, planned radial speed and pitch error
(:class:`~controllers.templates.leap_planner.PushPlan`: Horner's rule on the power-basis
coefficients, linear interpolation between the rollout's nodes), the radial law
u_c = u_plan(t + h/2) + k_v (rhodot_plan(t) - rhodot) with its last-period blend, and the
pitch reference phi_ref = phi* + e + (i_b eddot + k_d edot) / k_p. The switch is
:func:`plants.kernels.compiled`, read at touchdown.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.templates.leap_planner import STEPS, PushPlan
from plants.kernels import njit

__all__ = ["LEAP_OUT", "leap_stance_kernel", "plan_arrays"]

#: Entries of the kernel's output: u_c [N], u_plan [N], phi_ref [rad], pushing, release,
#: final (0/1).
LEAP_OUT = 6


def plan_arrays(plan: PushPlan) -> tuple[np.ndarray, np.ndarray]:
    """The plan's polynomials (force, e, edot, eddot; power basis, lowest first, zero-padded
    to one length: Horner's rule on leading zeros is exact) and its radial-speed nodes."""
    polys = plan._polynomials
    width = max(len(p) for p in polys)
    table = np.zeros((len(polys), width))
    for i, p in enumerate(polys):
        table[i, : len(p)] = p
    return table, np.ascontiguousarray(plan.radial_speeds, dtype=float)


@njit
def _horner(table: np.ndarray, row: int, s: float) -> float:
    out = 0.0
    for i in range(table.shape[1] - 1, -1, -1):
        out = out * s + table[row, i]
    return out


@njit
def _clip_s(t: float, duration: float) -> float:
    return min(max(t / duration, 0.0), 1.0)


@njit
def leap_stance_kernel(
    table: np.ndarray,
    speeds: np.ndarray,
    params: np.ndarray,
    state: np.ndarray,
    out: np.ndarray,
) -> None:
    """One stance step of the improved leap (module docstring) into ``out`` (:data:`LEAP_OUT`).

    Parameters
    ----------
    table, speeds : ndarray
        :func:`plan_arrays` of the plan in force.
    params : ndarray, shape (11,)
        Plan duration T [s], switch time [s], h/2 [s], k_v [N s/m], rho_LO [m], m_b [kg],
        g [m/s^2], i_b [kg m^2], k_d, k_p of (15), phi* [rad].
    state : ndarray, shape (7,)
        Time since the plan's start [s], rho [m], rhodot [m/s], psi [rad] of the physical
        CoM about the toe, pushing and final flags (0/1), the clock slack [s].
    """
    duration, switch, half, k_v, rho_lo = params[0], params[1], params[2], params[3], params[4]
    mass, gravity, inertia, kd, kp, phi_target = (
        params[5],
        params[6],
        params[7],
        params[8],
        params[9],
        params[10],
    )
    t, rho, rhodot, psi = state[0], state[1], state[2], state[3]
    pushing, final = state[4] != 0.0, state[5] != 0.0
    if not pushing and t >= switch - state[6]:
        pushing = True
    release = pushing and (rho >= rho_lo or final)
    u_plan = _horner(table, 0, _clip_s(t + half, duration))
    k = _clip_s(t, duration) * STEPS
    i = min(int(k), STEPS - 1)
    w = k - i
    feedback = k_v * ((1 - w) * speeds[i] + w * speeds[i + 1] - rhodot)
    u_c = u_plan + feedback
    period = 2.0 * half
    if pushing and not release and rhodot > 0 and rho + rhodot * period > rho_lo:
        part = (rho_lo - rho) / (rhodot * period)
        u_plan = _horner(table, 0, _clip_s(t + part * half, duration))
        u_c = part * (u_plan + feedback) + (1 - part) * mass * gravity * math.sin(psi)
        final = True
    e = edot = eddot = 0.0
    if t < duration:
        s = _clip_s(t, duration)
        e, edot = _horner(table, 1, s), _horner(table, 2, s)
    if t + half < duration:
        eddot = _horner(table, 3, _clip_s(t + half, duration))
    out[0], out[1] = u_c, u_plan
    out[2] = phi_target + e + (inertia * eddot + kd * edot) / kp
    out[3] = 1.0 if pushing else 0.0
    out[4] = 1.0 if release else 0.0
    out[5] = 1.0 if final else 0.0
