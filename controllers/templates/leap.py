"""CFA leap template controllers of Sec. IV-B1, (30)-(34): a paper-faithful and an improved one.

Both (:class:`CFALeap`) drive the template through ``wait`` (radial velocity servo to 0) and
``push`` (servo to rhodot_p), release the leg at rho = rho_LO and place the leg in flight;
the template force is F_T = u_c rhat. They differ in how they choose the switch and rhodot_p.

:class:`PaperLeap` evaluates (30)-(34) literally, with the choices the paper leaves open:

* alpha (31) about the virtual toe, low-pass filtered with time constant ``alpha_filter``;
  psi_p, rhodot_p re-evaluated every step from the filtered alpha;
* rho_p of (33) := rho at touchdown (the wait servo holds rho there);
* the root of (32): see :func:`~controllers.templates.leap_planner.paper_plan`;
* chi_p = 1/2 + arctan(k sign(alpha) (psi - psi_p)) / pi, so the switch also works for
  rightward travel (the paper writes the leftward case).

It lags the target (docs/errata.md E10): alpha about the virtual toe is shifted by the pitch
transient (~ kappa phidot) and gravity changes it during the push.

:class:`ImprovedLeap` plans (T_w, T_p, rhodot_p) at touchdown with the shooting planner
:func:`~controllers.templates.leap_planner.plan_leap` on the exact reduced dynamics (total
angular momentum about the toe, gravity, servo lag, closed-form pitch transient (17) with the
anchoring's gains), optionally re-plans every ``replan_period`` during wait, switches on the
*physical* leg angle psi reaching the planned psi_switch and servoes the physical radial
speed, so in the nominal pinned case it hits the target up to the ZOH error. If the planner
cannot meet the target it keeps the best plan and reports ``plan_converged = 0``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Literal, TypedDict, Unpack

import numpy as np

from common.errors import check_array, check_range
from controllers.errors import ControllerError
from controllers.interface import (
    TemplateCommand,
    TemplateController,
    TemplateReference,
    TemplateState,
)
from controllers.templates.leap_planner import (
    LeapPlan,
    _rollout_function,
    paper_guess,
    paper_plan,
    plan_leap,
)
from controllers.templates.servo import hold_leg_pose
from plants import FloatingTorsoModel, HybridState

__all__ = ["REPLAN_CLOCK_SLACK", "CFALeap", "ImprovedLeap", "LeapOptions", "PaperLeap"]

#: A re-plan due after ``replan_period`` fires this much early [s]: the loop's sample times
#: t0 + k / rate carry rounding, and a re-plan due on a sample must not slip to the next one.
REPLAN_CLOCK_SLACK = 1e-12


class LeapOptions(TypedDict, total=False):
    """The options every leap controller takes (documented, with defaults, on :class:`CFALeap`)."""

    target_velocity: Sequence[float] | np.ndarray
    phi_target: float
    k_v: float
    rho_liftoff: float
    touchdown_angle: float
    touchdown_length: float


class CFALeap(TemplateController):
    """Leap with the CFA template (Sec. IV-B1): what both leap controllers share.

    Subclasses choose the wait -> push switch and rhodot_p in :meth:`stance`; this base
    places the leg in flight, records the stance geometry at touchdown, runs the radial
    servo, releases the leg at rho_LO and builds the horizon reference.

    Parameters
    ----------
    target_velocity : (float, float)
        Target liftoff CoM velocity rdot*_LO [m/s]; the paper's Fig. 4 uses (-2, 2).
    phi_target : float
        Pitch target phi* [rad] (Fig. 4: -1).
    k_v : float
        Radial velocity servo gain of (30) [N s/m], > 0.
    rho_liftoff : float
        Release leg length rho_LO [m], > 0.
    touchdown_angle : float
        Angle of the CoM-to-toe vector from straight down at touchdown [rad]; negative puts
        the toe ahead for leftward travel.
    touchdown_length : float
        CoM-to-toe distance commanded in flight [m].
    """

    template = "CFA"
    #: Whether the radial servo adds the radial part of the weight, m_b g sin(psi).
    feedforward: bool = False

    def __init__(
        self,
        *,
        target_velocity: Sequence[float] | np.ndarray = (-2.0, 2.0),
        phi_target: float = -1.0,
        k_v: float = 300.0,
        rho_liftoff: float = 0.4,
        touchdown_angle: float = -0.2,
        touchdown_length: float = 0.3,
    ) -> None:
        self.target = check_array("target_velocity", target_velocity, (2,)).copy()
        if math.hypot(*self.target) == 0:
            raise ControllerError("target_velocity = [0, 0] m/s; allowed: a nonzero velocity")
        self.phi_target = check_range("phi_target", phi_target, unit="rad")
        self.k_v = check_range("k_v", k_v, low=0.0, unit="N s/m")
        self.rho_lo = check_range("rho_liftoff", rho_liftoff, low=0.0, unit="m")
        self.td_angle = check_range(
            "touchdown_angle", touchdown_angle, low=-1.5, high=1.5, unit="rad"
        )
        self.td_length = check_range("touchdown_length", touchdown_length, low=0.0, unit="m")

    # ------------------------------------------------------------------ flight
    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        joints = hold_leg_pose(model, state, self.td_angle, self.td_length)
        return TemplateCommand("flight", self.phi_target, "CFA", flight_joints=joints)

    # ------------------------------------------------------------------ stance
    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        legs = list(state.stance_legs)
        # the height the template's wait posture reaches over the toe (rho held at its
        # touchdown value): the wait target of horizon backends (App. D weights p_z in wait)
        self.z_hold = float(state.toes[legs][:, 1].mean()) + ts.rho_phys
        self._toe = state.toes[legs].mean(axis=0)
        self._mass, self._gravity = model.mass, model.gravity

    def _radial_servo(self, pushing: bool, rhodot_p: float, rhodot: float, sin_psi: float) -> float:
        """u_c [N] of the wait (servo to 0) or push (servo to rhodot_p) phase of (30)."""
        u_c = self.k_v * ((rhodot_p if pushing else 0.0) - rhodot)
        if self.feedforward:
            u_c += self._mass * self._gravity * sin_psi
        return u_c

    def _command(
        self,
        *,
        pushing: bool,
        rho: float,
        force: np.ndarray,
        u_c: float,
        chi: float,
        switch: tuple[float, float, float],
        reference: bool,
        diagnostics: Mapping[str, float],
    ) -> TemplateCommand:
        """The stance command; the leg is released in push once rho >= rho_LO.

        ``switch`` = (psi at the switch, rhodot_p, direction sign) of the current plan, for
        the horizon reference (built only when ``reference``).
        """
        mode = "push" if pushing else "wait"
        return TemplateCommand(
            mode,
            self.phi_target,
            "CFA",
            force=force,
            u_c=u_c,
            chi=chi,
            reference=self._reference(mode, switch) if reference else None,
            release=pushing and rho >= self.rho_lo,
            diagnostics=diagnostics,
        )

    def _reference(self, mode: str, switch: tuple[float, float, float]) -> TemplateReference:
        """y* for horizon backends (App. D leaves y* open):

        * ``target``: a constant per mode - wait holds phi* and the height of the template's
          wait posture over the toe (toe height + rho at touchdown; holding the touchdown
          height instead would ask the MPC to compress the leg while the CoM vaults), push
          asks for the liftoff velocity and phi* (the entries App. D's Q weights select);
        * ``rollout_fn``: the CFA point-mass template rolled out from the body state with this
          controller's own radial law and its current switch plan (psi_switch, rhodot_p,
          direction) frozen: m (rhoddot - rho psidot^2) = u_c - m g sin(psi),
          rho psiddot + 2 rhodot psidot = -g cos(psi); phi* and phidot* = 0 throughout.
        """
        if mode == "wait":
            target = np.array([0.0, self.z_hold, self.phi_target, 0.0, 0.0, 0.0])
        else:
            target = np.array([0.0, 0.0, self.phi_target, self.target[0], self.target[1], 0.0])
        psi_switch, rhodot_p, sigma = switch
        pushing = mode == "push"
        toe = np.array(self._toe, dtype=float)

        def rollout(y0: np.ndarray, n: int, dt: float) -> np.ndarray:
            return self._template_rollout(y0, n, dt, toe, pushing, psi_switch, rhodot_p, sigma)

        return TemplateReference(target=target, rollout_fn=rollout)

    def _template_rollout(self, y0, n, dt, toe, pushing, psi_switch, rhodot_p, sigma) -> np.ndarray:
        """(n + 1, 6) body-state reference from the CFA template (see :meth:`_reference`)."""
        g = self._gravity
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
            u_c = self._radial_servo(pushing, rhodot_p, rhodot, s)
            if pushing and rho >= self.rho_lo:  # released: ballistic after liftoff
                u_c = 0.0
            rhoddot = rho * psidot * psidot - g * s + u_c / self._mass
            psiddot = (-2.0 * rhodot * psidot - g * c) / rho
            rhodot += dt * rhoddot  # semi-implicit Euler
            psidot += dt * psiddot
            rho += dt * rhodot
            psi += dt * psidot
        return out


class PaperLeap(CFALeap):
    """(30)-(34) literally on the template coordinates (module docstring).

    Parameters
    ----------
    **shared
        ``target_velocity``, ``phi_target``, ``k_v``, ``rho_liftoff``, ``touchdown_angle``,
        ``touchdown_length`` as for :class:`CFALeap` (:class:`LeapOptions`).
    switch_sharpness : float
        k of chi_p (30) [1/rad], > 0.
    alpha_filter : float
        Time constant of the alpha low-pass filter [s], >= 0 (0: no filter).
    momentum : {"alpha", "total"}
        The angular momentum in (32)-(33) and the switch direction: the paper's alpha (31)
        of the template coordinates, or the total angular momentum about the toe per unit
        mass, ell = alpha_physical + kappa phidot, which only gravity changes (docs/errata.md E10).
        With a physical-CoM backend (MPC, App. D's guard on psi = angle(p - a)) "alpha" is
        the paper-literal guard.
    """

    def __init__(
        self,
        *,
        switch_sharpness: float = 50.0,
        alpha_filter: float = 0.01,
        momentum: Literal["alpha", "total"] = "alpha",
        **shared: Unpack[LeapOptions],
    ) -> None:
        super().__init__(**shared)
        self.sharpness = check_range("switch_sharpness", switch_sharpness, low=0.0, unit="1/rad")
        self.alpha_tau = check_range(
            "alpha_filter", alpha_filter, low=0.0, low_inclusive=True, unit="s"
        )
        if momentum not in ("alpha", "total"):
            raise ControllerError(f"momentum = {momentum!r}; allowed: alpha, total")
        self.momentum = momentum

    def _momentum(self, ts: TemplateState) -> float:
        return ts.alpha if self.momentum == "alpha" else ts.ell

    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        super().touchdown(model, state, ts)
        self.t_prev = state.t
        self.alpha_f = self._momentum(ts)
        self.rho_p = ts.rho

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        dt = state.t - self.t_prev
        self.t_prev = state.t
        alpha = self._momentum(ts)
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
        return self._command(
            pushing=chi >= 0.5,
            rho=ts.rho,
            force=np.array([u_c * ts.r[0] / ts.rho, u_c * ts.r[1] / ts.rho]),
            u_c=u_c,
            chi=chi,
            switch=(plan.psi_p, plan.rhodot_p, sigma),
            reference=reference,
            diagnostics={
                "alpha_filtered": self.alpha_f,
                "psi_p": plan.psi_p,
                "rhodot_p": plan.rhodot_p,
                "psi_lo": plan.psi_lo,
                "plan_feasible": float(plan.feasible),
            },
        )


class ImprovedLeap(CFALeap):
    """Leap planned by shooting on the exact reduced dynamics (module docstring).

    Works on the physical CoM and the total angular momentum only, so the stack skips the
    virtual-CoM map for it.

    Parameters
    ----------
    **shared
        ``target_velocity``, ``phi_target``, ``k_v``, ``rho_liftoff``, ``touchdown_angle``,
        ``touchdown_length`` as for :class:`CFALeap` (:class:`LeapOptions`).
    pitch_gains : (float, float)
        (k_p, k_d) of the anchoring's pitch loop (17) [N m/rad, N m s/rad], used by the
        planner.
    replan_period : float
        Re-plan every this many seconds during wait [s]; 0 plans at touchdown only.
    radial_feedforward : bool
        Add the radial part of the weight m_b g sin(psi) to u_c, so the leg carries the body
        in wait and the normal force stays up while the pitch is corrected.
    """

    uses_template_coordinates = False

    def __init__(
        self,
        *,
        pitch_gains: Sequence[float] | np.ndarray = (20.0, 1.6),
        replan_period: float = 0.0,
        radial_feedforward: bool = True,
        **shared: Unpack[LeapOptions],
    ) -> None:
        super().__init__(**shared)
        gains = check_array("pitch_gains", pitch_gains, (2,))
        self.kp = check_range("kp", gains[0], low=0.0, unit="N m/rad")
        self.kd = check_range("kd", gains[1], low=0.0, low_inclusive=True, unit="N m s/rad")
        self.replan_period = check_range(
            "replan_period", replan_period, low=0.0, low_inclusive=True, unit="s"
        )
        self.feedforward = bool(radial_feedforward)
        self.plan: LeapPlan | None = None
        _rollout_function()  # build the planner once, outside the control loop

    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        super().touchdown(model, state, ts)
        self.pushing = False
        self._plan(model, state, ts, None)

    def _reduced_state(self, state: HybridState, ts: TemplateState) -> np.ndarray:
        """(rho, rhodot, psi, ell, e, edot) of the physical CoM about the toe (planner state)."""
        e = float(state.x[2]) - self.phi_target
        return np.array(
            [ts.rho_phys, ts.rho_dot_phys, ts.psi_phys, ts.ell, e, float(state.xdot[2])]
        )

    def _plan(
        self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState, guess
    ) -> LeapPlan:
        """Plan from the current state (``guess`` None: the (32)-(34) guess) and keep it."""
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
        if guess is None:
            guess = paper_guess(s0[0], s0[2], s0[3], self.rho_lo, self.target)
        self.plan = plan_leap(s0, const, self.rho_lo, self.target, np.asarray(guess))
        self.t_plan = state.t
        return self.plan

    def _current_plan(
        self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState
    ) -> LeapPlan:
        """The plan in force, re-planned first when ``replan_period`` is due in wait.

        A re-plan starts from the remaining wait time of the previous plan.
        """
        plan = self.plan
        if plan is None:
            raise ControllerError("ImprovedLeap: stance() before touchdown() planned the leap")
        if (
            not self.pushing
            and self.replan_period > 0
            and state.t - self.t_plan >= self.replan_period - REPLAN_CLOCK_SLACK
        ):
            elapsed = state.t - self.t_plan
            guess = (max(plan.wait_time - elapsed, 0.0), plan.push_time, plan.rhodot_p)
            plan = self._plan(model, state, ts, guess)
        return plan

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        rho, rhodot, psi = ts.rho_phys, ts.rho_dot_phys, ts.psi_phys
        plan = self._current_plan(model, state, ts)
        sigma = 1.0 if ts.ell >= 0 else -1.0
        if not self.pushing and sigma * (psi - plan.psi_switch) >= 0:
            self.pushing = True
        u_c = self._radial_servo(self.pushing, plan.rhodot_p, rhodot, math.sin(psi))
        return self._command(
            pushing=self.pushing,
            rho=rho,
            force=np.array([u_c * math.cos(psi), u_c * math.sin(psi)]),  # along p - a
            u_c=u_c,
            chi=1.0 if self.pushing else 0.0,
            switch=(plan.psi_switch, plan.rhodot_p, sigma),
            reference=reference,
            diagnostics={
                "psi_p": plan.psi_switch,
                "rhodot_p": plan.rhodot_p,
                "plan_converged": float(plan.converged),
                "plan_residual": plan.residual,
                "plan_iterations": float(plan.iterations),
            },
        )
