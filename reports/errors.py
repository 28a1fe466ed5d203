"""Errors of the report layer (the root of the hierarchy is :mod:`common.errors`)."""

from __future__ import annotations

from common.errors import StudyError

__all__ = ["ReportError"]


class ReportError(StudyError, ValueError):
    """The results directory cannot be rendered (missing files, unwritable output)."""
