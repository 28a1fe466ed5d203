"""The trajectory-optimization oracle (controllers.oracle): its model equals the plant's, its
plans replay in the simulator as predicted, and it bounds what the monoped and biped leaps
can reach under the friction cone and the actuator limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import plants
from controllers.errors import ControllerError
from controllers.oracle import OpenLoopReplay, OracleTask, solve_oracle, stance_function
from plants import SimulationOptions

#: CasADi port vs plants.solve_stance: the same operations in the same order.
PORT_TOL = 1e-12
#: The scenario's success tolerances on the liftoff velocity [m/s] and pitch [rad].
VELOCITY_TOL, PITCH_TOL = 0.1, 0.05
#: Replay round-off [state units]. The simulator repeats the plan's RK4 arithmetic (the port
#: is the same operations in the same order), so a replay differs from the prediction by the
#: shooting defects IPOPT leaves (each <= its constr_viol_tol of 1e-10) carried to liftoff by
#: the stance's transition matrices, which the plan reports as ``replay_bound``; round-off adds
#: a few ulps of states of order 1-10 (~4e-15) per period times the summed transition norms
#: (<= ~2.5e4 on these tasks: the light torso's pitch about the toe amplifies), ~1e-10.
ROUNDOFF = 1e-10


def fig4_touchdown(model: plants.FloatingTorsoModel) -> plants.HybridState:
    """Fig. 4: touchdown at (-1.5, -0.5) m/s, level body, toe 0.35 rad ahead of the CoM at
    0.3 m (toe at the origin, travel towards -x)."""
    angle, length = 0.35, 0.3
    x = np.array([length * math.sin(angle), length * math.cos(angle), 0.0])
    return plants.initial_state(model, x, np.array([-1.5, -0.5, 0.0]), toes=np.zeros((1, 2)))


#: Fig. 4's target; the release reach of the scenario's leap template (rho_LO = 0.4 m).
FIG4_TASK = OracleTask(target_velocity=(-2.0, 2.0), phi_target=-1.0, max_reach=0.4)


def biped_double_stance(model: plants.FloatingTorsoModel) -> plants.HybridState:
    """Fig. 6 (unlevel): at rest 0.17 m high, pitched 0.15 rad, toes below the hips."""
    x = np.array([0.0, 0.17, 0.15])
    hips = [x[:2] + plants.rotation(x[2]) @ np.asarray(leg.hip_offset) for leg in model.legs]
    toes = np.array([[hips[0][0], 0.0], [hips[1][0], 0.0]])
    return plants.initial_state(model, x, np.zeros(3), toes=toes)


def replay(model, state, plan, task: OracleTask) -> plants.Trajectory:
    """The plan played open loop with unilateral contact, to its commanded liftoff."""
    opts = SimulationOptions(
        t_final=plan.duration + 2 * task.control_period,
        control_rate=1.0 / task.control_period,
        substeps=task.substeps,
        contact_model="unilateral",
        stop_on={"liftoff"},
    )
    return plants.simulate(model, state, OpenLoopReplay(plan), opts)


def assert_replays(model, plan, traj: plants.Trajectory) -> None:
    """The replay reproduces the prediction, lifts off when told, never slips, pulls or
    saturates, and its realized contact stays inside the true cone."""
    assert plan.max_defect <= 1e-10
    assert traj.termination == "liftoff"
    assert [(e.name, e.cause) for e in traj.events] == [("liftoff", "commanded")]
    assert traj.final_state.t == pytest.approx(plan.times[-1], abs=1e-12)
    final = np.concatenate((traj.final_state.x, traj.final_state.xdot))
    assert np.linalg.norm(final - plan.states[-1]) <= plan.replay_bound + ROUNDOFF
    assert not traj.saturated.any()
    assert_allclose(traj.tau, plan.tau, rtol=0, atol=0)
    ext = traj.contact_extremes
    assert np.all(ext.min_normal_force[list(plan.stance_legs)] > 0)
    assert np.all(ext.min_friction_margin[list(plan.stance_legs)] > 0)
    assert np.all(plan.peak_efforts <= model.effort_limits)


# ---------------------------------------------------------------------- (a) the model
@pytest.mark.parametrize(
    "model",
    [
        plants.offset_hip_monoped(joint_damping=(2.0, 0.1)),
        plants.raibert_hopper(joint_damping=(3.0, 0.2)),  # passive spring shank
        plants.sagittal_biped(joint_damping=(1.0, 0.05), leg_stiffness=500.0),
        plants.sagittal_biped(kinematics=plants.TwoLinkLeg(0.2, 0.2)),
    ],
    ids=["monoped", "hopper", "biped", "biped_two_link"],
)
def test_casadi_dynamics_equal_solve_stance(model):
    rng = np.random.default_rng(7)
    stance = stance_function(model)
    for _ in range(20):
        x = np.array([rng.uniform(-0.05, 0.05), rng.uniform(0.17, 0.25), rng.uniform(-0.4, 0.4)])
        xdot = rng.normal(size=3)
        hips = [x[:2] + plants.rotation(x[2]) @ np.asarray(leg.hip_offset) for leg in model.legs]
        toes = np.array([[h[0] + rng.uniform(-0.08, 0.08), 0.0] for h in hips])
        tau = rng.normal(scale=20.0, size=model.m)
        want = model.solve_stance(x, xdot, toes, tau)
        ydot, forces, theta_dot, shank, reach = (
            np.array(v).ravel() for v in stance(np.r_[x, xdot], toes.ravel(), tau)
        )
        assert_allclose(ydot, np.r_[xdot, want.xddot], rtol=PORT_TOL, atol=PORT_TOL)
        assert_allclose(forces, want.toe_forces.ravel(), rtol=PORT_TOL, atol=PORT_TOL)
        assert_allclose(theta_dot, want.theta_dot, rtol=PORT_TOL, atol=PORT_TOL)
        assert_allclose(shank, np.linalg.norm(model.hip_to_toe(x, toes), axis=1), rtol=1e-14)
        assert_allclose(reach, np.linalg.norm(toes - x[:2], axis=1), rtol=1e-14)


# ---------------------------------------------------------------------- (b), (c) monoped
@pytest.fixture(scope="module")
def monoped_leap():
    model = plants.offset_hip_monoped()
    state = fig4_touchdown(model)
    plan = solve_oracle(model, state, FIG4_TASK)
    return model, state, plan


def test_the_monoped_leap_plan_replays_as_predicted(monoped_leap):
    model, state, plan = monoped_leap
    assert_replays(model, plan, replay(model, state, plan, FIG4_TASK))


def test_the_monoped_leap_is_met_within_the_limits(monoped_leap):
    """The issue's independent optimization found the leap feasible under 150 N / 12 N m
    (and with as little as ~90 N / 9 N m): the oracle meets it within the scenario's
    tolerances with the cone and the limits respected."""
    model, _, plan = monoped_leap
    assert plan.converged
    assert plan.velocity_error < VELOCITY_TOL
    assert abs(plan.pitch_error) < PITCH_TOL
    assert np.all(plan.peak_efforts <= model.effort_limits)
    assert plan.min_normal_force >= 0 and plan.min_friction_margin >= 0
    lo, hi = FIG4_TASK.duration
    assert lo <= plan.duration <= hi and plan.steps in plan.steps_tried
    reach = np.linalg.norm(plan.states[:, :2], axis=1)  # toe at the origin
    assert reach.max() <= FIG4_TASK.max_reach + 1e-9


def test_the_monoped_leap_is_met_with_the_issues_small_limits():
    model = plants.offset_hip_monoped(effort_limit=(90.0, 9.0))
    plan = solve_oracle(model, fig4_touchdown(model), FIG4_TASK)
    assert plan.converged
    assert plan.velocity_error < VELOCITY_TOL and abs(plan.pitch_error) < PITCH_TOL
    assert np.all(plan.peak_efforts <= model.effort_limits)


# ---------------------------------------------------------------------- (d) infeasible
def test_an_infeasible_target_returns_the_best_error_and_the_limits_hold():
    model = plants.offset_hip_monoped(effort_limit=(60.0, 5.0))
    state = fig4_touchdown(model)
    task = OracleTask(target_velocity=(-4.0, 4.0), phi_target=-1.0, max_reach=0.4)
    plan = solve_oracle(model, state, task)
    assert plan.converged  # a local optimum of the best error, not a failure
    assert plan.velocity_error > 1.0  # far from the target: the limits cannot do it
    assert np.all(plan.peak_efforts <= model.effort_limits)
    assert_replays(model, plan, replay(model, state, plan, task))


def test_the_torque_speed_line_is_planned_so_the_plant_never_clips():
    """With finite no-load speeds the plant derates the effort from the joint speeds of each
    control instant; the plan keeps inside that line (it binds here) and nothing clips."""
    model = plants.offset_hip_monoped(no_load_speed=(4.0, 25.0))
    state = fig4_touchdown(model)
    plan = solve_oracle(model, state, FIG4_TASK)
    traj = replay(model, state, plan, FIG4_TASK)
    assert_replays(model, plan, traj)
    speed = traj.theta_dot[:, model.actuator_joints]
    line = np.abs(traj.tau) / model.effort_limits + np.sign(traj.tau) * speed / model.no_load_speeds
    assert 0.999 < line.max() <= 1.0


# ---------------------------------------------------------------------- (e) biped
def test_the_biped_double_stance_leap_solves_and_replays():
    model = plants.sagittal_biped()
    state = biped_double_stance(model)
    task = OracleTask(target_velocity=(-0.5, 1.75), phi_target=0.0, max_shank_length=0.34)
    plan = solve_oracle(model, state, task)
    assert plan.converged and plan.stance_legs == (0, 1)
    assert plan.velocity_error < VELOCITY_TOL and abs(plan.pitch_error) < PITCH_TOL
    assert plan.tau.shape == (plan.steps, 4) and plan.toe_forces.shape == (plan.steps + 1, 2, 2)
    assert_replays(model, plan, replay(model, state, plan, task))


def test_a_passive_spring_hopper_plan_with_substeps_replays():
    """A passive shank spring, joint damping and two RK4 substeps per period (contact is
    planned at every substep, where the simulator checks it)."""
    model = plants.raibert_hopper(joint_damping=(2.0, 0.05))
    state = plants.initial_state(
        model, np.array([0.08, 0.28, 0.0]), np.array([-1.0, -0.8, 0.0]), toes=np.zeros((1, 2))
    )
    task = OracleTask(target_velocity=(-1.0, 0.8), phi_target=0.0, max_reach=0.3, substeps=2)
    plan = solve_oracle(model, state, task)
    assert plan.converged and plan.tau.shape == (plan.steps, 1)
    assert plan.velocity_error < VELOCITY_TOL and abs(plan.pitch_error) < PITCH_TOL
    assert_replays(model, plan, replay(model, state, plan, task))


# ---------------------------------------------------------------------- bad input
def test_a_flight_state_is_refused():
    model = plants.offset_hip_monoped()
    flight = plants.initial_state(model, np.array([0.0, 0.5, 0.0]), np.zeros(3))
    with pytest.raises(ControllerError, match="flight state"):
        solve_oracle(model, flight, FIG4_TASK)


def test_a_start_beyond_a_geometric_limit_is_refused():
    model = plants.offset_hip_monoped()
    task = OracleTask(target_velocity=(-2.0, 2.0), phi_target=-1.0, max_reach=0.25)
    with pytest.raises(ControllerError, match=r"max_reach = 0\.25 m is already violated"):
        solve_oracle(model, fig4_touchdown(model), task)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"duration": (0.2, 0.1)}, "duration"),
        ({"duration": (0.0101, 0.0109)}, "no whole number of control periods"),
        ({"friction_margin": 1.0}, r"friction_margin = 1 is out of range; allowed: \[0, 1\)"),
        ({"substeps": 0}, "substeps = 0"),
        ({"target_velocity": (1.0, 2.0, 3.0)}, "target_velocity"),
        ({"min_shank_length": 0.3, "max_shank_length": 0.2}, "min_shank_length = 0.3 m"),
        ({"velocity_weight": 0.0, "pitch_weight": 0.0}, "all 0"),
    ],
)
def test_bad_tasks_name_the_field(fields, message):
    base = {"target_velocity": (-2.0, 2.0), "phi_target": -1.0}
    with pytest.raises(ControllerError, match=message):
        OracleTask(**{**base, **fields})


def test_the_replay_is_idle_in_flight_and_releases_after_the_plan(monoped_leap):
    model, state, plan = monoped_leap
    controller = OpenLoopReplay(plan)
    flight = plants.initial_state(model, np.array([0.0, 0.5, 0.0]), np.zeros(3))
    assert not controller(flight).tau.any() and controller(flight).release is None
    last = state._replace(t=plan.times[-1])
    act = controller(last)
    assert act.release == (True,) and not act.tau.any()
    assert_allclose(controller(state).tau, plan.tau[0], rtol=0, atol=0)
