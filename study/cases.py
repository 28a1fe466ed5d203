"""A case over its starting conditions: success fraction with its confidence interval and the
error distributions (``cases.csv`` / ``cases.json``).

A *case* is one (scenario, backend, solver, variant) of the study; a scenario that draws
starting conditions (:meth:`study.scenarios.base.Scenario.draws`, e.g. the biped's Fig. 6
trials) runs each case from every draw, one summary row each (column ``draw``). Rows of a case
are independent Bernoulli trials of "the task is met" (the draws are independent; the
simulation is deterministic given the draw), so the success fraction k / n gets the Wilson
score interval (:data:`CONFIDENCE`), which keeps its coverage for small n and for k = 0 or n,
where the normal approximation collapses to a zero-width interval. Errors are summarized by
quantiles over the rows that simulated.

Columns (units as in :mod:`study.metrics`):

==================================  ====================================================
scenario, backend, solver, variant  the case
trials                              rows of the case (its draws)
simulated                           rows that simulated (status ``ok``)
successes                           rows that met the task (``success``)
success_fraction                    successes / trials [-]
success_ci_low, success_ci_high     Wilson score interval of the fraction [-]
<metric>_median, _p90, _max         quantiles over the simulated rows of
                                    ``liftoff_velocity_error`` [m/s],
                                    ``pitch_error_at_liftoff`` [rad], ``peak_shank_force``
                                    [N], ``peak_hip_torque`` [N m]
min_friction_margin_min             smallest friction margin over the case [N]
failure_reasons                     ``cause (count)`` (:func:`common.reasons.cause` of each
                                    clause of the failure reasons), most frequent first,
                                    ``; ``-joined
==================================  ====================================================
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.stats import binomtest

from common.reasons import cause, clauses

__all__ = ["CASE_COLUMNS", "CASE_KEY", "CONFIDENCE", "case_rows", "success_interval"]

#: The columns that identify a case.
CASE_KEY = ("scenario", "backend", "solver", "variant")
#: Confidence level of the success-fraction interval.
CONFIDENCE = 0.95
#: Metrics summarized by quantiles, and the quantiles.
QUANTILE_METRICS = (
    "liftoff_velocity_error",
    "pitch_error_at_liftoff",
    "peak_shank_force",
    "peak_hip_torque",
)
QUANTILES = (("median", 0.5), ("p90", 0.9), ("max", 1.0))

CASE_COLUMNS = [
    *CASE_KEY,
    "trials",
    "simulated",
    "successes",
    "success_fraction",
    "success_ci_low",
    "success_ci_high",
    *(f"{m}_{q}" for m in QUANTILE_METRICS for q, _ in QUANTILES),
    "min_friction_margin_min",
    "failure_reasons",
]


def success_interval(successes: int, trials: int) -> tuple[float, float]:
    """The Wilson score interval [-] of ``successes`` of ``trials`` at :data:`CONFIDENCE`
    (``scipy.stats.binomtest``); (nan, nan) for no trials."""
    if trials <= 0:
        return math.nan, math.nan
    ci = binomtest(successes, trials).proportion_ci(CONFIDENCE, method="wilson")
    return float(ci.low), float(ci.high)


def _finite(rows: Iterable[Mapping[str, Any]], column: str) -> np.ndarray:
    values = []
    for r in rows:
        v = r.get(column)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            values.append(float(v))
    return np.asarray(values)


def _case(rows: list[Mapping[str, Any]]) -> dict[str, Any]:
    ran = [r for r in rows if r.get("status") == "ok"]
    k = sum(bool(r.get("success")) for r in rows)
    low, high = success_interval(k, len(rows))
    out: dict[str, Any] = {c: rows[0].get(c, "") for c in CASE_KEY}
    out.update(
        trials=len(rows),
        simulated=len(ran),
        successes=k,
        success_fraction=k / len(rows),
        success_ci_low=low,
        success_ci_high=high,
    )
    for metric in QUANTILE_METRICS:
        values = _finite(ran, metric)
        for name, q in QUANTILES:
            out[f"{metric}_{name}"] = float(np.quantile(values, q)) if values.size else math.nan
    margins = _finite(ran, "min_friction_margin")
    out["min_friction_margin_min"] = float(margins.min()) if margins.size else math.nan
    reasons = Counter(
        cause(clause)
        for r in rows
        if not r.get("success")
        for clause in clauses(str(r.get("failure_reason") or ""))
    )
    out["failure_reasons"] = "; ".join(f"{why} ({n})" for why, n in reasons.most_common())
    return out


def case_rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per case (module docstring) that ran from more than one starting condition,
    in the order of the cases' first rows; the cases of single runs are their summary row."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(c, "") for c in CASE_KEY), []).append(r)
    return [_case(g) for g in groups.values() if len(g) > 1]
