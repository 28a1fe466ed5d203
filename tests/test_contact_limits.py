"""Realizable contact and effort in the plant: the one contact tolerance, actuator saturation
and the realized contact extremes (plants.contact, plants.actuators, plants.simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import plants
from plants import Actuation, SimulationOptions
from plants.contact import CONTACT_TOLERANCE, contact_witnesses

ROUNDOFF = 1e-12


# ---------------------------------------------------------------------- contact tolerance
def test_the_cone_boundary_holds_and_one_percent_outside_slips():
    mu, weight, fz = 0.8, 30.0, 20.0
    lift, slip = contact_witnesses(mu * fz, fz, mu, weight)
    assert lift > 0 and slip > 0  # on the boundary: holds
    assert contact_witnesses(1.01 * mu * fz, fz, mu, weight)[1] < 0  # 1 % outside: slips
    # round-off below the tolerance is no slip, a pull beyond it is a liftoff
    assert contact_witnesses(mu * fz * (1 + 1e-9), fz, mu, weight)[1] > 0
    assert contact_witnesses(0.0, -2 * CONTACT_TOLERANCE * weight, mu, weight)[0] < 0
    assert contact_witnesses(0.0, -1e-13, mu, weight)[0] > 0


@pytest.mark.parametrize("angle", [0.0, 0.3, 0.7, math.atan(1.0)])
def test_a_force_that_unloads_inside_the_cone_lifts_off_before_it_slips(angle):
    """Along f = s (sin b, cos b), tan b <= mu, s decreasing through 0: the liftoff witness
    reaches zero first (the slip test's cone apex sits below the liftoff threshold)."""
    mu, weight = 1.0, 30.0
    direction = np.array([math.sin(angle), math.cos(angle)])
    s_lift = -CONTACT_TOLERANCE * weight / direction[1]  # where f_z = -delta
    path = np.linspace(1.0, s_lift, 100001)
    w = np.array([contact_witnesses(*(si * direction), mu, weight) for si in path])
    assert np.all(w[:-1, 0] > 0) and abs(w[-1, 0]) < ROUNDOFF  # liftoff at the path's end
    assert np.all(w[:, 1] > 0)  # and no slip on the way, even along the cone boundary


def _squeezed_biped(outward: float, contact: str = "unilateral"):
    """Biped at rest in double stance, toes pushed apart by f_x = +-outward * mu f_z: a
    static equilibrium (no motion, so the forces stay where they were put)."""
    model = plants.sagittal_biped()
    x = np.array([0.0, 0.17, 0.0])
    toes = np.array([[0.2, 0.0], [-0.2, 0.0]])
    fz = model.mass * model.gravity / 2
    fx = outward * model.friction * fz
    forces = np.array([[-fx, fz], [fx, fz]])
    tau = model.actuator_efforts(x, toes, forces)
    state = plants.initial_state(model, x, np.zeros(3), toes=toes)
    opts = SimulationOptions(t_final=0.05, contact_model=contact)
    return model, plants.simulate(model, state, lambda s: Actuation(tau=tau), opts)


def test_a_static_force_on_the_cone_boundary_does_not_slip():
    _, traj = _squeezed_biped(1.0)
    assert traj.termination == "t_final" and not traj.events


def test_a_static_force_one_percent_outside_the_cone_slips_at_once():
    _, traj = _squeezed_biped(1.01)
    assert traj.termination == "slip" and traj.events[0].t == 0.0


def test_pinned_toes_record_the_cone_violation_the_unilateral_ones_act_on():
    _, traj = _squeezed_biped(1.01, "pinned")
    assert traj.termination == "t_final"
    assert [e.name for e in traj.events] == ["cone_violation", "cone_violation"]
    ext = traj.contact_extremes
    mu_fz = plants.sagittal_biped().friction * traj.toe_forces[0, :, 1]
    np.testing.assert_allclose(ext.min_friction_margin, -0.01 * mu_fz, rtol=1e-9)


# ---------------------------------------------------------------------- actuator limits
def test_efforts_beyond_the_limits_are_clipped_and_reported():
    model = plants.offset_hip_monoped()
    limits = model.effort_limits
    np.testing.assert_array_equal(limits, [150.0, 12.0])
    toes = np.array([[0.0, 0.0]])
    x = np.array([-0.1, 0.3, 0.0])
    state = plants.initial_state(model, x, np.zeros(3), toes=toes)
    opts = SimulationOptions(t_final=0.01)
    big = plants.simulate(model, state, lambda s: Actuation(tau=np.array([1e3, -1e3])), opts)
    at = plants.simulate(model, state, lambda s: Actuation(tau=np.array([150.0, -12.0])), opts)
    np.testing.assert_array_equal(big.tau, np.tile([150.0, -12.0], (len(big), 1)))
    np.testing.assert_array_equal(big.tau_commanded, np.tile([1e3, -1e3], (len(big), 1)))
    assert big.saturated.all() and not at.saturated.any()
    np.testing.assert_array_equal(big.x, at.x)  # the plant saw exactly the limit


def test_unlimited_actuators_leave_the_command_untouched():
    model = plants.offset_hip_monoped(effort_limit=(math.inf, math.inf))
    assert not model.has_effort_limits
    state = plants.initial_state(model, [-0.1, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    traj = plants.simulate(
        model, state, lambda s: Actuation(tau=np.array([1e3, 5.0])), SimulationOptions(0.003)
    )
    np.testing.assert_array_equal(traj.tau, traj.tau_commanded)


def test_torque_speed_line_derates_motoring_and_keeps_braking():
    peaks = np.array([10.0, 10.0, 10.0, 10.0])
    no_load = np.array([20.0, 20.0, 20.0, math.inf])
    speeds = np.array([5.0, -5.0, 40.0, 100.0])
    b = plants.effort_bounds(peaks, no_load, speeds)
    np.testing.assert_allclose(b.upper, [7.5, 10.0, 0.0, 10.0])
    np.testing.assert_allclose(b.lower, [-10.0, -7.5, -10.0, -10.0])
    np.testing.assert_allclose(
        plants.saturate(np.array([9.0, 9.0, 9.0, -11.0]), b), [7.5, 9, 0, -10]
    )


def test_the_plant_derates_from_the_joint_speed_of_the_instant():
    """A monoped shank extending at rho_dot: available force 150 (1 - rho_dot / v0)."""
    v0 = 4.0
    model = plants.offset_hip_monoped(no_load_speed=(v0, math.inf))
    toes = np.array([[0.0, 0.0]])
    x, xdot = np.array([-0.1, 0.3, 0.0]), np.array([0.0, 1.0, 0.0])
    state = plants.initial_state(model, x, xdot, toes=toes)
    traj = plants.simulate(
        model, state, lambda s: Actuation(tau=np.array([1e3, 0.0])), SimulationOptions(0.001)
    )
    rho_dot = traj.theta_dot[0, 0]
    assert rho_dot > 0
    assert traj.tau[0, 0] == pytest.approx(150.0 * (1 - rho_dot / v0), rel=ROUNDOFF)


@pytest.mark.parametrize("bad", [(0.0, 1.0), (-1.0, 1.0), (math.nan, 1.0), (1.0,)])
def test_bad_limits_are_refused_naming_the_field(bad):
    with pytest.raises(plants.ParameterError, match=r"effort_limit = .*allowed: 2 values > 0"):
        plants.offset_hip_monoped(effort_limit=bad)


# ---------------------------------------------------------------------- contact extremes
def test_extremes_cover_the_states_between_control_samples():
    """Passive hopper, pinned toe, launched upward at v0: z - (rho0 - delta) = A cos(w t + psi)
    (delta = m g / k, A = hypot(delta, v0 / w)), so the most negative normal force is exactly
    m g - k A, reached at t* = (2 pi - psi) / w, here between two control instants
    (t* = 196.55 ms). With 16 RK4 substeps per period the recorded extreme is within
    k A (w h / 2)^2 / 2 = 3e-5 N of it; the 1 kHz samples alone miss it by ~5e-3 N."""
    model = plants.raibert_hopper()
    k, m, g, rho0, v0 = model.legs[0].stiffness, model.mass, model.gravity, 0.3, 1.0
    w, delta = math.sqrt(k / m), m * g / k
    amplitude = math.hypot(delta, v0 / w)
    exact = m * g - k * amplitude
    t_star = (2 * math.pi - math.atan2(v0 / w, delta)) / w
    assert 0.3 < (t_star * 1000) % 1 < 0.7  # between two control instants
    state = plants.initial_state(model, [0.0, rho0, 0.0], [0.0, v0, 0.0], toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=0.2, substeps=16, contact_model="pinned")
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)
    extreme = traj.contact_extremes.min_normal_force[0]
    assert extreme == pytest.approx(exact, abs=1e-4)
    assert traj.toe_forces[:, 0, 1].min() - exact > 1e-3
    assert [e.name for e in traj.events][:1] == ["unilateral_violation"]


def test_extremes_are_inf_for_a_leg_that_never_stood():
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 1.0, 0.0], np.zeros(3))
    traj = plants.simulate(model, state, plants.hold_pose(model), SimulationOptions(0.01))
    assert np.isinf(traj.contact_extremes.min_normal_force).all()
