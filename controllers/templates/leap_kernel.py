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
from controllers.templates.state_kernel import template_coordinates
from plants.kernels import njit

__all__ = [
    "LEAP_FUSED_HEAD",
    "LEAP_FUSED_KEYS",
    "LEAP_OUT",
    "PAPER_FUSED_KEYS",
    "leap_fused_params",
    "leap_fused_step",
    "leap_stance_kernel",
    "paper_fused_step",
    "paper_plan_kernel",
    "paper_rollout_kernel",
    "paper_rollout_python",
    "plan_arrays",
    "rollout_kernel",
    "rollout_python",
]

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


#: The plan table's rows (force, pitch error, its rate, its acceleration) as int64 values:
#: a literal row number would compile :func:`_horner` once per literal.
_FORCE, _PITCH, _PITCH_RATE, _PITCH_ACCEL = (np.int64(i) for i in range(4))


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
def _leap_law(table, speeds, params, t, rho, rhodot, psi, pushing, final, slack):
    """The law of :func:`leap_stance_kernel` on scalars: (u_c [N], u_plan [N], phi_ref
    [rad], pushing, release, final)."""
    duration, switch, half, k_v, rho_lo = params[0], params[1], params[2], params[3], params[4]
    mass, gravity, inertia, kd, kp, phi_target = (
        params[5],
        params[6],
        params[7],
        params[8],
        params[9],
        params[10],
    )
    if not pushing and t >= switch - slack:
        pushing = True
    release = pushing and (rho >= rho_lo or final)
    u_plan = _horner(table, _FORCE, _clip_s(t + half, duration))
    k = _clip_s(t, duration) * STEPS
    i = min(int(k), STEPS - 1)
    w = k - i
    feedback = k_v * ((1 - w) * speeds[i] + w * speeds[i + 1] - rhodot)
    u_c = u_plan + feedback
    period = 2.0 * half
    if pushing and not release and rhodot > 0 and rho + rhodot * period > rho_lo:
        part = (rho_lo - rho) / (rhodot * period)
        u_plan = _horner(table, _FORCE, _clip_s(t + part * half, duration))
        u_c = part * (u_plan + feedback) + (1 - part) * mass * gravity * math.sin(psi)
        final = True
    e = edot = eddot = 0.0
    if t < duration:
        s = _clip_s(t, duration)
        e, edot = _horner(table, _PITCH, s), _horner(table, _PITCH_RATE, s)
    if t + half < duration:
        eddot = _horner(table, _PITCH_ACCEL, _clip_s(t + half, duration))
    phi_ref = phi_target + e + (inertia * eddot + kd * edot) / kp
    return u_c, u_plan, phi_ref, pushing, release, final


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
    u_c, u_plan, phi_ref, pushing, release, final = _leap_law(
        table, speeds, params, state[0], state[1], state[2], state[3],
        state[4] != 0.0, state[5] != 0.0, state[6],
    )  # fmt: skip
    out[0], out[1], out[2] = u_c, u_plan, phi_ref
    out[3] = 1.0 if pushing else 0.0
    out[4] = 1.0 if release else 0.0
    out[5] = 1.0 if final else 0.0


#: Leading entries of :func:`leap_fused_step`'s ``params``: the memory (pushing, final),
#: the clock slack [s], the plan's start time [s] and the polynomials' length W.
LEAP_FUSED_HEAD = 5
#: The diagnostics :func:`leap_fused_step` writes every step, in its order.
LEAP_FUSED_KEYS = (
    "template_mode", "u_c", "chi", "force_x", "force_z", "u_c_plan", "phi_reference"
)  # fmt: skip


def leap_fused_params(
    memory: tuple[bool, bool],
    slack: float,
    t_plan: float,
    plan: tuple[np.ndarray, np.ndarray],
    params: np.ndarray,
) -> np.ndarray:
    """The improved leap's block of the fused step (:func:`leap_fused_step`): the head
    (:data:`LEAP_FUSED_HEAD`), the 11 ``params`` of :func:`leap_stance_kernel`, the plan
    table and its radial speeds (:func:`plan_arrays`)."""
    table, speeds = plan
    head = (float(memory[0]), float(memory[1]), slack, t_plan, table.shape[1])
    return np.concatenate((head, params, table.ravel(), speeds))


@njit
def leap_fused_step(p, x, xdot, toes, t, force, diag) -> tuple[bool, float]:
    """The improved leap's stance step inside the fused control step
    (:mod:`controllers.fused`): the template state of the physical CoM about the one toe
    (:func:`controllers.templates.state.template_state`), :func:`_leap_law`, the template
    force F_T = u_c (cos psi, sin psi) along p - a into ``force`` and the step's
    diagnostics (:data:`LEAP_FUSED_KEYS`) into ``diag``; updates the memory in ``p``
    (:func:`leap_fused_params`). Returns (release, phi_ref [rad])."""
    dx, dz = x[0] - toes[0, 0], x[1] - toes[0, 1]  # p - a
    rho = math.hypot(dx, dz)
    rhodot = (dx * xdot[0] + dz * xdot[1]) / rho
    psi = math.atan2(dz, dx)
    w = int(p[4])
    o = LEAP_FUSED_HEAD + 11
    table = p[o : o + 4 * w].reshape(4, w)
    u_c, u_plan, phi_ref, pushing, release, final = _leap_law(
        table, p[o + 4 * w :], p[LEAP_FUSED_HEAD:o], t - p[3], rho, rhodot, psi,
        p[0] != 0.0, p[1] != 0.0, p[2],
    )  # fmt: skip
    p[0] = 1.0 if pushing else 0.0
    p[1] = 1.0 if final else 0.0
    force[0], force[1] = u_c * math.cos(psi), u_c * math.sin(psi)
    diag[0] = 2.0 if pushing else 1.0  # MODE_CODES of push and wait
    diag[1], diag[2], diag[3], diag[4] = u_c, p[0], force[0], force[1]
    diag[5], diag[6] = u_plan, phi_ref
    return release, phi_ref


def rollout_python(
    state: np.ndarray,
    params: np.ndarray,
    times: np.ndarray,
    profiles: np.ndarray,
    dt: float,
    out: np.ndarray,
) -> None:
    """The template's rollout (:meth:`ImprovedLeap._rollout_function`, its docstring has the
    model) into ``out`` (n + 1, 6): semi-implicit Euler of the reduced dynamics with the
    radial law along the plan. ``state`` = (rho, psi, rhodot, ell) at ``times[0]``;
    ``params`` = (toe_x, toe_z, kappa, g, m, phi*, k_v, rho_LO, switch time);
    ``profiles`` (4, n + 1) = the plan's e, edot, u_c and rhodot at ``times``
    (:meth:`~controllers.templates.leap_planner.PushPlan.sample`). The readable reference of
    :func:`rollout_kernel` (the same code, compiled)."""
    rho, psi, rhodot, ell = state[0], state[1], state[2], state[3]
    toe_x, toe_z, kappa, g, mass = params[0], params[1], params[2], params[3], params[4]
    phi_target, k_v, rho_lo, switch = params[5], params[6], params[7], params[8]
    released = False
    for k in range(times.shape[0]):
        e, edot = profiles[0, k], profiles[1, k]
        psidot = (ell - kappa * edot) / (rho * rho)
        c, s = math.cos(psi), math.sin(psi)
        out[k, 0] = toe_x + rho * c
        out[k, 1] = toe_z + rho * s
        out[k, 2] = phi_target + e
        out[k, 3] = rhodot * c - rho * psidot * s
        out[k, 4] = rhodot * s + rho * psidot * c
        out[k, 5] = edot
        released = released or (times[k] >= switch and rho >= rho_lo)
        u_c = 0.0 if released else profiles[2, k] + k_v * (profiles[3, k] - rhodot)
        rhodot += dt * (rho * psidot * psidot - g * s + u_c / mass)  # semi-implicit Euler
        rho += dt * rhodot
        ell -= dt * g * rho * c
        psi += dt * psidot


#: :func:`rollout_python` compiled (numba, cached on disk).
rollout_kernel = njit(rollout_python)


def paper_rollout_python(state: np.ndarray, params: np.ndarray, dt: float, out: np.ndarray) -> None:
    """:class:`~controllers.templates.leap.PaperLeap`'s rollout into ``out`` (n + 1, 6): the
    CFA point-mass template (30) with the switch plan (32)-(34) frozen, semi-implicit Euler
    (the model: ``PaperLeap._rollout_function``'s docstring). ``state`` = (rho [m], psi
    [rad], rhodot [m/s], (p - a) x pdot [m^2/s]) about the toe; ``params`` = (toe_x, toe_z
    [m], g [m/s^2], m [kg], phi* [rad], k_v [N s/m], rho_LO [m], psi_p [rad], rhodot_p
    [m/s], direction sign(alpha), pushing at the start (0/1)). The readable reference of
    :func:`paper_rollout_kernel` (the same code, compiled)."""
    rho, psi, rhodot = state[0], state[1], state[2]
    psidot = state[3] / (rho * rho)
    toe_x, toe_z, g, mass, phi_target = params[0], params[1], params[2], params[3], params[4]
    k_v, rho_lo, psi_switch, rhodot_p, sigma = params[5], params[6], params[7], params[8], params[9]
    push = params[10] != 0.0
    for k in range(out.shape[0]):
        c, s = math.cos(psi), math.sin(psi)
        out[k, 0] = toe_x + rho * c
        out[k, 1] = toe_z + rho * s
        out[k, 2] = phi_target
        out[k, 3] = rhodot * c - rho * psidot * s
        out[k, 4] = rhodot * s + rho * psidot * c
        out[k, 5] = 0.0
        if not push and sigma * (psi - psi_switch) >= 0:
            push = True  # chi_p of (30) past 1/2
        u_c = k_v * ((rhodot_p if push else 0.0) - rhodot)  # (30)
        if push and rho >= rho_lo:  # released: ballistic after liftoff
            u_c = 0.0
        rhoddot = rho * psidot * psidot - g * s + u_c / mass
        psiddot = (-2.0 * rhodot * psidot - g * c) / rho
        rhodot += dt * rhoddot  # semi-implicit Euler
        psidot += dt * psiddot
        rho += dt * rhodot
        psi += dt * psidot


#: :func:`paper_rollout_python` compiled (numba, cached on disk).
paper_rollout_kernel = njit(paper_rollout_python)


@njit
def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@njit
def paper_plan_kernel(alpha: float, rho_p: float, rho_lo: float, vx: float, vz: float, psi_now):
    """:func:`~controllers.templates.leap_planner.paper_plan` (its reference) on scalars:
    (psi_LO, psi_p [rad], rhodot_p [m/s], feasible)."""
    speed = math.hypot(vx, vz)
    beta = math.atan2(-vx, vz)
    cos_arg = alpha / (rho_lo * speed)
    feasible = abs(cos_arg) <= 1.0
    delta = math.acos(max(-1.0, min(1.0, cos_arg)))
    sigma = 1.0 if alpha >= 0 else -1.0
    roots = (_wrap(beta + delta), _wrap(beta - delta))
    # the root above the ground (0 < psi < pi) ahead in the direction of travel, the
    # nearest one of those that qualify (each filter dropped when nothing passes it)
    above = (0.0 < roots[0] < math.pi, 0.0 < roots[1] < math.pi)
    if not (above[0] or above[1]):
        above = (True, True)
    ahead = (
        above[0] and sigma * (roots[0] - psi_now) > 0,
        above[1] and sigma * (roots[1] - psi_now) > 0,
    )
    if not (ahead[0] or ahead[1]):
        ahead = above
    psi_lo = roots[0]
    if not ahead[0] or (ahead[1] and abs(roots[1] - psi_now) < abs(roots[0] - psi_now)):
        psi_lo = roots[1]
    c, s = math.cos(psi_lo), math.sin(psi_lo)
    rhodot_p = math.hypot(vx + (alpha / rho_lo) * s, vz - (alpha / rho_lo) * c)
    psi_p = psi_lo - (alpha / rhodot_p) * (1.0 / rho_p - 1.0 / rho_lo)
    return psi_lo, psi_p, rhodot_p, feasible


#: The diagnostics :func:`paper_fused_step` writes every step, in its order.
PAPER_FUSED_KEYS = (
    "template_mode", "u_c", "chi", "force_x", "force_z",
    "alpha_filtered", "psi_p", "rhodot_p", "psi_lo", "plan_feasible",
)  # fmt: skip


@njit
def paper_fused_step(p, x, xdot, toes, t, force, diag) -> tuple[bool, float]:
    """:class:`~controllers.templates.leap.PaperLeap`'s stance step inside the fused control
    step (its ``stance`` is the reference): the template coordinates
    (:func:`~controllers.templates.state_kernel.template_coordinates`), the filtered
    momentum, (32)-(34) and the switch chi_p of (30); F_T into ``force``, the diagnostics
    (:data:`PAPER_FUSED_KEYS`) into ``diag``. ``p`` = memory (alpha_f [m^2/s], t_prev [s]),
    then alpha_filter [s], rho_p [m], rho_LO [m], rdot*_LO (2) [m/s], k [1/rad], k_v
    [N s/m], kappa [m^2], phi* [rad], virtual coordinates (0/1), momentum "total" (0/1).
    Returns (release, phi* [rad])."""
    tau_f, rho_p, rho_lo, kappa, phi_target = p[2], p[3], p[4], p[9], p[10]
    ts = template_coordinates(x, xdot, toes, kappa, phi_target, p[11] != 0.0)
    rx, rz, rho, rho_dot, psi = ts[0], ts[1], ts[4], ts[5], ts[6]
    alpha = ts[8] if p[12] != 0.0 else ts[7]
    dt = t - p[1]
    p[1] = t
    if tau_f > 0 and dt > 0:
        p[0] += (dt / (tau_f + dt)) * (alpha - p[0])
    elif tau_f == 0:
        p[0] = alpha
    alpha_f = p[0]
    psi_lo, psi_p, rhodot_p, feasible = paper_plan_kernel(alpha_f, rho_p, rho_lo, p[5], p[6], psi)
    sigma = 1.0 if alpha_f >= 0 else -1.0
    chi = 0.5 + math.atan(p[7] * sigma * (psi - psi_p)) / math.pi
    k_v = p[8]
    u_c = (1 - chi) * k_v * (0.0 - rho_dot) + chi * k_v * (rhodot_p - rho_dot)
    force[0], force[1] = u_c * rx / rho, u_c * rz / rho
    diag[0] = 2.0 if chi >= 0.5 else 1.0  # MODE_CODES of push and wait
    diag[1], diag[2], diag[3], diag[4] = u_c, chi, force[0], force[1]
    diag[5], diag[6], diag[7], diag[8] = alpha_f, psi_p, rhodot_p, psi_lo
    diag[9] = 1.0 if feasible else 0.0
    return chi >= 0.5 and rho >= rho_lo, phi_target
