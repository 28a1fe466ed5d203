"""``biped_leap`` (Sec. V-B, Fig. 6): FA leap of the sagittal biped from double stance.

The biped servoes its CoM velocity to a takeoff target with the FA template while the pitch
goes to level. Two variants (the two cases of Fig. 6): ``unlevel``, the pitch initially
``phi_initial`` with both toes on level ground, and ``uneven``, a level body with the front
toe ``step_height`` above the back one. The trial starts at rest and ends at liftoff.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

import plants
from common.errors import ParameterError, check_range
from controllers.templates.servo import FAServo
from plants import FloatingTorsoModel, HybridState
from study.scenarios.base import (
    Scenario,
    ScenarioConfig,
    ScenarioRun,
    Variant,
    pair,
    target_metrics,
)

if TYPE_CHECKING:
    from controllers.oracle import OracleTask

__all__ = ["VARIANTS", "BipedCase", "BipedLeap", "BipedLeapConfig"]


@dataclass(frozen=True, kw_only=True)
class BipedLeapConfig(ScenarioConfig):
    """``[biped_leap]`` (fields of :class:`~study.scenarios.base.ScenarioConfig` too).

    Attributes
    ----------
    phi_target : float
        phi* [rad] (level: 0), within +-``PHI_LIMIT`` = 0.8 (beyond it a hip of the nominal
        stance nears the ground).
    kp, kd : float
        Pitch gains (15) [N m/rad, N m s/rad] (biped inertia 0.08 kg m^2; 30 rad/s critically
        damped).
    t_final : float
        Longest simulated time [s]; the trial ends at liftoff.
    phi_initial : float
        Initial pitch [rad] of ``unlevel``, within +-``PHI_LIMIT``.
    step_height : float
        Height of the front toe above the back toe of ``uneven`` [m], within +-0.15.
    stance_height : float
        Initial CoM height above the back toe [m], in [0.05, 0.3].
    target_velocity : (float, float)
        Takeoff velocity [m/s] (Fig. 6: (-0.5, 1.75) uphill).
    downhill_target_velocity : (float, float)
        Takeoff velocity [m/s] of an ``uneven`` draw with the front toe below the back one
        (Fig. 6: (-0.5, 1.25) downhill: the longer front leg reaches ``max_leg_length``
        sooner, so the paper asks less of it).
    k_v : float
        FA velocity servo bandwidth [1/s], > 0.
    tolerance : float
        Release when the velocity error is below this [m/s], > 0.
    max_leg_length : float
        Release when a leg extends past this [m], > 0.
    initial_velocity : (float, float)
        Initial CoM velocity (x, z) [m/s], each within +-1 (Fig. 6: at rest).
    draws : int
        Starting conditions each case runs from in ``compare`` (Fig. 6 shows 10 per case),
        0 to 1000; drawn from the ranges below with the study's seed
        (:meth:`BipedLeap.draws`), each overriding ``stance_height``, ``initial_velocity``
        and ``phi_initial`` (``unlevel``) or ``step_height`` (``uneven``; downhill also
        ``target_velocity``). 0: one trial from the config's own values.
    phi_initial_range : (float, float)
        ``unlevel``: |initial pitch| drawn uniformly in this range [rad], nose up or down
        with equal odds (Fig. 6: trials pitched uphill and downhill).
    step_height_range : (float, float)
        ``uneven``: |front toe height above the back toe| drawn in this range [m], uphill or
        downhill with equal odds.
    stance_height_range : (float, float)
        Initial CoM height above the back toe drawn in this range [m] (legs at different
        extensions).
    initial_speed_range : (float, float)
        Initial CoM speed drawn in this range [m/s], at most 1, in a direction drawn
        uniformly (the body already moving when the servo starts).
    """

    PHI_LIMIT = 0.8

    phi_target: float = 0.0
    kp: float = 72.0
    kd: float = 4.8
    t_final: float = 0.6
    phi_initial: float = 0.15
    step_height: float = 0.05
    stance_height: float = 0.17
    target_velocity: tuple[float, float] = (-0.5, 1.75)
    downhill_target_velocity: tuple[float, float] = (-0.5, 1.25)
    k_v: float = 25.0
    tolerance: float = 0.02
    max_leg_length: float = 0.34
    initial_velocity: tuple[float, float] = (0.0, 0.0)
    draws: int = 10
    phi_initial_range: tuple[float, float] = (0.05, 0.25)
    step_height_range: tuple[float, float] = (0.02, 0.08)
    stance_height_range: tuple[float, float] = (0.15, 0.19)
    initial_speed_range: tuple[float, float] = (0.0, 0.1)

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("target_velocity", "downhill_target_velocity"):
            object.__setattr__(self, name, pair(name, getattr(self, name)))
        lim = self.PHI_LIMIT
        check_range("phi_initial", self.phi_initial, low=-lim, high=lim, unit="rad")
        check_range("step_height", self.step_height, low=-0.15, high=0.15, unit="m")
        check_range("stance_height", self.stance_height, low=0.05, high=0.3, unit="m")
        check_range("k_v", self.k_v, low=0.0, unit="1/s")
        check_range("tolerance", self.tolerance, low=0.0, unit="m/s")
        check_range("max_leg_length", self.max_leg_length, low=0.0, unit="m")
        velocity = pair("initial_velocity", self.initial_velocity)
        for axis, v in zip("xz", velocity):
            check_range(f"initial_velocity[{axis}]", v, low=-1.0, high=1.0, unit="m/s")
        object.__setattr__(self, "initial_velocity", velocity)
        if isinstance(self.draws, bool) or not isinstance(self.draws, int):
            raise ParameterError(f"draws = {self.draws!r}; allowed: an integer from 0 to 1000")
        check_range("draws", self.draws, low=0, high=1000, low_inclusive=True)
        for name, low, high, unit in (
            ("phi_initial_range", 0.0, self.PHI_LIMIT, "rad"),
            ("step_height_range", 0.0, 0.15, "m"),
            ("stance_height_range", 0.05, 0.3, "m"),
            ("initial_speed_range", 0.0, 1.0, "m/s"),
        ):
            lo, hi = pair(name, getattr(self, name))
            check_range(f"{name}[0]", lo, low=low, high=high, low_inclusive=True, unit=unit)
            check_range(f"{name}[1]", hi, low=lo, high=high, low_inclusive=True, unit=unit)
            object.__setattr__(self, name, (lo, hi))


@dataclass(frozen=True)
class BipedCase(Variant):
    """A biped case.

    Attributes
    ----------
    uneven_footing : bool
        Level body, front toe ``step_height`` up (else pitched ``phi_initial``, level toes).
    """

    uneven_footing: bool = False


VARIANTS = (
    BipedCase("unlevel", "pitch initially phi_initial, toes level"),
    BipedCase("uneven", "level pitch, front toe step_height up", uneven_footing=True),
)


class BipedLeap(Scenario[BipedLeapConfig, BipedCase]):
    """The ``biped_leap`` spec (module docstring)."""

    name = "biped_leap"
    summary = "sagittal biped leap from double stance, FA template, two cases (Fig. 6)"
    Config = BipedLeapConfig
    template_class = "FA"
    variants = VARIANTS
    figures = ("fig6",)
    oracle_per_variant = True  # the two cases start from different states

    def robot(self, **params: Any) -> FloatingTorsoModel:
        """:func:`plants.sagittal_biped`."""
        return plants.sagittal_biped(**params)

    def template(
        self, config: BipedLeapConfig, variant: BipedCase, model: FloatingTorsoModel
    ) -> FAServo:
        """The FA velocity servo; the legs hold their rest length in flight."""
        return FAServo(
            config.target_velocity,
            config.phi_target,
            config.k_v,
            config.tolerance,
            config.max_leg_length,
            flight_length=model.legs[0].rest_length,
            pitch_gains=config.pitch_gains,
        )

    def initial_state(
        self, plant: FloatingTorsoModel, config: BipedLeapConfig, variant: BipedCase
    ) -> HybridState:
        """Double stance at rest: toes below the hips of the level (or pitched) body."""
        if variant.uneven_footing:
            phi, front_z = 0.0, config.step_height
        else:
            phi, front_z = config.phi_initial, 0.0
        x0 = np.array([0.0, config.stance_height, phi])
        hips = [x0[:2] + plants.rotation(phi) @ np.asarray(leg.hip_offset) for leg in plant.legs]
        toes = np.array([[hips[0][0], front_z], [hips[1][0], 0.0]])
        xdot0 = np.array([*config.initial_velocity, 0.0])
        return plants.initial_state(plant, x0, xdot0, toes=toes)

    def draws(
        self, config: BipedLeapConfig, variant: BipedCase, rng: np.random.Generator
    ) -> tuple[dict[str, Any], ...]:
        """``config.draws`` starting conditions of the case: the stance height, the initial
        CoM velocity (speed from its range, direction uniform) and the initial pitch
        (``unlevel``) or the front toe's height (``uneven``, downhill with its own target
        velocity), each of random sign, from the config's ranges; ``draws = 0``: the
        config's own values, one trial."""
        if config.draws == 0:
            return ({},)
        out = []
        for _ in range(config.draws):
            sign = 1.0 if rng.random() < 0.5 else -1.0
            speed = float(rng.uniform(*config.initial_speed_range))
            heading = float(rng.uniform(-math.pi, math.pi))
            draw: dict[str, Any] = {
                "stance_height": float(rng.uniform(*config.stance_height_range)),
                "initial_velocity": (speed * math.cos(heading), speed * math.sin(heading)),
            }
            if variant.uneven_footing:
                draw["step_height"] = sign * float(rng.uniform(*config.step_height_range))
                if sign < 0:
                    draw["target_velocity"] = config.downhill_target_velocity
            else:
                draw["phi_initial"] = sign * float(rng.uniform(*config.phi_initial_range))
            out.append(draw)
        return tuple(out)

    def oracle_task(
        self, config: BipedLeapConfig, variant: BipedCase, model: FloatingTorsoModel
    ) -> OracleTask:
        """The takeoff target and level pitch, the legs at most ``max_leg_length`` long
        (the FA servo releases there)."""
        return self.oracle_task_with(config, max_shank_length=config.max_leg_length)

    def target_velocity(self, config: BipedLeapConfig) -> tuple[float, float]:
        """``target_velocity`` [m/s]."""
        return config.target_velocity

    def metrics(self, run: ScenarioRun) -> dict[str, float]:
        """:func:`~study.scenarios.base.target_metrics`."""
        return target_metrics(run)
