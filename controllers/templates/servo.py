"""Template controllers for the UA hopper (passive SLIP) and the FA double stance (Sec. V-B)."""

from __future__ import annotations

import math

import numpy as np

from common.errors import check_array, check_range
from controllers.errors import ControllerError
from controllers.interface import (
    TemplateCommand,
    TemplateController,
    TemplateReference,
    TemplateState,
)
from plants import FloatingTorsoModel, HybridState, place_toe

__all__ = ["FAServo", "PassiveTemplate", "hold_leg_pose"]


def hold_leg_pose(model: FloatingTorsoModel, state: HybridState, angle: float, length: float):
    """Flight poses putting every toe at ``length`` from the CoM, ``angle`` from straight down."""
    toe = length * np.array([math.sin(angle), -math.cos(angle)])
    return np.array([place_toe(model, state.x, j, toe) for j in range(model.k)])


class PassiveTemplate(TemplateController):
    """UA template (Prop. 2.1): no CoM input; the natural compliance makes it SLIP (26).

    Parameters
    ----------
    phi_target : float
        phi* [rad] (Sec. IV-A: -1).
    touchdown_angle, touchdown_length : float
        Flight leg placement: CoM-to-toe angle from straight down [rad] and length [m].
    release_at_rest : float or None
        Release the leg when the template leg length rho reaches this [m] while extending
        (the SLIP liftoff); None keeps the toe until the simulation ends.
    """

    template = "UA"

    def __init__(
        self,
        phi_target: float = -1.0,
        touchdown_angle: float = -0.2,
        touchdown_length: float = 0.3,
        release_at_rest: float | None = 0.3,
    ) -> None:
        self.phi_target = check_range("phi_target", phi_target, unit="rad")
        self.td_angle = check_range("touchdown_angle", touchdown_angle, low=-1.5, high=1.5)
        self.td_length = check_range("touchdown_length", touchdown_length, low=0.0, unit="m")
        self.release_at = (
            None
            if release_at_rest is None
            else check_range("release_at_rest", release_at_rest, low=0.0, unit="m")
        )

    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        joints = hold_leg_pose(model, state, self.td_angle, self.td_length)
        return TemplateCommand("flight", self.phi_target, "UA", flight_joints=joints)

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        release = self.release_at is not None and ts.rho >= self.release_at and ts.rho_dot > 0
        return TemplateCommand("passive", self.phi_target, "UA", release=release)


class FAServo(TemplateController):
    """FA template in double stance: servo the CoM velocity to a takeoff target (Sec. V-B).

    F_T = m_b g e_z + m_b k_v (v* - rdot); the leap is released when the template velocity is
    within ``tolerance`` of v*, or when a leg reaches ``max_leg_length`` (then the error at
    release is what the stroke allowed).

    Parameters
    ----------
    target_velocity : (float, float)
        Takeoff velocity v* [m/s] (Fig. 6: (-0.5, 1.75)).
    phi_target : float
        phi* [rad] (level: 0).
    k_v : float
        Velocity servo bandwidth [1/s], > 0.
    tolerance : float
        Release when |rdot - v*| < tolerance [m/s].
    max_leg_length : float
        Release when any stance hip-to-toe distance exceeds this [m].
    flight_length : float
        Leg length held in flight [m].
    """

    template = "FA"

    def __init__(
        self,
        target_velocity=(-0.5, 1.75),
        phi_target: float = 0.0,
        k_v: float = 25.0,
        tolerance: float = 0.02,
        max_leg_length: float = 0.34,
        flight_length: float = 0.2,
    ) -> None:
        self.target = check_array("target_velocity", target_velocity, (2,)).copy()
        self.phi_target = check_range("phi_target", phi_target, unit="rad")
        self.k_v = check_range("k_v", k_v, low=0.0, unit="1/s")
        self.tolerance = check_range("tolerance", tolerance, low=0.0, unit="m/s")
        self.max_length = check_range("max_leg_length", max_leg_length, low=0.0, unit="m")
        self.flight_length = check_range("flight_length", flight_length, low=0.0, unit="m")

    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        joints = np.array([[self.flight_length, 0.0]] * model.k)
        return TemplateCommand("flight", self.phi_target, "FA", flight_joints=joints)

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        if len(state.stance_legs) < 2:
            raise ControllerError(
                f"FAServo needs double stance; legs in contact: {list(state.stance_legs)}"
            )
        m = model.mass
        err = self.target - np.asarray(ts.rdot)
        force = m * self.k_v * err + np.array([0.0, m * model.gravity])
        lengths = np.linalg.norm(
            model.restrict(state.stance_legs).hip_to_toe(
                state.x, state.toes[list(state.stance_legs)]
            ),
            axis=1,
        )
        release = bool(np.hypot(*err) < self.tolerance or lengths.max() >= self.max_length)
        ref = None
        if reference:
            ref = TemplateReference(
                np.array([0.0, 0.0, self.phi_target, self.target[0], self.target[1], 0.0])
            )
        return TemplateCommand(
            "servo",
            self.phi_target,
            "FA",
            force=force,
            reference=ref,
            release=release,
            diagnostics={
                "velocity_error": float(np.hypot(*err)),
                "max_leg_length": float(lengths.max()),
            },
        )
