"""Liftoff planners of the CFA leap (Sec. IV-B1): the paper's closed form and a shooting plan.

:func:`paper_plan` evaluates (32)-(34) as printed: psi_LO, psi_p and rhodot_p from the
angular momentum alpha, assuming alpha is conserved and the radial speed reaches rhodot_p at
once. :class:`~controllers.templates.leap.PaperLeap` uses it every step; :func:`plan_leap`
uses it as the initial guess.

:func:`plan_leap` is the planner of :class:`~controllers.templates.leap.ImprovedLeap`. For one
pinned toe a under input-decoupled anchoring with the central force u_c along the physical
leg p - a, the body's motion in polar coordinates about the toe (rho, psi) with the total
angular momentum per unit mass ell = L / m_b and the pitch error e obeys *exactly*

    psidot   = (ell - kappa edot) / rho^2         (ell = rho^2 psidot + kappa phidot)
    elldot   = -g rho cos(psi)                   (dL/dt = -m_b g (p - a)_x)
    rhoddot  = rho psidot^2 - g sin(psi) + u_c / m_b
    i_b eddot = -k_p e - k_d edot                (17)
    u_c      = k_v (rhodot_des - rhodot) + f_ff m_b g sin(psi),
               rhodot_des = 0 (wait) or rhodot_p (push); f_ff in {0, 1} switches the
               gravity feedforward (the leg carries the weight's radial part)

(c_phi^dagger u_phi is orthogonal to p - a, so the pitch input has no radial component).
The plan (T_w, T_p, rhodot_p) - wait duration, push duration, push speed - solves the three
equations rho(T_w + T_p) = rho_LO and pdot(T_w + T_p) = pdot*_LO by Newton's method on a
CasADi RK4 rollout with its exact Jacobian. It accounts for gravity's effect on the momentum,
for the servo lag (finite k_v) and for the pitch transient, which the paper's (32)-(34)
ignore (docs/errata.md E10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "NEWTON_TOL",
    "TARGET_TOL",
    "LeapPlan",
    "PaperPlan",
    "paper_guess",
    "paper_plan",
    "plan_leap",
    "predicted_liftoff",
]

#: RK4 steps per phase in the planner's rollout.
STEPS = 40
#: Newton stops once every residual |rho - rho_LO| [m], |pdot - pdot*_LO| [m/s] is below
#: this. Newton converges quadratically here, so the step that passes this test usually lands
#: at rounding level (~1e-14 on the Fig. 4 task) for the cost of about one extra rollout.
NEWTON_TOL = 1e-9
#: A plan meets the target (:attr:`LeapPlan.converged`) when its residual is below this
#: [m, m/s]: over three orders of magnitude below the closed loop's own liftoff error (ZOH
#: and integration, ~5e-3 m/s on the nominal task). It is looser than :data:`NEWTON_TOL` on
#: purpose: a Newton run whose line search stalls between the two still hits the target.
TARGET_TOL = 1e-6
#: Most Newton iterations per plan.
MAX_NEWTON_ITERATIONS = 20
#: Most step halvings of the damped Newton step before the planner keeps its best plan.
MAX_STEP_HALVINGS = 30
#: Shortest push duration T_p the planner may return [s]: keeps the push phase's RK4 step
#: T_p / STEPS positive.
MIN_PUSH_TIME = 1e-3
#: Floor of the push speed in the initial guess's push duration (rho_LO - rho) / rhodot_p
#: [m/s]: (34) can return a speed near 0 far from a feasible target.
MIN_GUESS_PUSH_SPEED = 1e-3


# --------------------------------------------------------------------------- (32)-(34)
@dataclass(frozen=True)
class PaperPlan:
    """(32)-(34) evaluated: liftoff angle, switch angle, push speed, and feasibility.

    Attributes
    ----------
    psi_lo : float
        Leg angle at liftoff psi_LO, the root of (32) [rad].
    psi_p : float
        Leg angle of the wait -> push switch (33) [rad].
    rhodot_p : float
        Push radial speed (34) [m/s].
    feasible : bool
        |alpha / (rho_LO |rdot*|)| <= 1, i.e. (32) has a real root.
    """

    psi_lo: float
    psi_p: float
    rhodot_p: float
    feasible: bool


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def paper_plan(
    alpha: float, rho_p: float, rho_lo: float, target: np.ndarray, psi_now: float
) -> PaperPlan:
    """psi_LO from (32), psi_p from (33), rhodot_p from (34).

    The root of (32) (the paper leaves it open, docs/errata.md E9): the psi_LO with the CoM
    above the ground (0 < psi < pi) that lies ahead of ``psi_now`` in the direction of
    travel (sign alpha), the nearest one if several qualify.

    Parameters
    ----------
    alpha : float
        Angular momentum about the toe per unit mass (31) [m^2/s].
    rho_p : float
        Leg length at the switch, rho_p of (33) [m].
    rho_lo : float
        Leg length at liftoff rho_LO [m].
    target : ndarray, shape (2,)
        Target liftoff velocity rdot*_LO [m/s].
    psi_now : float
        Current leg angle [rad].
    """
    vx, vz = float(target[0]), float(target[1])
    speed = math.hypot(vx, vz)
    beta = math.atan2(-vx, vz)  # angle of J^T rdot* = (vz, -vx)
    cos_arg = alpha / (rho_lo * speed)
    feasible = abs(cos_arg) <= 1.0
    delta = math.acos(max(-1.0, min(1.0, cos_arg)))
    sigma = 1.0 if alpha >= 0 else -1.0
    roots = [_wrap(beta + delta), _wrap(beta - delta)]
    above = [r for r in roots if 0.0 < r < math.pi] or roots
    ahead = [r for r in above if sigma * (r - psi_now) > 0] or above
    psi_lo = min(ahead, key=lambda r: abs(r - psi_now))
    c, s = math.cos(psi_lo), math.sin(psi_lo)
    rad = (vx + (alpha / rho_lo) * s, vz - (alpha / rho_lo) * c)  # rdot* - alpha/rho J rhat
    rhodot_p = math.hypot(*rad)
    psi_p = psi_lo - (alpha / rhodot_p) * (1.0 / rho_p - 1.0 / rho_lo)
    return PaperPlan(psi_lo, psi_p, rhodot_p, feasible)


# --------------------------------------------------------------------------- shooting
@lru_cache(maxsize=4)
def _rollout_function(steps: int = STEPS):
    """CasADi function (s0, plan, const) -> (outputs, Jacobian of the first three wrt plan)."""
    import casadi as ca

    s0 = ca.SX.sym("s0", 6)  # rho, rhodot, psi, ell, e, edot
    plan = ca.SX.sym("plan", 3)  # T_w, T_p, rhodot_p
    const = ca.SX.sym("const", 8)  # g, kappa, m, k_v, k_p, k_d, i_b, f_ff
    g, kappa, m, k_v, k_p, k_d, i_b, f_ff = (const[i] for i in range(8))

    def rhs(s, rhodot_des):
        rho, rhodot, psi, ell, e, edot = (s[i] for i in range(6))
        psidot = (ell - kappa * edot) / rho**2
        u_c = k_v * (rhodot_des - rhodot) + f_ff * m * g * ca.sin(psi)
        return ca.vertcat(
            rhodot,
            rho * psidot**2 - g * ca.sin(psi) + u_c / m,
            psidot,
            -g * rho * ca.cos(psi),
            edot,
            -(k_p * e + k_d * edot) / i_b,
        )

    def integrate(s, duration, rhodot_des):
        h = duration / steps
        for _ in range(steps):
            k1 = rhs(s, rhodot_des)
            k2 = rhs(s + 0.5 * h * k1, rhodot_des)
            k3 = rhs(s + 0.5 * h * k2, rhodot_des)
            k4 = rhs(s + h * k3, rhodot_des)
            s = s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        return s

    s_switch = integrate(s0, plan[0], 0.0)
    s_end = integrate(s_switch, plan[1], plan[2])
    rho, rhodot, psi, ell, _, edot = (s_end[i] for i in range(6))
    psidot = (ell - kappa * edot) / rho**2
    vel = ca.vertcat(
        rhodot * ca.cos(psi) - rho * psidot * ca.sin(psi),
        rhodot * ca.sin(psi) + rho * psidot * ca.cos(psi),
    )
    out = ca.vertcat(rho, vel, s_switch[2])
    return ca.Function(
        "leap_rollout",
        [s0, plan, const],
        [out, ca.jacobian(out[:3], plan)],
    )


@dataclass(frozen=True)
class LeapPlan:
    """A solved (or best-effort) liftoff plan.

    Attributes
    ----------
    wait_time, push_time : float
        T_w, T_p [s].
    rhodot_p : float
        Push radial speed target [m/s].
    psi_switch : float
        Physical leg angle psi at the wait -> push switch [rad] (the phase guard).
    converged : bool
        ``residual`` < :data:`TARGET_TOL`: the plan meets the target.
    residual : float
        max |rho - rho_LO|, |pdot - pdot*| at the predicted liftoff [m, m/s].
    iterations : int
        Newton iterations used.
    """

    wait_time: float
    push_time: float
    rhodot_p: float
    psi_switch: float
    converged: bool
    residual: float
    iterations: int


def predicted_liftoff(s0, plan, const) -> tuple[np.ndarray, np.ndarray]:
    """(outputs, Jacobian) of the rollout; outputs = (rho, vx, vz, psi_switch) at liftoff."""
    out, jac = _rollout_function()(s0, plan, const)
    return np.asarray(out).ravel(), np.asarray(jac)


def _clip_plan(z: np.ndarray) -> None:
    """Keep the durations feasible in place: T_w >= 0, T_p >= MIN_PUSH_TIME."""
    z[0] = max(z[0], 0.0)
    z[1] = max(z[1], MIN_PUSH_TIME)


def _damped_step(s0, const, want, z, res, step):
    """Halve the Newton ``step`` until the residual norm decreases (None if it never does).

    Returns (plan, outputs, Jacobian, residual) of the accepted trial.
    """
    lam = 1.0
    for _ in range(MAX_STEP_HALVINGS):
        trial = z + lam * step
        _clip_plan(trial)
        out_t, jac_t = predicted_liftoff(s0, trial, const)
        res_t = out_t[:3] - want
        if np.all(np.isfinite(res_t)) and np.linalg.norm(res_t) < np.linalg.norm(res):
            return trial, out_t, jac_t, res_t
        lam *= 0.5
    return None


def plan_leap(
    s0: np.ndarray,
    const: np.ndarray,
    rho_lo: float,
    target: np.ndarray,
    guess: np.ndarray,
) -> LeapPlan:
    """Solve for (T_w, T_p, rhodot_p) from the stance state ``s0`` (damped Newton).

    Parameters
    ----------
    s0 : ndarray, shape (6,)
        (rho, rhodot, psi, ell, e, edot) now [m, m/s, rad, m^2/s, rad, rad/s].
    const : ndarray, shape (8,)
        (g, kappa, m_b, k_v, k_p, k_d, i_b, f_ff) of the controller's model and gains.
    rho_lo : float
        Release leg length rho_LO [m].
    target : ndarray, shape (2,)
        Target liftoff velocity [m/s].
    guess : ndarray, shape (3,)
        Initial (T_w, T_p, rhodot_p).
    """
    want = np.array([rho_lo, float(target[0]), float(target[1])])
    z = np.array(guess, dtype=float)
    _clip_plan(z)
    out, jac = predicted_liftoff(s0, z, const)
    res = out[:3] - want
    it = 0
    for it in range(1, MAX_NEWTON_ITERATIONS + 1):  # noqa: B007 - iteration count is reported
        if np.max(np.abs(res)) < NEWTON_TOL:
            break
        try:
            step = np.linalg.solve(jac, -res)
        except np.linalg.LinAlgError:
            step = -np.linalg.lstsq(jac, res, rcond=None)[0]
        accepted = _damped_step(s0, const, want, z, res, step)
        if accepted is None:
            break
        z, out, jac, res = accepted
    err = float(np.max(np.abs(res)))
    return LeapPlan(
        wait_time=float(z[0]),
        push_time=float(z[1]),
        rhodot_p=float(z[2]),
        psi_switch=float(out[3]),
        converged=err < TARGET_TOL,
        residual=err,
        iterations=it,
    )


def paper_guess(
    rho: float, psi: float, ell: float, rho_lo: float, target: np.ndarray
) -> tuple[float, float, float]:
    """Initial (T_w, T_p, rhodot_p) from (32)-(34) with alpha := ell (momentum conserved)."""
    plan = paper_plan(ell, rho, rho_lo, target, psi)
    psidot = ell / (rho * rho)
    t_w = max(0.0, (plan.psi_p - psi) / psidot) if psidot != 0 else 0.0
    t_p = max(MIN_PUSH_TIME, (rho_lo - rho) / max(plan.rhodot_p, MIN_GUESS_PUSH_SPEED))
    return t_w, t_p, plan.rhodot_p
