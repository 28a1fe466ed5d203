"""``monoped_leap`` (Sec. IV-B, Fig. 4): leap of the offset-hip monoped with the CFA template.

The monoped touches down at (-1.5, v_z) m/s with a level body and leaps to phi* = -1 rad and
a liftoff velocity (-2, 2) m/s. The trial starts in flight shortly before touchdown and ends
at liftoff. Variants (:data:`VARIANTS`):

* ``improved``: the planned leap of :mod:`controllers.templates.leap` (total momentum about
  the toe, physical leg angle);
* ``paper``: (30)-(34) literally, with the total momentum about the toe in the plan and the
  switch;
* ``paper_alpha``: (30)-(34) with the paper-literal alpha (31) of the template coordinates
  (with the MPC, the paper's guard on psi = angle(p - a));
* ``paper_tuned``: ``paper`` with the MPC's push weights tuned (:attr:`MonopedLeapConfig.
  tuned_q_push`, ``tuned_r_push``); MPC only.

Re-planning rate and compute latency (``improved`` otherwise; :mod:`controllers.latency`):

* ``replan_every_period``: the MPC re-planning every control period (``recompute_period`` =
  the control period, 1 ms) instead of App. D's every 10 ms; MPC only.
* ``latency_paper``: every MPC command applied ``compute_delay_s`` late (default 0.12 s, the
  paper's MATLAB solve time, Sec. IV-B: "about 120ms on a desktop processor"), i.e. what that
  latency would have done to the leap; MPC only (the paper's pointwise controllers ran within
  the 1 ms period on the robot).
* ``latency_measured``: every backend's command applied after its own measured compute time
  on this machine, rounded up to control periods (at least one period): what our path
  allows. Machine dependent (``applied_delay_*`` columns of the summary say what it ran with).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

import plants
from common.errors import ParameterError, check_range
from controllers import (
    AnchoringTask,
    TemplateCommand,
    TemplateReference,
    available_backends,
    make_backend,
)
from controllers.templates.leap import CFALeap, ImprovedLeap, LeapOptions, PaperLeap
from plants import FloatingTorsoModel, HybridState
from study.scenarios.base import (
    Scenario,
    ScenarioRun,
    TouchdownConfig,
    Variant,
    nonnegative,
    pair,
    target_metrics,
)

if TYPE_CHECKING:
    from controllers.oracle import OracleTask
    from study.config import StudyConfig

__all__ = ["VARIANTS", "LeapVariant", "MonopedLeap", "MonopedLeapConfig", "initial_state"]


@dataclass(frozen=True, kw_only=True)
class MonopedLeapConfig(TouchdownConfig):
    """``[monoped_leap]`` (fields of :class:`~study.scenarios.base.TouchdownConfig` too).

    Attributes
    ----------
    phi_target : float
        phi* [rad] (paper: -1).
    kp, kd : float
        Pitch gains (15) [N m/rad, N m s/rad]: critically damped at 41 rad/s, so the pitch
        settles within the ~0.17 s stance.
    t_final : float
        Longest simulated time [s]; the trial ends at liftoff.
    touchdown_velocity : (float, float)
        CoM velocity at touchdown [m/s] (paper: horizontal -1.5; vertical unspecified).
    touchdown_angle : float
        CoM-to-toe angle from straight down at touchdown [rad]; -0.35 puts the toe 0.10 m
        ahead, long enough a stance for the pitch to settle.
    touchdown_length : float
        CoM-to-toe distance at touchdown [m], > 0.
    time_before_touchdown : float
        The simulation starts this long before touchdown, in flight [s], >= 0 (Fig. 4:
        ~0.1). The extra half control period keeps the touchdown off a control instant,
        where which side of the instant the event lands on would hinge on round-off.
    phi_initial : float
        Pitch in flight and at touchdown [rad] ("roughly horizontal": 0).
    target_velocity : (float, float)
        Liftoff target rdot*_LO [m/s] (paper: (-2, 2)).
    rho_liftoff : float
        Release leg length rho_LO [m], > 0.
    k_v : float
        Radial servo gain of (30) [N s/m], > 0.
    switch_sharpness : float
        k of chi_p (30) [1/rad], > 0 (paper variants).
    alpha_filter : float
        Low-pass time constant on alpha [s], >= 0 (paper variants).
    tuned_q_push : tuple of 6 float
        ``paper_tuned``: the MPC's push-mode state weights Q = P on (p_x, p_z, phi, pdot_x,
        pdot_z, phidot) [1/m^2, 1/rad^2, s^2/m^2, s^2/rad^2], >= 0 (App. D's: 0, 0, 10, 500,
        500, 10; raised on the pitch and the velocity so the push meets the target).
    tuned_r_push : tuple of 3 float
        ``paper_tuned``: the MPC's push-mode input weights R on (f_x, f_z, 1) [1/N^2], >= 0.
    """

    phi_target: float = -1.0
    kp: float = 50.0
    kd: float = 2.45
    t_final: float = 1.0
    touchdown_velocity: tuple[float, float] = (-1.5, -0.5)
    touchdown_angle: float = -0.35
    touchdown_length: float = 0.3
    time_before_touchdown: float = 0.1005
    phi_initial: float = 0.0
    target_velocity: tuple[float, float] = (-2.0, 2.0)
    rho_liftoff: float = 0.4
    k_v: float = 300.0
    switch_sharpness: float = 50.0
    alpha_filter: float = 0.01
    tuned_q_push: tuple[float, ...] = (0.0, 0.0, 50.0, 2000.0, 2000.0, 10.0)
    tuned_r_push: tuple[float, ...] = (0.002, 0.002, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "target_velocity", pair("target_velocity", self.target_velocity))
        check_range("touchdown_length", self.touchdown_length, low=0.0, unit="m")
        check_range(
            "time_before_touchdown",
            self.time_before_touchdown,
            low=0.0,
            low_inclusive=True,
            unit="s",
        )
        self._check_flight_before_touchdown()
        check_range("rho_liftoff", self.rho_liftoff, low=0.0, unit="m")
        check_range("k_v", self.k_v, low=0.0, unit="N s/m")
        check_range("switch_sharpness", self.switch_sharpness, low=0.0, unit="1/rad")
        check_range("alpha_filter", self.alpha_filter, low=0.0, low_inclusive=True, unit="s")
        for name, n in (("tuned_q_push", 6), ("tuned_r_push", 3)):
            object.__setattr__(self, name, nonnegative(name, getattr(self, name), n))

    def _check_flight_before_touchdown(self) -> None:
        """The state asked for is the state at the touchdown event: the flight that leads to
        it must keep the toe (held in the body frame) above the ground. Ballistically the
        CoM was higher than at touchdown only for 2 |v_z| / g before it, so a longer
        ``time_before_touchdown`` (or v_z >= 0) would start the toe under the ground."""
        t, vz = self.time_before_touchdown, self.touchdown_velocity[1]
        if t == 0:
            return
        if vz >= 0:
            raise ParameterError(
                f"touchdown_velocity = {list(self.touchdown_velocity)} m/s: a touchdown from "
                "flight needs v_z < 0; allowed: v_z < 0, or time_before_touchdown = 0 to "
                "start at touchdown"
            )
        latest = 2.0 * -vz / plants.STANDARD_GRAVITY
        if t >= latest:
            raise ParameterError(
                f"time_before_touchdown = {t:g} s: with v_z = {vz:g} m/s the toe would start "
                f"below the ground; allowed: < 2 |v_z| / g = {latest:.4g} s, or 0 to start at "
                "touchdown"
            )


@dataclass(frozen=True)
class LeapVariant(Variant):
    """A monoped variant: which leap controller, and which angular momentum it plans with.

    Attributes
    ----------
    paper : bool
        The paper's (30)-(34), :class:`PaperLeap` (else the planned :class:`ImprovedLeap`).
    momentum : {"total", "alpha"}
        Paper variants: the total momentum about the toe or the literal alpha (31).
    """

    paper: bool = False
    momentum: Literal["total", "alpha"] = "total"


#: Re-plans timed in the paper form for the MPC cost claim (:meth:`MonopedLeap.claims`).
PAPER_FORM_REPLANS = 5
#: The backend of App. D: ``paper_tuned`` tunes its push weights, and its paper-form problem
#: size at touchdown is the paper's nnz(H) ~ 70000 claim (:meth:`MonopedLeap.claims`).
MPC = "mpc"

VARIANTS = (
    LeapVariant("improved", "planned leap on the exact reduced dynamics"),
    LeapVariant("paper", "(30)-(34) with the total momentum about the toe", paper=True),
    LeapVariant(
        "paper_alpha", "(30)-(34) with the literal alpha (31)", paper=True, momentum="alpha"
    ),
    LeapVariant(
        "paper_tuned",
        "paper, with the MPC's push weights tuned (MPC only)",
        backend_options={MPC: {"q_push": "tuned_q_push", "r_push": "tuned_r_push"}},
        other_backends="the tuned MPC push weights apply to mpc only (same as 'paper' here)",
        paper=True,
    ),
    LeapVariant(
        "replan_every_period",
        "improved, the MPC re-planning every control period (App. D: every 10 ms; MPC only)",
        backend_options={MPC: {"recompute_period": "control_period"}},
        other_backends="the re-planning period is an mpc option (same as 'improved' here)",
        axis="re-plan rate",
    ),
    LeapVariant(
        "latency_paper",
        "improved, MPC commands applied compute_delay_s (the paper's ~120 ms) late (MPC only)",
        backend_options={MPC: {}},
        other_backends=(
            "the paper's ~120 ms is its MATLAB MPC's solve time; its pointwise controllers ran "
            "within the 1 ms period (see latency_measured)"
        ),
        compute_delay="fixed",
        axis="compute latency",
    ),
    LeapVariant(
        "latency_measured",
        "improved, each command applied after its own measured compute time (this machine)",
        compute_delay="measured",
        axis="compute latency",
    ),
)


def initial_state(model: FloatingTorsoModel, config: MonopedLeapConfig) -> HybridState:
    """Flight state ``time_before_touchdown`` before a touchdown with the toe at x = 0 (at
    touchdown itself when it is 0)."""
    a, length = config.touchdown_angle, config.touchdown_length
    toe = length * np.array([math.sin(a), -math.cos(a)])  # CoM to toe
    p_td = -toe  # toe at the origin
    v_td = np.array(config.touchdown_velocity)
    t = config.time_before_touchdown
    g = np.array([0.0, -model.gravity])
    v0 = v_td - g * t
    p0 = p_td - v0 * t - 0.5 * g * t * t
    x0 = np.array([p0[0], p0[1], config.phi_initial])
    xd0 = np.array([v0[0], v0[1], 0.0])
    if t == 0:
        return plants.initial_state(model, x0, xd0, toes=np.zeros((1, 2)))
    # the leg pose that puts the toe at the touchdown point (the template keeps it there)
    joints = plants.place_toe(model, x0, 0, toe)
    return plants.initial_state(model, x0, xd0, flight_joints=joints[None, :])


class MonopedLeap(Scenario[MonopedLeapConfig, LeapVariant]):
    """The ``monoped_leap`` spec (module docstring)."""

    name = "monoped_leap"
    summary = "offset-hip monoped leap to a liftoff velocity and pitch, CFA template (Fig. 4)"
    Config = MonopedLeapConfig
    template_class = "CFA"
    variants = VARIANTS
    figures = ("fig4", "fig4_snapshots")

    def robot(self, **params: Any) -> FloatingTorsoModel:
        """:func:`plants.offset_hip_monoped`."""
        return plants.offset_hip_monoped(**params)

    def template(
        self, config: MonopedLeapConfig, variant: LeapVariant, model: FloatingTorsoModel
    ) -> CFALeap:
        """The leap controller of the variant: :class:`PaperLeap` or :class:`ImprovedLeap`."""
        shared: LeapOptions = {
            "target_velocity": config.target_velocity,
            "phi_target": config.phi_target,
            "k_v": config.k_v,
            "rho_liftoff": config.rho_liftoff,
            "touchdown_angle": config.touchdown_angle,
            "touchdown_length": config.touchdown_length,
        }
        if variant.paper:
            return PaperLeap(
                switch_sharpness=config.switch_sharpness,
                alpha_filter=config.alpha_filter,
                momentum=variant.momentum,
                **shared,
            )
        return ImprovedLeap(
            pitch_gains=config.pitch_gains, control_period=config.control_period, **shared
        )

    def initial_state(
        self, plant: FloatingTorsoModel, config: MonopedLeapConfig, variant: LeapVariant
    ) -> HybridState:
        """:func:`initial_state`."""
        return initial_state(plant, config)

    def oracle_task(
        self, config: MonopedLeapConfig, variant: LeapVariant, model: FloatingTorsoModel
    ) -> OracleTask:
        """The leap's target and pitch with the release geometry of the templates: the CoM
        may reach at most ``rho_liftoff`` from the toe (they release the leg there)."""
        return self.oracle_task_with(config, max_reach=config.rho_liftoff)

    def target_velocity(self, config: MonopedLeapConfig) -> tuple[float, float]:
        """``target_velocity`` [m/s]."""
        return config.target_velocity

    def metrics(self, run: ScenarioRun) -> dict[str, float]:
        """:func:`~study.scenarios.base.target_metrics`."""
        return target_metrics(run)

    def claims(self, config: StudyConfig) -> dict[str, Any]:
        """The MPC paper form's problem size at touchdown (the paper: nnz(H) ~ 70000) and
        the wall-clock time of :data:`PAPER_FORM_REPLANS` whole re-plans in that form (the
        MPC cost claim sets it beside the form the study runs)."""
        if not available_backends()[MPC].available:
            return {}
        model = self.robot()
        cfg = replace(config.section(self.name), time_before_touchdown=0.0)
        state = initial_state(model, cfg)
        options = {**config.backend_options(MPC), "form": "paper"}
        backend = make_backend(MPC, **options)
        backend.reset(model, AnchoringTask((0,), cfg.control_period, cfg.pitch_gains))
        target = np.array([0.0, float(state.x[1]), cfg.phi_target, 0.0, 0.0, 0.0])
        command = TemplateCommand(
            "wait", cfg.phi_target, "CFA", reference=TemplateReference(target)
        )
        size = backend.compute(0.0, state, command).problem
        if size is None:
            return {}
        # whole re-plans in the paper form (relinearize, condense, solve) at the touchdown
        # state, one per re-plan period after the first (cold) one, wall clock [us]
        period = backend.options.recompute_period
        times = []
        for k in range(1, PAPER_FORM_REPLANS + 1):
            start = time.perf_counter()
            backend.compute(k * period, state, command)
            times.append((time.perf_counter() - start) * 1e6)
        return {
            "mpc_paper_form": {
                "variables": size.variables,
                "constraints": size.constraints,
                "nnz_H": size.nnz_paper,
                "horizon": options["horizon"],
                "solver": backend.options.solver,
                "replan_median_us": float(np.median(times)),
                "replan_p90_us": float(np.percentile(times, 90)),
            }
        }
