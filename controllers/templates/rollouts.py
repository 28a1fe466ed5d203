"""Horizon references of the FA servo and the UA (SLIP) template for horizon backends.

Each builder returns ``rollout_fn(y0, N, dt) -> (N + 1, 6)`` of
:class:`~controllers.interface.TemplateReference`: the template's own motion from the body
state y0 = (p, phi, pdot, phidot) [m, rad, m/s, rad/s], rows y*_k at t = k dt, with the pitch
held at phi* (phidot* = 0) as the CFA leap's rollouts do (:mod:`controllers.templates.leap`).
Both act on the physical CoM p, the coordinates of the MPC that consumes them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["RolloutFn", "servo_rollout", "slip_rollout"]

#: ``rollout_fn(y0, N, dt) -> (N + 1, 6)``.
RolloutFn = Callable[[np.ndarray, int, float], np.ndarray]


def servo_rollout(
    target: np.ndarray, k_v: float, phi_target: float, tolerance: float, gravity: float
) -> RolloutFn:
    """The FA velocity servo of :class:`~controllers.templates.servo.FAServo`, unsaturated
    (sigma = 1): F_T = m_b g e_z + m_b k_v (v* - pdot) gives pddot = k_v (v* - pdot), so in
    closed form pdot(t) = v* + (v0 - v*) e^{-k_v t} and
    p(t) = p0 + v* t + (v0 - v*) (1 - e^{-k_v t}) / k_v, until the release the servo requests
    at |pdot - v*| = ``tolerance`` (t_r = ln(|v0 - v*| / tolerance) / k_v), ballistic after.
    The MPC's own effort and friction rows decide what the legs can deliver of it.

    Parameters
    ----------
    target : ndarray, shape (2,)
        v* [m/s].
    k_v : float
        Servo bandwidth [1/s], > 0.
    phi_target : float
        phi* [rad].
    tolerance : float
        Release tolerance [m/s], > 0.
    gravity : float
        g [m/s^2].
    """
    v_star = np.asarray(target, dtype=float)

    def rollout(y0: np.ndarray, n: int, dt: float) -> np.ndarray:
        p0, v0 = np.asarray(y0[:2], float), np.asarray(y0[3:5], float)
        gap = float(np.hypot(*(v0 - v_star)))
        t_release = math.log(gap / tolerance) / k_v if gap > tolerance else 0.0
        t = np.arange(n + 1) * dt
        ts = np.minimum(t, t_release)[:, None]  # servo phase
        decay = np.exp(-k_v * ts)
        vel = v_star + (v0 - v_star) * decay
        pos = p0 + v_star * ts + (v0 - v_star) * (1.0 - decay) / k_v
        tb = (t - ts[:, 0])[:, None]  # ballistic phase after the release
        drop = np.array([0.0, -gravity])
        pos = pos + vel * tb + 0.5 * drop * tb * tb
        vel = vel + drop * tb
        out = np.zeros((n + 1, 6))
        out[:, :2], out[:, 2], out[:, 3:5] = pos, phi_target, vel
        return out

    return rollout


def slip_rollout(
    toe: np.ndarray,
    stiffness: float,
    rest_length: float,
    mass: float,
    gravity: float,
    phi_target: float,
) -> RolloutFn:
    """The SLIP (26) about the toe a: m_b pddot = -m_b g e_z - k (|p - a| - rho0) (p - a) /
    |p - a|, ballistic once the leg is back at rho0 while extending (the SLIP liftoff), by
    semi-implicit Euler with the backend's step. The CoM stands for the hip: exact for the
    catalog hopper (hip at the CoM, Sec. IV-A), whose passive dynamics are this SLIP when the
    hip torque is zero.

    Parameters
    ----------
    toe : ndarray, shape (2,)
        a [m].
    stiffness, rest_length : float
        k [N/m] and rho0 [m] of (24).
    mass, gravity : float
        m_b [kg], g [m/s^2].
    phi_target : float
        phi* [rad].
    """
    ax, az = (float(v) for v in toe)
    ratio = stiffness / mass

    def rollout(y0: np.ndarray, n: int, dt: float) -> np.ndarray:
        px, pz, vx, vz = float(y0[0]), float(y0[1]), float(y0[3]), float(y0[4])
        out = np.empty((n + 1, 6))
        flight = False
        for k in range(n + 1):
            out[k] = (px, pz, phi_target, vx, vz, 0.0)
            dx, dz = px - ax, pz - az
            rho = math.hypot(dx, dz)
            flight = flight or (rho >= rest_length and dx * vx + dz * vz > 0)
            spring = 0.0 if flight else ratio * (rho - rest_length) / rho
            vx -= dt * spring * dx
            vz -= dt * (spring * dz + gravity)
            px += dt * vx
            pz += dt * vz
        return out

    return rollout
