"""The verdict of a model-reliance sweep on the paper's claim (Sec. IV-B2.b) that the
traction-aware hierarchical controller is "less reliant on an accurate model" than the MPC.

Measured from the one-factor-at-a-time part of the sweep, against each cell's *own*
nominal trial: the change of the liftoff velocity error at every swept value of every
model-error factor (:func:`changes`); a factor's swing is its largest |change| [m/s] and a
cell's total sensitivity the sum of its swings [m/s]. Totals are taken over the (factor,
value) points every cell of the scenario has, so that a ``--limit`` subset compares like
with like. The traction QP and the MPC are compared on every scenario both ran, and the
verdict is that of the scenario with the smallest ratio MPC / traction QP: reproduced when
it is at least :data:`CLEARLY_LESS` (so on every scenario), ``partly`` above 1 and refuted
at or below 1 (:func:`study.claims.verdict_of`, rule ``ratio_at_least``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from study.claims import Claim, Comparison

__all__ = ["CLEARLY_LESS", "MODEL_FACTORS", "changes", "model_reliance_claim", "swings"]

#: Factors that are errors of the controller's model (not noise, delay, friction or the
#: task): its body, its geometry (hip, toe estimate) and Assumption 1 (leg mass, contact).
MODEL_FACTORS = (
    "mismatch.mass", "mismatch.inertia", "mismatch.hip_offset_x", "mismatch.hip_offset_z",
    "mismatch.toe_x", "mismatch.rest_length", "monoped_leap.leg_mass", "biped_leap.leg_mass",
    "monoped_leap.contact_time_constant", "biped_leap.contact_time_constant",
)  # fmt: skip

#: "Less reliant": a total sensitivity at least 25 % smaller (the sweep is deterministic
#: without noise, so there is no run-to-run spread to beat; the factor ranges are a choice,
#: and 25 % is a margin no reasonable re-choice of them would erase).
CLEARLY_LESS = 1.25

#: The error the claim is judged on.
METRIC = "liftoff_velocity_error"

#: The two backends the claim compares (the traction-aware hierarchical one and the MPC).
PROPOSED, ALTERNATIVE = "traction_qp", "mpc"


def changes(df: pd.DataFrame, nominal: Mapping[str, Mapping[str, float]]) -> pd.DataFrame:
    """One row per (scenario, cell, model factor, swept value) of the one-factor-at-a-time
    trials: the change of the liftoff velocity error from the cell's own nominal trial [m/s]
    (columns ``scenario``, ``cell``, ``backend``, ``factor``, ``value``, ``change``)."""
    from reports.sensitivity import at_nominal, on_line, one_factor_trials

    rows = []
    for scenario, g in df.groupby("scenario"):
        mine = dict(nominal.get(str(scenario), {}))
        trials = one_factor_trials(g, mine)
        trials = trials[pd.to_numeric(trials[METRIC], errors="coerce").notna()]
        factors = [f"p:{f}" for f in MODEL_FACTORS if f"p:{f}" in trials]
        for cell, c in trials.groupby("cell"):
            base = at_nominal(c, mine)
            if base.empty:
                continue
            y0 = float(base[METRIC].astype(float).mean())
            for f in factors:
                line = on_line(c, f, mine)
                for value, at in line.groupby(f):
                    if not np.isclose(float(value), mine.get(f[2:], 0.0)):
                        change = float(at[METRIC].astype(float).mean()) - y0
                        backend = str(at["backend"].iloc[0])
                        rows.append((str(scenario), str(cell), backend, f[2:], value, change))
    return pd.DataFrame(rows, columns=["scenario", "cell", "backend", "factor", "value", "change"])


def _common(table: pd.DataFrame) -> pd.DataFrame:
    """The rows at the (factor, value) points every cell of their scenario has (a
    ``--limit`` subset misses some): totals over them compare like with like."""
    kept = []
    for _, g in table.groupby("scenario"):
        points = [set(zip(c["factor"], c["value"])) for _, c in g.groupby("cell")]
        common = set.intersection(*points)
        kept.append(g[[p in common for p in zip(g["factor"], g["value"])]])
    return pd.concat(kept) if kept else table


def swings(table: pd.DataFrame) -> pd.DataFrame:
    """Per (scenario, cell, backend, factor) of :func:`changes` rows: the swing, the largest
    |change| over the factor's values [m/s] (column ``swing``)."""
    keys = ["scenario", "cell", "backend", "factor"]
    return table.assign(swing=table["change"].abs()).groupby(keys, as_index=False)["swing"].max()


def _on(plants: Mapping[str, str]) -> str:
    """Which plant the trials ran on, and whether it breaks Assumption 1."""
    if not plants:
        return "on the sweep's plant"
    names = sorted(set(plants.values()))
    if names == ["mujoco"]:
        return "on MuJoCo, a plant that breaks Assumption 1 (massive legs, soft contact)"
    each = ", ".join(f"{s}: {p}" for s, p in sorted(plants.items()))
    return f"on the {' and '.join(names)} plant ({each}; only MuJoCo breaks Assumption 1)"


def model_reliance_claim(
    directory: Path,
    nominal: Mapping[str, Mapping[str, float]],
    trials: int | None = None,
    plants: Mapping[str, str] | None = None,
) -> Claim:
    """The judged claim from the sweep stored in ``directory``.

    Parameters
    ----------
    directory : Path
        The sweep's folder (``results.sqlite``).
    nominal : mapping
        Scenario -> factor -> nominal value (:func:`study.sweep.factors.nominal_values`).
    trials : int, optional
        The trials the sweep plans (to say when the claim rests on a subset).
    plants : mapping, optional
        Scenario -> the plant its trials ran on (``exact`` or ``mujoco``), named in the
        claim's quantity: only MuJoCo breaks Assumption 1.
    """
    from reports.sweep import load_sweep_results

    df = load_sweep_results(directory)
    common = _common(changes(df, nominal))
    table = swings(common)
    totals = table.groupby(["scenario", "cell", "backend"], as_index=False)["swing"].sum()
    values: dict[str, float | None] = {
        f"total:{cell}": float(v) for cell, v in zip(totals["cell"], totals["swing"])
    }
    compared = []  # (ratio, scenario, QP cell, MPC cell, QP total, MPC total)
    for scenario, g in totals.groupby("scenario"):
        for qp in g[g["backend"] == PROPOSED].itertuples():
            for mpc in g[g["backend"] == ALTERNATIVE].itertuples():
                ratio = mpc.swing / qp.swing if qp.swing > 0 else math.inf
                compared.append((ratio, str(scenario), qp.cell, mpc.cell, qp.swing, mpc.swing))
                for cell in (qp.cell, mpc.cell):
                    mine = table[table["cell"] == cell]
                    values.update(
                        {f"swing:{cell}:{f}": float(v) for f, v in zip(mine.factor, mine.swing)}
                    )
    worst = min(compared, default=None)
    values["numerator"] = worst[5] if worst else None
    values["denominator"] = worst[4] if worst else None
    stored = len(df)
    subset = f" of {trials} planned" if trials and trials > stored else ""
    points = ", ".join(
        f"{s} {len(g)} (factor, value) points"
        for s, g in common.drop_duplicates(["scenario", "factor", "value"]).groupby("scenario")
    )
    if worst:
        ratios = "; ".join(f"{c[3]} / {c[2]} = {c[0]:.3g}" for c in compared)
        notes = (
            f"{stored} trials stored{subset}; totals over the model-factor values every cell "
            f"of a scenario has ({points}); ratios {ratios}; numerator and denominator are "
            f"those of {worst[1]}, the smallest ratio"
        )
    else:
        notes = (
            f"{stored} trials stored{subset}: no scenario with one-factor-at-a-time model "
            f"errors of both {PROPOSED} and {ALTERNATIVE} and their nominal trials"
        )
    return Claim(
        "less_reliant_on_model",
        "Sec. IV-B2.b",
        "the traction-aware version of the proposed Sec. III controller is less reliant on "
        "an accurate model",
        "total sensitivity of the liftoff velocity error to the model errors (sum over "
        "factors of the largest change from the backend's own nominal trial), MPC over "
        f"traction QP, {_on(plants or {})}",
        "m/s",
        values,
        Comparison(
            "ratio_at_least",
            None,
            CLEARLY_LESS,
            "'less reliant': the MPC's total at least 25 % above the traction QP's on every "
            "scenario both ran; above 1 only: partly; at or below 1: refuted",
        ),
        rests_on=("results.sqlite of the sweep (its one-factor-at-a-time trials)",),
        notes=notes,
    ).judged()
