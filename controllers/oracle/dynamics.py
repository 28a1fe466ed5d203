"""CasADi port of the stance dynamics (5)/(11) and of the simulator's RK4 (the oracle's model).

:func:`stance_function` is :meth:`plants.FloatingTorsoModel.solve_stance` written again in
CasADi ``SX`` with the same operations in the same order (inverse kinematics of (1), the
toe-fixed joint rates of (2), the top row of (5) with spring (24) and joint damping, the toe
forces lambda_j = R Dg^{-T} e of (8) reported as the force of the ground on the robot
f_j = -lambda_j, and (11)), so the two agree to round-off (``tests/test_oracle.py``: 1e-12).
:func:`interval_function` integrates one control period of held efforts with the simulator's
classical RK4 (``plants.simulator``: ``substeps`` equal steps), so a plan's predicted states
are the simulator's states up to the solver's dynamics defects.

Only the catalog's kinematics (:class:`plants.RPLeg`, :class:`plants.TwoLinkLeg`) have a
symbolic port; another :class:`plants.LegKinematics` is refused with a clear error.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca

from controllers.errors import ControllerError
from plants import FloatingTorsoModel, LegKinematics, RPLeg, TwoLinkLeg

__all__ = ["interval_function", "stance_function"]

#: Symbolic (inverse map, Jacobian entries) of one leg's kinematics.
_Kinematics = tuple[
    Callable[[ca.SX, ca.SX], tuple[ca.SX, ca.SX]],
    Callable[[ca.SX, ca.SX], tuple[ca.SX, ca.SX, ca.SX, ca.SX]],
]


def _rp_leg(kin: RPLeg) -> _Kinematics:
    """(20): theta = (|g|, atan2(-g_x, -g_z)), the port of :class:`plants.RPLeg`."""

    def inverse(gx: ca.SX, gz: ca.SX) -> tuple[ca.SX, ca.SX]:
        return ca.hypot(gx, gz), ca.atan2(-gx, -gz)

    def jacobian(t0: ca.SX, t1: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        s, c = ca.sin(t1), ca.cos(t1)
        return -s, -t0 * c, -c, t0 * s

    return inverse, jacobian


def _two_link_leg(kin: TwoLinkLeg) -> _Kinematics:
    """Hip and knee revolute joints, the port of :class:`plants.TwoLinkLeg` (same branch)."""
    l1, l2, knee = kin.thigh, kin.shin, kin.knee

    def inverse(gx: ca.SX, gz: ca.SX) -> tuple[ca.SX, ca.SX]:
        c2 = (gx * gx + gz * gz - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        t2 = knee * ca.acos(c2)
        t1 = ca.atan2(-gx, -gz) - ca.atan2(l2 * ca.sin(t2), l1 + l2 * ca.cos(t2))
        return t1, t2

    def jacobian(t0: ca.SX, t1: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        t01 = t0 + t1
        c01, s01 = l2 * ca.cos(t01), l2 * ca.sin(t01)
        return -(l1 * ca.cos(t0) + c01), -c01, l1 * ca.sin(t0) + s01, s01

    return inverse, jacobian


def _symbolic_kinematics(kin: LegKinematics, leg: int) -> _Kinematics:
    if isinstance(kin, RPLeg):
        return _rp_leg(kin)
    if isinstance(kin, TwoLinkLeg):
        return _two_link_leg(kin)
    raise ControllerError(
        f"leg {leg}: kinematics {kin!r} has no symbolic port; allowed: RPLeg, TwoLinkLeg"
    )


def stance_function(model: FloatingTorsoModel) -> ca.Function:
    """The stance solution of (5)/(11) with every leg of ``model`` pinned, as a CasADi function.

    Inputs ``y`` (6: x [m, m, rad], xdot [m/s, m/s, rad/s]), ``toes`` (2k: a_1x, a_1z, ...
    [m]) and ``tau`` (m efforts [N or N m], ordered as :attr:`FloatingTorsoModel.B`).
    Outputs ``ydot`` (6: xdot, then xddot of (11)), ``forces`` (2k: force of the ground on
    each toe f_jx, f_jz [N]), ``theta_dot`` (n joint rates of (2) [m/s or rad/s]),
    ``shank`` (k hip-to-toe distances |g_j| [m]) and ``reach`` (k CoM-to-toe distances
    |a_j - p| [m]).
    """
    kins = [_symbolic_kinematics(leg.kinematics, j) for j, leg in enumerate(model.legs)]
    y = ca.SX.sym("y", 6)
    toes = ca.SX.sym("toes", 2 * model.k)
    tau = ca.SX.sym("tau", model.m)
    px, pz, phi, vx, vz, w = (y[i] for i in range(6))
    c, s = ca.cos(phi), ca.sin(phi)
    actuator = {int(joint): i for i, joint in enumerate(model.actuator_joints)}
    fx_sum = fz_sum = moment = ca.SX(0.0)
    forces, theta_dot, shank, reach = [], [], [], []
    for j, (leg, (inverse, jacobian)) in enumerate(zip(model.legs, kins)):
        rx, rz = toes[2 * j] - px, toes[2 * j + 1] - pz
        # body-frame hip-to-toe vector g_j = R^T (a_j - p) - d_j, from (1)
        gx = c * rx + s * rz - leg.hip_offset[0]
        gz = -s * rx + c * rz - leg.hip_offset[1]
        t0, t1 = inverse(gx, gz)
        d00, d01, d10, d11 = jacobian(t0, t1)
        det = d00 * d11 - d01 * d10
        # toe velocity zero (2): R Dg theta_dot = -(pdot + phidot J (a - p))
        ux, uz = w * rz - vx, -(vz + w * rx)
        bx, bz = c * ux + s * uz, -s * ux + c * uz
        td0, td1 = (d11 * bx - d01 * bz) / det, (d00 * bz - d10 * bx) / det
        # top row of (5): A_theta^T lambda = B tau - G_theta - C theta_dot
        e = []
        for q, td in enumerate((td0, td1)):
            a = actuator.get(2 * j + q)
            e.append((tau[a] if a is not None else 0.0) - leg.damping[q] * td)
        e0, e1 = e
        if leg.stiffness:
            glen = ca.hypot(gx, gz)
            spring = leg.stiffness * (glen - leg.rest_length) / glen
            e0 = e0 - spring * (d00 * gx + d10 * gz)
            e1 = e1 - spring * (d01 * gx + d11 * gz)
        # lambda_j = R Dg^{-T} e (8); the ground pushes the robot with f_j = -lambda_j
        yx, yz = (d11 * e0 - d10 * e1) / det, (d00 * e1 - d01 * e0) / det
        fx, fz = s * yz - c * yx, -(s * yx + c * yz)
        forces += [fx, fz]
        theta_dot += [td0, td1]
        shank.append(ca.hypot(gx, gz))
        reach.append(ca.hypot(rx, rz))
        fx_sum += fx
        fz_sum += fz
        moment += rx * fz - rz * fx  # c_j . f_j, the pitch moment about the CoM (11)
    xddot = [fx_sum / model.mass, fz_sum / model.mass - model.gravity, moment / model.inertia]
    ydot = ca.vertcat(vx, vz, w, *xddot)
    return ca.Function(
        "stance",
        [y, toes, tau],
        [ydot, ca.vertcat(*forces), ca.vertcat(*theta_dot), ca.vertcat(*shank), ca.vertcat(*reach)],
        ["y", "toes", "tau"],
        ["ydot", "forces", "theta_dot", "shank", "reach"],
    )


def interval_function(stance: ca.Function, substeps: int) -> ca.Function:
    """One period of held efforts: ``substeps`` classical RK4 steps, as ``plants.simulate``.

    Inputs ``y0`` (6), ``h`` (the RK4 step [s], the period / ``substeps``), ``toes`` (2k) and
    ``tau`` (m). Outputs ``y1`` (6, the state after the period) and ``samples``
    (6 x (substeps + 1): the state at the period's start and after every RK4 step, where the
    simulator evaluates its contact witnesses).
    """
    y0 = ca.SX.sym("y0", 6)
    h = ca.SX.sym("h")
    toes = ca.SX.sym("toes", stance.size1_in(1))
    tau = ca.SX.sym("tau", stance.size1_in(2))

    def rhs(y: ca.SX) -> ca.SX:
        return stance(y, toes, tau)[0]

    y = y0
    samples = [y0]
    for _ in range(substeps):
        k1 = rhs(y)
        k2 = rhs(y + 0.5 * h * k1)
        k3 = rhs(y + 0.5 * h * k2)
        k4 = rhs(y + h * k3)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        samples.append(y)
    return ca.Function(
        "interval",
        [y0, h, toes, tau],
        [y, ca.horzcat(*samples)],
        ["y0", "h", "toes", "tau"],
        ["y1", "samples"],
    )
