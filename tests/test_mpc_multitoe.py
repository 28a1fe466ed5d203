"""The MPC with one force per stance toe: the biped's double stance (FA template) and the
hopper's passive spring as drift (UA template), and the closed-form linearization.

Conventions as in ``tests/test_mpc.py``: y = (p_x, p_z, phi, pdot_x, pdot_z, phidot),
Upsilon_j the toe force of the robot on the ground (lambda), the model
M_x xddot + G = -sum_j A_j^T Upsilon_j (App. D for k toes).

Tolerances (none copied from a run)
-----------------------------------
* Closed form vs CasADi: both evaluate the same few products of O(1..1e3) numbers, so they
  agree to round-off, 1e-12 relative to the largest entry.
* ZOH series vs expm: the series is exact (A_c^4 = 0); expm's Pade approximant is accurate
  to ~1e-15 relative at |A dt| << 1: 1e-12.
* QP plans: the per-solver table ``tests/solver_tolerances.py``.
* SLIP rollout (semi-implicit Euler, first order): halving dt halves the error against
  DOP853, a ratio in [1.5, 2.5].
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from solver_tolerances import TOLERANCES

import plants
from controllers import Status, make_backend
from controllers.anchoring.mpc import SLIP_WEIGHTS, MPCBackend
from controllers.anchoring.mpc_model import discretize, linearize, linearize_casadi
from controllers.conformance import check_backend, standard_case, standard_task
from controllers.interface import TemplateReference
from controllers.templates.models import rollout, slip_force
from controllers.templates.rollouts import servo_rollout, slip_rollout
from controllers.templates.servo import PassiveTemplate
from controllers.templates.state import template_state

DT = 1e-3
N = 100
RTOL_ROUNDOFF = 1e-12
FORMS = {
    "paper": {"form": "paper"},
    "fast-cone": {"form": "fast", "cone": True},
    "fast-rows": {"form": "fast", "cone": False},
}


def rel_err(x, ref):
    return float(np.abs(np.asarray(x) - ref).max() / np.abs(ref).max())


def _replan(model, state, command, **options):
    """A fresh backend's first plan (forces v (N, 2k)) for the stance of ``state``."""
    b = make_backend("mpc", horizon=N, **options)
    b.reset(model, standard_task(state.stance_legs))
    res = b.replan(0.0, state, command)
    assert res.status is Status.OK and res.fallback == "", res.fallback
    return b.plan.copy(), b


def _hopper_case():
    """The hopper in mid-stance: the spring compressed (rho = 0.26 m of rho0 = 0.3 m) and
    a pitch error, with the UA template's own SLIP reference."""
    model = plants.raibert_hopper()
    state = plants.initial_state(
        model,
        np.array([-0.04, 0.257, -0.6]),
        np.array([-1.0, 0.4, 1.0]),
        toes=np.array([[0.0, 0.0]]),
    )
    ts = template_state(model, state, -1.0, "physical")
    command = PassiveTemplate(phi_target=-1.0).stance(model, state, ts, reference=True)
    return model, state, command


# ------------------------------------------------------------- 1. model and linearization
@pytest.mark.parametrize("k", [1, 2])
def test_closed_form_linearization_equals_casadi(k):
    """(A_c, B_c) in closed form equal CasADi's Jacobians of App. D's f on random states,
    toe positions and operating forces Upsilon0, for one and two toes."""
    rng = np.random.default_rng(k)
    params = (6.0, 0.08, 9.81)
    for _ in range(20):
        y0 = rng.normal(0.0, 1.0, 6)
        toes = rng.normal(0.0, 0.3, (k, 2))
        ups0 = rng.normal(0.0, 50.0, 2 * k)
        got, ref = linearize(y0, ups0, toes, params), linearize_casadi(y0, ups0, toes, params)
        assert got.B.shape == (6, 2 * k + 1)
        for a, b in zip(got, ref):
            assert_allclose(a, b, rtol=0, atol=RTOL_ROUNDOFF * np.abs(b).max())


def test_zoh_series_equals_expm_of_the_augmented_model():
    """The finite series of the ZOH (A_c^4 = 0 at Upsilon0 != 0, module docstring of
    mpc_model) equals expm([A_c B_c; 0 0] dt) on a two-toe model."""
    import scipy.linalg

    rng = np.random.default_rng(3)
    toes = np.array([[0.2, 0.0], [-0.2, 0.01]])
    lin = linearize(rng.normal(0, 1, 6), rng.normal(0, 40.0, 4), toes, (6.0, 0.08, 9.81))
    a4 = np.linalg.matrix_power(lin.A, 4)
    assert not a4.any() and np.linalg.matrix_power(lin.A, 3).any()
    aug = np.zeros((11, 11))
    aug[:6, :6], aug[:6, 6:] = lin.A, lin.B
    e = scipy.linalg.expm(aug * DT)
    a_d, b_d = discretize(lin, DT)
    assert_allclose(a_d, e[:6, :6], rtol=0, atol=RTOL_ROUNDOFF)
    assert_allclose(b_d, e[:6, 6:], rtol=0, atol=RTOL_ROUNDOFF * np.abs(e[:6, 6:]).max())


def test_two_coincident_toes_are_the_single_toe_model():
    """Two toes at one point carry App. D's single-toe model: each toe's B columns are the
    single toe's, and a force split between them acts as their sum."""
    params = (3.0, 0.03, 9.81)
    y0 = np.array([0.05, 0.27, -0.3, -1.2, -0.3, 1.0])
    toe = np.array([0.01, 0.0])
    ups = np.array([12.0, -35.0])
    one = linearize(y0, ups, toe, params)
    two = linearize(y0, np.r_[0.25 * ups, 0.75 * ups], np.array([toe, toe]), params)
    assert_allclose(two.B[:, :2], one.B[:, :2], rtol=0, atol=0)
    assert_allclose(two.B[:, 2:4], one.B[:, :2], rtol=0, atol=0)
    assert_allclose(two.A, one.A, rtol=0, atol=RTOL_ROUNDOFF * np.abs(one.A).max())
    assert_allclose(two.B[:, 4], one.B[:, 2], rtol=0, atol=RTOL_ROUNDOFF * 50)


# ------------------------------------------------------------- 2. backend on every template
def test_mpc_passes_conformance_on_every_template():
    """The backend declares UA, CFA and FA with up to two stance legs and passes the
    conformance check on each (the FA case is the biped's double stance)."""
    caps = MPCBackend.capabilities
    assert caps.templates == {"UA", "CFA", "FA"} and caps.max_contacts == 2
    model, state, _ = standard_case("FA")
    assert len(state.stance_legs) == 2 and make_backend("mpc").supports(model, (0, 1), "FA")
    hopper = plants.raibert_hopper()
    assert make_backend("mpc").supports(hopper, (0,), "UA")
    check_backend("mpc")


@pytest.mark.parametrize("case", ["biped", "hopper"])
def test_condensed_multitoe_qp_equals_the_cvxpy_reference(case):
    """The condensed QP (every form, daqp) plans the same toe forces as the non-condensed
    cvxpy problem: the biped's two toes (4 forces per stage, the two legs' effort rows), and
    the hopper with its spring as drift and the passive shank's row W_s^T v = 0."""
    pytest.importorskip("cvxpy")
    if case == "biped":
        model, state, command = standard_case("FA")
    else:
        model, state, command = _hopper_case()
    ref, _ = _replan(model, state, command)
    cvx, _ = _replan(model, state, command, solver="cvxpy")
    assert ref.shape == (N, 2 * len(state.stance_legs))
    assert rel_err(cvx, ref) <= TOLERANCES["cvxpy"].plan_rtol
    for name, opts in FORMS.items():
        plan, _ = _replan(model, state, command, **opts)
        assert rel_err(plan, ref) <= TOLERANCES["daqp"].plan_rtol, name


def test_biped_plan_respects_both_cones_and_both_legs_limits():
    """Every stage's toe forces lie in each toe's mu_c cone and every joint effort
    W_j^T Upsilon_j within its peak (the re-plan state's geometry at stage 0 is exact)."""
    model, state, command = standard_case("FA")
    plan, b = _replan(model, state, command)
    scale = float(np.abs(plan).max())
    tol = TOLERANCES["daqp"].primal(scale)
    for j in range(2):
        fx, fz = plan[:, 2 * j], plan[:, 2 * j + 1]
        assert np.all(-fx - b.mu * fz >= -tol) and np.all(fx - b.mu * fz >= -tol)
    jac = model.leg_jacobians(state.x, state.toes)
    tau0 = np.concatenate([jac[j].T @ plan[0, 2 * j : 2 * j + 2] for j in range(2)])
    assert np.all(np.abs(tau0) <= model.effort_limits + tol)


def test_hopper_drift_is_the_spring_and_the_plan_moves_only_the_hip():
    """With the hopper's passive shank the drift at stage 0 is the spring's toe force
    (radial, k (rho0 - rho) pushing on the ground), the plan's actuated part leaves the
    shank effort zero (the equality row) and the applied efforts are the hip's alone."""
    model, state, command = _hopper_case()
    plan, b = _replan(model, state, command)
    toe = state.toes[0]
    rel = toe - state.x[:2]
    rho = float(np.hypot(*rel))
    leg = model.legs[0]
    spring = leg.stiffness * (leg.rest_length - rho) * rel / rho  # robot pushes the ground
    assert_allclose(b.drift[0], spring, rtol=0, atol=RTOL_ROUNDOFF * np.abs(spring).max())
    jac = model.leg_jacobians(state.x, state.toes)[0]
    shank = jac[:, 0] @ plan[0]
    assert abs(shank) <= TOLERANCES["daqp"].primal(float(np.abs(plan).max()))
    res = b.compute(0.0, state, command)
    assert res.tau.shape == (1,) and abs(res.tau[0]) <= model.effort_limits[0]
    assert_allclose(-res.toe_forces[0], res.u_T, rtol=0, atol=0)
    assert b.weights["passive"][0][2, 2] == SLIP_WEIGHTS["passive"][0][2]


def test_two_toe_reference_forces_carry_the_reference_without_pitch_moment():
    """u*_k on two toes sums to the reference's -m_b (a*_k + g e_z) and has no pitch moment
    about p*_k (Prop. 2's pitch-neutral split)."""
    model, state, _ = standard_case("FA")
    b = make_backend("mpc")
    b.reset(model, standard_task(state.stance_legs))
    y0 = np.concatenate((state.x, state.xdot))
    ref = servo_rollout(np.array([-0.5, 1.75]), 25.0, 0.0, 0.02, model.gravity)(y0, N, DT)
    u = b._reference_forces(ref, state.toes, np.zeros((N, 4)))
    acc = np.diff(ref[:, 3:5], axis=0) / DT
    need = -model.mass * (acc + np.array([0.0, model.gravity]))
    assert_allclose(u[:, :2] + u[:, 2:], need, rtol=0, atol=RTOL_ROUNDOFF * np.abs(need).max())
    rel = state.toes[None] - ref[:-1, None, :2]
    moment = np.sum(-rel[:, :, 1] * u[:, 0::2] + rel[:, :, 0] * u[:, 1::2], axis=1)
    assert np.abs(moment).max() <= RTOL_ROUNDOFF * np.abs(need).max()


# ------------------------------------------------------------- 3. template references
def test_servo_rollout_follows_the_velocity_servo_then_flies():
    """The FA servo's reference starts at y0, obeys pddot = k_v (v* - pdot) until the
    release at |pdot - v*| = tolerance, and is ballistic after it; phi* throughout."""
    target, k_v, tol, g = np.array([-0.5, 1.75]), 25.0, 0.02, 9.81
    y0 = np.array([0.0, 0.17, 0.1, -0.38, 1.59, 0.5])  # 0.2 m/s off v*: t_r = ln(10) / k_v
    out = servo_rollout(target, k_v, 0.0, tol, g)(y0, N, DT)
    assert_allclose(out[0, [0, 1, 3, 4]], y0[[0, 1, 3, 4]], rtol=0, atol=RTOL_ROUNDOFF)
    assert np.all(out[:, 2] == 0.0) and np.all(out[:, 5] == 0.0)
    t = np.arange(N + 1) * DT
    t_r = np.log(np.hypot(*(y0[3:5] - target)) / tol) / k_v
    servo, flight = t <= t_r, t > t_r + DT
    assert 0.8 * N * DT < t_r < N * DT - 5 * DT  # the release falls within the horizon
    # the closed form's velocity: its derivative k_v (v* - v) (central difference, O(dt^2))
    vdot = np.gradient(out[:, 3:5], DT, axis=0)
    inner = servo & (t > DT) & (t < t_r - DT)
    expected = k_v * (target - out[:, 3:5])
    assert np.abs(vdot[inner] - expected[inner]).max() <= (k_v * DT) ** 2 * np.abs(expected).max()
    assert_allclose(vdot[flight][1:-1], [[0.0, -g]] * (flight.sum() - 2), rtol=0, atol=1e-9)


def test_slip_rollout_converges_to_the_slip():
    """The UA template's reference is the SLIP (26) (DOP853 via models.rollout as the
    reference): first-order convergence of its semi-implicit Euler."""
    model = plants.raibert_hopper()
    leg = model.legs[0]
    y0 = np.array([-0.03, 0.29, -0.5, -1.0, -0.8, 0.0])
    toe = np.zeros(2)
    fn = slip_rollout(toe, leg.stiffness, leg.rest_length, model.mass, model.gravity, -1.0)
    horizon = 0.05  # within the stance
    exact = rollout(
        y0[:2],
        y0[3:5],
        np.array([0.0, horizon]),
        model.mass,
        model.gravity,
        slip_force(leg.stiffness, leg.rest_length),
    )
    errors = []
    for dt in (1e-3, 5e-4):
        out = fn(y0, round(horizon / dt), dt)
        errors.append(np.abs(out[-1, :2] - exact.r[-1]).max())
        assert np.all(out[:, 2] == -1.0)
    assert 1.5 <= errors[0] / errors[1] <= 2.5


def test_passive_template_gives_the_slip_reference_only_when_asked():
    """``stance(..., reference=True)`` carries the SLIP rollout and the rest-posture target;
    without it the command has none (the pointwise backends' path is unchanged)."""
    model, state, command = _hopper_case()
    assert isinstance(command.reference, TemplateReference)
    assert command.reference.rollout_fn is not None
    leg = model.legs[0]
    assert_allclose(command.reference.target, [0.0, leg.rest_length, -1.0, 0.0, 0.0, 0.0])
    ts = template_state(model, state, -1.0, "physical")
    assert PassiveTemplate(phi_target=-1.0).stance(model, state, ts).reference is None
