"""Errors of the controller layer (subclasses of :class:`common.errors.StudyError`).

The |c_phi|^2 condition of (14) (every toe at the CoM) is a property of the configuration,
so the backends raise the plant layer's :class:`plants.SingularConfiguration` for it, the
same exception (and threshold, ``plants.model.C_PHI_MIN_SQ``) as ``c_phi_dagger``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from common.errors import ParameterError, StudyError, check_range
from common.suggest import unknown_choice

__all__ = [
    "BackendUnavailable",
    "ControllerError",
    "SolverError",
    "UnknownBackend",
    "UnknownSolver",
    "UnsupportedPairing",
    "check_option_bool",
    "check_option_choice",
    "check_option_floats",
    "check_option_int",
    "check_option_range",
]


class ControllerError(ParameterError):
    """Bad controller input: a gain, a target or an option out of range."""


class UnknownBackend(StudyError, KeyError):
    """No backend (or solver) of that name is registered; the message suggests a close match."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class UnknownSolver(ControllerError, UnknownBackend):
    """A backend's ``solver`` option names no solver it accepts (a bad option value and an
    unknown registry name at once); the message suggests a close match."""

    __str__ = UnknownBackend.__str__


class BackendUnavailable(StudyError, ImportError):
    """The backend or solver exists but an optional dependency is missing (names the extra)."""


class UnsupportedPairing(StudyError, ValueError):
    """A backend refuses a model / contact mode / template; the message says why."""


class SolverError(StudyError, RuntimeError):
    """A QP solver refused its problem at setup (e.g. daqp's negative exit flag)."""


# ----------------------------------------------------------------------------- option checks
# Every backend's ``Options.__post_init__`` validates through these: the message starts with
# the field name, shows the bad value and says what is allowed.


def check_option_range(name: str, value: float, **bounds: Any) -> float:
    """:func:`common.errors.check_range` (same keywords: low, high, low_inclusive, unit)
    raising :class:`ControllerError`."""
    try:
        return check_range(name, value, **bounds)
    except ParameterError as err:
        raise ControllerError(str(err)) from None


def check_option_int(name: str, value: object, low: int, high: int) -> int:
    """An integer in [low, high] (bool refused), or :class:`ControllerError`."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ControllerError(f"{name} = {value!r}; allowed: an integer from {low} to {high}")
    return value


def check_option_bool(name: str, value: object) -> bool:
    """A bool (true or false), or :class:`ControllerError`."""
    if not isinstance(value, bool):
        raise ControllerError(f"{name} = {value!r}; allowed: true or false")
    return value


def check_option_choice(
    name: str, value: object, allowed: Sequence[str], error: type[ControllerError] = ControllerError
) -> str:
    """One of ``allowed``, or ``error`` with a close-match suggestion."""
    if value not in allowed:
        raise error(f"{name} = {value!r}: {unknown_choice(name, value, allowed)}")
    return str(value)


def check_option_floats(
    name: str,
    value: object,
    *,
    size: int | None = None,
    low: float = 0.0,
    low_inclusive: bool = True,
    unit: str = "",
) -> tuple[float, ...]:
    """A tuple of ``size`` (any number if None) finite floats >= ``low`` (> ``low`` unless
    ``low_inclusive``), or :class:`ControllerError`."""
    count = "any number of" if size is None else str(size)
    sep = " " if unit else ""
    allowed = f"{count} finite values {'>=' if low_inclusive else '>'} {low:g}{sep}{unit}"
    try:
        floats = tuple(float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ControllerError(f"{name} = {value!r}; allowed: {allowed}") from None
    bad = size is not None and len(floats) != size
    if bad or not all(
        math.isfinite(v) and (v >= low if low_inclusive else v > low) for v in floats
    ):
        raise ControllerError(f"{name} = {floats}; allowed: {allowed}")
    return floats
