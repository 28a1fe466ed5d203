"""Model conventions, the affordance classification (Props. 1-3) and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import plants
from plants import ParameterError, SingularConfiguration

X = np.array([0.05, 0.28, 0.1])
XDOT = np.array([0.3, -0.2, 0.5])
ONE_TOE = np.array([[0.0, 0.0]])
TWO_TOES = np.array([[0.25, 0.0], [-0.15, 0.0]])


# ---------------------------------------------------------------------- conventions
def test_rp_leg_points_down_at_zero_angle_and_forward_for_negative_angle():
    leg = plants.RPLeg()
    assert_allclose(leg.forward(np.array([0.3, 0.0])), [0.0, -0.3], atol=1e-15)
    # counter-clockwise angles: a negative leg angle swings the toe forward (+x)
    assert leg.forward(np.array([0.3, -0.2]))[0] > 0


def test_ground_pushes_up_when_the_shank_extends():
    """Sign of toe_forces (docs/errata.md E2): extending the shank pushes the body up."""
    model = plants.offset_hip_monoped()
    x = np.array([0.1, 0.3, 0.0])  # hip right above the toe, leg vertical
    f = model.toe_forces(x, np.array([[0.2, 0.0]]), np.array([50.0, 0.0]))
    assert_allclose(f, [[0.0, 50.0]], atol=1e-12)


def test_gravity_only_has_no_pitch_moment():
    """Assumption 1.4: a free-falling torso has phiddot = 0 and G_x = (0, m g, 0)."""
    model = plants.sagittal_biped()
    assert_allclose(model.G_x(X), [0.0, model.mass * model.gravity, 0.0])
    assert_allclose(model.flight_acceleration(), [0.0, -model.gravity, 0.0])


def test_table1_shapes_for_the_biped():
    model = plants.sagittal_biped()
    x = np.array([0.02, 0.18, 0.05])
    assert model.A_theta(x, TWO_TOES).shape == (4, 4)
    assert model.A_x(x, TWO_TOES).shape == (4, 3)
    assert model.B.shape == (4, 4)
    assert model.c_phi(x, TWO_TOES).shape == (4,)
    assert model.e_c(x, TWO_TOES).shape == (4,)
    assert model.G_theta(x, TWO_TOES).shape == (4,)
    assert_allclose(model.c_phi(x, TWO_TOES) @ model.c_phi_dagger(x, TWO_TOES), 1.0)
    # e_c is orthogonal to c_phi (proof of Prop. 2)
    assert abs(model.e_c(x, TWO_TOES) @ model.c_phi(x, TWO_TOES)) < 1e-15


def test_hopper_spring_term_is_radial_remark4():
    """Remark 4 with the toe at the origin, corrected sign (docs/errata.md E5).

    The paper's middle line says A_theta^{dagger T} G_theta = +k (|p| - rho0) p_hat, but
    R Dg^{-T} (1, 0) = R g_hat = -p_hat, so the value is -k (|p| - rho0) p_hat; with it the
    hopper's zero-torque dynamics (11) are exactly SLIP (26), which is what the paper concludes.
    """
    model = plants.raibert_hopper()
    x = np.array([0.08, 0.25, -0.4])
    lhs = model.A_theta_dagger_T(x, ONE_TOE) @ model.G_theta(x, ONE_TOE)
    p = x[:2]
    rho = np.linalg.norm(p)
    spring = 2000.0 * (rho - 0.3) * p / rho
    assert_allclose(lhs, -spring, rtol=1e-12)
    # (26): m pddot + (0, m g) + k (|p| - rho0) p_hat = 0, and no pitch moment (d = 0)
    acc = model.stance_acceleration(x, XDOT, ONE_TOE, np.zeros(1))
    m, g = model.mass, model.gravity
    assert_allclose(m * acc[:2] + np.array([0.0, m * g]) + spring, 0.0, atol=1e-10)
    assert abs(acc[2]) < 1e-12


def test_actuator_efforts_invert_toe_forces():
    model = plants.offset_hip_monoped()
    want = np.array([[3.0, 40.0]])
    tau = model.actuator_efforts(X, ONE_TOE, want)
    assert_allclose(model.toe_forces(X, ONE_TOE, tau), want, atol=1e-10)


def test_hip_only_leg_cannot_produce_arbitrary_toe_force():
    model = plants.raibert_hopper(leg_stiffness=0.0)
    with pytest.raises(ParameterError, match="unactuated joints"):
        model.actuator_efforts(X, ONE_TOE, np.array([[0.0, 40.0]]))


def test_restrict_keeps_torso_and_selects_actuators():
    model = plants.sagittal_biped()
    back = model.restrict([1])
    assert back.k == 1 and back.m == 2 and back.mass == model.mass
    assert_allclose(model.actuator_slice([1]), [2, 3])
    tau = np.array([1.0, 2.0, 3.0, 4.0])
    acc_sub = back.stance_acceleration(X, XDOT, TWO_TOES[[1]], tau[2:])
    # the same leg alone in a one-leg model built by hand
    solo = plants.FloatingTorsoModel(model.mass, model.inertia, (model.legs[1],), model.gravity)
    assert_allclose(acc_sub, solo.stance_acceleration(X, XDOT, TWO_TOES[[1]], tau[2:]))


def test_two_link_leg_ik_round_trip_and_singularity():
    leg = plants.TwoLinkLeg(0.2, 0.2)
    theta = np.array([0.3, 1.1])
    assert_allclose(leg.inverse(leg.forward(theta)), theta, atol=1e-12)
    with pytest.raises(SingularConfiguration, match="reachable annulus"):
        leg.inverse(np.array([0.0, -0.5]))


# ---------------------------------------------------------------------- affordance
def test_affordance_hopper_hip_only_is_ua():
    a = plants.affordance(plants.raibert_hopper(), X, ONE_TOE)
    assert a.prop1 and a.prop3 and a.template == "UA"


def test_affordance_offset_monoped_both_joints_is_cfa():
    a = plants.affordance(plants.offset_hip_monoped(), X, ONE_TOE)
    assert a.prop1 and a.template == "CFA" and a.central_force_condition


def test_affordance_biped_double_stance_is_fa():
    a = plants.affordance(plants.sagittal_biped(), np.array([0.02, 0.18, 0.05]), TWO_TOES)
    assert a.prop1 and a.template == "FA" and a.template_rank == 2


def test_affordance_offset_hip_only_fails_prop1_but_not_prop3():
    model = plants.offset_hip_monoped(actuated=(False, True))
    a = plants.affordance(model, X, ONE_TOE)
    assert not a.prop1 and a.template is None and "Prop. 1 fails" in a.reason
    # Remark 6: Prop. 3 is weaker; the hip torque still moves the pitch
    assert a.prop3


def test_affordance_matches_eq21_for_the_offset_hip_only_leg():
    """(21): A_theta^T c_phi has shank component -d_x c + d_z s, nonzero for d != 0."""
    d = (0.1, 0.0)
    model = plants.offset_hip_monoped(hip_offsets=[d], actuated=(False, True))
    theta = model.joint_angles(X, ONE_TOE)
    v = model.A_theta(X, ONE_TOE).T @ model.c_phi(X, ONE_TOE)
    c2, s2 = math.cos(theta[1]), math.sin(theta[1])
    assert_allclose(v[0], -d[0] * c2 + d[1] * s2, rtol=1e-12)
    assert_allclose(v[1], theta[0] * (-theta[0] + d[1] * c2 + d[0] * s2), rtol=1e-12)


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "field", "value"),
    [
        ({"mass": -1.0}, "mass", "-1"),
        ({"mass": 0.0}, "mass", "0"),
        ({"inertia": 0.0}, "inertia", "0"),
        ({"inertia": -0.5}, "inertia", "-0.5"),
        ({"friction": -0.1}, "friction", "-0.1"),
        ({"leg_rest_length": 0.0}, "leg_rest_length", "0"),
        ({"leg_stiffness": -5.0}, "leg_stiffness", "-5"),
        ({"gravity": float("nan")}, "gravity", "nan"),
    ],
)
def test_bad_parameters_name_field_value_and_range(kwargs, field, value):
    with pytest.raises(ParameterError, match=rf"{field} = {value}.*allowed: [<>]") as info:
        plants.offset_hip_monoped(**kwargs)
    assert isinstance(info.value, ValueError)


def test_bad_hip_offsets_shape_and_count():
    with pytest.raises(ParameterError, match=r"hip_offsets has shape \(3,\)"):
        plants.offset_hip_monoped(hip_offsets=[0.1, 0.0, 0.0])
    with pytest.raises(ParameterError, match="exactly 2"):
        plants.sagittal_biped(hip_offsets=[(0.1, 0.0)])


def test_leg_at_kinematic_singularity():
    model = plants.raibert_hopper()
    x = np.array([0.0, 1e-9, 0.0])  # the CoM (= hip) on the toe: shank length ~ 0
    with pytest.raises(SingularConfiguration, match=r"leg 0: shank length theta_1 \[m\] = 1e-09"):
        model.stance_acceleration(x, XDOT, ONE_TOE, np.zeros(1))


def test_toes_coincident_with_com():
    model = plants.offset_hip_monoped()
    x = np.array([0.0, 0.0, 0.0])  # toe at the CoM, 0.1 m from the hip
    with pytest.raises(SingularConfiguration, match=r"\|c_phi\|\^2 = 0 m\^2"):
        model.c_phi_dagger(x, ONE_TOE)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros(2), XDOT, ONE_TOE, np.zeros(2)), r"x has shape \(2,\); expected \(3\)"),
        ((X, XDOT, np.zeros((2, 2)), np.zeros(2)), r"toes has shape \(2, 2\); expected \(1, 2\)"),
        ((X, XDOT, ONE_TOE, np.zeros(3)), r"tau has shape \(3,\); expected \(2\)"),
        ((np.array([0.0, np.nan, 0.0]), XDOT, ONE_TOE, np.zeros(2)), r"x = \[0.0, nan, 0.0\]"),
        ((X, np.array([np.inf, 0, 0]), ONE_TOE, np.zeros(2)), r"xdot = \[inf"),
    ],
)
def test_bad_arrays(args, match):
    with pytest.raises(ParameterError, match=match):
        plants.offset_hip_monoped().stance_acceleration(*args)


def test_leg_rejects_non_kinematics():
    with pytest.raises(ParameterError, match=r"not a plants\.LegKinematics"):
        plants.Leg(kinematics="rp")  # type: ignore[arg-type]


def test_leg_angles_are_clockwise_and_pitch_counter_clockwise():
    """The sign conventions of ``plants.kinematics`` and ``plants.model``: a positive leg
    angle (RP hip angle; two-link hip) swings the toe back (to -x) from straight down, i.e.
    clockwise in the (x, z) plane, while a positive pitch R(phi) turns the body's forward axis
    up, counter-clockwise."""
    from plants import RPLeg, TwoLinkLeg, rotation

    gx, gz = RPLeg().forward_xy(0.3, 0.2)
    assert gx < 0 and gz < 0 and math.isclose(math.atan2(-gx, -gz), 0.2)
    gx, gz = TwoLinkLeg(0.15, 0.15).forward_xy(0.2, 0.0)  # straight leg at hip angle 0.2
    assert gx < 0 and math.isclose(math.atan2(-gx, -gz), 0.2)
    forward = rotation(0.2) @ np.array([1.0, 0.0])
    assert forward[1] > 0 and math.isclose(math.atan2(forward[1], forward[0]), 0.2)
