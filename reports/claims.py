"""The paper's claims as ``claims.json`` states them; the report renders, never judges.

``claims.json`` is a list of objects (the study computes every verdict)::

    {"id", "section", "statement", "quantity", "unit", "values": {label: number, ...},
     "comparison": {"rule", "reference", "threshold", "reason"}, "verdict",
     "rests_on": [summary rows or files], "notes"}

with ``verdict`` one of ``reproduced``, ``partly``, ``not reproduced``, ``refuted``,
``not testable here``. Every text and number shown comes from the file: the verdict is
shown as written (any other word too, uncoloured), ``reference`` is the paper's value in
the claim's ``unit``, and ``threshold`` is shown with ``comparison.threshold_unit`` when the
file gives one (a threshold may be relative, so the claim's unit is not assumed).

An older ``claims.json`` is a dict of numbers; it renders as a key / value table.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

from reports.columns import is_missing

__all__ = ["Claim", "claim_list", "format_number", "legacy_rows", "mentions", "verdict_class"]


def format_number(value: Any, unit: str = "") -> str:
    """A claim's value as text: numbers to 4 significant digits, lists joined, with
    ``unit``; text as it is; "" when missing."""
    if is_missing(value):
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, list | tuple):
        text = ", ".join(format_number(v) for v in value)
    elif isinstance(value, int):
        text = f"{value:d}"
    elif isinstance(value, float):
        text = f"{value:.4g}"
    elif isinstance(value, dict):
        text = json.dumps(value, sort_keys=True)
    else:
        text = str(value)
    return f"{text} {unit}".strip() if unit and isinstance(value, int | float | list) else text


def _text(value: Any) -> str:
    return "" if is_missing(value) else str(value)


@dataclass(frozen=True)
class Claim:
    """One claim of ``claims.json`` (module docstring), every field as the file gives it."""

    id: str
    section: str
    statement: str
    quantity: str
    unit: str
    values: tuple[tuple[str, Any], ...]
    rule: str
    reference: Any
    threshold: Any
    threshold_unit: str
    reason: str
    verdict: str
    rests_on: tuple[str, ...]
    notes: str

    @classmethod
    def of(cls, data: dict[str, Any]) -> Claim:
        """Read one claim object; absent or mistyped fields become empty, never an error."""
        comparison = data.get("comparison")
        comparison = comparison if isinstance(comparison, dict) else {}
        values = data.get("values")
        pairs = (
            tuple((str(k), v) for k, v in values.items())
            if isinstance(values, dict)
            else (() if is_missing(values) else (("value", values),))
        )
        rests = data.get("rests_on")
        rests_on = tuple(str(r) for r in rests) if isinstance(rests, list) else ((_text(rests),))
        return cls(
            id=_text(data.get("id")),
            section=_text(data.get("section")),
            statement=_text(data.get("statement")),
            quantity=_text(data.get("quantity")),
            unit=_text(data.get("unit")),
            values=pairs,
            rule=_text(comparison.get("rule")),
            reference=comparison.get("reference"),
            threshold=comparison.get("threshold"),
            threshold_unit=_text(comparison.get("threshold_unit")),
            reason=_text(comparison.get("reason")),
            verdict=_text(data.get("verdict")),
            rests_on=tuple(r for r in rests_on if r),
            notes=_text(data.get("notes")),
        )

    def shown_values(self) -> list[str]:
        """``label: value unit`` per measured value."""
        return [f"{label}: {format_number(v, self.unit)}" for label, v in self.values]

    def shown_reference(self) -> str:
        """The paper's value with the claim's unit."""
        return format_number(self.reference, self.unit)

    def shown_threshold(self) -> str:
        """The threshold with ``threshold_unit`` (bare without one)."""
        return format_number(self.threshold, self.threshold_unit)


def claim_list(raw: Any) -> list[Claim] | None:
    """The claims of a list-form ``claims.json``; None for the older dict form."""
    if isinstance(raw, list):
        return [Claim.of(item) for item in raw if isinstance(item, dict)]
    return None


def legacy_rows(raw: Any, prefix: str = "") -> list[tuple[str, str]]:
    """An older dict-form ``claims.json`` flattened to (dotted key, value) rows."""
    if not isinstance(raw, dict):
        return []
    rows: list[tuple[str, str]] = []
    for key, value in raw.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            rows += legacy_rows(value, f"{name}.")
        else:
            rows.append((name, format_number(value)))
    return rows


def verdict_class(verdict: str) -> str:
    """CSS class of a verdict: ``v-`` and its words joined by hyphens (the stylesheet
    colours the vocabulary of the module docstring; any other word stays uncoloured)."""
    return "v-" + re.sub(r"[^a-z0-9]+", "-", verdict.lower()).strip("-")


def mentions(claim: Claim, scenario: str) -> bool:
    """Whether the claim rests on a summary row or file of ``scenario`` (its name appears
    as a word in ``rests_on``)."""
    pattern = re.compile(rf"(?<![A-Za-z0-9]){re.escape(scenario)}(?![A-Za-z0-9])")
    return any(pattern.search(r) for r in claim.rests_on)
