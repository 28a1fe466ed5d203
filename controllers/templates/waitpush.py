"""The wait / push template controller (35) with its epsilon-ball guard, and Raibert's
neutral-point touchdown angle (36) (Sec. V-A).

Sign note: (35) prints the wait law as u_c = -k_p (rho_des - rho). With u_c > 0 pushing the
CoM away from the toe ((23): -I_bar E_T u_T = u_c e_c, e_c along p - a), a SLIP-like virtual
spring must be u_c = +k_p (rho_des - rho); we implement the spring (the paper's sign would
pull a compressed leg further in).
"""

from __future__ import annotations

import math

import numpy as np

from common.errors import check_range
from controllers.interface import TemplateCommand, TemplateController, TemplateState
from controllers.templates.servo import hold_leg_pose
from plants import FloatingTorsoModel, HybridState

__all__ = ["WaitPush", "raibert_angle"]


def raibert_angle(
    xdot: float, stance_time: float, leg_length: float, k_x: float = 0.0, xdot_des: float = 0.0
) -> float:
    """Neutral-point touchdown angle (36) [rad] from straight down (toe ahead for psi > 0).

    psi = arcsin(xdot T_s / (2 rho) + k_x (xdot - xdot_d) / rho); the argument is clipped to
    [-1, 1] (a touchdown angle beyond 90 degrees does not exist).

    Parameters
    ----------
    xdot : float
        Horizontal CoM velocity [m/s].
    stance_time : float
        Expected stance duration T_s [s].
    leg_length : float
        Nominal leg extension rho [m].
    k_x : float
        Velocity feedback gain [s].
    xdot_des : float
        Desired horizontal velocity [m/s].
    """
    rho = check_range("leg_length", leg_length, low=0.0, unit="m")
    arg = xdot * stance_time / (2 * rho) + k_x * (xdot - xdot_des) / rho
    return math.asin(max(-1.0, min(1.0, arg)))


class WaitPush(TemplateController):
    """Sequential composition (35): virtual spring in ``wait``, constant push in ``push``.

    The switch wait -> push fires once (e, phidot) enters the ball of radius ``epsilon`` (in the
    (rad, rad/s) plane; the goal set G(wait) of (35)); the leg is released at rho >= rho_LO.

    Parameters
    ----------
    phi_target : float
        phi* [rad].
    k_spring : float
        Virtual spring stiffness in wait [N/m], >= 0.
    rho_des : float
        Virtual spring rest length [m].
    push_force : float
        u_r,max in push [N], > 0.
    epsilon : float
        Radius of the pitch goal ball [rad, rad/s], > 0.
    rho_liftoff : float
        Release leg length [m].
    stance_time, k_x, xdot_des : float
        Parameters of (36) for the flight leg angle.
    touchdown_angle : float or None
        Fixed touchdown angle [rad] ("pre-selected", Sec. V-A: 0.21 rad); None evaluates (36)
        with the measured horizontal velocity every flight step.
    touchdown_length : float
        Leg length held in flight [m].
    """

    template = "CFA"

    def __init__(
        self,
        phi_target: float = 0.0,
        k_spring: float = 2000.0,
        rho_des: float = 0.3,
        push_force: float = 120.0,
        epsilon: float = 0.1,
        rho_liftoff: float = 0.4,
        stance_time: float = 0.15,
        k_x: float = 0.0,
        xdot_des: float = 0.0,
        touchdown_angle: float | None = None,
        touchdown_length: float = 0.3,
    ) -> None:
        self.phi_target = check_range("phi_target", phi_target, unit="rad")
        self.k_spring = check_range("k_spring", k_spring, low=0.0, low_inclusive=True, unit="N/m")
        self.rho_des = check_range("rho_des", rho_des, low=0.0, unit="m")
        self.push_force = check_range("push_force", push_force, low=0.0, unit="N")
        self.epsilon = check_range("epsilon", epsilon, low=0.0)
        self.rho_lo = check_range("rho_liftoff", rho_liftoff, low=0.0, unit="m")
        self.stance_time = check_range("stance_time", stance_time, low=0.0, unit="s")
        self.k_x = check_range("k_x", k_x, low=0.0, low_inclusive=True, unit="s")
        self.xdot_des = check_range("xdot_des", xdot_des, unit="m/s")
        self.td_angle = (
            None
            if touchdown_angle is None
            else check_range("touchdown_angle", touchdown_angle, low=-1.5, high=1.5, unit="rad")
        )
        self.td_length = check_range("touchdown_length", touchdown_length, low=0.0, unit="m")
        self.pushing = False

    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        angle = self.td_angle
        if angle is None:
            angle = raibert_angle(
                float(state.xdot[0]), self.stance_time, self.td_length, self.k_x, self.xdot_des
            )
        joints = hold_leg_pose(model, state, angle, self.td_length)
        return TemplateCommand(
            "flight",
            self.phi_target,
            "CFA",
            flight_joints=joints,
            diagnostics={"touchdown_angle": angle},
        )

    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        self.pushing = False

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        e = float(state.x[2]) - self.phi_target
        if not self.pushing and math.hypot(e, float(state.xdot[2])) < self.epsilon:
            self.pushing = True
        if self.pushing:
            u_c, mode = self.push_force, "push"
        else:
            u_c, mode = self.k_spring * (self.rho_des - ts.rho), "wait"
        rx, rz = ts.r
        return TemplateCommand(
            mode,
            self.phi_target,
            "CFA",
            force=np.array([u_c * rx / ts.rho, u_c * rz / ts.rho]),
            u_c=u_c,
            chi=1.0 if self.pushing else 0.0,
            release=self.pushing and ts.rho >= self.rho_lo,
        )
