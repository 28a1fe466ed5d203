"""The three scenarios of the paper as plain functions (Secs. IV-A, IV-B, V-B).

Each scenario has a frozen config dataclass (every parameter the paper leaves open is a
documented field with its unit) and a ``run_*`` function that builds the true plant and the
controller's own model (equal unless a mismatch is given), the template controller, the
backend and the initial state, simulates, and returns a :class:`ScenarioRun`.

* ``hopper_slip`` (Fig. 3): Raibert hopper landing with a pitch error, anchored to phi* by a
  backend (``decoupled`` in the paper); the physical CoM, the virtual CoM and a SLIP started
  from the virtual CoM's touchdown state are compared.
* ``monoped_leap`` (Fig. 4): offset-hip monoped touching down at (-1.5, v_z) m/s with a level
  body, leaping to phi* = -1 rad and a liftoff velocity (-2, 2) m/s with the CFA controller.
* ``biped_leap`` (Fig. 6): sagittal biped in double stance servoing its CoM velocity to a
  takeoff target with the FA template while the pitch goes to level; two cases, initially
  unlevel pitch (``unlevel``) and uneven footing with a level body (``uneven``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import plants
from common.errors import ParameterError, check_array, check_range
from controllers import ControlStack, make_backend
from controllers.templates.leap import CFALeap, ImprovedLeap, LeapOptions, PaperLeap
from controllers.templates.models import rollout, slip_force
from controllers.templates.servo import FAServo, PassiveTemplate
from plants import FloatingTorsoModel, HybridState, Trajectory

__all__ = [
    "BipedLeapConfig",
    "HopperSlipConfig",
    "MonopedLeapConfig",
    "ScenarioRun",
    "monoped_leap_template",
    "run_biped_leap",
    "run_hopper_slip",
    "run_monoped_leap",
]


def _pair(name: str, value) -> tuple[float, float]:
    arr = check_array(name, value, (2,))
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class ScenarioRun:
    """One simulated trial and what it needs for metrics and reports.

    Attributes
    ----------
    scenario, backend, solver, variant : str
        What ran.
    trajectory : Trajectory
        The closed-loop simulation.
    plant, controller_model : FloatingTorsoModel
        The true plant and the controller's own model.
    phi_target : float
        phi* [rad].
    target_velocity : tuple of float or None
        Liftoff target [m/s] (None for the hopper).
    template : str
        Template class anchored.
    extras : dict
        Scenario-specific arrays (e.g. the SLIP reference of ``hopper_slip``).
    problem : controllers.ProblemSize or None
        The last problem size the backend reported (solver-based backends).
    """

    scenario: str
    backend: str
    solver: str
    variant: str
    trajectory: Trajectory
    plant: FloatingTorsoModel
    controller_model: FloatingTorsoModel
    phi_target: float
    target_velocity: tuple[float, float] | None
    template: str
    extras: dict[str, Any] = field(default_factory=dict)
    problem: Any = None

    @property
    def liftoff(self) -> plants.Event | None:
        """The first liftoff event, if any."""
        events = self.trajectory.events_named("liftoff")
        return events[0] if events else None


def _backend(name: str, solver: str | None, options: dict | None):
    opts = dict(options or {})
    if solver is not None:
        opts["solver"] = solver
    return make_backend(name, **opts)


def _closed_loop(
    scenario: str,
    variant: str,
    plant: FloatingTorsoModel,
    own: FloatingTorsoModel,
    template,
    backend: str,
    solver: str | None,
    gains: tuple[float, float],
    backend_options: dict | None,
    state: HybridState,
    options: plants.SimulationOptions,
    target: tuple[float, float] | None,
    observe=None,
) -> ScenarioRun:
    """Simulate ``template`` + ``backend`` (on the controller's model ``own``) on ``plant``;
    ``observe`` maps the true state to the measured one (noise, delay, estimate errors)."""
    stack = ControlStack(
        own,
        template,
        _backend(backend, solver, backend_options),
        control_period=1.0 / options.control_rate,
        pitch_gains=gains,
    )
    traj = plants.simulate(plant, state, stack, options, observe=observe)
    return ScenarioRun(
        scenario,
        backend,
        solver or "",
        variant,
        traj,
        plant,
        own,
        template.phi_target,
        target,
        template.template,
        problem=stack.last_problem,
    )


def _leap_options(cfg) -> plants.SimulationOptions:
    """Simulation settings of the leap scenarios: stop at the (first) liftoff."""
    return plants.SimulationOptions(
        t_final=cfg.t_final,
        control_rate=cfg.control_rate,
        contact_model=cfg.contact_model,
        stop_on=("liftoff",),
    )


# --------------------------------------------------------------------------- hopper_slip
@dataclass(frozen=True)
class HopperSlipConfig:
    """Sec. IV-A: Raibert hopper landing with a pitch error (the paper gives none of these).

    Attributes
    ----------
    touchdown_velocity : (float, float)
        CoM velocity at touchdown [m/s].
    touchdown_angle : float
        CoM-to-toe angle from straight down at touchdown [rad] (negative: toe ahead in -x).
    phi_initial : float
        Pitch at touchdown [rad].
    phi_target : float
        phi* [rad] (paper: -1).
    kp, kd : float
        Pitch gains of (15) [N m/rad, N m s/rad] (critically damped, 30 rad/s).
    t_final : float
        Longest simulated time [s]; the trial ends at the SLIP liftoff.
    control_rate : float
        [Hz].
    substeps : int
        RK4 steps per control period.
    """

    touchdown_velocity: tuple[float, float] = (-1.0, -0.8)
    touchdown_angle: float = -0.15
    phi_initial: float = -0.5
    phi_target: float = -1.0
    kp: float = 27.0
    kd: float = 1.8
    t_final: float = 0.5
    control_rate: float = 1000.0
    substeps: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "touchdown_velocity", _pair("touchdown_velocity", self.touchdown_velocity)
        )
        check_range("touchdown_angle", self.touchdown_angle, low=-1.2, high=1.2, unit="rad")
        check_range("phi_initial", self.phi_initial, low=-1.5, high=1.5, unit="rad")
        check_range("phi_target", self.phi_target, low=-1.5, high=1.5, unit="rad")
        check_range("kp", self.kp, low=0.0, unit="N m/rad")
        check_range("kd", self.kd, low=0.0, low_inclusive=True, unit="N m s/rad")
        check_range("t_final", self.t_final, low=0.0, unit="s")
        check_range("control_rate", self.control_rate, low=0.0, unit="Hz")


def run_hopper_slip(
    config: HopperSlipConfig | None = None,
    backend: str = "decoupled",
    solver: str | None = None,
    *,
    plant: FloatingTorsoModel | None = None,
    controller_model: FloatingTorsoModel | None = None,
    backend_options: dict | None = None,
    observe=None,
) -> ScenarioRun:
    """Simulate ``hopper_slip`` with ``backend``; the SLIP reference goes in ``extras``."""
    cfg = config or HopperSlipConfig()
    true = plant or plants.raibert_hopper()
    own = controller_model or true
    length = true.legs[0].rest_length
    a = cfg.touchdown_angle
    toe = np.zeros(2)
    p = toe - length * np.array([math.sin(a), -math.cos(a)])
    x0 = np.array([p[0], p[1], cfg.phi_initial])
    xd0 = np.array([*cfg.touchdown_velocity, 0.0])
    state = plants.initial_state(true, x0, xd0, toes=toe[None, :])
    template = PassiveTemplate(cfg.phi_target, a, length, release_at_rest=length)
    opts = plants.SimulationOptions(
        t_final=cfg.t_final,
        control_rate=cfg.control_rate,
        substeps=cfg.substeps,
        stop_on=("liftoff",),
        fall_pitch=3.0,
    )
    run = _closed_loop(
        "hopper_slip",
        "",
        true,
        own,
        template,
        backend,
        solver,
        (cfg.kp, cfg.kd),
        backend_options,
        state,
        opts,
        None,
        observe=observe,
    )
    run.extras["slip"] = slip_reference(own, state, run.trajectory, cfg.phi_target)
    return run


def slip_reference(
    model: FloatingTorsoModel, state: HybridState, traj: Trajectory, phi_target: float
):
    """SLIP (26) from the virtual CoM's touchdown state, sampled at the trajectory's times."""
    from controllers.templates.state import template_state

    ts = template_state(model, state, phi_target)
    leg = model.legs[0]
    return rollout(
        np.asarray(ts.r),
        np.asarray(ts.rdot),
        traj.t if len(traj.t) > 1 else np.array([0.0, 1e-9]),
        model.mass,
        model.gravity,
        slip_force(leg.stiffness, leg.rest_length),
    )


# --------------------------------------------------------------------------- monoped_leap
@dataclass(frozen=True)
class MonopedLeapConfig:
    """Sec. IV-B: leap of the offset-hip monoped (Fig. 4).

    Attributes
    ----------
    touchdown_velocity : (float, float)
        CoM velocity at touchdown [m/s] (paper: horizontal -1.5; vertical unspecified).
    touchdown_angle : float
        CoM-to-toe angle from straight down at touchdown [rad]; -0.35 puts the toe 0.10 m
        ahead, long enough a stance for the pitch to settle.
    touchdown_length : float
        CoM-to-toe distance at touchdown [m].
    time_before_touchdown : float
        The simulation starts this long before touchdown, in flight [s] (Fig. 4: ~0.1). The
        extra half control period keeps the touchdown off a control instant, where which
        side of the instant the event lands on would hinge on round-off.
    phi_initial : float
        Pitch in flight and at touchdown [rad] ("roughly horizontal": 0).
    phi_target : float
        phi* [rad] (paper: -1).
    target_velocity : (float, float)
        Liftoff target rdot*_LO [m/s] (paper: (-2, 2)).
    rho_liftoff : float
        Release leg length rho_LO [m].
    k_v : float
        Radial servo gain of (30) [N s/m].
    switch_sharpness : float
        k of chi_p (30) [1/rad] (paper variant).
    alpha_filter : float
        Low-pass time constant on alpha [s] (paper variant).
    kp, kd : float
        Pitch gains (15) [N m/rad, N m s/rad]: critically damped at 41 rad/s, so the pitch
        settles within the ~0.17 s stance.
    variant : {"improved", "paper"}
        Template controller variant (``controllers.templates.leap``).
    momentum : {"total", "alpha"}
        Angular momentum of the paper variant's plan and switch: the total momentum about
        the toe (only gravity changes it) or the literal alpha (31) of the template
        coordinates (with the MPC, the paper's guard on psi = angle(p - a)).
    t_final : float
        Longest simulated time [s]; the trial ends at liftoff.
    control_rate : float
        [Hz].
    contact_model : {"pinned", "unilateral"}
        Toe contact model (the paper's simulations: pinned).
    """

    touchdown_velocity: tuple[float, float] = (-1.5, -0.5)
    touchdown_angle: float = -0.35
    touchdown_length: float = 0.3
    time_before_touchdown: float = 0.1005
    phi_initial: float = 0.0
    phi_target: float = -1.0
    target_velocity: tuple[float, float] = (-2.0, 2.0)
    rho_liftoff: float = 0.4
    k_v: float = 300.0
    switch_sharpness: float = 50.0
    alpha_filter: float = 0.01
    kp: float = 50.0
    kd: float = 2.45
    variant: str = "improved"
    momentum: str = "total"
    t_final: float = 1.0
    control_rate: float = 1000.0
    contact_model: str = "pinned"

    def __post_init__(self) -> None:
        for name in ("touchdown_velocity", "target_velocity"):
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        check_range("touchdown_angle", self.touchdown_angle, low=-1.2, high=1.2, unit="rad")
        check_range("touchdown_length", self.touchdown_length, low=0.0, unit="m")
        check_range(
            "time_before_touchdown",
            self.time_before_touchdown,
            low=0.0,
            low_inclusive=True,
            unit="s",
        )
        check_range("phi_initial", self.phi_initial, low=-1.5, high=1.5, unit="rad")
        check_range("phi_target", self.phi_target, low=-1.5, high=1.5, unit="rad")
        check_range("rho_liftoff", self.rho_liftoff, low=0.0, unit="m")
        check_range("kp", self.kp, low=0.0, unit="N m/rad")
        check_range("kd", self.kd, low=0.0, low_inclusive=True, unit="N m s/rad")
        check_range("t_final", self.t_final, low=0.0, unit="s")
        if self.variant not in ("improved", "paper"):
            raise ParameterError(f"variant = {self.variant!r}; allowed: improved, paper")
        if self.momentum not in ("total", "alpha"):
            raise ParameterError(f"momentum = {self.momentum!r}; allowed: total, alpha")


def monoped_initial_state(model: FloatingTorsoModel, cfg: MonopedLeapConfig) -> HybridState:
    """Flight state ``time_before_touchdown`` before a touchdown with the toe at x = 0."""
    a, length = cfg.touchdown_angle, cfg.touchdown_length
    p_td = -length * np.array([math.sin(a), -math.cos(a)])  # toe at the origin
    v_td = np.array(cfg.touchdown_velocity)
    t = cfg.time_before_touchdown
    g = np.array([0.0, -model.gravity])
    v0 = v_td - g * t
    p0 = p_td - v0 * t - 0.5 * g * t * t
    x0 = np.array([p0[0], p0[1], cfg.phi_initial])
    xd0 = np.array([v0[0], v0[1], 0.0])
    if t == 0:
        return plants.initial_state(model, x0, xd0, toes=np.zeros((1, 2)))
    # the leg pose that puts the toe at the touchdown point (the template keeps it there)
    from plants import place_toe

    joints = place_toe(model, x0, 0, length * np.array([math.sin(a), -math.cos(a)]))
    return plants.initial_state(model, x0, xd0, flight_joints=joints[None, :])


def monoped_leap_template(cfg: MonopedLeapConfig) -> CFALeap:
    """The CFA leap controller of ``cfg.variant`` with the scenario's parameters."""
    shared: LeapOptions = {
        "target_velocity": cfg.target_velocity,
        "phi_target": cfg.phi_target,
        "k_v": cfg.k_v,
        "rho_liftoff": cfg.rho_liftoff,
        "touchdown_angle": cfg.touchdown_angle,
        "touchdown_length": cfg.touchdown_length,
    }
    if cfg.variant == "paper":
        return PaperLeap(
            switch_sharpness=cfg.switch_sharpness,
            alpha_filter=cfg.alpha_filter,
            momentum=cfg.momentum,  # type: ignore[arg-type]
            **shared,
        )
    return ImprovedLeap(pitch_gains=(cfg.kp, cfg.kd), **shared)


def run_monoped_leap(
    config: MonopedLeapConfig | None = None,
    backend: str = "decoupled",
    solver: str | None = None,
    *,
    plant: FloatingTorsoModel | None = None,
    controller_model: FloatingTorsoModel | None = None,
    backend_options: dict | None = None,
    observe=None,
) -> ScenarioRun:
    """Simulate ``monoped_leap`` with the CFA leap controller of ``config.variant``."""
    cfg = config or MonopedLeapConfig()
    true = plant or plants.offset_hip_monoped()
    own = controller_model or true
    template = monoped_leap_template(cfg)
    opts = _leap_options(cfg)
    return _closed_loop(
        "monoped_leap",
        cfg.variant,
        true,
        own,
        template,
        backend,
        solver,
        (cfg.kp, cfg.kd),
        backend_options,
        monoped_initial_state(true, cfg),
        opts,
        cfg.target_velocity,
        observe=observe,
    )


# --------------------------------------------------------------------------- biped_leap
@dataclass(frozen=True)
class BipedLeapConfig:
    """Sec. V-B: FA leap from double stance (Fig. 6).

    Attributes
    ----------
    case : {"unlevel", "uneven"}
        Pitch initially unlevel (toes level) or level pitch on uneven footing.
    phi_initial : float
        Initial pitch [rad] for ``unlevel``.
    step_height : float
        Height of the front toe above the back toe for ``uneven`` [m].
    stance_height : float
        Initial CoM height above the back toe [m].
    phi_target : float
        phi* [rad] (level: 0).
    target_velocity : (float, float)
        Takeoff velocity [m/s] (Fig. 6: (-0.5, 1.75)).
    k_v : float
        FA velocity servo bandwidth [1/s].
    tolerance : float
        Release when the velocity error is below this [m/s].
    max_leg_length : float
        Release when a leg extends past this [m].
    kp, kd : float
        Pitch gains (15) (biped inertia 0.08 kg m^2; 30 rad/s critically damped).
    t_final, control_rate : float
        [s], [Hz].
    contact_model : {"pinned", "unilateral"}
        Toe contact model.
    """

    case: str = "unlevel"
    phi_initial: float = 0.15
    step_height: float = 0.05
    stance_height: float = 0.17
    phi_target: float = 0.0
    target_velocity: tuple[float, float] = (-0.5, 1.75)
    k_v: float = 25.0
    tolerance: float = 0.02
    max_leg_length: float = 0.34
    kp: float = 72.0
    kd: float = 4.8
    t_final: float = 0.6
    control_rate: float = 1000.0
    contact_model: str = "pinned"

    def __post_init__(self) -> None:
        if self.case not in ("unlevel", "uneven"):
            raise ParameterError(f"case = {self.case!r}; allowed: unlevel, uneven")
        object.__setattr__(self, "target_velocity", _pair("target_velocity", self.target_velocity))
        check_range("phi_initial", self.phi_initial, low=-0.8, high=0.8, unit="rad")
        check_range("step_height", self.step_height, low=-0.15, high=0.15, unit="m")
        check_range("stance_height", self.stance_height, low=0.05, high=0.3, unit="m")
        check_range("kp", self.kp, low=0.0, unit="N m/rad")
        check_range("kd", self.kd, low=0.0, low_inclusive=True, unit="N m s/rad")


def biped_initial_state(model: FloatingTorsoModel, cfg: BipedLeapConfig) -> HybridState:
    """Double stance at rest: toes below the hips of the level (or pitched) body."""
    if cfg.case == "unlevel":
        phi, front_z = cfg.phi_initial, 0.0
    else:
        phi, front_z = 0.0, cfg.step_height
    x0 = np.array([0.0, cfg.stance_height, phi])
    hips = [x0[:2] + plants.rotation(phi) @ np.asarray(leg.hip_offset) for leg in model.legs]
    toes = np.array([[hips[0][0], front_z], [hips[1][0], 0.0]])
    return plants.initial_state(model, x0, np.zeros(3), toes=toes)


def run_biped_leap(
    config: BipedLeapConfig | None = None,
    backend: str = "decoupled",
    solver: str | None = None,
    *,
    plant: FloatingTorsoModel | None = None,
    controller_model: FloatingTorsoModel | None = None,
    backend_options: dict | None = None,
    observe=None,
) -> ScenarioRun:
    """Simulate ``biped_leap`` (FA servo) with ``backend``."""
    cfg = config or BipedLeapConfig()
    true = plant or plants.sagittal_biped()
    own = controller_model or true
    template = FAServo(
        cfg.target_velocity,
        cfg.phi_target,
        cfg.k_v,
        cfg.tolerance,
        cfg.max_leg_length,
        flight_length=own.legs[0].rest_length,
    )
    opts = _leap_options(cfg)
    return _closed_loop(
        "biped_leap",
        cfg.case,
        true,
        own,
        template,
        backend,
        solver,
        (cfg.kp, cfg.kd),
        backend_options,
        biped_initial_state(true, cfg),
        opts,
        cfg.target_velocity,
        observe=observe,
    )
