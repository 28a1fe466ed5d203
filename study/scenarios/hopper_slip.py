"""``hopper_slip`` (Sec. IV-A, Fig. 3): the Raibert hopper landing with a pitch error.

The UA template (passive leg, Prop. 2.1) is anchored to phi* by a backend (``decoupled`` in
the paper); the physical CoM, the virtual CoM and a SLIP (26) started from the virtual CoM's
touchdown state are compared. The trial starts at touchdown and ends at liftoff.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

import plants
from controllers.templates.models import Rollout, rollout, slip_force
from controllers.templates.servo import PassiveTemplate
from controllers.templates.state import template_state
from plants import FloatingTorsoModel, HybridState, Trajectory
from study.scenarios.base import ONE_RUN, Scenario, TouchdownConfig, Variant

if TYPE_CHECKING:
    from controllers.oracle import OracleTask

__all__ = ["HopperSlip", "HopperSlipConfig"]


@dataclass(frozen=True, kw_only=True)
class HopperSlipConfig(TouchdownConfig):
    """``[hopper_slip]``: the paper gives none of these (fields of
    :class:`~study.scenarios.base.TouchdownConfig` too).

    Attributes
    ----------
    phi_target : float
        phi* [rad] (paper: -1).
    kp, kd : float
        Pitch gains of (15) [N m/rad, N m s/rad]: critically damped at 30 rad/s.
    t_final : float
        Longest simulated time [s]; the trial ends at the SLIP liftoff.
    touchdown_velocity, touchdown_angle, phi_initial : float
        The touchdown: CoM velocity [m/s], CoM-to-toe angle [rad], pitch [rad].
    """

    phi_target: float = -1.0
    kp: float = 27.0
    kd: float = 1.8
    t_final: float = 0.5
    touchdown_velocity: tuple[float, float] = (-1.0, -0.8)
    touchdown_angle: float = -0.15
    phi_initial: float = -0.5


class HopperSlip(Scenario[HopperSlipConfig, Variant]):
    """The ``hopper_slip`` spec (module docstring)."""

    name = "hopper_slip"
    summary = "Raibert hopper landing with a pitch error, anchored UA template vs SLIP (Fig. 3)"
    Config = HopperSlipConfig
    template_class = "UA"
    variants = (ONE_RUN,)
    figures = ("fig3",)
    reference_name = "slip"
    #: The pitch swings through a full turn's worth of error before it settles: a fall is
    #: |phi| > 3 rad here, not the simulator's pi/2.
    simulation_settings: ClassVar[dict[str, Any]] = {"fall_pitch": 3.0}

    def robot(self, **params: Any) -> FloatingTorsoModel:
        """:func:`plants.raibert_hopper`."""
        return plants.raibert_hopper(**params)

    def template(
        self, config: HopperSlipConfig, variant: Variant, model: FloatingTorsoModel
    ) -> PassiveTemplate:
        """The passive UA template, released when the leg is back at its rest length."""
        length = model.legs[0].rest_length
        return PassiveTemplate(
            config.phi_target, config.touchdown_angle, length, release_at_rest=length
        )

    def initial_state(
        self, plant: FloatingTorsoModel, config: HopperSlipConfig, variant: Variant
    ) -> HybridState:
        """Touchdown: toe at the origin, leg at rest length and ``touchdown_angle``."""
        length = plant.legs[0].rest_length
        a = config.touchdown_angle
        toe = np.zeros(2)
        p = toe - length * np.array([math.sin(a), -math.cos(a)])
        x0 = np.array([p[0], p[1], config.phi_initial])
        xd0 = np.array([*config.touchdown_velocity, 0.0])
        return plants.initial_state(plant, x0, xd0, toes=toe[None, :])

    def oracle_task(
        self, config: HopperSlipConfig, variant: Variant, model: FloatingTorsoModel
    ) -> OracleTask:
        """The pitch target at liftoff, the passive leg released by the time it is back at
        its rest length (when the template releases it); no velocity target."""
        return self.oracle_task_with(config, max_shank_length=model.legs[0].rest_length)

    def template_reference(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        trajectory: Trajectory,
        config: HopperSlipConfig,
    ) -> Rollout:
        """SLIP (26) from the virtual CoM's touchdown state, sampled at the trajectory's
        times (relative to the toe)."""
        ts = template_state(model, state, config.phi_target)
        leg = model.legs[0]
        times = trajectory.t if len(trajectory.t) > 1 else np.array([0.0, 1e-9])
        return rollout(
            np.asarray(ts.r),
            np.asarray(ts.rdot),
            times,
            model.mass,
            model.gravity,
            slip_force(leg.stiffness, leg.rest_length),
        )
