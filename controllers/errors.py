"""Errors of the controller layer (subclasses of :class:`plants.errors.StudyError`)."""

from __future__ import annotations

from common.errors import ParameterError, StudyError

__all__ = ["BackendUnavailable", "ControllerError", "UnknownBackend", "UnsupportedPairing"]


class ControllerError(ParameterError):
    """Bad controller input: a gain, a target or an option out of range."""


class UnknownBackend(StudyError, KeyError):
    """No backend (or solver) of that name is registered; the message suggests a close match."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class BackendUnavailable(StudyError, ImportError):
    """The backend or solver exists but an optional dependency is missing (names the extra)."""


class UnsupportedPairing(StudyError, ValueError):
    """A backend refuses a model / contact mode / template; the message says why."""
