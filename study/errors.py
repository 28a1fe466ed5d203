"""Errors of the study layer (the root of the hierarchy is :mod:`common.errors`) and the
choice checks that raise them.

A check's message starts with the field name (``variants contains 'papr'; did you mean
'paper'? (allowed: ...)``) so that the config layer can prefix the section
(``monoped_leap.variants ...``).
"""

from __future__ import annotations

from collections.abc import Iterable

from common.errors import ParameterError, StudyError
from common.suggest import did_you_mean
from controllers.errors import ControllerError

__all__ = ["ConfigError", "UsageError", "check_choice", "check_choices"]


class ConfigError(ControllerError):
    """A bad config file, key or value (the CLI prints it on one line and exits with 2)."""


class UsageError(StudyError):
    """A bad command line or output folder (one line, exit code 2)."""


def check_choice(name: str, value: object, allowed: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise :class:`ParameterError`
    (``name = 'x' is unknown; did you mean 'y'? (allowed: ...)``)."""
    choices = tuple(allowed)
    if value in choices:
        return str(value)
    raise ParameterError(
        f"{name} = {value!r} is unknown{did_you_mean(value, choices)} "
        f"(allowed: {', '.join(choices)})"
    )


def check_choices(name: str, values: Iterable[str], allowed: Iterable[str]) -> tuple[str, ...]:
    """Return ``values`` as a tuple if it is a non-empty selection of ``allowed``, else raise
    :class:`ParameterError` naming the first bad entry and a close match."""
    choices = tuple(allowed)
    out = tuple(values)
    for v in out:
        if v not in choices:
            raise ParameterError(
                f"{name} contains {v!r}{did_you_mean(v, choices)} (allowed: {', '.join(choices)})"
            )
    if not out:
        raise ParameterError(f"{name} is empty; allowed: one or more of {', '.join(choices)}")
    return out
