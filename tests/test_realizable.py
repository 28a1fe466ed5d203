"""Issue 10 on the study side: realizability metrics, success conditions, the touchdown the user
asks for, the oracle's row and the biped's seeded starting conditions."""

from __future__ import annotations

import math

import numpy as np
import pytest

import plants
from common.errors import ParameterError
from plants.contact import CONTACT_TOLERANCE
from study.metrics import summary_row
from study.scenarios import get_scenario
from study.scenarios.monoped_leap import MonopedLeapConfig

TOL_V, TOL_PHI = 0.1, 0.05


def row_of(run):
    return summary_row(run, TOL_V, TOL_PHI, 1e-3)


@pytest.fixture(scope="module")
def monoped_oracle():
    return get_scenario("monoped_leap").run_oracle()


def test_the_oracle_row_is_a_realizable_success(monoped_oracle):
    """Under unilateral contact and the catalog's limits, the oracle's open-loop replay meets
    the paper's leap target within the study's tolerances with nothing clipped."""
    row = row_of(monoped_oracle)
    assert monoped_oracle.backend == "oracle" and row["contact_model"] == "unilateral"
    assert row["success"], row["failure_reason"]
    assert row["liftoff_velocity_error"] <= TOL_V and row["pitch_error_at_liftoff"] <= TOL_PHI
    model = monoped_oracle.plant
    assert row["peak_shank_force"] <= model.effort_limits[0]
    assert row["peak_hip_torque"] <= model.effort_limits[1]
    assert row["saturated_steps"] == 0 and row["slip_events"] == 0
    assert row["min_normal_force"] >= -CONTACT_TOLERANCE * model.mass * model.gravity


def test_metrics_agree_with_the_trajectory_and_the_event_log(monoped_oracle):
    """Every realizability column is the trajectory's own number, recomputed here."""
    run = monoped_oracle
    tr, row = run.trajectory, row_of(run)
    stance = tr.contact.any(axis=1)
    assert row["peak_shank_force"] == pytest.approx(np.abs(tr.tau[stance, 0]).max())
    assert row["peak_hip_torque"] == pytest.approx(np.abs(tr.tau[stance, 1]).max())
    power = tr.tau[stance] * tr.theta_dot[stance]  # RP leg: actuators drive both joints
    assert row["peak_power_w"] == pytest.approx(np.clip(power, 0, None).sum(axis=1).max())
    dt = 1.0 / 1000.0
    assert row["energy_j"] == pytest.approx(np.abs(power).sum() * dt)
    assert row["energy_j"] >= row["positive_work_j"] > 0
    assert row["min_normal_force"] == pytest.approx(tr.contact_extremes.min_normal_force.min())
    assert row["min_friction_margin"] == pytest.approx(
        tr.contact_extremes.min_friction_margin.min()
    )
    names = [e.name for e in tr.events]
    assert row["cone_violations"] == sum(n in ("slip", "cone_violation") for n in names)


def test_a_row_that_slips_or_saturates_is_a_failure_with_that_reason():
    """The paper's template (30)-(34) with decoupled anchoring asks for more than the
    monoped's actuators and the toe's friction give: the law saturates its pitch input (its
    own count), the toe slips, and the row fails saying so; the plant clipped nothing the
    law had not already clipped."""
    run = get_scenario("monoped_leap").run(backend="decoupled", variant="paper")
    row = row_of(run)
    assert row["saturated_steps"] == int(run.trajectory.saturated.any(axis=1).sum())
    assert row["controller_saturated_steps"] > 0
    assert not row["success"]
    assert "slipped" in row["failure_reason"] or "actuator limits" in row["failure_reason"]


def test_pinned_rows_say_so_and_count_their_violations():
    cfg = get_scenario("monoped_leap").default_config()
    from dataclasses import replace

    run = get_scenario("monoped_leap").run(
        replace(cfg, contact_model="pinned"), backend="feedback_linearizing"
    )
    row = row_of(run)
    assert row["contact_model"] == "pinned"
    assert row["cone_violations"] == sum(
        e.name in ("cone_violation", "unilateral_violation") for e in run.trajectory.events
    )


# ---------------------------------------------------------------------- the touchdown asked for
@pytest.mark.parametrize("v_td", [(-1.5, -0.5), (-1.5, -0.9), (-1.0, -2.0)])
def test_the_requested_touchdown_state_is_the_state_at_the_touchdown_event(v_td):
    """The flight before touchdown is ballistic, so the touchdown event must find the CoM at
    the requested touchdown geometry and velocity (to the event location, 1e-9 s x speed)."""
    spec = get_scenario("monoped_leap")
    cfg = MonopedLeapConfig(touchdown_velocity=v_td)
    model = spec.robot()
    state = spec.initial_state(model, cfg, spec.variant("improved"))
    assert not state.stance_legs  # it starts in flight, above the ground
    assert np.all(state.toes[:, 1] > 0)
    hold = plants.hold_pose(model)
    opts = plants.SimulationOptions(t_final=1.0, stop_on=("touchdown",))
    traj = plants.simulate(model, state, hold, opts)
    (td,) = traj.events_named("touchdown")
    a, length = cfg.touchdown_angle, cfg.touchdown_length
    expect = -length * np.array([math.sin(a), -math.cos(a)])  # CoM with the toe at the origin
    np.testing.assert_allclose(td.x[:2], expect, atol=1e-8)
    np.testing.assert_allclose(td.xdot[:2], v_td, atol=1e-8)
    assert td.t == pytest.approx(cfg.time_before_touchdown, abs=1e-8)


@pytest.mark.parametrize(
    ("v_td", "message"),
    [
        ((-2.0, -0.3), "time_before_touchdown = 0.1005 s: with v_z = -0.3 m/s"),
        ((-1.5, 0.2), "a touchdown from flight needs v_z < 0"),
    ],
)
def test_a_touchdown_the_flight_cannot_lead_to_is_a_clear_error(v_td, message):
    with pytest.raises(ParameterError, match=message):
        MonopedLeapConfig(touchdown_velocity=v_td)
    assert MonopedLeapConfig(touchdown_velocity=v_td, time_before_touchdown=0.0)


# ---------------------------------------------------------------------- the biped's draws
def test_biped_draws_are_seeded_reproducible_and_within_their_ranges():
    spec = get_scenario("biped_leap")
    cfg = spec.default_config()
    for case in spec.variants:
        a = spec.draws(cfg, case, np.random.default_rng([7, 1]))
        b = spec.draws(cfg, case, np.random.default_rng([7, 1]))
        c = spec.draws(cfg, case, np.random.default_rng([8, 1]))
        assert a == b and a != c and len(a) == cfg.draws >= 10
        key, (lo, hi) = (
            ("step_height", cfg.step_height_range)
            if case.uneven_footing
            else ("phi_initial", cfg.phi_initial_range)
        )
        many = spec.draws(
            type(cfg)(draws=200), case, np.random.default_rng(0)
        )  # both signs, magnitudes in range
        values = np.array([d[key] for d in many])
        assert np.all((np.abs(values) >= lo) & (np.abs(values) <= hi))
        assert (values > 0).any() and (values < 0).any()
        heights = np.array([d["stance_height"] for d in many])
        assert np.all(
            (heights >= cfg.stance_height_range[0]) & (heights <= cfg.stance_height_range[1])
        )


def test_every_success_of_a_compare_run_is_realizable_and_the_oracle_bounds_them(compare_run):
    """On a real ``compare`` output (unilateral contact, the catalog's limits): every row
    marked success meets every condition; a feedback backend succeeds on the monoped and on
    the biped leap; the oracle's errors are at most every backend's on the same scenario."""
    import pandas as pd

    df = pd.read_csv(compare_run / "summary.csv")
    ok = df[df["success"] == True]  # noqa: E712 (a pandas mask)
    assert (ok["contact_model"] == "unilateral").all()
    assert (ok["slip_events"] == 0).all() and (ok["saturated_steps"] == 0).all()
    assert (ok["cone_violations"] == 0).all()
    model_weights = {"monoped_leap": 3.0 * 9.81, "biped_leap": 6.0 * 9.81, "hopper_slip": 29.43}
    for _, row in ok.iterrows():
        assert row["min_normal_force"] >= -CONTACT_TOLERANCE * model_weights[row["scenario"]]
        if pd.notna(row["liftoff_velocity_error"]):
            assert row["liftoff_velocity_error"] <= TOL_V
        assert row["pitch_error_at_liftoff"] <= TOL_PHI
    feedback = ok[ok["backend"] != "oracle"]
    assert {"monoped_leap", "biped_leap"} <= set(feedback["scenario"])
    # the same starting condition: the scenario's own (start '') or one drawn one
    ran_ = df[df["status"] == "ok"].fillna({"start": ""})
    for (scenario, start), g in ran_.groupby(["scenario", "start"]):
        oracle = g[g["backend"] == "oracle"]
        others = g[g["backend"] != "oracle"]
        if oracle.empty or others.empty:
            continue
        for col in ("liftoff_velocity_error", "pitch_error_at_liftoff"):
            best = others[col].dropna()
            if len(best):
                assert oracle[col].min() <= best.min() + 1e-9, (scenario, start, col)
