"""Compute latency in the loop (:mod:`controllers.latency`) and its study axes: the delay
models, the command queue against the undelayed stack, the config keys and the monoped
variants (re-planning every period, the paper's and the measured latency)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from common.errors import ParameterError
from controllers import ControlStack, UnsupportedPairing
from controllers.latency import ComputeDelay, DelayedStack, periods
from plants import HybridState
from study.config import ConfigError, StudyConfig, apply_overrides
from study.metrics import summary_row
from study.scenarios import get_scenario
from study.scenarios.base import Variant

SPEC = get_scenario("monoped_leap")
#: The cheapest closed loop here: the pointwise paper template with the traction QP (every
#: stance step one solve), cut to 50 ms of flight and 50 ms of stance.
BACKEND, VARIANT = "traction_qp", "paper"
CONFIG = dataclasses.replace(SPEC.default_config(), t_final=0.15)
PERIOD = CONFIG.control_period


@pytest.fixture(scope="module")
def states() -> list[HybridState]:
    """The states the undelayed closed loop showed its controller (flight, touchdown,
    stance)."""
    seen: list[HybridState] = []

    def observe(state: HybridState) -> HybridState:
        seen.append(state)
        return state

    SPEC.run(CONFIG, BACKEND, variant=VARIANT, observe=observe)
    return seen


def _stack(delay: ComputeDelay | None = None, clock=None) -> ControlStack:
    cfg = CONFIG
    if delay is not None:
        cfg = dataclasses.replace(CONFIG, compute_delay=delay.mode, compute_delay_s=delay.delay_s)
    stack = SPEC.control_stack(cfg, SPEC.variant(VARIANT), SPEC.robot(), BACKEND, {})
    if clock is not None:
        assert isinstance(stack, DelayedStack)
        stack.clock = clock
    return stack


def _segment_start(states: list[HybridState]) -> list[int]:
    """For each step, the first step of its run of equal contact sets."""
    start = [0] * len(states)
    for j in range(1, len(states)):
        same = states[j].stance_legs == states[j - 1].stance_legs
        start[j] = start[j - 1] if same else j
    return start


def test_periods_round_up_to_whole_control_periods():
    assert periods(0.0, PERIOD) == 0
    assert periods(0.007, 0.001) == 7  # 7.000000000000001 in floating point
    assert periods(0.0071, 0.001) == 8
    assert periods(0.12, 0.001) == 120  # the paper's MATLAB solve at 1 kHz
    assert periods(1e-7, 0.001) == 1  # any computation takes at least one period


@pytest.mark.parametrize("d", [1, 3, 40])
def test_a_fixed_delay_shifts_the_applied_commands_by_exactly_d_periods(d, states):
    """On the same states, the delayed stack applies at step j what the undelayed one
    applied at j - d, within a contact set; before the first command of a contact set
    arrives (trial start, touchdown) zero effort with the legs' poses kept, never a command
    of the other mode."""
    plain, delayed = _stack(), _stack(ComputeDelay("fixed", delay_s=d * PERIOD))
    ref = [plain(s) for s in states]
    got = [delayed(s) for s in states]
    start = _segment_start(states)
    touchdown = next(j for j, s in enumerate(states) if s.stance_legs)
    assert 0 < touchdown < len(states) - d  # flight, touchdown and delayed stance commands
    for j, act in enumerate(got):
        if j - d >= start[j]:
            np.testing.assert_array_equal(act.tau, ref[j - d].tau)
            assert act.release == ref[j - d].release
            if ref[j - d].flight_joints is None:
                assert act.flight_joints is None
            else:
                np.testing.assert_array_equal(act.flight_joints, ref[j - d].flight_joints)
            assert act.diagnostics["command_age_periods"] == d
        else:
            np.testing.assert_array_equal(act.tau, np.zeros_like(act.tau))
            assert act.flight_joints is None and act.release is None
            assert math.isnan(act.diagnostics["command_age_periods"])
        assert act.diagnostics["applied_delay_periods"] == d
        # the diagnostics are those of this step's computation
        assert act.diagnostics["template_mode"] == ref[j].diagnostics["template_mode"]
    assert any(np.any(ref[j].tau != 0) for j in range(touchdown, touchdown + d))  # was zeroed


def test_zero_delay_reproduces_the_undelayed_trajectory_exactly():
    base = SPEC.run(CONFIG, BACKEND, variant=VARIANT).trajectory
    zero = dataclasses.replace(CONFIG, compute_delay="fixed", compute_delay_s=0.0)
    delayed = SPEC.run(zero, BACKEND, variant=VARIANT).trajectory
    for name in ("t", "x", "xdot", "tau", "tau_commanded", "contact", "toes", "theta"):
        np.testing.assert_array_equal(getattr(delayed, name), getattr(base, name))
    assert delayed.events == base.events
    assert (delayed.diagnostics["applied_delay_periods"] == 0).all()


def test_measured_delays_round_each_steps_own_compute_time_up_and_keep_the_order(states):
    """A stub clock makes the stack calls take 0.3, 2.5, 0.2, 0.2, 0.2, 0.7 periods: delays
    1, 3, 1, 1, 1, 1; the cheap steps after the slow one arrive with it (in order), so the
    plant holds command 0 until step 4, then the newest arrived, command 3."""
    stance = [s for s in states if s.stance_legs][:6]
    elapsed = [0.3, 2.5, 0.2, 0.2, 0.2, 0.7]
    ticks = iter(np.cumsum([x for e in elapsed for x in (1.0, e)]) * PERIOD)
    delayed = _stack(ComputeDelay("measured"), clock=lambda: float(next(ticks)))
    plain = _stack()
    ref = [plain(s) for s in stance]
    got = [delayed(s) for s in stance]
    assert [a.diagnostics["applied_delay_periods"] for a in got] == [1, 3, 2, 1, 1, 1]
    applied = [None, 0, 0, 0, 3, 4]  # the step whose command the plant holds
    for j, (act, k) in enumerate(zip(got, applied)):
        if k is None:
            assert not act.tau.any() and math.isnan(act.diagnostics["command_age_periods"])
        else:
            np.testing.assert_array_equal(act.tau, ref[k].tau)
            assert act.diagnostics["command_age_periods"] == j - k


def test_the_cost_model_prices_the_backends_own_counters():
    cost = ComputeDelay("cost", step_s=2e-4, solve_s=3e-3, iteration_s=1e-4)
    assert cost.seconds({}, elapsed=5.0) == pytest.approx(2e-4)  # flight: a step
    replan = {"replanned": 1.0, "iterations": 4.0, "solve_time_s": 1e-3}
    assert cost.seconds(replan, 5.0) == pytest.approx(2e-4 + 3e-3 + 4e-4)
    between = {"replanned": 0.0, "iterations": 0.0, "solve_time_s": 0.0}
    assert cost.seconds(between, 5.0) == pytest.approx(2e-4)
    pointwise = {"iterations": 2.0, "solve_time_s": 4e-6}
    assert cost.seconds(pointwise, 5.0) == pytest.approx(2e-4 + 3e-3 + 2e-4)
    assert cost.seconds({"solve_time_s": 0.0, "iterations": math.nan}, 5.0) == 2e-4


def test_the_cost_model_in_the_loop_delays_the_solving_stance_steps():
    """Flight steps cost 0.2 ms (one period), stance steps of the traction QP one solve
    more (1.5 ms: two periods); reproducible, so the applied delays are exactly these."""
    cfg = dataclasses.replace(
        CONFIG, compute_delay="cost", compute_cost_step_s=2e-4, compute_cost_solve_s=1.3e-3
    )
    tr = SPEC.run(cfg, BACKEND, variant=VARIANT).trajectory
    stance = tr.contact.any(axis=1)
    delays = tr.diagnostics["applied_delay_periods"]
    assert (delays[~stance] == 1).all() and (delays[stance] == 2).all()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("monoped_leap.compute_delay=fixd", "did you mean 'fixed'"),
        ("monoped_leap.compute_delay_s=-0.1", "compute_delay_s = -0.1 s is out of range"),
        ("hopper_slip.compute_delay_s=inf", "compute_delay_s = inf s is out of range"),
        ("biped_leap.compute_cost_solve_s=-1", "compute_cost_solve_s = -1 s is out of range"),
        ("monoped_leap.compute_cost_step_s=nan", "allowed: >= 0 s"),
    ],
)
def test_bad_compute_delay_keys_name_the_key_the_value_and_the_range(override, message):
    with pytest.raises(ConfigError, match="compute_") as err:
        apply_overrides(StudyConfig(), [override])
    assert message in str(err.value)


def test_compute_delay_keys_reach_the_stack():
    config = apply_overrides(
        StudyConfig(), ["monoped_leap.compute_delay=fixed", "monoped_leap.compute_delay_s=0.004"]
    )
    cfg = config.section("monoped_leap")
    stack = SPEC.control_stack(cfg, SPEC.variant("improved"), SPEC.robot(), "decoupled", {})
    assert isinstance(stack, DelayedStack) and stack.delay == ComputeDelay("fixed", 0.004)
    plain = SPEC.control_stack(CONFIG, SPEC.variant("improved"), SPEC.robot(), "decoupled", {})
    assert type(plain) is ControlStack
    with pytest.raises(ParameterError, match="did you mean 'cost'"):
        ComputeDelay("cots")
    with pytest.raises(ParameterError, match="delay_s = -1 s is out of range"):
        ComputeDelay("fixed", delay_s=-1.0)
    with pytest.raises(ParameterError, match="compute_delay = 'mesured' is unknown; did you"):
        Variant("v", "a variant", compute_delay="mesured")


def test_the_summary_reports_the_applied_delays():
    cfg = dataclasses.replace(CONFIG, compute_delay="fixed", compute_delay_s=3 * PERIOD)
    row = summary_row(SPEC.run(cfg, BACKEND, variant=VARIANT), 0.1, 0.1, PERIOD)
    assert row["applied_delay_median_periods"] == 3 and row["applied_delay_max_periods"] == 3
    row = summary_row(SPEC.run(CONFIG, BACKEND, variant=VARIANT), 0.1, 0.1, PERIOD)
    assert math.isnan(row["applied_delay_median_periods"])


# --------------------------------------------------------------------- the monoped variants
def test_latency_variants_declare_their_mode_and_backends():
    cfg = SPEC.default_config()
    paper, measured = SPEC.variant("latency_paper"), SPEC.variant("latency_measured")
    assert cfg.compute_delay_model(paper.compute_delay) == ComputeDelay("fixed", delay_s=0.12)
    assert paper.refusal("mpc") == "" and "MATLAB MPC" in paper.refusal("decoupled")
    with pytest.raises(UnsupportedPairing, match="MATLAB MPC"):
        SPEC.run(backend="traction_qp", variant="latency_paper")
    assert measured.compute_delay == "measured" and measured.refusal("decoupled") == ""
    assert {"latency_paper", "latency_measured"} <= set(SPEC.default_variants)


def test_latency_measured_runs_with_the_cheapest_backend():
    cfg = dataclasses.replace(SPEC.default_config(), t_final=0.13)
    run = SPEC.run(cfg, "traction_qp", variant="latency_measured")
    delays = run.trajectory.diagnostics["applied_delay_periods"]
    assert (delays >= 1).all()  # a measured computation is never instantaneous
    row = summary_row(run, 0.1, 0.1, PERIOD)
    assert row["applied_delay_max_periods"] >= row["applied_delay_median_periods"] >= 1


def test_latency_paper_holds_the_mpc_commands_back_by_compute_delay_s():
    """``latency_paper`` with a short delay (3 periods) on a short trial: every MPC command
    applied 3 periods late, zero effort for the first 3 stance steps."""
    cfg = dataclasses.replace(SPEC.default_config(), t_final=0.12, compute_delay_s=3 * PERIOD)
    tr = SPEC.run(cfg, "mpc", variant="latency_paper").trajectory
    stance = np.flatnonzero(tr.contact.any(axis=1))
    age = tr.diagnostics["command_age_periods"]
    assert np.isnan(age[stance[:3]]).all() and not tr.tau[stance[:3]].any()
    assert (age[stance[3:]] == 3).all() and tr.tau[stance[3:]].any()


def test_replan_every_period_replans_the_mpc_at_every_stance_step():
    """``MPCOptions.recompute_period`` = the control period is the paper's question of a
    re-plan rate: App. D's 10 ms against every 1 ms period."""
    cfg = dataclasses.replace(SPEC.default_config(), t_final=0.125)
    variant = SPEC.variant("replan_every_period")
    assert variant.options(cfg, "mpc") == {"recompute_period": cfg.control_period}
    assert "mpc option" in variant.refusal("decoupled")
    tr = SPEC.run(cfg, "mpc", variant="replan_every_period").trajectory
    stance = tr.contact.any(axis=1)
    assert (tr.diagnostics["replanned"][stance] == 1).all()
    every_10 = SPEC.run(cfg, "mpc", variant="improved").trajectory
    assert np.nansum(every_10.diagnostics["replanned"]) < stance.sum()
    # the same from the command line, for every variant: --set mpc.recompute_period=0.001
    config = apply_overrides(StudyConfig(), ["mpc.recompute_period=0.001"])
    assert config.backend_options("mpc")["recompute_period"] == cfg.control_period


def test_study_axis_variants_are_left_out_of_the_papers_claims():
    """Latency and re-plan-rate rows are along another study axis: the paper's claims are
    judged without them (a slipping 120 ms row must not refute a template claim)."""
    from study.runner import _axis

    assert _axis({"scenario": "monoped_leap", "variant": "latency_paper"}) == "compute latency"
    assert _axis({"scenario": "monoped_leap", "variant": "latency_measured"}) == "compute latency"
    assert _axis({"scenario": "monoped_leap", "variant": "replan_every_period"}) == "re-plan rate"
    assert _axis({"scenario": "monoped_leap", "variant": "improved"}) == ""
    assert _axis({"scenario": "hopper_slip", "variant": ""}) == ""
