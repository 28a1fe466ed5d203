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

:class:`ImprovedLeap` plans the whole stance at touchdown with
:func:`~controllers.templates.leap_planner.plan_push` on the exact reduced dynamics (total
angular momentum about the toe, gravity, the pitch's share kappa edot): one smooth radial
force profile u_c(t) from touchdown to liftoff (no step at the wait -> push switch) and a
pitch trajectory the anchoring's own loop (15) tracks exactly, chosen so that the predicted
toe force stays inside the friction cone and the predicted shank force and hip torque (the
pitch input's share included) inside the actuator limits with a margin. In the loop it
commands u_c = u_plan(t) + k_v (rhodot_plan(t) - rhodot) along the physical leg and the
moving pitch target phi_ref(t); it optionally re-plans every ``replan_period`` during wait.
If the planner cannot meet the target within the limits it keeps the best plan and reports
``plan_converged = 0``. The plan predicts the input-decoupled anchoring (Prop. 1: the pitch
input adds no radial force); under Prop. 3's (42) the pitch input pushes radially too, which
the radial servo absorbs (a liftoff error of ~2 cm/s on the Fig. 4 task instead of ~2 mm/s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Literal, TypedDict, Unpack

import numpy as np

from common.errors import check_array, check_range
from controllers.errors import ControllerError
from controllers.interface import (
    TEMPLATE_IMPROVED_LEAP,
    TEMPLATE_PAPER_LEAP,
    FusedPart,
    TemplateCommand,
    TemplateController,
    TemplateReference,
    TemplateState,
)
from controllers.templates.leap_kernel import (
    LEAP_FUSED_KEYS,
    LEAP_OUT,
    PAPER_FUSED_KEYS,
    leap_fused_params,
    leap_stance_kernel,
    paper_rollout_kernel,
    paper_rollout_python,
    plan_arrays,
    rollout_kernel,
    rollout_python,
)
from controllers.templates.leap_planner import (
    PushPlan,
    PushTask,
    _solvers,
    paper_plan,
    plan_push,
)
from controllers.templates.servo import check_margin, hold_leg_pose
from plants import FloatingTorsoModel, HybridState
from plants.kernels import compiled

__all__ = ["REPLAN_CLOCK_SLACK", "CFALeap", "ImprovedLeap", "LeapOptions", "PaperLeap"]

#: ``rollout_fn(y0, N, dt) -> (N + 1, 6)`` of :class:`~controllers.interface.TemplateReference`.
Rollout = Callable[[np.ndarray, int, float], np.ndarray]

#: A re-plan due after ``replan_period`` fires this much early [s]: the loop's sample times
#: t0 + k / rate carry rounding, and a re-plan due on a sample must not slip to the next one.
REPLAN_CLOCK_SLACK = 1e-12


def _polar(y0: np.ndarray, toe: Sequence[float] | np.ndarray) -> tuple[float, float, float, float]:
    """(rho [m], psi [rad], rhodot [m/s], (p - a) x pdot [m^2/s]) of the body state
    y0 = (p, phi, pdot, phidot) about the toe ``toe``."""
    dx, dz = float(y0[0]) - toe[0], float(y0[1]) - toe[1]
    vx, vz = float(y0[3]), float(y0[4])
    rho = math.hypot(dx, dz)
    return rho, math.atan2(dz, dx), (dx * vx + dz * vz) / rho, dx * vz - dz * vx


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

    Subclasses choose the radial force, the wait -> push switch and the pitch target in
    :meth:`stance`; this base places the leg in flight, records the stance geometry at
    touchdown, releases the leg in push at rho_LO and builds the horizon reference around
    each subclass's own rollout.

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

    def _command(
        self,
        *,
        pushing: bool,
        release: bool,
        force: np.ndarray,
        u_c: float,
        chi: float,
        phi_ref: float,
        rollout: Rollout | None,
        diagnostics: Mapping[str, float],
    ) -> TemplateCommand:
        """The stance command with pitch target ``phi_ref``, releasing the leg if
        ``release``. ``rollout`` (None: no horizon reference asked for) is the template's own
        rollout for horizon backends (:meth:`_reference`)."""
        mode = "push" if pushing else "wait"
        return TemplateCommand(
            mode,
            phi_ref,
            "CFA",
            force=force,
            u_c=u_c,
            chi=chi,
            reference=None if rollout is None else self._reference(mode, rollout),
            release=release,
            diagnostics=diagnostics,
        )

    def _reference(self, mode: str, rollout: Rollout) -> TemplateReference:
        """y* for horizon backends (App. D leaves y* open):

        * ``target``: a constant per mode - wait holds phi* and the height of the template's
          wait posture over the toe (toe height + rho at touchdown; holding the touchdown
          height instead would ask the MPC to compress the leg while the CoM vaults), push
          asks for the liftoff velocity and phi* (the entries App. D's Q weights select);
        * ``rollout_fn``: the template's own rollout from the body state (each controller's
          ``rollout``), evaluated only when the backend re-plans.
        """
        if mode == "wait":
            target = np.array([0.0, self.z_hold, self.phi_target, 0.0, 0.0, 0.0])
        else:
            target = np.array([0.0, 0.0, self.phi_target, self.target[0], self.target[1], 0.0])
        return TemplateReference(target=target, rollout_fn=rollout)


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
        self._compiled = False  # the fused stance step (leap_kernel), set at touchdown
        if compiled():  # the rollout's kernel, loaded before a horizon backend's re-plan
            paper_rollout_kernel(np.ones(4), np.ones(11), 1e-3, np.empty((1, 6)))

    def _momentum(self, ts: TemplateState) -> float:
        return ts.alpha if self.momentum == "alpha" else ts.ell

    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        super().touchdown(model, state, ts)
        self.t_prev = state.t
        self.alpha_f = self._momentum(ts)
        self.rho_p = ts.rho
        self._kappa, self._compiled = model.kappa, compiled()

    def fused_stance(
        self, model: FloatingTorsoModel, state: HybridState, coordinates: str, method: str
    ) -> FusedPart | None:
        """(30)-(34) as the fused step's template part
        (:func:`~controllers.templates.leap_kernel.paper_fused_step`), when the compiled
        paths are on, the stance has one toe and the template coordinates are physical or
        the exact virtual CoM."""
        if not self._compiled or len(state.stance_legs) != 1:
            return None
        if coordinates == "virtual" and method != "exact":
            return None
        params = np.array(
            [
                self.alpha_f, self.t_prev, self.alpha_tau, self.rho_p, self.rho_lo,
                *self.target, self.sharpness, self.k_v, self._kappa, self.phi_target,
                float(coordinates == "virtual"), float(self.momentum == "total"),
            ]
        )  # fmt: skip
        return FusedPart(TEMPLATE_PAPER_LEAP, params, PAPER_FUSED_KEYS, sync=self._sync)

    def _sync(self, params: np.ndarray) -> None:
        """The memory of the fused step (alpha_f, t_prev) back onto the controller."""
        self.alpha_f, self.t_prev = float(params[0]), float(params[1])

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
        rollout = None
        if reference:
            switch = (plan.psi_p, plan.rhodot_p, sigma)
            rollout = self._rollout_function(chi >= 0.5, switch)
        return self._command(
            pushing=chi >= 0.5,
            release=chi >= 0.5 and ts.rho >= self.rho_lo,
            force=np.array([u_c * ts.r[0] / ts.rho, u_c * ts.r[1] / ts.rho]),
            u_c=u_c,
            chi=chi,
            phi_ref=self.phi_target,
            rollout=rollout,
            diagnostics={
                "alpha_filtered": self.alpha_f,
                "psi_p": plan.psi_p,
                "rhodot_p": plan.rhodot_p,
                "psi_lo": plan.psi_lo,
                "plan_feasible": float(plan.feasible),
            },
        )

    def _rollout_function(self, pushing: bool, switch: tuple[float, float, float]) -> Rollout:
        """The CFA point-mass template rolled out from the body state with this controller's
        radial law and its current switch plan ``switch`` = (psi_p, rhodot_p, direction)
        frozen: m (rhoddot - rho psidot^2) = u_c - m g sin(psi), rho psiddot + 2 rhodot
        psidot = -g cos(psi), u_c = k_v (rhodot_des - rhodot) with rhodot_des = 0 before the
        switch and rhodot_p after it, 0 once released (ballistic); phi* and phidot* = 0
        throughout. Semi-implicit Euler with the backend's step
        (:func:`~controllers.templates.leap_kernel.paper_rollout_python`, compiled when the
        compiled paths are on)."""
        step = paper_rollout_kernel if compiled() else paper_rollout_python

        def rollout(y0: np.ndarray, n: int, dt: float) -> np.ndarray:
            # built when a horizon backend re-plans, not at every step that asks for it
            toe = self._toe.tolist()  # Python floats: the same IEEE arithmetic, less dispatch
            params = np.array(
                [*toe, self._gravity, self._mass, self.phi_target, self.k_v, self.rho_lo,
                 *switch, float(pushing)]
            )  # fmt: skip
            out = np.empty((n + 1, 6))
            step(np.array(_polar(y0, toe)), params, dt, out)
            return out

        return rollout


class ImprovedLeap(CFALeap):
    """Leap on a push plan that keeps the efforts and the toe force within the limits
    (module docstring; the plan: :mod:`controllers.templates.leap_planner`).

    Works on the physical CoM and the total angular momentum only, so the stack skips the
    virtual-CoM map for it. Each stance step (t the time since the plan was made):

    * u_c = u_plan(t + h/2) + k_v (rhodot_plan(t) - rhodot) along the physical leg p - a: the
      planned radial force, and the radial velocity servo of (30) on the planned radial
      speed (zero in the nominal case; it absorbs the sampled-data and model errors);
    * the pitch target handed to the anchoring is phi_ref = phi* + e(t) + (i_b eddot(t + h/2)
      + k_d edot(t)) / k_p with (e, edot, eddot) the planned pitch error: the pitch loop (15)
      with the gains ``pitch_gains`` then follows the plan, with u_phi = -i_b eddot;
    * the feedforward parts are sampled at the middle of the hold interval, t + h/2 (h the
      loop's zero-order-hold period): the efforts held over [t, t + h] then average the
      smooth profiles to second order in h, which removes most of the sampled-data error;
    * ``wait`` until the planned radial speed turns positive (``switch_time``), then
      ``push``; the leg is released in push once rho >= rho_LO. The loop can release only
      at its instants, so the hold period in which the leg will reach rho_LO (rho + rhodot h
      > rho_LO) is the last: it holds the fraction q = (rho_LO - rho) / (rhodot h) of the
      push, u_c = q u_plan + (1 - q) m_b g sin(psi) (the push for the part of the period the
      plan has left, and the radial share of the weight for the ballistic rest, so that the
      radial speed at release is the planned one), and the leg is released at the next
      instant; otherwise the release would come up to one period late with the leg still
      pushing (~(u_c / m_b) h of extra speed).

    Parameters
    ----------
    **shared
        ``target_velocity``, ``phi_target``, ``k_v``, ``rho_liftoff``, ``touchdown_angle``,
        ``touchdown_length`` as for :class:`CFALeap` (:class:`LeapOptions`).
    pitch_gains : (float, float)
        (k_p, k_d) of the anchoring's pitch loop (15) [N m/rad, N m s/rad], k_p > 0: the
        pitch target is shaped for them.
    replan_period : float
        Re-plan every this many seconds during wait [s], >= 0; 0 plans at touchdown only. A
        re-plan starts from the rest of the plan in force.
    effort_margin : float
        The plan keeps every effort within (1 - effort_margin) of its actuator's region [-],
        in [0, 1): headroom for the servo's feedback and the sampled-data error.
    friction_margin : float
        The plan keeps the toe force in the cone of mu_ctrl = (1 - friction_margin) mu [-],
        in [0, 1): mu is rarely known better than that.
    control_period : float
        The loop's zero-order-hold period h [s], >= 0 (the paper's 1 kHz by default).
    """

    uses_template_coordinates = False

    def __init__(
        self,
        *,
        pitch_gains: Sequence[float] | np.ndarray = (50.0, 2.45),
        replan_period: float = 0.0,
        effort_margin: float = 0.1,
        friction_margin: float = 0.1,
        control_period: float = 1e-3,
        **shared: Unpack[LeapOptions],
    ) -> None:
        super().__init__(**shared)
        self.half_period = 0.5 * check_range(
            "control_period", control_period, low=0.0, low_inclusive=True, unit="s"
        )
        gains = check_array("pitch_gains", pitch_gains, (2,))
        self.kp = check_range("kp", gains[0], low=0.0, unit="N m/rad")
        self.kd = check_range("kd", gains[1], low=0.0, low_inclusive=True, unit="N m s/rad")
        self.replan_period = check_range(
            "replan_period", replan_period, low=0.0, low_inclusive=True, unit="s"
        )
        self.effort_margin = check_margin("effort_margin", effort_margin)
        self.friction_margin = check_margin("friction_margin", friction_margin)
        self.plan: PushPlan | None = None
        self._compiled = False  # the compiled stance step (leap_kernel), set at touchdown
        # build the planner once, outside the control loop, for the catalog's layout (a flat
        # torque-speed line, mu > 0); another layout is built at its first touchdown
        _solvers(False, False)

    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        super().touchdown(model, state, ts)
        legs = state.stance_legs
        if len(legs) != 1:
            raise ControllerError(
                f"ImprovedLeap plans a stance on one toe; legs in contact: {list(legs)}"
            )
        self.task = PushTask.from_model(
            model,
            legs[0],
            phi_target=self.phi_target,
            rho_liftoff=self.rho_lo,
            target_velocity=self.target,
            effort_margin=self.effort_margin,
            friction_margin=self.friction_margin,
        )
        self.inertia, self.kappa = model.inertia, model.kappa
        self.pushing = self.final = False
        self._compiled = compiled()
        self._plan(state, ts, None)

    def _plan(self, state: HybridState, ts: TemplateState, guess: np.ndarray | None) -> PushPlan:
        """Plan from the current state, (rho, rhodot, psi, ell, e, edot) of the physical CoM
        about the toe and the pitch error, and keep the plan with its diagnostics."""
        e = float(state.x[2]) - self.phi_target
        s0 = np.array([ts.rho_phys, ts.rho_dot_phys, ts.psi_phys, ts.ell, e, float(state.xdot[2])])
        plan = plan_push(s0, self.task, guess)
        self.plan, self.t_plan = plan, state.t
        if self._compiled:
            self._plan_table, self._plan_speeds = plan_arrays(plan)
            timing = (plan.duration, plan.switch_time, self.half_period)
            body = (self._mass, self._gravity, self.inertia)
            gains = (self.k_v, self.rho_lo, self.kd, self.kp, self.phi_target)
            self._leap_params = np.array([*timing, *gains[:2], *body, *gains[2:]])
        self._plan_diagnostics = {
            "psi_p": plan.psi_switch,
            "rhodot_p": plan.liftoff_radial_speed,
            "plan_converged": float(plan.converged),
            "plan_residual": plan.residual,
            "plan_iterations": float(plan.iterations),
            "plan_time": state.t,
            "plan_duration": plan.duration,
            "plan_peak_shank_force": plan.peak_efforts[0],
            "plan_peak_hip_torque": plan.peak_efforts[1],
            "plan_min_friction_margin": plan.min_friction_margin,
        }
        return plan

    def _current_plan(self, state: HybridState, ts: TemplateState) -> PushPlan:
        """The plan in force, re-planned first when ``replan_period`` is due in wait."""
        plan = self.plan
        if plan is None:
            raise ControllerError("ImprovedLeap: stance() before touchdown() planned the leap")
        elapsed = state.t - self.t_plan
        if (
            not self.pushing
            and self.replan_period > 0
            and elapsed >= self.replan_period - REPLAN_CLOCK_SLACK
        ):
            plan = self._plan(
                state, ts, plan.continuation(elapsed, self.task.mass * self.task.gravity)
            )
        return plan

    def _pitch_reference(self, plan: PushPlan, t: float) -> float:
        """phi_ref [rad] at time ``t`` of the plan (class docstring)."""
        e, edot, _ = plan.pitch(t)
        eddot = plan.pitch(t + self.half_period)[2]
        return self.phi_target + e + (self.inertia * eddot + self.kd * edot) / self.kp

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        plan = self._current_plan(state, ts)
        t = state.t - self.t_plan
        psi = ts.psi_phys
        if self._compiled:
            out = np.empty(LEAP_OUT)
            flags = (float(self.pushing), float(self.final), REPLAN_CLOCK_SLACK)
            inputs = np.array((t, ts.rho_phys, ts.rho_dot_phys, psi, *flags))
            leap_stance_kernel(self._plan_table, self._plan_speeds, self._leap_params, inputs, out)
            u_c, u_plan, phi_ref, pushing, released, final = out.tolist()
            self.pushing, self.final, release = pushing != 0.0, final != 0.0, released != 0.0
        else:
            u_c, u_plan, phi_ref, release = self._radial_law(plan, t, ts)
        return self._command(
            pushing=self.pushing,
            release=release,
            force=np.array([u_c * math.cos(psi), u_c * math.sin(psi)]),  # along p - a
            u_c=u_c,
            chi=1.0 if self.pushing else 0.0,
            phi_ref=phi_ref,
            rollout=self._rollout_function(plan, t) if reference else None,
            diagnostics={**self._plan_diagnostics, "u_c_plan": u_plan, "phi_reference": phi_ref},
        )

    def fused_stance(
        self, model: FloatingTorsoModel, state: HybridState, coordinates: str, method: str
    ) -> FusedPart | None:
        """The stance law as the fused step's template part
        (:func:`~controllers.templates.leap_kernel.leap_fused_step`), when the compiled
        stance step is on and the plan stays in force (no ``replan_period``)."""
        if not self._compiled or self.replan_period > 0:
            return None
        params = leap_fused_params(
            (self.pushing, self.final),
            REPLAN_CLOCK_SLACK,
            self.t_plan,
            (self._plan_table, self._plan_speeds),
            self._leap_params,
        )
        return FusedPart(
            TEMPLATE_IMPROVED_LEAP, params, LEAP_FUSED_KEYS, self._plan_diagnostics, self._sync
        )

    def _sync(self, params: np.ndarray) -> None:
        """The memory of the fused step (pushing, final) back onto the controller."""
        self.pushing, self.final = bool(params[0]), bool(params[1])

    def _radial_law(
        self, plan: PushPlan, t: float, ts: TemplateState
    ) -> tuple[float, float, float, bool]:
        """(u_c [N], u_plan [N], phi_ref [rad], release) at time ``t`` of the plan (class
        docstring; the readable reference of
        :func:`~controllers.templates.leap_kernel.leap_stance_kernel`)."""
        if not self.pushing and t >= plan.switch_time - REPLAN_CLOCK_SLACK:
            self.pushing = True
        rho, rhodot, psi = ts.rho_phys, ts.rho_dot_phys, ts.psi_phys
        release = self.pushing and (rho >= self.rho_lo or self.final)
        u_plan = plan.force(t + self.half_period)
        feedback = self.k_v * (plan.radial_speed(t) - rhodot)
        u_c = u_plan + feedback
        period = 2.0 * self.half_period
        if self.pushing and not release and rhodot > 0 and rho + rhodot * period > self.rho_lo:
            # the last hold period: the leg reaches rho_LO within it
            part = (self.rho_lo - rho) / (rhodot * period)
            u_plan = plan.force(t + part * self.half_period)
            u_c = part * (u_plan + feedback) + (1 - part) * self._mass * self._gravity * math.sin(
                psi
            )
            self.final = True
        return u_c, u_plan, self._pitch_reference(plan, t), release

    def _rollout_function(self, plan: PushPlan, t0: float) -> Rollout:
        """The template's own rollout from the body state: the planner's reduced dynamics
        (leap_planner docstring) with this controller's radial law along the plan from time
        ``t0`` of the plan (u_c = 0 once released: ballistic), and the planned pitch (phi*
        and phidot = 0 after the plan's end). Semi-implicit Euler with the backend's step
        (:func:`~controllers.templates.leap_kernel.rollout_python`, compiled when the
        compiled paths are on)."""
        step = rollout_kernel if compiled() else rollout_python

        def rollout(y0: np.ndarray, n: int, dt: float) -> np.ndarray:
            # built when a horizon backend re-plans, not at every step that asks for it
            toe, kappa = np.array(self._toe, dtype=float), self.kappa
            params = np.array(
                [toe[0], toe[1], kappa, self._gravity, self._mass, self.phi_target,
                 self.k_v, self.rho_lo, plan.switch_time]
            )  # fmt: skip
            rho, psi, rhodot, orbital = _polar(y0, toe)
            state = np.array([rho, psi, rhodot, orbital + kappa * float(y0[5])])
            times = t0 + dt * np.arange(n + 1)
            profiles = np.array(plan.sample(times))[[1, 2, 0, 3]]  # e, edot, u_c, rhodot
            out = np.empty((n + 1, 6))
            step(state, params, times, profiles, dt, out)
            return out

        return rollout
