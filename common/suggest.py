"""The one "did you mean" helper used by every error message that names a bad choice."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["closest", "did_you_mean", "unknown_choice"]


def closest(value: object, allowed: Iterable[str], cutoff: float = 0.5) -> str | None:
    """The entry of ``allowed`` closest to ``value`` (difflib ratio >= ``cutoff``), or None.

    A case-only difference (``MPC`` for ``mpc``) always matches.
    """
    choices = [str(a) for a in allowed]
    text = str(value)
    folded = {c.lower(): c for c in choices}
    if text.lower() in folded:
        return folded[text.lower()]
    close = difflib.get_close_matches(text, choices, n=1, cutoff=cutoff)
    return close[0] if close else None


def did_you_mean(value: object, allowed: Iterable[str], cutoff: float = 0.5) -> str:
    """``"; did you mean 'x'?"`` for the :func:`closest` entry of ``allowed``, else ``""``."""
    close = closest(value, allowed, cutoff)
    return f"; did you mean {close!r}?" if close is not None else ""


def unknown_choice(kind: str, value: object, allowed: Iterable[str]) -> str:
    """The message ``unknown <kind> 'v'; did you mean 'w'? (allowed: a, b, c)``."""
    choices = [str(a) for a in allowed]
    hint = did_you_mean(value, choices)
    return f"unknown {kind} {value!r}{hint} (allowed: {', '.join(choices)})"
