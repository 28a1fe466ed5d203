"""Physics only: the Assumption-1 floating-torso model, contact modes and guards, the hybrid
simulator and the robot catalog of De et al. (IEEE Access 2022), Sec. II.

Knows nothing of controllers or studies. See ``plants.model`` for the sign conventions.
``plants.mujoco`` is a second plant behind the same loop (massive legs, soft contact) on the
optional ``mujoco`` package; it is not imported here.
"""

from plants.actuators import EffortBounds, effort_bounds, saturate
from plants.affordance import Affordance, affordance
from plants.catalog import STANDARD_GRAVITY, offset_hip_monoped, raibert_hopper, sagittal_biped
from plants.contact import CONTACT_TOLERANCE, ContactModel, Event, Guard, contact_witnesses
from plants.errors import ParameterError, PlantError, SingularConfiguration, StudyError
from plants.kinematics import LegKinematics, RPLeg, TwoLinkLeg
from plants.model import FloatingTorsoModel, J, Leg, StanceSolution, place_toe, rotation
from plants.simulator import (
    Actuation,
    Controller,
    HybridState,
    SimulationOptions,
    hold_pose,
    initial_state,
    simulate,
)
from plants.trajectory import ContactExtremes, Trajectory

__all__ = [
    "CONTACT_TOLERANCE",
    "STANDARD_GRAVITY",
    "Actuation",
    "Affordance",
    "ContactExtremes",
    "ContactModel",
    "Controller",
    "EffortBounds",
    "Event",
    "FloatingTorsoModel",
    "Guard",
    "HybridState",
    "J",
    "Leg",
    "LegKinematics",
    "ParameterError",
    "PlantError",
    "RPLeg",
    "SimulationOptions",
    "SingularConfiguration",
    "StanceSolution",
    "StudyError",
    "Trajectory",
    "TwoLinkLeg",
    "affordance",
    "contact_witnesses",
    "effort_bounds",
    "hold_pose",
    "initial_state",
    "offset_hip_monoped",
    "place_toe",
    "raibert_hopper",
    "rotation",
    "sagittal_biped",
    "saturate",
    "simulate",
]
