"""The verdict of a model-reliance sweep on the paper's claim (Sec. IV-B2.b) that the
traction-aware hierarchical controller is "less reliant on an accurate model" than the MPC.

Measured, per backend cell, from the one-factor-at-a-time part of the sweep and against the
cell's *own* nominal trial (:func:`reports.sensitivity.one_factor`): for each model-error
factor the swing, the largest |change| of the liftoff velocity error across its swept
values [m/s]; their sum over the model factors is the cell's total sensitivity [m/s]. The
traction QP and the MPC are compared on every scenario both ran, over the model factors
both have a swing for (a ``--limit`` subset may miss some), and the verdict is that of the
scenario with the smallest ratio MPC / traction QP: the claim is reproduced when it is at
least :data:`CLEARLY_LESS` (on every scenario), ``partly`` above 1 and refuted at or below 1
(:func:`study.claims.verdict_of`, rule ``ratio_at_least``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from study.claims import Claim, Comparison

__all__ = ["CLEARLY_LESS", "MODEL_FACTORS", "model_reliance_claim", "swings"]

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


def swings(df: pd.DataFrame, nominal: Mapping[str, Mapping[str, float]]) -> pd.DataFrame:
    """One row per (scenario, cell, model factor): the swing of the liftoff velocity error
    from the cell's nominal trial [m/s] (columns ``scenario``, ``cell``, ``backend``,
    ``factor``, ``swing``)."""
    from reports.sensitivity import one_factor

    rows = []
    for scenario, g in df.groupby("scenario"):
        for r in one_factor(g, METRIC, dict(nominal.get(str(scenario), {}))):
            if r.factor in MODEL_FACTORS and math.isfinite(r.change_low):
                backend = str(g.loc[g["cell"] == r.cell, "backend"].iloc[0])
                swing = max(abs(r.change_low), abs(r.change_high))
                rows.append((str(scenario), r.cell, backend, r.factor, swing))
    return pd.DataFrame(rows, columns=["scenario", "cell", "backend", "factor", "swing"])


def _compared(table: pd.DataFrame) -> list[tuple[str, str, str, float, float, int]]:
    """(scenario, QP cell, MPC cell, QP total, MPC total, factors) for every scenario where
    both ran, each total over the factors both have."""
    out = []
    for scenario, g in table.groupby("scenario"):
        qp, mpc = g[g["backend"] == PROPOSED], g[g["backend"] == ALTERNATIVE]
        for qp_cell, a in qp.groupby("cell"):
            for mpc_cell, b in mpc.groupby("cell"):
                common = set(a["factor"]) & set(b["factor"])
                if common:
                    total_a = float(a.loc[a["factor"].isin(common), "swing"].sum())
                    total_b = float(b.loc[b["factor"].isin(common), "swing"].sum())
                    out.append(
                        (str(scenario), str(qp_cell), str(mpc_cell), total_a, total_b, len(common))
                    )
    return out


def model_reliance_claim(
    directory: Path, nominal: Mapping[str, Mapping[str, float]], trials: int | None = None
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
    """
    from reports.sweep import load_sweep_results

    df = load_sweep_results(directory)
    table = swings(df, nominal)
    values: dict[str, float | None] = {}
    for cell, g in table.groupby("cell"):
        values[f"total:{cell}"] = float(g["swing"].sum())
    compared = _compared(table)
    ratios = []
    for _, qp_cell, mpc_cell, qp_total, mpc_total, n in compared:
        ratio = mpc_total / qp_total if qp_total > 0 else math.inf
        ratios.append(f"{mpc_cell} / {qp_cell} = {ratio:.3g} over {n} factors")
        for cell in (qp_cell, mpc_cell):
            mine = table[table["cell"] == cell]
            values.update({f"swing:{cell}:{f}": float(v) for f, v in zip(mine.factor, mine.swing)})
    worst = min(compared, key=lambda c: c[4] / c[3] if c[3] > 0 else math.inf, default=None)
    values["numerator"] = worst[4] if worst else None
    values["denominator"] = worst[3] if worst else None
    stored = len(df)
    subset = f" of {trials} planned" if trials and trials > stored else ""
    if worst:
        notes = (
            f"{stored} trials stored{subset}; ratios {'; '.join(ratios)}; numerator and "
            f"denominator are those of {worst[0]}, the smallest ratio"
        )
    else:
        notes = (
            f"{stored} trials stored{subset}: no scenario with a one-factor-at-a-time swing of "
            f"both {PROPOSED} and {ALTERNATIVE} from their own nominal trial"
        )
    return Claim(
        "less_reliant_on_model",
        "Sec. IV-B2.b",
        "the traction-aware version of the proposed Sec. III controller is less reliant on "
        "an accurate model",
        "total sensitivity of the liftoff velocity error to the model errors (sum over "
        "factors of the largest change from the backend's own nominal trial), MPC over "
        "traction QP, on a plant that breaks Assumption 1 (MuJoCo)",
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
