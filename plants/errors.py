"""Errors of the physics layer (the root of the hierarchy is :mod:`common.errors`)."""

from __future__ import annotations

from common.errors import ParameterError, StudyError

__all__ = [
    "ParameterError",
    "PlantError",
    "PlantUnavailable",
    "SingularConfiguration",
    "StudyError",
]


class PlantError(StudyError, ValueError):
    """A state or configuration the physics layer cannot handle."""


class SingularConfiguration(PlantError):
    """A configuration where the stance dynamics (11) are not defined.

    Raised for a leg at its kinematic singularity (Assumption 1.2 violated) and for toes
    coincident with the CoM (c_phi = 0, footnote 5).
    """


class PlantUnavailable(StudyError, ImportError):
    """A plant whose optional dependency is not installed (the message names the extra)."""
