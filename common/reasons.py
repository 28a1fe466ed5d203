"""Failure reasons as text: a row's ``failure_reason`` is clauses joined by ``"; "``, and
each clause has a cause that counts trials alike whatever their numbers. Shared by the
study's case table (:mod:`study.cases`) and the sweep report (:mod:`reports.sweep`)."""

from __future__ import annotations

import re

__all__ = ["cause", "clauses"]

#: Where a failure reason splits into its clauses: "; " outside parentheses (a clause may
#: hold its own, e.g. "(134 inaccurate, 0 fell back; allowed: 5%)").
_CLAUSE_BREAK = re.compile(r";\s*(?![^()]*\))")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def clauses(reason: str) -> list[str]:
    """The non-empty clauses of ``reason``, stripped."""
    return [c.strip() for c in _CLAUSE_BREAK.split(reason) if c.strip()]


def cause(reason: str) -> str:
    """The cause of one failure clause: the event name before ``:``, else the clause with
    its numbers replaced by ``#`` (``pitch error 0.051 rad > 0.05`` -> ``pitch error # rad >
    #``)."""
    clause = reason.strip()
    head, sep, _ = clause.partition(":")
    if sep and head and " " not in head.strip():
        return head.strip()
    return _NUMBER.sub("#", clause)
