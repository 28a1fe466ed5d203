"""Compiled servo scale of :class:`~controllers.templates.servo.FAServo` (its per-step work).

:func:`servo_scale_kernel` does what ``FAServo.servo_scale`` does in Python (the readable
reference; ``tests/test_compiled.py`` checks the two equal): the stance legs' Jacobians and
joint speeds from (5)/(11) (:func:`plants.kernels.stance_kernel`), the minimum-norm
pitch-neutral toe forces carrying a template force (Prop. 2: sum f_j = F, sum c_j . f_j = 0,
solved by elimination: with s = sum c_j, (k |c|^2 - |s|^2) w = -s . F and
f_j = (F - s w) / k + c_j w), the pitch input's toe forces -c_phi u_phi / |c_phi|^2 (14),
the efforts tau = -A_theta^T f (5) against the actuators' region at the joint speeds
(:mod:`plants.actuators`) and the friction cone rows, and the largest feasible sigma.
The switch is :func:`plants.kernels.compiled`, read at touchdown.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.templates.state_kernel import template_coordinates
from plants.kernels import available, njit, stance_kernel

__all__ = ["SERVO_FUSED_HEAD", "SERVO_FUSED_KEYS", "servo_fused_step", "servo_scale_kernel"]


@njit
def _interval(base: float, part: float, low: float, up: float, lo: float, hi: float):
    """:func:`~controllers.templates.servo.feasible_interval` for one row: (lo, hi, ok)."""
    if part > 0.0:
        return max(lo, (low - base) / part), min(hi, (up - base) / part), True
    if part < 0.0:
        return max(lo, (up - base) / part), min(hi, (low - base) / part), True
    return lo, hi, low <= base <= up


@njit
def _split(c, k: int, fx: float, fz: float, f) -> bool:
    """Minimum-norm toe forces ``f`` (2k) with sum f_j = (fx, fz) and c . f = 0 (module
    docstring); False when the toes coincide (the system is singular)."""
    sx = sz = c_sq = 0.0
    for j in range(k):
        sx += c[2 * j]
        sz += c[2 * j + 1]
        c_sq += c[2 * j] * c[2 * j] + c[2 * j + 1] * c[2 * j + 1]
    den = k * c_sq - (sx * sx + sz * sz)
    if not den > 1e-9 * c_sq:
        return False
    w = -(sx * fx + sz * fz) / den
    for j in range(k):
        f[2 * j] = (fx - sx * w) / k + c[2 * j] * w
        f[2 * j + 1] = (fz - sz * w) / k + c[2 * j + 1] * w
    return True


@njit
def servo_scale_kernel(legs, body, x, xdot, toes, support, servo, params, out) -> None:
    """The servo scale sigma of ``FAServo.servo_scale`` into ``out[1]`` (``out[0]`` the
    status: 0, or nonzero when the reference path must run).

    ``legs``, ``body``, ``x``, ``xdot``, ``toes`` as for
    :func:`controllers.anchoring.kernels.pointwise_kernel` (every stance leg fully
    actuated); ``support``, ``servo`` the two parts of F_T [N]; ``params`` = (k_p, k_d,
    phi*, 1 - effort_margin, mu_ctrl, then per actuator its peak effort and no-load speed).
    """
    k = legs.shape[0]
    n = 2 * k
    work = np.empty(6 + n + 3 + 10 * k + 3 * n)
    y, tau0 = work[:6], work[6 : 6 + n]
    geo = work[6 + n : 9 + n + 10 * k]
    o = 9 + n + 10 * k
    c, base, part = work[o : o + n], work[o + n : o + 2 * n], work[o + 2 * n : o + 3 * n]
    for i in range(3):
        y[i], y[3 + i] = x[i], xdot[i]
    for i in range(n):
        tau0[i] = 0.0
    if stance_kernel(legs, body, y, toes, tau0, geo):
        out[0] = 1.0
        return
    theta_dot, jac = geo[3 + n : 3 + 2 * n], geo[3 + 3 * n :]
    c_sq = 0.0
    for j in range(k):
        c[2 * j], c[2 * j + 1] = -(toes[j, 1] - x[1]), toes[j, 0] - x[0]  # J (a_j - p)
        c_sq += c[2 * j] * c[2 * j] + c[2 * j + 1] * c[2 * j + 1]
    if not (_split(c, k, support[0], support[1], base) and _split(c, k, servo[0], servo[1], part)):
        out[0] = 2.0
        return
    u_phi = params[0] * (x[2] - params[2]) + params[1] * xdot[2]
    for i in range(n):
        base[i] += -c[i] * (u_phi / c_sq)
    keep, mu = params[3], params[4]
    lo, hi, ok = 0.0, 1.0, True  # the actuators' rows: tau = -A_theta^T f, leg by leg
    for j in range(k):
        a = jac[4 * j : 4 * j + 4]
        for q in range(2):  # column q of R D g_j: (a[q], a[2 + q])
            b = -(a[q] * base[2 * j] + a[2 + q] * base[2 * j + 1])
            p = -(a[q] * part[2 * j] + a[2 + q] * part[2 * j + 1])
            i = 2 * j + q
            low, up = available(params[5 + 2 * i], theta_dot[i], params[6 + 2 * i])
            lo, hi, row_ok = _interval(b, p, keep * low, keep * up, lo, hi)
            ok = ok and row_ok
    if not ok:
        lo, hi = 1.0, 0.0
    lo_c, hi_c, ok_c = 0.0, 1.0, True  # the cone rows f_x - mu f_z <= 0, -f_x - mu f_z <= 0
    for j in range(k):
        bx, bz, px, pz = base[2 * j], base[2 * j + 1], part[2 * j], part[2 * j + 1]
        lo_c, hi_c, row_ok = _interval(bx - mu * bz, px - mu * pz, -math.inf, 0.0, lo_c, hi_c)
        ok_c = ok_c and row_ok
        lo_c, hi_c, row_ok = _interval(-bx - mu * bz, -px - mu * pz, -math.inf, 0.0, lo_c, hi_c)
        ok_c = ok_c and row_ok
    if not ok_c:
        lo_c, hi_c = 1.0, 0.0
    out[0] = 0.0
    if max(lo, lo_c) <= min(hi, hi_c):
        out[1] = min(hi, hi_c)
    else:
        out[1] = max(hi, 0.0)  # no sigma meets every row: the actuators' rows win


#: The diagnostics :func:`servo_fused_step` writes every step, in its order.
SERVO_FUSED_KEYS = (
    "template_mode", "u_c", "chi", "force_x", "force_z",
    "velocity_error", "max_leg_length", "servo_scale",
)  # fmt: skip
#: Entries of :func:`servo_fused_step`'s ``params`` before the variable-length blocks.
SERVO_FUSED_HEAD = 16


@njit
def servo_fused_step(p, x, xdot, toes, t, force, diag) -> tuple[bool, float]:
    """:class:`~controllers.templates.servo.FAServo`'s stance step inside the fused control
    step (its ``stance`` is the reference): the template velocity
    (:func:`~controllers.templates.state_kernel.template_coordinates`), the servo scale
    (:func:`servo_scale_kernel`), F_T = m_b g e_z + sigma m_b k_v (v* - rdot) into
    ``force``, the release test, the diagnostics (:data:`SERVO_FUSED_KEYS`) into ``diag``.
    ``p`` = two unused memory entries, k_v [1/s], m_b [kg], g [m/s^2], tolerance [m/s],
    max_leg_length [m], phi* [rad], v* (2) [m/s], kappa [m^2], virtual coordinates (0/1),
    the servo kernel's parameter count, then (m_b, i_b, g), its parameters, the hip offsets
    (k, 2) [m] and the stance legs' table (k, 12). Returns (release, phi* [rad]); a NaN
    pitch target when the servo kernel defers."""
    k_v, mass, gravity, tol, max_len, phi_target = p[2], p[3], p[4], p[5], p[6], p[7]
    ts = template_coordinates(x, xdot, toes, p[10], phi_target, p[11] != 0.0)
    ex, ez = p[8] - ts[2], p[9] - ts[3]
    k = toes.shape[0]
    n = int(p[12])
    o = SERVO_FUSED_HEAD
    body, params = p[o - 3 : o], p[o : o + n]
    hips = p[o + n : o + n + 2 * k]
    legs = p[o + n + 2 * k : o + n + 14 * k].reshape(k, 12)
    support, servo, out = np.empty(2), np.empty(2), np.empty(2)
    support[0], support[1] = 0.0, mass * gravity
    servo[0], servo[1] = mass * k_v * ex, mass * k_v * ez
    servo_scale_kernel(legs, body, x, xdot, toes, support, servo, params, out)
    if out[0] != 0.0:
        return False, math.nan
    sigma = out[1]
    force[0], force[1] = support[0] + sigma * servo[0], support[1] + sigma * servo[1]
    c, s = math.cos(x[2]), math.sin(x[2])
    longest = 0.0
    for j in range(k):  # g_j = R^T (a_j - p) - d_j
        rx, rz = toes[j, 0] - x[0], toes[j, 1] - x[1]
        longest = max(
            longest, math.hypot(c * rx + s * rz - hips[2 * j], -s * rx + c * rz - hips[2 * j + 1])
        )
    error = math.hypot(ex, ez)
    diag[0], diag[1], diag[2] = 3.0, math.nan, math.nan  # MODE_CODES of servo; no u_c, chi
    diag[3], diag[4], diag[5], diag[6], diag[7] = force[0], force[1], error, longest, sigma
    return error < tol or longest >= max_len, phi_target
