"""Physics only: the Assumption-1 floating-torso model, contact modes and guards, the hybrid
simulator and the robot catalog of De et al. (IEEE Access 2022), Sec. II.

Knows nothing of controllers or studies. See ``plants.model`` for the sign conventions.
"""

from plants.affordance import Affordance, affordance
from plants.catalog import offset_hip_monoped, raibert_hopper, sagittal_biped
from plants.contact import ContactModel, Event, Guard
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
from plants.trajectory import Trajectory

__all__ = [
    "Actuation",
    "Affordance",
    "ContactModel",
    "Controller",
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
    "hold_pose",
    "initial_state",
    "offset_hip_monoped",
    "place_toe",
    "raibert_hopper",
    "rotation",
    "sagittal_biped",
    "simulate",
]
