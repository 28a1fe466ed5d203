"""Errors of the study layer (the root of the hierarchy is :mod:`common.errors`)."""

from __future__ import annotations

from common.errors import StudyError
from controllers.errors import ControllerError

__all__ = ["ConfigError", "UsageError"]


class ConfigError(ControllerError):
    """A bad config file, key or value (the CLI prints it on one line and exits with 2)."""


class UsageError(StudyError):
    """A bad command line or output folder (one line, exit code 2)."""
