"""Liftoff planners of the CFA leap (Sec. IV-B1): the paper's closed form and a push plan that
respects the friction cone and the actuator limits.

:func:`paper_plan` evaluates (32)-(34) as printed: psi_LO, psi_p and rhodot_p from the
angular momentum alpha, assuming alpha is conserved and the radial speed reaches rhodot_p at
once. :class:`~controllers.templates.leap.PaperLeap` uses it every step.

:func:`plan_push` is the planner of :class:`~controllers.templates.leap.ImprovedLeap`. For one
pinned toe a under input-decoupled anchoring (Prop. 1) with the central force u_c along the
physical leg p - a, the body's motion in polar coordinates about the toe (rho, psi), with the
total angular momentum per unit mass ell = L / m_b and the pitch error e = phi - phi*, obeys
*exactly*

    psidot   = (ell - kappa edot) / rho^2         (ell = rho^2 psidot + kappa phidot)
    elldot   = -g rho cos(psi)                   (dL/dt = -m_b g (p - a)_x)
    rhoddot  = rho psidot^2 - g sin(psi) + u_c / m_b
    i_b eddot = -u_phi                           ((11): the pitch moment is -u_phi, (16))

because the pitch input c_phi^dagger u_phi of (14) is orthogonal to p - a. The ground pushes
the toe with f = u_c e_r + (u_phi / rho) J e_r, e_r = (p - a) / rho, and the RP leg (20)
needs the shank force tau_s = f . (h - a) / |h - a| and the hip torque tau_h = (a - h) x f
(h = p + R(phi) d the hip; the top row of (5) with B = I).

The plan is a function of s = t / T on [0, 1] (t from the plan's start, T the stance time):

* the radial force u_c(s) = m_b g sum_i c_i b_{i,4}(s), a Bernstein polynomial of degree
  :data:`FORCE_DEGREE`: one smooth profile from touchdown to liftoff, so the commanded force
  has no step where the leg stops compressing (the wait -> push switch);
* the pitch error e(s) = sum_i q_i b_{i,5}(s) of degree :data:`PITCH_DEGREE` with q_0 = e_0
  and q_1 = e_0 + edot_0 T / 5 (it starts at the measured pitch and rate) and q_5 = 0
  (phi = phi* at liftoff); the template hands the anchoring the moving pitch target
  phi_ref = phi* + e + (i_b eddot + k_d edot) / k_p, so that the pitch loop (15) with its
  own gains tracks e(s) exactly and the pitch input is u_phi = -i_b eddot;
* the duration T in :data:`DURATION_RANGE`.

It minimizes the integral of the squared scaled efforts, int (tau_s / S_s)^2 + (tau_h / S_h)^2
dt (S the actuator peaks: the gentlest plan, which also picks a natural duration, as the
oracle's regularization), subject to rho(T) = rho_LO and pdot(T) = pdot*_LO and, at every
node of its RK4 rollout (:data:`STEPS` steps): each effort inside (1 - effort_margin) times
its actuator's torque-speed region (:mod:`plants.actuators`: |tau| <= tau_max and
|tau / tau_max + qdot / qdot_0| <= 1, exact for the motoring line), |f_x| <= mu_ctrl f_z with
mu_ctrl = (1 - friction_margin) mu, f_z >= 0 and rho <= rho_LO; if the target cannot be
met within the limits, the least-squares version (terminal errors in the objective, the
same limits) gives the best plan, which says so (``converged`` False). 9 decision
variables, 3 + 7 x 21 constraint rows.

Two solvers (:data:`PLANNERS`, the default :data:`PLANNER`): ``sqp``, the Gauss-Newton SQP
of :mod:`controllers.templates.push_solver` on the compiled rollout and its exact
derivatives (:mod:`controllers.templates.push_kernel`), and ``ipopt``, IPOPT on the CasADi
problem (the reference; built once per process, ~1 s); tests/test_push_solver.py checks
the SQP's plans are IPOPT's. On the Fig. 4 touchdown the SQP takes 12 QP iterations and
~2.3 ms, IPOPT ~15 iterations and ~16 ms; with the target out of reach (half the actuator
peaks) ~20 iterations and ~8 ms against ~80 and ~96 ms (both solves). Where the SQP
cannot vouch for its answer (:func:`_plan_sqp`) IPOPT plans, so either solver's plan is a
KKT point of the same problem.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from math import comb
from typing import Any, NamedTuple

import numpy as np

from common.errors import ParameterError
from controllers.errors import ControllerError
from controllers.templates.push_kernel import PARAMETERS
from controllers.templates.push_solver import PushProblem
from controllers.templates.push_solver import solve as solve_sqp
from plants import FloatingTorsoModel, RPLeg

__all__ = [
    "DURATION_RANGE",
    "FORCE_DEGREE",
    "PITCH_DEGREE",
    "PLANNER",
    "PLANNERS",
    "STEPS",
    "TARGET_TOL",
    "PaperPlan",
    "PushPlan",
    "PushTask",
    "bernstein",
    "paper_guess",
    "paper_plan",
    "plan_push",
]

#: Degree of the radial force profile u_c(s) (Bernstein, FORCE_DEGREE + 1 control points).
FORCE_DEGREE = 4
#: Degree of the pitch error e(s) (Bernstein; 3 control points fixed, the others free).
PITCH_DEGREE = 5
#: RK4 steps of the plan's rollout over [0, T]; every constraint is checked at its
#: STEPS + 1 nodes. 20 steps of ~8 ms on the ~0.16 s stance: the rollout's error on the
#: smooth profiles is O((T / STEPS)^4), ~3e-7 m/s at liftoff on the Fig. 4 task against a
#: DOP853 integration (tests/test_leap_planner.py), far below the closed loop's own error;
#: the effort and friction margins cover what the profiles do between nodes.
STEPS = 20
#: Range of the stance duration T [s].
DURATION_RANGE = (0.02, 0.5)
#: A plan meets the target (:attr:`PushPlan.converged`) when its residual max(|rho(T) -
#: rho_LO|, |pdot(T) - pdot*|) is below this [m, m/s] (and no limit is violated by more than
#: :data:`FEASIBILITY_TOL`): three orders of magnitude below the closed loop's liftoff
#: error (sampled data, ~2e-3 m/s on the nominal task).
TARGET_TOL = 1e-6
#: Largest violation of a scaled constraint row (efforts / their peak, cone rows / m_b g,
#: reach / rho_LO) a converged plan may have [-]: IPOPT's constr_viol_tol.
FEASIBILITY_TOL = 1e-8
#: IPOPT's (scaled) optimality tolerance [-].
IPOPT_TOL = 1e-9
#: Most IPOPT iterations per solve.
MAX_ITERATIONS = 200
#: Weight of the squared terminal errors [1/m^2, s^2/m^2] in the least-squares fallback,
#: against the effort integral of order 0.1 s [s]: the terminal errors dominate, so the
#: best plan for an unreachable target is the closest one the limits allow (the effort
#: term moves its errors by ~1e-4 m/s).
FALLBACK_WEIGHT = 1e4
#: Bounds of the force control points c_i [m_b g]: u_c >= 0 (the leg pushes; it cannot pull
#: on a unilateral contact) up to 20 body weights.
FORCE_POINT_RANGE = (0.0, 20.0)
#: Bounds of the free pitch control points [rad].
PITCH_POINT_RANGE = (-2 * math.pi, 2 * math.pi)

#: The solvers of the plan: ``sqp``, the Gauss-Newton SQP of
#: :mod:`controllers.templates.push_solver` on the compiled rollout, and ``ipopt``, IPOPT on
#: the CasADi problem (the reference; tests/test_push_solver.py checks both give the same plan).
PLANNERS = ("sqp", "ipopt")
#: The planner :func:`plan_push` uses when none is named.
PLANNER = "sqp"

#: Parameters of the problem, in the order of its parameter vector (the compiled rollout's).
_PARAMETERS = PARAMETERS
#: Index of the first free pitch control point in the decision vector (T, c_0..c_n, q...).
_PITCH_START = 2 + FORCE_DEGREE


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


def paper_guess(rho: float, psi: float, ell: float, rho_lo: float, target: np.ndarray) -> float:
    """A stance duration [s] from (32)-(34) with alpha := ell (momentum conserved): the
    time to swing to psi_p at the current rate plus the push (rho_LO - rho) / rhodot_p,
    clipped to :data:`DURATION_RANGE` (the push plan's initial guess)."""
    plan = paper_plan(ell, rho, rho_lo, target, psi)
    psidot = ell / (rho * rho)
    t_wait = max(0.0, (plan.psi_p - psi) / psidot) if psidot != 0 else 0.0
    t_push = max(0.0, rho_lo - rho) / max(plan.rhodot_p, 1.0)
    lo, hi = DURATION_RANGE
    return min(max(t_wait + t_push, lo), hi)


# --------------------------------------------------------------------------- Bernstein
def bernstein(points, s):
    """sum_i points_i C(n, i) s^i (1 - s)^(n - i), n = len(points) - 1 (floats or CasADi)."""
    n = len(points) - 1
    return sum(p * comb(n, i) * s**i * (1 - s) ** (n - i) for i, p in enumerate(points))


def _derivative(points, scale=1.0):
    """Control points of d/ds of a Bernstein polynomial, times ``scale`` (degree n - 1)."""
    n = len(points) - 1
    return [n * scale * (points[i + 1] - points[i]) for i in range(n)]


def _monomial(points) -> tuple[float, ...]:
    """Power-basis coefficients a_k (lowest first) of a Bernstein polynomial:
    a_k = C(n, k) sum_{i <= k} (-1)^(k - i) C(k, i) p_i (exact conversion; the loop evaluates
    a plan by Horner's rule, a few operations instead of the Bernstein sums)."""
    n = len(points) - 1
    return tuple(
        comb(n, k) * sum((-1) ** (k - i) * comb(k, i) * float(points[i]) for i in range(k + 1))
        for k in range(n + 1)
    )


def _horner(coefficients: tuple[float, ...], s: float) -> float:
    """sum_k a_k s^k by Horner's rule."""
    out = 0.0
    for a in reversed(coefficients):
        out = out * s + a
    return out


def _subdivide(points, s: float) -> list[float]:
    """Control points of the same polynomial on [s, 1], rescaled to [0, 1] (de Casteljau)."""
    right = [float(p) for p in points]
    out = []
    level = right
    while level:
        out.append(level[-1])
        level = [(1 - s) * a + s * b for a, b in itertools.pairwise(level)]
    return out[::-1]


# --------------------------------------------------------------------------- the task
@dataclass(frozen=True)
class PushTask:
    """What a push plan must reach and respect, from the controller's own model.

    Attributes
    ----------
    gravity, kappa, mass, inertia : float
        g [m/s^2], i_b / m_b [m^2], m_b [kg], i_b [kg m^2].
    hip_offset : (float, float)
        The stance leg's hip d in the body frame [m].
    phi_target : float
        phi* [rad].
    friction : float
        mu_ctrl = (1 - friction_margin) mu [-], the cone the plan keeps to.
    limits : (float, float)
        Shank force [N] and hip torque [N m] the plan may use: (1 - effort_margin) times the
        peaks (inf: unlimited).
    inverse_no_load : (float, float)
        1 / qdot_0 of the shank [s/m] and hip [s/rad] torque-speed lines (0: flat).
    scales : (float, float)
        Effort scales of the objective [N, N m]: the peaks, or m_b g and m_b g |d| + m_b g
        rho_LO where unlimited.
    rho_liftoff : float
        rho_LO [m].
    target_velocity : (float, float)
        pdot*_LO [m/s].
    """

    gravity: float
    kappa: float
    mass: float
    inertia: float
    hip_offset: tuple[float, float]
    phi_target: float
    friction: float
    limits: tuple[float, float]
    inverse_no_load: tuple[float, float]
    scales: tuple[float, float]
    rho_liftoff: float
    target_velocity: tuple[float, float]

    @classmethod
    def from_model(
        cls,
        model: FloatingTorsoModel,
        leg: int,
        *,
        phi_target: float,
        rho_liftoff: float,
        target_velocity: np.ndarray,
        effort_margin: float,
        friction_margin: float,
    ) -> PushTask:
        """The task of stance leg ``leg`` of ``model`` (an RP leg (20) with both joints
        actuated and no spring or damping: what the reduced dynamics above assume).

        Raises
        ------
        ControllerError
            If the leg is not such a leg.
        """
        spec = model.legs[leg]
        if not isinstance(spec.kinematics, RPLeg) or not all(spec.actuated):
            raise ControllerError(
                f"ImprovedLeap plans the efforts of an RP leg (20) with both joints actuated; "
                f"leg {leg} is {spec.kinematics!r} with actuated joints {list(spec.actuated)}"
            )
        if spec.stiffness or any(spec.damping):
            raise ControllerError(
                f"ImprovedLeap's reduced dynamics assume a leg without spring or damping; leg "
                f"{leg} has stiffness {spec.stiffness:g} N/m and damping {list(spec.damping)}"
            )
        weight = model.mass * model.gravity
        peaks = spec.effort_limit
        default_scales = (weight, weight * (math.hypot(*spec.hip_offset) + rho_liftoff))
        return cls(
            gravity=model.gravity,
            kappa=model.kappa,
            mass=model.mass,
            inertia=model.inertia,
            hip_offset=spec.hip_offset,
            phi_target=float(phi_target),
            friction=(1.0 - friction_margin) * model.friction,
            limits=(peaks[0] * (1 - effort_margin), peaks[1] * (1 - effort_margin)),
            inverse_no_load=(1.0 / spec.no_load_speed[0], 1.0 / spec.no_load_speed[1]),
            scales=tuple(p if math.isfinite(p) else d for p, d in zip(peaks, default_scales)),  # type: ignore[arg-type]
            rho_liftoff=float(rho_liftoff),
            target_velocity=(float(target_velocity[0]), float(target_velocity[1])),
        )

    @property
    def speed_line(self) -> bool:
        """Whether a torque-speed line is finite (its motoring rows are then constrained)."""
        return any(self.inverse_no_load)

    @property
    def frictionless(self) -> bool:
        """mu_ctrl = 0 (then f_z >= 0 is a row of its own)."""
        return self.friction == 0.0

    def parameters(self, s0: np.ndarray) -> np.ndarray:
        """The problem's parameter vector (:data:`_PARAMETERS`) from the start state ``s0``."""
        return np.array(
            [
                *map(float, s0),
                self.gravity,
                self.kappa,
                self.mass,
                self.inertia,
                *self.hip_offset,
                self.phi_target,
                self.friction,
                *self.limits,
                *self.inverse_no_load,
                *self.scales,
                self.rho_liftoff,
                *self.target_velocity,
            ]
        )


# --------------------------------------------------------------------------- the problem
def _profiles(z, p):
    """(T, force control points [N], pitch control points [rad]) of the decision vector."""
    duration = z[0]
    weight = p["m"] * p["g"]
    force = [z[1 + i] * weight for i in range(FORCE_DEGREE + 1)]
    free = [z[_PITCH_START + i] for i in range(PITCH_DEGREE - 2)]
    pitch = [p["e0"], p["e0"] + p["edot0"] * duration / PITCH_DEGREE, *free, 0.0]
    return duration, force, pitch


def _node(x, u_c, e, edot, eddot, p):
    """Toe force, efforts and joint speeds at one node (module docstring), as CasADi SX.

    Returns (f_x, f_z, tau_s, tau_h, thetadot_s, thetadot_h) with x = (rho, rhodot, psi, ell).
    """
    import casadi as ca

    rho, rhodot, psi, ell = x[0], x[1], x[2], x[3]
    psidot = (ell - p["kappa"] * edot) / rho**2
    c, s = ca.cos(psi), ca.sin(psi)
    u_phi = -p["i_b"] * eddot
    fx = u_c * c - (u_phi / rho) * s  # f = u_c e_r + (u_phi / rho) J e_r
    fz = u_c * s + (u_phi / rho) * c
    phi = p["phi_t"] + e
    cp, sp = ca.cos(phi), ca.sin(phi)
    dx = cp * p["d_x"] - sp * p["d_z"]  # R(phi) d
    dz = sp * p["d_x"] + cp * p["d_z"]
    lx, lz = -(rho * c + dx), -(rho * s + dz)  # a - h
    length = ca.sqrt(lx**2 + lz**2)
    tau_s = -(fx * lx + fz * lz) / length
    tau_h = lx * fz - lz * fx
    # d(a - h)/dt = -(rhodot e_r + rho psidot J e_r + phidot J R d)
    vx = -(rhodot * c - rho * psidot * s - edot * dz)
    vz = -(rhodot * s + rho * psidot * c + edot * dx)
    theta_s = (lx * vx + lz * vz) / length
    # hip angle theta_2 = phi - pi/2 - angle(a - h) (RP leg (20))
    theta_h = edot - (lx * vz - lz * vx) / length**2
    return fx, fz, tau_s, tau_h, theta_s, theta_h


def _node_upper(speed_line: bool, frictionless: bool) -> tuple[float, ...]:
    """Upper bounds of one node's scaled constraint rows (the lower ones are -inf): the shank
    and hip peaks (+-), their motoring lines (+-, only with a finite torque-speed line), the
    two cone rows, f_z >= 0 (only for mu = 0: else the cone rows imply it), the reach."""
    return (1.0,) * (8 if speed_line else 4) + (0.0,) * (4 if frictionless else 3)


@lru_cache(maxsize=4)
def _ipopt_solvers(speed_line: bool, frictionless: bool):
    """IPOPT solvers of the plan (equality-constrained, least-squares fallback) and the node
    evaluation, built once per row layout (:func:`_node_upper`)."""
    import casadi as ca

    z = ca.SX.sym("z", _PITCH_START + PITCH_DEGREE - 2)
    pv = ca.SX.sym("p", len(_PARAMETERS))
    p = {name: pv[i] for i, name in enumerate(_PARAMETERS)}
    duration, force, pitch = _profiles(z, p)
    dpitch = _derivative(pitch, 1 / duration)
    ddpitch = _derivative(dpitch, 1 / duration)

    def rhs(x, s):
        rho, rhodot, psi, ell = x[0], x[1], x[2], x[3]
        psidot = (ell - p["kappa"] * bernstein(dpitch, s)) / rho**2
        return duration * ca.vertcat(
            rhodot,
            rho * psidot**2 - p["g"] * ca.sin(psi) + bernstein(force, s) / p["m"],
            psidot,
            -p["g"] * rho * ca.cos(psi),
        )

    h = 1.0 / STEPS
    weight = p["m"] * p["g"]
    x = ca.vertcat(p["rho0"], p["rhodot0"], p["psi0"], p["ell0"])
    rows, effort, states, forces = [], 0, [], []
    for k in range(STEPS + 1):
        s = k * h
        fx, fz, tau_s, tau_h, qd_s, qd_h = _node(
            x, bernstein(force, s), bernstein(pitch, s), bernstein(dpitch, s),
            bernstein(ddpitch, s), p,
        )  # fmt: skip
        a_s, a_h = tau_s / p["lim_s"], tau_h / p["lim_h"]
        rows += [a_s, -a_s, a_h, -a_h]
        if speed_line:
            m_s, m_h = a_s + qd_s * p["inv_q0_s"], a_h + qd_h * p["inv_q0_h"]
            rows += [m_s, -m_s, m_h, -m_h]
        mu = p["mu"]
        rows += [(fx - mu * fz) / weight, (-fx - mu * fz) / weight]
        if frictionless:
            rows.append(-fz / weight)
        rows.append(x[0] / p["rho_lo"] - 1.0)
        states.append(x)
        forces.append(ca.vertcat(fx, fz, tau_s, tau_h))
        trapezoid = 0.5 if k in (0, STEPS) else 1.0
        effort += (
            trapezoid * h * duration * ((tau_s / p["scale_s"]) ** 2 + (tau_h / p["scale_h"]) ** 2)
        )
        if k < STEPS:
            k1 = rhs(x, s)
            k2 = rhs(x + 0.5 * h * k1, s + 0.5 * h)
            k3 = rhs(x + 0.5 * h * k2, s + 0.5 * h)
            k4 = rhs(x + h * k3, s + h)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    rho, rhodot, psi, ell = x[0], x[1], x[2], x[3]
    psidot = (ell - p["kappa"] * bernstein(dpitch, 1.0)) / rho**2
    c, sn = ca.cos(psi), ca.sin(psi)
    terminal = ca.vertcat(
        rho - p["rho_lo"],
        rhodot * c - rho * psidot * sn - p["vx_t"],
        rhodot * sn + rho * psidot * c - p["vz_t"],
    )
    options: dict[str, Any] = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.tol": IPOPT_TOL,
        "ipopt.constr_viol_tol": FEASIBILITY_TOL,
        "ipopt.max_iter": MAX_ITERATIONS,
    }
    limits = ca.vertcat(*rows)
    problem: dict[str, Any] = {"x": z, "p": pv, "f": effort, "g": ca.vertcat(terminal, limits)}
    hard = ca.nlpsol("leap_push_plan", "ipopt", problem, options)
    fallback: dict[str, Any] = {
        "x": z,
        "p": pv,
        "f": effort + FALLBACK_WEIGHT * ca.sumsqr(terminal),
        "g": limits,
    }
    soft = ca.nlpsol("leap_push_plan_ls", "ipopt", fallback, options)
    nodes = ca.Function(
        "leap_push_nodes", [z, pv], [terminal, limits, ca.horzcat(*states), ca.horzcat(*forces)]
    )
    return hard, soft, nodes


# --------------------------------------------------------------------------- the plan
class PlanSamples(NamedTuple):
    """A plan's profiles at many times (:meth:`PushPlan.sample`): u_c [N], the pitch error
    e [rad] and its rate [rad/s] (0 after the plan's end), the planned rhodot [m/s]."""

    force: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    radial_speed: np.ndarray


@dataclass(frozen=True, eq=False)
class PushPlan:
    """A solved (or best-effort) push plan (module docstring).

    Attributes
    ----------
    duration : float
        T [s].
    force_points : tuple of float
        Control points of u_c(s) [N].
    pitch_points : tuple of float
        Control points of e(s) = phi - phi* [rad].
    switch_time : float
        Time from the plan's start at which the planned radial speed turns positive [s]
        (the wait -> push switch; 0 if the leg already extends).
    psi_switch : float
        Planned leg angle psi there [rad].
    radial_speeds : ndarray, shape (STEPS + 1,)
        Planned rhodot at the rollout's nodes t_k = k T / STEPS [m/s].
    liftoff_radial_speed : float
        Planned rhodot at liftoff [m/s].
    peak_efforts : (float, float)
        Largest planned |tau_s| [N] and |tau_h| [N m] over the nodes.
    min_friction_margin : float
        Smallest planned mu_ctrl f_z - |f_x| over the nodes [N].
    min_normal_force : float
        Smallest planned f_z [N].
    converged : bool
        The plan meets the target (residual < :data:`TARGET_TOL`) within the limits
        (violation <= :data:`FEASIBILITY_TOL`).
    residual : float
        max |rho(T) - rho_LO|, |pdot(T) - pdot*| [m, m/s].
    violation : float
        Largest scaled constraint violation over the nodes [-] (0 if none).
    iterations : int
        Solver iterations (both solves; SQP: QP solves).
    status : str
        The solver's return status of the plan kept.
    solve_time : float
        Wall time of :func:`plan_push` [s].
    """

    duration: float
    force_points: tuple[float, ...]
    pitch_points: tuple[float, ...]
    switch_time: float
    psi_switch: float
    radial_speeds: np.ndarray
    liftoff_radial_speed: float
    peak_efforts: tuple[float, float]
    min_friction_margin: float
    min_normal_force: float
    converged: bool
    residual: float
    violation: float
    iterations: int
    status: str
    solve_time: float
    _polynomials: tuple[tuple[float, ...], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        inv = 1.0 / self.duration
        dpitch = _derivative(self.pitch_points, inv)
        profiles = (self.force_points, self.pitch_points, dpitch, _derivative(dpitch, inv))
        object.__setattr__(self, "_polynomials", tuple(map(_monomial, profiles)))

    @property
    def max_force_rate(self) -> float:
        """An upper bound of |du_c/dt| over the plan [N/s]: the largest control point of the
        derivative (a Bernstein polynomial lies in the hull of its control points)."""
        return max(abs(d) for d in _derivative(self.force_points, 1.0 / self.duration))

    def _s(self, t: float) -> float:
        return min(max(t / self.duration, 0.0), 1.0)

    def force(self, t: float) -> float:
        """u_c at time ``t`` [s] from the plan's start [N] (held at its end value after T)."""
        return _horner(self._polynomials[0], self._s(t))

    def pitch(self, t: float) -> tuple[float, float, float]:
        """(e, edot, eddot) of the planned pitch error [rad, rad/s, rad/s^2] (0 after T)."""
        if t >= self.duration:
            return 0.0, 0.0, 0.0
        s = self._s(t)
        _, e, edot, eddot = self._polynomials
        return _horner(e, s), _horner(edot, s), _horner(eddot, s)

    def radial_speed(self, t: float) -> float:
        """Planned rhodot at time ``t`` [m/s], linear between the rollout's nodes."""
        k = self._s(t) * STEPS
        i = min(int(k), STEPS - 1)
        w = k - i
        return float((1 - w) * self.radial_speeds[i] + w * self.radial_speeds[i + 1])

    def sample(self, times: np.ndarray) -> PlanSamples:
        """The profiles at many ``times`` [s] from the plan's start at once (numpy): the
        same values as :meth:`force`, :meth:`pitch` and :meth:`radial_speed` (the MPC's
        rollout reference evaluates them at every horizon stage of every re-plan)."""
        t = np.asarray(times, dtype=float)
        s = np.clip(t / self.duration, 0.0, 1.0)
        force, e, edot, _ = (np.polyval(c[::-1], s) for c in self._polynomials)
        ended = t >= self.duration
        e[ended] = 0.0
        edot[ended] = 0.0
        nodes = np.arange(STEPS + 1, dtype=float)
        speed = np.interp(s * STEPS, nodes, self.radial_speeds)
        return PlanSamples(force, e, edot, speed)

    def continuation(self, t: float, weight: float) -> np.ndarray:
        """A decision vector for re-planning at time ``t`` [s] from the plan's start: the
        rest of this plan, the same profiles on [t, T] (de Casteljau), the force points in
        units of ``weight`` = m_b g [N]; the pitch points the new start state fixes are
        dropped (the new problem sets them)."""
        s = self._s(t)
        duration = max(self.duration - t, DURATION_RANGE[0])
        force = np.array(_subdivide(self.force_points, s)) / weight
        pitch = _subdivide(self.pitch_points, s)
        return np.concatenate(([duration], force, pitch[2:-1]))


def _bounds() -> tuple[list[float], list[float]]:
    """Bounds of the decision vector (T, c_0..c_n, free q)."""
    n_force, n_pitch = FORCE_DEGREE + 1, PITCH_DEGREE - 2
    lower = [DURATION_RANGE[0]] + [FORCE_POINT_RANGE[0]] * n_force
    upper = [DURATION_RANGE[1]] + [FORCE_POINT_RANGE[1]] * n_force
    return lower + [PITCH_POINT_RANGE[0]] * n_pitch, upper + [PITCH_POINT_RANGE[1]] * n_pitch


def initial_guess(s0: np.ndarray, task: PushTask) -> np.ndarray:
    """Decision vector to start from without a previous plan: the (32)-(34) duration
    (:func:`paper_guess`), a constant radial force m_b (g + |pdot* - pdot_0| / T) (the
    average push that turns the touchdown velocity into the target against gravity) and a
    pitch error falling linearly to 0."""
    rho, rhodot, psi, ell, e0 = (float(v) for v in s0[:5])
    target = np.asarray(task.target_velocity)
    duration = paper_guess(rho, psi, ell, task.rho_liftoff, target)
    psidot = ell / (rho * rho)  # the pitch's share of ell is unknown before the plan
    c, s = math.cos(psi), math.sin(psi)
    v0 = np.array([rhodot * c - rho * psidot * s, rhodot * s + rho * psidot * c])
    push = 1.0 + float(np.linalg.norm(target - v0)) / (task.gravity * duration)
    n = PITCH_DEGREE
    pitch = [e0 * (1 - i / n) for i in range(2, n)]
    return np.concatenate(([duration], [push] * (FORCE_DEGREE + 1), pitch))


def _solvers(speed_line: bool, frictionless: bool) -> None:
    """Make the planner of :data:`PLANNER` ready for the row layout (:func:`_node_upper`)
    outside the control loop: build the IPOPT problem (~1 s), or run the compiled rollout
    once (its first call loads it from numba's disk cache or compiles it)."""
    if PLANNER == "ipopt":
        _ipopt_solvers(speed_line, frictionless)
        return
    task = PushTask(
        gravity=9.81, kappa=0.01, mass=3.0, inertia=0.03, hip_offset=(0.0, 0.0),
        phi_target=0.0, friction=0.9, limits=(150.0, 12.0), inverse_no_load=(0.0, 0.0),
        scales=(150.0, 12.0), rho_liftoff=0.4, target_velocity=(-2.0, 2.0),
    )  # fmt: skip
    s0 = np.array([0.3, -0.5, 1.2, 0.4, 0.0, 0.0])
    problem = _sqp_problem(task.parameters(s0), (speed_line, frictionless))
    problem.evaluate(initial_guess(s0, task), True)


def plan_push(
    s0: np.ndarray, task: PushTask, guess: np.ndarray | None = None, planner: str | None = None
) -> PushPlan:
    """Plan the push from the stance state ``s0`` (module docstring).

    Parameters
    ----------
    s0 : ndarray, shape (6,)
        (rho, rhodot, psi, ell, e, edot) now [m, m/s, rad, m^2/s, rad, rad/s]: the physical
        CoM about the toe, the total angular momentum per unit mass, the pitch error.
    task : PushTask
        Model, target and limits.
    guess : ndarray, optional
        Initial decision vector (T [s], c_0..c_4 [m_b g], q_2..q_4 [rad]); None:
        :func:`initial_guess`.
    planner : {"sqp", "ipopt"}, optional
        The solver (:data:`PLANNERS`); None: :data:`PLANNER`.

    Raises
    ------
    ParameterError
        If ``planner`` is not one of :data:`PLANNERS`.
    """
    start = time.perf_counter()
    planner = PLANNER if planner is None else planner
    if planner not in PLANNERS:
        raise ParameterError(f"planner must be one of {PLANNERS}; got {planner!r}")
    layout = (task.speed_line, task.frictionless)
    params = task.parameters(s0)
    lower, upper = _bounds()
    z0 = np.clip(initial_guess(s0, task) if guess is None else guess, lower, upper)
    if planner == "sqp":
        found = _plan_sqp(params, layout, z0)
        if found is not None:
            return found[0].plan(task, found[1], time.perf_counter() - start)
    best, iterations = _solve_ipopt(params, layout, z0, False)
    if not (best.success and best.met):
        fallback, more = _solve_ipopt(params, layout, z0, True)
        iterations += more
        if fallback.rank < best.rank:
            best = fallback
    return best.plan(task, iterations, time.perf_counter() - start)


def _plan_sqp(
    params: np.ndarray, layout: tuple[bool, bool], z0: np.ndarray
) -> tuple[_Candidate, int] | None:
    """The plan by the SQP when it can vouch for it, else None (IPOPT then plans).

    The hard problem from z0; if it does not converge, the least-squares fallback from z0
    and the hard problem again from the fallback's plan (near the solution when the target
    is within reach). Vouched for: a converged hard solve that meets the target, or a
    converged fallback with a hard solve that ended at a stationary point of its
    infeasibility (status ``infeasible``: no nearby plan meets the target within the
    limits), the SQP's counterpart of the reference's hard-then-fallback rule."""
    hard, iterations = _solve_sqp(params, layout, z0, False)
    if hard.success and hard.met:
        return hard, iterations
    fallback, more = _solve_sqp(params, layout, z0, True)
    again, more_again = _solve_sqp(params, layout, fallback.z, False)
    iterations += more + more_again
    if again.success and again.met:
        return again, iterations
    out_of_reach = "infeasible" in (hard.status, again.status)
    return (fallback, iterations) if fallback.success and out_of_reach else None


def _sqp_problem(params: np.ndarray, layout: tuple[bool, bool]) -> PushProblem:
    """The SQP's problem for the row layout, its buffers made once per process and layout
    (a plan's solves run one after the other; each candidate takes what it keeps)."""
    problem = _sqp_buffers(*layout)
    problem.params[:] = params
    return problem


@lru_cache(maxsize=4)
def _sqp_buffers(speed_line: bool, frictionless: bool) -> PushProblem:
    lower, upper = _bounds()
    row_upper = np.array(_node_upper(speed_line, frictionless) * (STEPS + 1))
    params = np.zeros(len(_PARAMETERS))
    return PushProblem(
        params, speed_line, frictionless, np.array(lower), np.array(upper), row_upper,
        FALLBACK_WEIGHT,
    )  # fmt: skip


def _solve_sqp(
    params: np.ndarray, layout: tuple[bool, bool], z0: np.ndarray, soft: bool
) -> tuple[_Candidate, int]:
    """The hard problem or (``soft``) its least-squares fallback by the Gauss-Newton SQP
    (:mod:`controllers.templates.push_solver`)."""
    problem = _sqp_problem(params, layout)
    result = solve_sqp(problem, z0, soft)
    problem.evaluate(result.z, False)
    nodes = problem.nodes
    candidate = _Candidate(
        result.z, result.status, result.converged, problem.terminal, problem.rows,
        nodes[:4], nodes[4:], params, problem.row_upper,
    )  # fmt: skip
    return candidate, result.iterations


def _solve_ipopt(
    params: np.ndarray, layout: tuple[bool, bool], z0: np.ndarray, soft: bool
) -> tuple[_Candidate, int]:
    """The hard problem or (``soft``) its least-squares fallback by IPOPT (the reference)."""
    hard, fallback, nodes = _ipopt_solvers(*layout)
    row_upper = np.array(_node_upper(*layout) * (STEPS + 1))
    row_lower = [-math.inf] * row_upper.size
    lower, upper = _bounds()
    bounds = {"lbx": lower, "ubx": upper}
    if soft:
        solver = fallback
        sol = solver(x0=z0, p=params, lbg=row_lower, ubg=list(row_upper), **bounds)
    else:
        solver = hard
        rows = {"lbg": [0.0] * 3 + row_lower, "ubg": [0.0] * 3 + list(row_upper)}
        sol = solver(x0=z0, p=params, **rows, **bounds)
    stats = solver.stats()
    z = np.asarray(sol["x"]).ravel()
    terminal, rows_at, states, forces = (np.asarray(a) for a in nodes(z, params))
    candidate = _Candidate(
        z, str(stats["return_status"]), bool(stats["success"]), terminal.ravel(),
        rows_at.ravel(), states, forces, params, row_upper,
    )  # fmt: skip
    return candidate, int(stats["iter_count"])


class _Candidate:
    """One solution evaluated on the plan's nodes: its terminal errors, limit rows, states
    (rho, rhodot, psi, ell) and forces (f_x, f_z, tau_s, tau_h), (4, STEPS + 1) each."""

    def __init__(
        self,
        z: np.ndarray,
        status: str,
        success: bool,
        terminal: np.ndarray,
        rows: np.ndarray,
        states: np.ndarray,
        forces: np.ndarray,
        params: np.ndarray,
        row_upper: np.ndarray,
    ) -> None:
        self.z, self.status, self.success = z, status, success
        e0, edot0 = float(params[4]), float(params[5])
        duration = float(z[0])
        free = [float(q) for q in z[_PITCH_START:]]
        self.pitch_points = (e0, e0 + edot0 * duration / PITCH_DEGREE, *free, 0.0)
        self.states, self.forces = states.copy(), forces.copy()
        self.residual = float(np.max(np.abs(terminal)))
        self.violation = float(max(0.0, np.max(rows - row_upper)))
        self.met = self.residual < TARGET_TOL and self.violation <= FEASIBILITY_TOL

    @property
    def rank(self) -> tuple[bool, float, float]:
        """Order of preference: feasible first, then the smaller residual."""
        return (self.violation > FEASIBILITY_TOL, self.residual, self.violation)

    def plan(self, task: PushTask, iterations: int, solve_time: float) -> PushPlan:
        z = self.z
        duration = float(z[0])
        weight = task.mass * task.gravity
        rhodot, psi = self.states[1], self.states[2]
        fx, fz, tau_s, tau_h = self.forces
        times = np.linspace(0.0, duration, STEPS + 1)
        rising = np.flatnonzero(rhodot >= 0)
        if not rising.size:
            switch, psi_switch = duration, float(psi[-1])
        elif rising[0] == 0:
            switch, psi_switch = 0.0, float(psi[0])
        else:
            k = int(rising[0])
            w = -rhodot[k - 1] / (rhodot[k] - rhodot[k - 1])
            switch = float(times[k - 1] + w * (times[k] - times[k - 1]))
            psi_switch = float(psi[k - 1] + w * (psi[k] - psi[k - 1]))
        return PushPlan(
            duration=duration,
            force_points=tuple(float(c) * weight for c in z[1:_PITCH_START]),
            pitch_points=self.pitch_points,
            switch_time=switch,
            psi_switch=psi_switch,
            radial_speeds=rhodot.copy(),
            liftoff_radial_speed=float(rhodot[-1]),
            peak_efforts=(float(np.max(np.abs(tau_s))), float(np.max(np.abs(tau_h)))),
            min_friction_margin=float(np.min(task.friction * fz - np.abs(fx))),
            min_normal_force=float(np.min(fz)),
            converged=self.met,
            residual=self.residual,
            violation=self.violation,
            iterations=iterations,
            status=self.status,
            solve_time=solve_time,
        )
