"""The project's one exception hierarchy and the input checks that raise it.

Every user error names the field, the bad value and the allowed range, e.g.
``mass = -1.0 kg is out of range; allowed: > 0 kg``. The root lives here, below the four
layers, so that every layer (``reports`` included, which imports neither ``plants`` nor
``controllers``) derives its errors from it. Each layer adds its own in its ``errors``
module::

    StudyError                                  common.errors
    ├── ParameterError (ValueError)             a value or an input array is invalid
    │   └── ControllerError                     controllers.errors: a gain, target, option
    │       └── ConfigError                     study.errors: a config file, key or value
    ├── PlantError (ValueError)                 plants.errors
    │   └── SingularConfiguration               (11) undefined at this configuration
    ├── PlantUnavailable (ImportError)          plants.errors: an optional plant not installed
    ├── UnknownBackend (KeyError)               controllers.errors
    ├── BackendUnavailable (ImportError)        controllers.errors
    ├── UnsupportedPairing (ValueError)         controllers.errors
    ├── UsageError                              study.errors: a bad command line
    └── ReportError (ValueError)                reports.errors
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["ParameterError", "StudyError", "check_array", "check_range"]


class StudyError(Exception):
    """Base class of every error this project raises on purpose."""


class ParameterError(StudyError, ValueError):
    """A parameter or an input array has a bad value or shape."""


def check_range(
    name: str,
    value: float,
    *,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = False,
    unit: str = "",
) -> float:
    """Return ``float(value)`` or raise :class:`ParameterError` naming the allowed range.

    Parameters
    ----------
    name : str
        Field name used in the message.
    value : float
        Value to check; NaN is always rejected.
    low, high : float, optional
        Bounds; ``low`` is exclusive unless ``low_inclusive``, ``high`` is inclusive.
    unit : str
        Unit appended to the numbers in the message.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {value!r} is not a number") from None
    sep = " " if unit else ""
    parts = []
    if low is not None:
        parts.append(f"{'>=' if low_inclusive else '>'} {low:g}{sep}{unit}")
    if high is not None:
        parts.append(f"<= {high:g}{sep}{unit}")
    allowed = " and ".join(parts) or "a finite number"
    bad = not math.isfinite(v)
    if low is not None:
        bad |= v < low if low_inclusive else v <= low
    if high is not None:
        bad |= v > high
    if bad:
        raise ParameterError(f"{name} = {v:g}{sep}{unit} is out of range; allowed: {allowed}")
    return v


def check_array(name: str, value: object, shape: Sequence[int]) -> np.ndarray:
    """Return ``value`` as a finite float array of ``shape`` or raise :class:`ParameterError`.

    A ``-1`` in ``shape`` matches any length along that axis.
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == tuple(shape):
        arr = value  # fast path: the common case in the control loop
    else:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} = {value!r} is not a numeric array") from None
        if arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("any" if s == -1 else str(s) for s in shape) + ")"
            raise ParameterError(f"{name} has shape {arr.shape}; expected {want}")
    if arr.size <= 16:
        finite = all(map(math.isfinite, arr.ravel().tolist()))
    else:
        finite = bool(np.isfinite(arr).all())
    if not finite:
        raise ParameterError(f"{name} = {arr.tolist()} contains NaN or inf; allowed: finite values")
    return arr
