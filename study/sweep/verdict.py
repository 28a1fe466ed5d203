"""The verdict of a model-reliance sweep on the paper's claim (Sec. IV-B2.b) that the
traction-aware hierarchical controller is "less reliant on an accurate model" than the MPC.

Measured, per backend cell, from the one-factor-at-a-time part of the sweep and against the
cell's *own* nominal trial (:mod:`reports.sensitivity`): for each model-error factor the
largest change of the liftoff velocity error across its swept values; their sum over the
model factors is the cell's total sensitivity [m/s]. The claim is reproduced when the MPC's
total is at least :data:`CLEARLY_LESS` times the traction QP's on every scenario both ran.
"""

from __future__ import annotations

import math
from pathlib import Path

from study.claims import Claim, Comparison

__all__ = ["CLEARLY_LESS", "MODEL_FACTORS", "model_reliance_claim", "total_sensitivity"]

#: Factors that are errors of the controller's model (not noise, delay or the task).
MODEL_FACTORS = (
    "mismatch.mass", "mismatch.inertia", "mismatch.hip_offset_x", "mismatch.hip_offset_z",
    "mismatch.toe_x", "mismatch.rest_length", "monoped_leap.leg_mass", "biped_leap.leg_mass",
    "monoped_leap.contact_time_constant", "biped_leap.contact_time_constant",
)  # fmt: skip

#: "Less reliant": a total sensitivity at least 25 % smaller (the run-to-run spread of a
#: deterministic sweep is zero, but the factor ranges are a choice; 25 % is a clear margin).
CLEARLY_LESS = 1.25

METRIC = "liftoff_velocity_error"


def total_sensitivity(df, nominal: dict[str, float]) -> dict[tuple[str, str], float]:
    """(scenario, cell) -> the sum over model factors of the largest |change| of the liftoff
    velocity error from the cell's nominal trial [m/s]."""
    from reports.sensitivity import one_factor

    out: dict[tuple[str, str], float] = {}
    for scenario, g in df.groupby("scenario"):
        rows = one_factor(g, METRIC, nominal)
        for r in rows:
            if r.factor in MODEL_FACTORS and math.isfinite(r.change_low):
                key = (str(scenario), r.cell)
                swing = max(abs(r.change_low), abs(r.change_high))
                out[key] = out.get(key, 0.0) + swing
    return out


def model_reliance_claim(directory: Path, nominal: dict[str, float]) -> Claim:
    """The judged claim from the sweep stored in ``directory`` (``nominal``: each factor's
    nominal value, e.g. the base leg mass)."""
    from reports.sweep import load_sweep_results

    df = load_sweep_results(directory)
    df = df.assign(cell=df["backend"] + df["solver"].map(lambda s: f"/{s}" if s else ""))
    totals = total_sensitivity(df, nominal)
    values: dict[str, float | None] = {f"{s}:{c}": v for (s, c), v in sorted(totals.items())}
    qp = [v for (s, c), v in totals.items() if c.startswith("traction_qp")]
    mpc = [v for (s, c), v in totals.items() if c.startswith("mpc")]
    values["numerator"] = max(mpc) if mpc else None
    values["denominator"] = max(qp) if qp else None
    return Claim(
        "less_reliant_on_model",
        "Sec. IV-B2.b",
        "the traction-aware version of the proposed Sec. III controller is less reliant on "
        "an accurate model",
        "total sensitivity of the liftoff velocity error to the model errors (sum over "
        "factors of the largest change from the backend's own nominal trial), MPC over "
        "traction QP, on a plant that breaks Assumption 1",
        "m/s",
        values,
        Comparison(
            "ratio_at_least",
            None,
            CLEARLY_LESS,
            "'less reliant': the MPC's total at least 25 % above the traction QP's",
        ),
        rests_on=(f"{directory}/results.sqlite (one-factor-at-a-time trials)",),
    ).judged()
