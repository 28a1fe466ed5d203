"""Synthetic additions to a real results folder for the report tests: list-form claims with
every verdict, robot limits, effort columns, an oracle row, bench.json, timing.json and an
MPC's predicted horizons (what the study may write later)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from controllers.anchoring.mpc import MPCBackend

#: The solver the study runs the MPC with (the fast path where numba is installed).
MPC_SOLVER = MPCBackend.study_solvers[0]

#: Verdicts of the claims contract, and one the report has never heard of (it must show
#: whatever the study writes).
VERDICTS = ("reproduced", "partly", "not reproduced", "refuted", "not testable here")
UNHEARD_OF = "verdict-from-the-future"


def synthetic_claims() -> list[dict]:
    """A list-form claims.json with every verdict, values and thresholds the report must
    pass through unchanged (odd numbers, so that a match is not a coincidence)."""
    scenarios = ("monoped_leap", "hopper_slip", "biped_leap", "monoped_leap", "biped_leap")
    claims = []
    for i, (verdict, scenario) in enumerate(zip((*VERDICTS, UNHEARD_OF), (*scenarios, ""))):
        claims.append(
            {
                "id": f"claim-{i}",
                "section": f"Sec. {i + 2}",
                "statement": f"statement number {i} of the paper",
                "quantity": f"quantity {i}",
                "unit": "ms",
                "values": {"this study": 1.23456 + i, "other form": 98.7654 * (i + 1)},
                "comparison": {
                    "rule": f"value <= {i} x reference",
                    "reference": 314.159 + i,
                    "threshold": 0.0271 * (i + 1),
                    "reason": f"the reason for threshold {i}",
                },
                "verdict": verdict,
                "rests_on": [f"summary: {scenario} / decoupled"] if scenario else ["bench.json"],
                "notes": f"note {i}",
            }
        )
    claims.append({"id": "nnz", "unit": "nnz", "comparison": {"reference": 11}, "verdict": ""})
    return claims


def enrich(d: Path) -> None:
    """Add what the study may write later: list-form claims, robot limits, effort columns,
    an oracle row, bench.json, timing.json and an MPC's predicted horizons."""
    (d / "claims.json").write_text(json.dumps(synthetic_claims()))
    manifest = json.loads((d / "scenarios.json").read_text())
    manifest["monoped_leap"]["robot"] = {
        "friction": 0.8,
        "actuators": [
            {"joint": "theta0_shank", "effort_limit": 150.0},
            {"joint": "theta0_hip", "effort_limit": 12.5},
        ],
    }
    (d / "scenarios.json").write_text(json.dumps(manifest))
    rows = json.loads((d / "summary.json").read_text())
    for i, r in enumerate(rows):
        r.update(peak_shank_force=80.5 + i, peak_hip_torque=4.25 + i, min_friction_margin=i - 5)
        r.update(saturated_steps=i % 3, slip_events=0, contact_model="pinned")
        r.update(applied_delay_median_periods=1.5 * (i % 2), applied_delay_max_periods=float(i))
    oracle = next(r for r in rows if r["scenario"] == "monoped_leap" and r["status"] == "ok")
    rows.append({**oracle, "backend": "oracle", "solver": "", "variant": oracle["variant"]})
    (d / "summary.json").write_text(json.dumps(rows))
    stem = "__".join(p for p in ("monoped_leap", oracle["backend"], oracle["variant"]) if p)
    traj = pd.read_csv(d / "trajectories" / f"{stem}.csv")
    traj.to_csv(d / "trajectories" / f"monoped_leap__oracle__{oracle['variant']}.csv")
    (d / "bench.json").write_text(
        json.dumps(
            {
                "python": "3.11",
                "machine": "x86_64",
                "unit": "us",
                "results": [
                    {"name": "step.decoupled", "samples": 10, "median_us": 17.5, "p90_us": 20.0,
                     "p99_us": 30.0, "max_us": 40.0, "ratio_to_decoupled": 1.0},
                    {"name": "mpc.recompute.fast.daqp", "samples": 10, "median_us": 812.5,
                     "p90_us": 900.0, "p99_us": 1500.0, "max_us": 2000.0,
                     "ratio_to_decoupled": 46.4},
                ],
            }
        )
    )  # fmt: skip
    timing = [
        {"scenario": "monoped_leap", "backend": b, "solver": s, "variant": "improved",
         "phase": phase, "median_us": m, "p90_us": m * 1.2, "p99_us": m * 1.5,
         "max_us": m * 3, "ci_low_us": m * 0.95, "ci_high_us": m * 1.05, "repeats": 5}
        for b, s, m0 in (("decoupled", "", 11.0), ("mpc", MPC_SOLVER, 23.0))
        for phase, m in (("anchoring", m0), ("template", m0 / 2))
    ]  # fmt: skip
    (d / "timing.json").write_text(json.dumps(timing))
    stem = f"monoped_leap__mpc__{MPC_SOLVER}__improved.csv"  # the study's MPC solver
    mpc = pd.read_csv(d / "trajectories" / stem)
    plans = []
    for i in np.flatnonzero(mpc["replanned"].fillna(0).to_numpy() == 1)[:5]:
        ahead = mpc.iloc[i : i + 40]
        plan = ahead[["t", "pz", "phi", "vx", "vz"]].copy()
        plan[["pz", "phi", "vx", "vz"]] *= 1.02  # a prediction a little off
        plan.insert(0, "t_plan", mpc["t"].iloc[i])
        plans.append(plan)
    (d / "horizons").mkdir(exist_ok=True)
    pd.concat(plans).to_csv(d / "horizons" / stem, index=False)


def describe(fig) -> dict:
    """What a matplotlib figure shows in words: its title, legends and, per visible axes
    (colour bars left out), labels, title, x tick labels and legend entries."""

    def texts(legend) -> list[str]:
        return [t.get_text() for t in legend.get_texts()] if legend else []

    axes = []
    for ax in fig.axes:
        if not ax.get_visible() or ax.get_label() == "<colorbar>":
            continue
        axes.append(
            {
                "xlabel": ax.get_xlabel(),
                "ylabel": ax.get_ylabel(),
                "title": ax.get_title() or ax.get_title(loc="left"),
                "xticks": [t.get_text() for t in ax.get_xticklabels()],
                "legend": texts(ax.get_legend()),
            }
        )
    title = fig.get_suptitle()
    return {"title": title, "legend": [x for leg in fig.legends for x in texts(leg)], "axes": axes}
