"""Liftoff planner of the improved CFA leap controller: shooting on the exact reduced model.

For one pinned toe a under input-decoupled anchoring with the central force u_c along the
physical leg p - a, the body's motion in polar coordinates about the toe (rho, psi) with the
total angular momentum per unit mass ell = L / m_b and the pitch error e obeys *exactly*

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
ignore (DESIGN.md 4.9).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["LeapPlan", "paper_guess", "plan_leap", "predicted_liftoff"]

#: RK4 steps per phase in the planner's rollout.
STEPS = 40


@lru_cache(maxsize=4)
def _rollout_function(steps: int = STEPS):
    """CasADi function (s0, plan, const) -> (residual-free outputs, Jacobian wrt plan)."""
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
    rho, rhodot, psi, ell, e, edot = (s_end[i] for i in range(6))
    psidot = (ell - kappa * edot) / rho**2
    vel = ca.vertcat(
        rhodot * ca.cos(psi) - rho * psidot * ca.sin(psi),
        rhodot * ca.sin(psi) + rho * psidot * ca.cos(psi),
    )
    out = ca.vertcat(rho, vel, s_switch[2], e, edot)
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
        Newton reached ``tol`` on all three equations.
    residual : float
        max |rho - rho_LO|, |pdot - pdot*| at the predicted liftoff [m, m/s].
    liftoff_velocity : ndarray, shape (2,)
        Predicted CoM velocity at liftoff [m/s].
    liftoff_pitch_error, liftoff_pitch_rate : float
        Predicted e [rad] and edot [rad/s] at liftoff.
    iterations : int
        Newton iterations used.
    """

    wait_time: float
    push_time: float
    rhodot_p: float
    psi_switch: float
    converged: bool
    residual: float
    liftoff_velocity: np.ndarray
    liftoff_pitch_error: float
    liftoff_pitch_rate: float
    iterations: int


def predicted_liftoff(s0, plan, const) -> tuple[np.ndarray, np.ndarray]:
    """(outputs, Jacobian) of the rollout; outputs = (rho, vx, vz, psi_switch, e, edot)."""
    out, jac = _rollout_function()(s0, plan, const)
    return np.asarray(out).ravel(), np.asarray(jac)


def plan_leap(
    s0: np.ndarray,
    const: np.ndarray,
    rho_lo: float,
    target: np.ndarray,
    guess: np.ndarray,
    max_iter: int = 20,
    tol: float = 1e-9,
) -> LeapPlan:
    """Solve for (T_w, T_p, rhodot_p) from the stance state ``s0``.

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
    z[0] = max(z[0], 0.0)
    z[1] = max(z[1], 1e-3)
    out, jac = predicted_liftoff(s0, z, const)
    res = out[:3] - want
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - iteration count is reported
        if np.max(np.abs(res)) < tol:
            break
        try:
            step = np.linalg.solve(jac, -res)
        except np.linalg.LinAlgError:
            step = -np.linalg.lstsq(jac, res, rcond=None)[0]
        # damped step keeping the durations positive and the push speed sensible
        lam = 1.0
        for _ in range(30):
            trial = z + lam * step
            trial[0] = max(trial[0], 0.0)
            trial[1] = max(trial[1], 1e-3)
            out_t, jac_t = predicted_liftoff(s0, trial, const)
            res_t = out_t[:3] - want
            if np.all(np.isfinite(res_t)) and np.linalg.norm(res_t) < np.linalg.norm(res):
                break
            lam *= 0.5
        else:
            break
        z, out, jac, res = trial, out_t, jac_t, res_t
    err = float(np.max(np.abs(res)))
    return LeapPlan(
        wait_time=float(z[0]),
        push_time=float(z[1]),
        rhodot_p=float(z[2]),
        psi_switch=float(out[3]),
        converged=err < 1e-6,
        residual=err,
        liftoff_velocity=out[1:3].copy(),
        liftoff_pitch_error=float(out[4]),
        liftoff_pitch_rate=float(out[5]),
        iterations=it,
    )


def paper_guess(
    rho: float, psi: float, ell: float, rho_lo: float, target: np.ndarray
) -> tuple[float, float, float]:
    """Initial (T_w, T_p, rhodot_p) from (32)-(34) with alpha := ell (momentum conserved)."""
    from controllers.templates.leap import paper_plan

    plan = paper_plan(ell, rho, rho_lo, target, psi)
    psidot = ell / (rho * rho)
    t_w = max(0.0, (plan.psi_p - psi) / psidot) if psidot != 0 else 0.0
    t_p = max(1e-3, (rho_lo - rho) / max(plan.rhodot_p, 1e-3))
    return t_w, t_p, plan.rhodot_p
