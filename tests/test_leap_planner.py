"""The limit-aware push plan of the improved leap (controllers.templates.leap_planner): its
prediction against an independent integration, its profiles, its limits, its refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

import plants
from controllers.errors import ControllerError
from controllers.templates.leap_planner import (
    FEASIBILITY_TOL,
    TARGET_TOL,
    PushTask,
    bernstein,
    plan_push,
)

#: Fig. 4's touchdown: (-1.5, -0.5) m/s, level body (e = 1 rad from phi* = -1), toe 0.35 rad
#: ahead of the CoM at 0.3 m.
ANGLE, LENGTH, V_TD = 0.35, 0.3, np.array([-1.5, -0.5])
TARGET = np.array([-2.0, 2.0])


def touchdown_state(e0: float = 1.0, edot0: float = 0.0) -> np.ndarray:
    """(rho, rhodot, psi, ell, e, edot) of the physical CoM about the toe at touchdown."""
    psi = math.atan2(math.cos(ANGLE), math.sin(ANGLE))
    er = np.array([math.cos(psi), math.sin(psi)])
    ell = LENGTH * (er[0] * V_TD[1] - er[1] * V_TD[0]) + 0.01 * edot0
    return np.array([LENGTH, V_TD @ er, psi, ell, e0, edot0])


def task(model=None, **margins) -> PushTask:
    options = {"effort_margin": 0.1, "friction_margin": 0.1, **margins}
    return PushTask.from_model(
        model or plants.offset_hip_monoped(),
        0,
        phi_target=-1.0,
        rho_liftoff=0.4,
        target_velocity=TARGET,
        **options,
    )


def integrate(plan, s0, t):
    """The reduced dynamics (module docstring of the planner) under the plan's profiles,
    DOP853 at rtol 1e-12, from s0 to time t; returns (rho, rhodot, psi, ell)."""
    g, kappa, m = 9.81, 0.01, 3.0

    def rhs(time, x):
        rho, rhodot, psi, ell = x
        psidot = (ell - kappa * plan.pitch(time)[1]) / rho**2
        return [
            rhodot,
            rho * psidot**2 - g * math.sin(psi) + plan.force(time) / m,
            psidot,
            -g * rho * math.cos(psi),
        ]

    return solve_ivp(rhs, (0.0, t), s0[:4], method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]


def test_plan_meets_the_paper_task_and_its_rk4_prediction_holds():
    """The Fig. 4 plan converges (residual < TARGET_TOL, no violation), and a DOP853
    integration of the same reduced dynamics under the planned profiles lands on the target
    too: the plan's 20-step RK4 errs by O((T / 20)^4) of the profiles' fourth derivative,
    ~1e-7 here, far below the 1e-5 [m, m/s] asserted."""
    s0 = touchdown_state()
    plan = plan_push(s0, task())
    assert plan.converged and plan.residual < TARGET_TOL and plan.violation <= FEASIBILITY_TOL
    t_end = plan.duration * (1 - 1e-12)  # pitch() is 0 from T on
    rho, rhodot, psi, ell = integrate(plan, s0, t_end)
    psidot = (ell - 0.01 * plan.pitch(t_end)[1]) / rho**2
    c, s = math.cos(psi), math.sin(psi)
    velocity = [rhodot * c - rho * psidot * s, rhodot * s + rho * psidot * c]
    assert rho == pytest.approx(0.4, abs=1e-5)
    assert_allclose(velocity, TARGET, atol=1e-5)


def test_profiles_start_at_the_state_and_end_on_the_pitch_target():
    """e(0) = e_0, edot(0) = edot_0 (the pitch plan starts where the body is) and e(T) = 0;
    the force profile is u_c >= 0 (Bernstein points in the allowed range)."""
    e0, edot0 = 0.8, -1.5
    plan = plan_push(touchdown_state(e0, edot0), task())
    e, edot, _ = plan.pitch(0.0)
    assert e == pytest.approx(e0, abs=1e-15) and edot == pytest.approx(edot0, rel=1e-12)
    assert bernstein(plan.pitch_points, 1.0) == 0.0
    assert min(plan.force_points) >= 0.0


def test_plan_respects_the_limits_with_its_margins():
    """Peaks within (1 - margin) of the catalog's 150 N / 12 N m, the toe force in the mu_ctrl
    cone with f_z >= 0, at every node (to the feasibility tolerance); a tighter margin moves
    the binding hip torque with it."""
    model = plants.offset_hip_monoped()
    peaks = model.effort_limits
    for margin in (0.1, 0.2):
        plan = plan_push(touchdown_state(), task(model, effort_margin=margin))
        assert plan.converged
        keep = (1 - margin) * peaks * (1 + FEASIBILITY_TOL)
        assert plan.peak_efforts[0] <= keep[0] and plan.peak_efforts[1] <= keep[1]
        assert plan.min_friction_margin >= -FEASIBILITY_TOL * model.mass * model.gravity
        assert plan.min_normal_force > 0
        assert plan.peak_efforts[1] == pytest.approx((1 - margin) * peaks[1], rel=1e-6)


def test_continuation_is_the_rest_of_the_plan():
    """A re-plan's warm start is the same profiles on [t, T] (de Casteljau): exact."""
    plan = plan_push(touchdown_state(), task())
    t = 0.3 * plan.duration
    z = plan.continuation(t, 3.0 * 9.81)
    rest = z[0]
    assert rest == pytest.approx(plan.duration - t, rel=1e-12)
    force = z[1 : 1 + len(plan.force_points)] * 3.0 * 9.81
    for s in np.linspace(0.0, 1.0, 7):
        assert bernstein(force, s) == pytest.approx(plan.force(t + s * rest), rel=1e-12)


def test_sampled_profiles_equal_the_scalar_ones():
    """PushPlan.sample (numpy, all stages at once) gives the values of force, pitch and
    radial_speed, before, inside and past the plan (held / zero after its end)."""
    plan = plan_push(touchdown_state(), task())
    times = np.r_[np.linspace(-0.01, 1.2 * plan.duration, 301), plan.duration]
    got = plan.sample(times)
    for k, t in enumerate(times):
        e, edot, _ = plan.pitch(float(t))
        assert got.force[k] == pytest.approx(plan.force(float(t)), rel=1e-12, abs=1e-12)
        assert got.e[k] == pytest.approx(e, rel=1e-12, abs=1e-14)
        assert got.edot[k] == pytest.approx(edot, rel=1e-12, abs=1e-13)
        assert got.radial_speed[k] == pytest.approx(plan.radial_speed(float(t)), rel=1e-12)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"kinematics": plants.TwoLinkLeg(0.2, 0.2)}, "plans the efforts of an RP leg"),
        ({"actuated": (False, True)}, "with both joints actuated"),
        ({"leg_stiffness": 800.0}, "without spring or damping"),
    ],
)
def test_task_refuses_legs_the_reduced_dynamics_do_not_describe(params, match):
    with pytest.raises(ControllerError, match=match):
        task(plants.offset_hip_monoped(**params))


def test_the_loop_evaluates_the_planned_profiles():
    """The loop's Horner evaluation equals the planner's Bernstein definition (to
    round-off), and edot, eddot are the time derivatives of e (central differences with a
    1e-6 s step: error ~1e-12 s^2 times the third derivative, far below 1e-6)."""
    plan = plan_push(touchdown_state(0.8, -1.5), task())
    step = 1e-6
    for s in np.linspace(0.05, 0.95, 7):
        t = s * plan.duration
        assert plan.force(t) == pytest.approx(bernstein(plan.force_points, s), rel=1e-12)
        e, edot, eddot = plan.pitch(t)
        assert e == pytest.approx(bernstein(plan.pitch_points, s), rel=1e-12, abs=1e-12)
        (e_lo, edot_lo, _), (e_hi, edot_hi, _) = plan.pitch(t - step), plan.pitch(t + step)
        assert edot == pytest.approx((e_hi - e_lo) / (2 * step), rel=1e-6, abs=1e-6)
        assert eddot == pytest.approx((edot_hi - edot_lo) / (2 * step), rel=1e-6, abs=1e-6)
