"""Drawn starting conditions (the biped's Fig. 6 trials): seeded, reproducible, the same for
every backend, in the trial names and the summary, and aggregated per case with a Wilson
interval (``study.cases``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.reasons import cause
from study.cases import case_rows, success_interval
from study.config import load_config
from study.errors import ConfigError
from study.runner import execute, plan_trials, starting_conditions, trial_name


def _biped(*sets: str):
    return load_config(
        overrides=[
            "study.scenarios=biped_leap",
            "study.backends=decoupled",
            "study.oracle=false",
            *sets,
        ]
    )


def test_draws_are_seeded_reproducible_and_extendable():
    a = starting_conditions(_biped(), "biped_leap", "unlevel")
    b = starting_conditions(_biped(), "biped_leap", "unlevel")
    assert a == b and len(a) == 10  # the documented default: 10 per case
    other_seed = starting_conditions(_biped("study.seed=1"), "biped_leap", "unlevel")
    assert other_seed != a
    more = starting_conditions(_biped("biped_leap.draws=15"), "biped_leap", "unlevel")
    assert more[:10] == a  # more draws keep the first ones
    uneven = starting_conditions(_biped(), "biped_leap", "uneven")
    assert uneven != a


def test_draws_stay_in_their_documented_ranges_with_both_signs():
    config = _biped("biped_leap.draws=200")
    cfg = config.section("biped_leap")
    pitched = [dict(d) for d in starting_conditions(config, "biped_leap", "unlevel")]
    stepped = [dict(d) for d in starting_conditions(config, "biped_leap", "uneven")]
    phi = np.array([d["phi_initial"] for d in pitched])
    step = np.array([d["step_height"] for d in stepped])
    lo, hi = cfg.phi_initial_range
    assert ((np.abs(phi) >= lo) & (np.abs(phi) <= hi)).all() and (phi > 0).any() and (phi < 0).any()
    lo, hi = cfg.step_height_range
    assert ((np.abs(step) >= lo) & (np.abs(step) <= hi)).all()
    assert (step > 0).any() and (step < 0).any()
    for d in pitched + stepped:
        assert cfg.stance_height_range[0] <= d["stance_height"] <= cfg.stance_height_range[1]
        speed = math.hypot(*d["initial_velocity"])
        assert cfg.initial_speed_range[0] <= speed <= cfg.initial_speed_range[1] + 1e-15
    # the paper's downhill target (Fig. 6) goes with a front toe below the back one
    for d in stepped:
        downhill = d["step_height"] < 0
        assert ("target_velocity" in d) == downhill
        if downhill:
            assert d["target_velocity"] == cfg.downhill_target_velocity


def test_every_backend_runs_the_same_draws_and_names_them():
    config = load_config(
        overrides=[
            "study.scenarios=biped_leap",
            "study.backends=decoupled,traction_qp",
            "traction_qp.solvers=daqp",
            "biped_leap.draws=3",
        ]
    )
    trials = plan_trials(config)
    by_backend: dict[str, list] = {}
    for t in trials:
        by_backend.setdefault(t.backend, []).append((t.variant, t.draw, t.start))
    assert set(by_backend) == {"decoupled", "traction_qp", "oracle"}
    assert by_backend["decoupled"] == by_backend["traction_qp"] == by_backend["oracle"]
    assert len(by_backend["decoupled"]) == 2 * 3
    names = [trial_name(t) for t in trials]
    assert len(set(names)) == len(names)
    assert "biped_leap__traction_qp__daqp__uneven__d02" in names


def test_draws_zero_runs_the_configs_own_state():
    config = _biped("biped_leap.draws=0", "biped_leap.phi_initial=0.2")
    trials = [t for t in plan_trials(config) if t.variant == "unlevel"]
    assert len(trials) == 1 and trials[0].start == ()
    assert trial_name(trials[0]) == "biped_leap__decoupled__unlevel"
    row = execute(config, trials[0]).row
    assert row["status"] == "ok" and row["draw"] == 0 and row["start"] == ""


def test_a_drawn_trial_starts_from_its_draw():
    """The summary row records the draw, and the run starts from it: the initial pitch and
    CoM velocity of the trajectory are the drawn ones."""
    config = _biped("biped_leap.draws=2", "biped_leap.variants=unlevel")
    trial = plan_trials(config)[1]
    draw = dict(trial.start)
    outcome = execute(config, trial)
    assert (
        outcome.row["draw"] == 1
        and f"phi_initial={draw['phi_initial']:.6g}" in outcome.row["start"]
    )
    first = outcome.trajectory.splitlines()[1].split(",")
    header = outcome.trajectory.splitlines()[0].split(",")
    values = dict(zip(header, first))
    assert float(values["phi"]) == pytest.approx(draw["phi_initial"], abs=1e-12)
    assert float(values["vx"]) == pytest.approx(draw["initial_velocity"][0], abs=1e-12)
    assert float(values["vz"]) == pytest.approx(draw["initial_velocity"][1], abs=1e-12)


def test_bad_draw_settings_are_refused():
    with pytest.raises(ConfigError, match=r"draws = -1"):
        _biped("biped_leap.draws=-1")
    with pytest.raises(ConfigError, match=r"initial_speed_range"):
        _biped("biped_leap.initial_speed_range=0.2,0.1")


def test_wilson_interval_matches_its_closed_form():
    z = 1.959963984540054
    for k, n in ((0, 10), (3, 10), (10, 10), (1, 1)):
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        low, high = success_interval(k, n)
        assert low == pytest.approx(max(0.0, centre - half), abs=1e-12)
        assert high == pytest.approx(min(1.0, centre + half), abs=1e-12)
    assert all(math.isnan(v) for v in success_interval(0, 0))


def test_cases_aggregate_the_draws_of_each_case():
    def row(variant, draw, ok, error, reason=""):
        return {
            "scenario": "s",
            "backend": "b",
            "solver": "",
            "variant": variant,
            "draw": draw,
            "status": "ok",
            "success": ok,
            "liftoff_velocity_error": error,
            "failure_reason": reason,
        }

    rows = [
        row("a", 0, True, 0.01),
        row("a", 1, False, 0.3, "liftoff velocity error 0.3 m/s > 0.1"),
        row("a", 2, False, 0.2, "liftoff velocity error 0.2 m/s > 0.1; slip (t = 0.1 s)"),
        row("c", 0, False, 0.0, "solver: 3 of 4 solves degraded (3 inaccurate; allowed: 5%)"),
        row("c", 1, True, 0.0),
        row("b", 0, True, 0.0),  # a single run: no case row
    ]
    case, solver = case_rows(rows)
    assert solver["failure_reasons"] == "solver (1)"  # the ';' inside parentheses stays
    assert (case["variant"], case["trials"], case["successes"]) == ("a", 3, 1)
    assert case["success_fraction"] == pytest.approx(1 / 3)
    assert case["liftoff_velocity_error_median"] == pytest.approx(0.2)
    assert case["liftoff_velocity_error_max"] == pytest.approx(0.3)
    assert case["failure_reasons"] == "liftoff velocity error # m/s > # (2); slip (t = # s) (1)"
    assert cause("pitch error 0.051 rad > 0.05") == "pitch error # rad > #"


def test_compare_writes_the_cases_and_the_report_shows_them(compare_run):
    """``compare --quick`` runs each biped case from its drawn starting conditions (2 with
    --quick), writes cases.csv / cases.json that agree with the summary, and the report
    shows the cases table."""
    import json

    import pandas as pd

    from study.cli import QUICK_DRAWS

    summary = pd.read_csv(compare_run / "summary.csv").fillna({"solver": "", "start": ""})
    cases = pd.read_csv(compare_run / "cases.csv").fillna({"solver": ""})
    assert json.loads((compare_run / "cases.json").read_text())  # the same rows as JSON
    biped = summary[summary["scenario"] == "biped_leap"]
    assert (biped["start"] != "").all() and set(biped["draw"]) == set(range(QUICK_DRAWS))
    for _, case in cases.iterrows():
        rows = summary[
            (summary["scenario"] == case["scenario"])
            & (summary["backend"] == case["backend"])
            & (summary["solver"] == case["solver"])
            & (summary["variant"] == case["variant"])
        ]
        assert case["trials"] == len(rows) == QUICK_DRAWS
        assert case["successes"] == int(rows["success"].astype(bool).sum())
        assert case["success_ci_low"] <= case["success_fraction"] <= case["success_ci_high"]
    assert "Over the starting conditions" in (compare_run / "report.html").read_text()
    assert (compare_run / "figures" / "biped_leap__distributions.png").is_file()
