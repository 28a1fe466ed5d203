"""CFA leap template controller of Sec. IV-B1, (30)-(34): a paper-faithful and an improved variant.

Both drive the template through ``wait`` (radial velocity servo to 0) and ``push`` (servo to
rhodot_p) and release the leg at rho = rho_LO; the template force is F_T = u_c rhat.

``variant="paper"`` (30)-(34) literally, with the choices the paper leaves open:
* alpha (31) about the virtual toe, low-pass filtered with time constant ``alpha_filter``;
  psi_p, rhodot_p re-evaluated every step from the filtered alpha;
* rho_p of (33) := rho at touchdown (the wait servo holds rho there);
* the root of (32): the psi_LO with the CoM above the ground (0 < psi < pi) that lies ahead
  of the current psi in the direction of travel (sign alpha);
* chi_p = 1/2 + arctan(k sign(alpha) (psi - psi_p)) / pi, so the switch also works for
  rightward travel (the paper writes the leftward case).
It lags the target (DESIGN.md 4.9): alpha about the virtual toe is shifted by the pitch
transient (~ kappa phidot) and gravity changes it during the push.

``variant="improved"`` plans (T_w, T_p, rhodot_p) at touchdown with the shooting planner of
:mod:`controllers.templates.leap_planner` on the exact reduced dynamics (total angular
momentum about the toe, gravity, servo lag, closed-form pitch transient (17)
with the anchoring's gains),
optionally re-plans every ``replan_period`` during wait, switches on the *physical* leg angle
psi reaching the planned psi_switch and servoes the physical radial speed, so in the nominal
pinned case it hits the target up to the ZOH error. If the planner cannot meet the target it
keeps the best plan and reports ``plan_converged = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from common.errors import check_array, check_range
from controllers.errors import ControllerError
from controllers.interface import (
    TemplateCommand,
    TemplateController,
    TemplateReference,
    TemplateState,
)
from controllers.templates.leap_planner import LeapPlan, _rollout_function, paper_guess, plan_leap
from plants import FloatingTorsoModel, HybridState, place_toe

__all__ = ["CFALeap", "PaperPlan", "paper_plan"]


@dataclass(frozen=True)
class PaperPlan:
    """(32)-(34) evaluated: liftoff angle, switch angle, push speed, and feasibility."""

    psi_lo: float
    psi_p: float
    rhodot_p: float
    feasible: bool


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def paper_plan(
    alpha: float, rho_p: float, rho_lo: float, target: np.ndarray, psi_now: float
) -> PaperPlan:
    """psi_LO from (32), psi_p from (33), rhodot_p from (34) (root choice: module docstring)."""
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


class CFALeap(TemplateController):
    """Leap with the CFA template (Sec. IV-B1).

    Parameters
    ----------
    target_velocity : (float, float)
        Target liftoff CoM velocity rdot*_LO [m/s]; the paper's Fig. 4 uses (-2, 2).
    phi_target : float
        Pitch target phi* [rad] (Fig. 4: -1).
    variant : {"paper", "improved"}
        See the module docstring.
    k_v : float
        Radial velocity servo gain of (30) [N s/m], > 0.
    switch_sharpness : float
        k of chi_p (30) [1/rad], > 0 (paper variant).
    rho_liftoff : float
        Release leg length rho_LO [m], > 0.
    alpha_filter : float
        Time constant of the alpha low-pass filter [s], >= 0 (0: no filter; paper variant).
    touchdown_angle : float
        Angle of the CoM-to-toe vector from straight down at touchdown [rad]; negative puts
        the toe ahead for leftward travel.
    touchdown_length : float
        CoM-to-toe distance commanded in flight [m].
    pitch_gains : (float, float)
        (k_p, k_d) of the anchoring's pitch loop (17), used by the improved planner.
    replan_period : float
        Re-plan every this many seconds during wait [s]; 0 plans at touchdown only.
    momentum : {"alpha", "total"}
        Paper variant: the angular momentum in (32)-(33) and the switch direction: the
        paper's alpha (31) of the template coordinates, or the total angular momentum about
        the toe per unit mass, ell = alpha_physical + kappa phidot, which only gravity
        changes (DESIGN.md 4.9). With a physical-CoM backend (MPC, App. D's guard on
        psi = angle(p - a)) "alpha" is the paper-literal guard.
    radial_feedforward : bool
        Improved variant: add the radial part of the weight m_b g sin(psi) to u_c, so the leg
        carries the body in wait and the normal force stays up while the pitch is corrected.
    """

    template = "CFA"

    def __init__(
        self,
        target_velocity=(-2.0, 2.0),
        phi_target: float = -1.0,
        variant: Literal["paper", "improved"] = "improved",
        k_v: float = 300.0,
        switch_sharpness: float = 50.0,
        rho_liftoff: float = 0.4,
        alpha_filter: float = 0.01,
        touchdown_angle: float = -0.2,
        touchdown_length: float = 0.3,
        pitch_gains=(20.0, 1.6),
        replan_period: float = 0.0,
        radial_feedforward: bool = True,
        momentum: Literal["alpha", "total"] = "alpha",
    ) -> None:
        self.target = check_array("target_velocity", target_velocity, (2,)).copy()
        if math.hypot(*self.target) == 0:
            raise ControllerError("target_velocity = [0, 0] m/s; allowed: a nonzero velocity")
        self.phi_target = check_range("phi_target", phi_target, unit="rad")
        if variant not in ("paper", "improved"):
            raise ControllerError(f"variant = {variant!r}; allowed: paper, improved")
        self.variant = variant
        self.k_v = check_range("k_v", k_v, low=0.0, unit="N s/m")
        self.sharpness = check_range("switch_sharpness", switch_sharpness, low=0.0, unit="1/rad")
        self.rho_lo = check_range("rho_liftoff", rho_liftoff, low=0.0, unit="m")
        self.alpha_tau = check_range(
            "alpha_filter", alpha_filter, low=0.0, low_inclusive=True, unit="s"
        )
        self.td_angle = check_range(
            "touchdown_angle", touchdown_angle, low=-1.5, high=1.5, unit="rad"
        )
        self.td_length = check_range("touchdown_length", touchdown_length, low=0.0, unit="m")
        gains = check_array("pitch_gains", pitch_gains, (2,))
        self.kp = check_range("kp", gains[0], low=0.0, unit="N m/rad")
        self.kd = check_range("kd", gains[1], low=0.0, low_inclusive=True, unit="N m s/rad")
        self.replan_period = check_range(
            "replan_period", replan_period, low=0.0, low_inclusive=True, unit="s"
        )
        self.feedforward = bool(radial_feedforward)
        # the improved variant works on the physical CoM and the total momentum only
        self.uses_template_coordinates = variant == "paper"
        if momentum not in ("alpha", "total"):
            raise ControllerError(f"momentum = {momentum!r}; allowed: alpha, total")
        self.momentum = momentum
        self.plan: LeapPlan | None = None
        if variant == "improved":
            _rollout_function()  # build the planner once, outside the control loop

    # ------------------------------------------------------------------ flight
    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        a = self.td_angle
        toe = self.td_length * np.array([math.sin(a), -math.cos(a)])
        joints = np.array([place_toe(model, state.x, j, toe) for j in range(model.k)])
        return TemplateCommand("flight", self.phi_target, "CFA", flight_joints=joints)

    # ------------------------------------------------------------------ stance
    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        self.t_prev = state.t
        self.alpha_f = ts.alpha if self.momentum == "alpha" else ts.ell
        self.rho_p = ts.rho
        # the height the template's wait posture reaches over the toe (rho held at its
        # touchdown value): the wait target of horizon backends (App. D weights p_z in wait)
        self.z_hold = float(state.toes[list(state.stance_legs)][:, 1].mean()) + ts.rho_phys
        self._toe = state.toes[list(state.stance_legs)].mean(axis=0)
        self._mass, self._gravity = model.mass, model.gravity
        self.pushing = False
        self.plan = None
        if self.variant == "improved":
            self._plan(model, state, ts, None)

    def _reduced_state(self, state: HybridState, ts: TemplateState) -> np.ndarray:
        """(rho, rhodot, psi, ell, e, edot) of the physical CoM about the toe (planner state)."""
        e = float(state.x[2]) - self.phi_target
        return np.array(
            [ts.rho_phys, ts.rho_dot_phys, ts.psi_phys, ts.ell, e, float(state.xdot[2])]
        )

    def _plan(
        self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState, guess
    ) -> None:
        s0 = self._reduced_state(state, ts)
        const = np.array(
            [
                model.gravity,
                model.kappa,
                model.mass,
                self.k_v,
                self.kp,
                self.kd,
                model.inertia,
                float(self.feedforward),
            ]
        )
        self._const = const
        if guess is None:
            guess = paper_guess(s0[0], s0[2], s0[3], self.rho_lo, self.target)
        self.plan = plan_leap(s0, const, self.rho_lo, self.target, np.asarray(guess))
        self.t_plan = state.t

    def stance(
        self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState
    ) -> TemplateCommand:
        dt = state.t - self.t_prev
        self.t_prev = state.t
        if self.variant == "paper":
            return self._paper_step(ts, dt)
        return self._improved_step(model, state, ts)

    def _reference(
        self, mode: str, z_hold: float, toe: np.ndarray, switch: tuple[float, float, float]
    ) -> TemplateReference | None:
        """y* for horizon backends (only built for them; App. D leaves y* open):

        * ``target``: a constant per mode - wait holds phi* and the height of the template's
          wait posture over the toe (toe height + rho at touchdown; holding the touchdown
          height instead would ask the MPC to compress the leg while the CoM vaults), push
          asks for the liftoff velocity and phi* (the entries App. D's Q weights select);
        * ``rollout_fn``: the CFA point-mass template rolled out from the body state with this
          controller's own radial law and its current switch plan (psi_switch, rhodot_p,
          direction) frozen: m (rhoddot - rho psidot^2) = u_c - m g sin(psi),
          rho psiddot + 2 rhodot psidot = -g cos(psi); phi* and phidot* = 0 throughout.
        """
        if not self.needs_reference:
            return None
        if mode == "wait":
            target = np.array([0.0, z_hold, self.phi_target, 0.0, 0.0, 0.0])
        else:
            target = np.array([0.0, 0.0, self.phi_target, self.target[0], self.target[1], 0.0])
        psi_switch, rhodot_p, sigma = switch
        pushing = mode == "push"
        toe = np.array(toe, dtype=float)

        def rollout(y0: np.ndarray, n: int, dt: float) -> np.ndarray:
            return self._template_rollout(y0, n, dt, toe, pushing, psi_switch, rhodot_p, sigma)

        return TemplateReference(target=target, rollout_fn=rollout)

    def _template_rollout(self, y0, n, dt, toe, pushing, psi_switch, rhodot_p, sigma) -> np.ndarray:
        """(n + 1, 6) body-state reference from the CFA template (see :meth:`_reference`)."""
        m, g = self._mass, self._gravity
        dx, dz = float(y0[0]) - toe[0], float(y0[1]) - toe[1]
        vx, vz = float(y0[3]), float(y0[4])
        rho = math.hypot(dx, dz)
        psi = math.atan2(dz, dx)
        rhodot = (dx * vx + dz * vz) / rho
        psidot = (dx * vz - dz * vx) / (rho * rho)
        out = np.empty((n + 1, 6))
        for k in range(n + 1):
            c, s = math.cos(psi), math.sin(psi)
            out[k] = (
                toe[0] + rho * c,
                toe[1] + rho * s,
                self.phi_target,
                rhodot * c - rho * psidot * s,
                rhodot * s + rho * psidot * c,
                0.0,
            )
            if not pushing and sigma * (psi - psi_switch) >= 0:
                pushing = True
            u_c = self.k_v * ((rhodot_p if pushing else 0.0) - rhodot)
            if self.variant == "improved" and self.feedforward:
                u_c += m * g * s
            if pushing and rho >= self.rho_lo:  # released: ballistic after liftoff
                u_c = 0.0
            rhoddot = rho * psidot * psidot - g * s + u_c / m
            psiddot = (-2.0 * rhodot * psidot - g * c) / rho
            rhodot += dt * rhoddot  # semi-implicit Euler
            psidot += dt * psiddot
            rho += dt * rhodot
            psi += dt * psidot
        return out

    def _paper_step(self, ts: TemplateState, dt: float) -> TemplateCommand:
        alpha = ts.alpha if self.momentum == "alpha" else ts.ell
        if self.alpha_tau > 0 and dt > 0:
            self.alpha_f += (dt / (self.alpha_tau + dt)) * (alpha - self.alpha_f)
        elif self.alpha_tau == 0:
            self.alpha_f = alpha
        plan = paper_plan(self.alpha_f, self.rho_p, self.rho_lo, self.target, ts.psi)
        sigma = 1.0 if self.alpha_f >= 0 else -1.0
        chi = 0.5 + math.atan(self.sharpness * sigma * (ts.psi - plan.psi_p)) / math.pi
        u_c = (1 - chi) * self.k_v * (0.0 - ts.rho_dot) + chi * self.k_v * (
            plan.rhodot_p - ts.rho_dot
        )
        mode = "push" if chi >= 0.5 else "wait"
        release = mode == "push" and ts.rho >= self.rho_lo
        return TemplateCommand(
            mode,
            self.phi_target,
            "CFA",
            force=np.array([u_c * ts.r[0] / ts.rho, u_c * ts.r[1] / ts.rho]),
            u_c=u_c,
            chi=chi,
            reference=self._reference(
                mode, self.z_hold, self._toe, (plan.psi_p, plan.rhodot_p, sigma)
            ),
            release=release,
            diagnostics={
                "alpha_filtered": self.alpha_f,
                "psi_p": plan.psi_p,
                "rhodot_p": plan.rhodot_p,
                "psi_lo": plan.psi_lo,
                "plan_feasible": float(plan.feasible),
            },
        )

    def _current_plan(self) -> LeapPlan:
        if self.plan is None:
            raise ControllerError("CFALeap: stance() before touchdown() planned the leap")
        return self.plan

    def _improved_step(
        self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState
    ) -> TemplateCommand:
        rho, rhodot, psi = ts.rho_phys, ts.rho_dot_phys, ts.psi_phys
        plan = self._current_plan()
        if (
            not self.pushing
            and self.replan_period > 0
            and state.t - self.t_plan >= self.replan_period - 1e-12
        ):
            elapsed = state.t - self.t_plan
            self._plan(
                model,
                state,
                ts,
                (max(plan.wait_time - elapsed, 0.0), plan.push_time, plan.rhodot_p),
            )
            plan = self._current_plan()
        sigma = 1.0 if ts.ell >= 0 else -1.0
        if not self.pushing and sigma * (psi - plan.psi_switch) >= 0:
            self.pushing = True
        target_speed = plan.rhodot_p if self.pushing else 0.0
        u_c = self.k_v * (target_speed - rhodot)
        if self.feedforward:
            u_c += model.mass * model.gravity * math.sin(psi)
        mode = "push" if self.pushing else "wait"
        release = self.pushing and rho >= self.rho_lo
        return TemplateCommand(
            mode,
            self.phi_target,
            "CFA",
            force=np.array([u_c * math.cos(psi), u_c * math.sin(psi)]),  # along p - a
            u_c=u_c,
            chi=1.0 if self.pushing else 0.0,
            reference=self._reference(
                mode, self.z_hold, self._toe, (plan.psi_switch, plan.rhodot_p, sigma)
            ),
            release=release,
            diagnostics={
                "psi_p": plan.psi_switch,
                "rhodot_p": plan.rhodot_p,
                "plan_converged": float(plan.converged),
                "plan_residual": plan.residual,
                "plan_iterations": float(plan.iterations),
            },
        )
