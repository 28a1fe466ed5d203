"""Anchoring physics: the virtual CoM (37), Prop. 1 decoupling, the pitch loop (17), Prop. 3.

The laws' physics are tested on robots without actuator limits (:func:`ideal`): the catalog's
limits would saturate the large random pitch demands used here. Saturation itself is tested
in ``tests/test_saturation.py``.
"""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
import scipy.linalg
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

import plants
from controllers import (
    AnchoringBackend,
    AnchoringTask,
    ControllerError,
    TemplateCommand,
    UnsupportedPairing,
    make_backend,
    virtual_com,
)
from controllers.conformance import standard_task
from controllers.templates.virtual_com import c_tilde

RNG_SEED = 20221
UNLIMITED = (math.inf, math.inf)


def ideal(robot: str, **params) -> plants.FloatingTorsoModel:
    """The catalog robot ``robot`` without actuator limits."""
    return getattr(plants, robot)(effort_limit=UNLIMITED, **params)


def random_stance(model: plants.FloatingTorsoModel, rng: np.random.Generator):
    """A non-singular stance state with toes on the ground below the hips."""
    while True:
        phi = rng.uniform(-0.8, 0.8)
        p = np.array([rng.uniform(-0.1, 0.1), rng.uniform(0.15, 0.32)])
        toes = np.array(
            [[p[0] + leg.hip_offset[0] + rng.uniform(-0.12, 0.12), 0.0] for leg in model.legs]
        )
        x = np.array([p[0], p[1], phi])
        try:
            model.joint_angles(x, toes)
        except plants.SingularConfiguration:
            continue
        xdot = rng.uniform(-1.5, 1.5, size=3)
        return plants.initial_state(model, x, xdot, toes=toes)


def toe_forces_from(model, state, tau):
    legs = list(state.stance_legs)
    sub = model.restrict(legs)
    return sub.toe_forces(state.x, state.toes[legs], tau[model.actuator_slice(legs)], state.xdot)


def acceleration_from(model, state, tau):
    legs = list(state.stance_legs)
    sub = model.restrict(legs)
    return sub.stance_acceleration(
        state.x, state.xdot, state.toes[legs], tau[model.actuator_slice(legs)]
    )


def u_phi_response(model, state, command, method="exact", order=2):
    """d rddot / d u_phi of the virtual CoM: change only the pitch gain, keep the command."""
    legs = state.stance_legs
    toes = state.toes[list(legs)]
    accs, us = [], []
    for kp in (10.0, 60.0):
        backend = make_backend("decoupled")
        backend.reset(model, standard_task(legs, pitch_gains=(kp, 1.0)))
        res = backend.compute(0.0, state, command)
        accs.append(acceleration_from(model, state, res.tau))
        us.append(res.u_phi)
    vc = virtual_com(state.x, state.xdot, toes, model.kappa, command.phi_target, method, order)
    d_acc = (accs[1] - accs[0]) / (us[1] - us[0])
    return vc.H_p @ d_acc[:2] + vc.h_phi * d_acc[2], d_acc


# ---------------------------------------------------------------------- virtual CoM (37)
@pytest.mark.parametrize("robot", ["offset_hip_monoped", "sagittal_biped"])
def test_exact_virtual_com_is_decoupled_from_u_phi(robot):
    """Lemma 1: with the exact h of (37), u_phi does not reach rddot (13).

    The u_phi response of the virtual CoM is H_p dpddot/du + h_phi dphiddot/du with the body
    accelerations from the *plant's* (11); exact h makes it vanish to round-off (1e-9 of the
    physical CoM's response, which is O(1/(m |c_phi|)))."""
    model = ideal(robot)
    rng = np.random.default_rng(RNG_SEED)
    template = "FA" if robot == "sagittal_biped" else "CFA"
    for _ in range(10):
        state = random_stance(model, rng)
        command = TemplateCommand(
            "push", rng.uniform(-1, 1), template, force=rng.uniform(-30, 60, 2)
        )
        coupling, d_acc = u_phi_response(model, state, command)
        assert np.linalg.norm(d_acc[:2]) > 1e-3  # the physical CoM does feel u_phi
        assert np.linalg.norm(coupling) <= 1e-9 * np.linalg.norm(d_acc[:2])


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_series_coupling_shrinks_like_e_to_the_K(order):
    """Lemma 2: with h_K the residual of (37) is (-e)^K / K! L^{K+1} p, so for a fixed p the
    u_phi coupling scales exactly as e^K: halving e divides it by 2^K (round-off aside)."""
    model = ideal("offset_hip_monoped")
    base = plants.initial_state(
        model, [0.04, 0.27, 0.0], [-1.0, 0.2, 0.3], toes=np.array([[0.0, 0.0]])
    )
    couplings = []
    for e in (0.4, 0.2):
        state = base._replace(x=np.array([0.04, 0.27, -1.0 + e]))
        command = TemplateCommand("push", -1.0, "CFA", force=np.array([0.0, 40.0]))
        coupling, _ = u_phi_response(model, state, command, "series", order)
        couplings.append(np.linalg.norm(coupling))
    assert couplings[0] / couplings[1] == pytest.approx(2.0**order, rel=1e-6)


@pytest.mark.parametrize("k", [1, 2])
def test_exact_map_matches_integrated_flow(k):
    """The closed form (rotation about the toe centroid) equals an RK4 integration of
    dp/ds = c~(p) over s in [0, -e] (200 steps: error ~1e-12) and satisfies (37)."""
    toes = np.array([[0.0, 0.0]]) if k == 1 else np.array([[0.2, 0.0], [-0.15, 0.03]])
    x, xdot = np.array([0.05, 0.28, -0.4]), np.array([-1.0, 0.3, 2.0])
    kappa, target = 0.01, -1.0
    exact = virtual_com(x, xdot, toes, kappa, target)
    flow = virtual_com(x, xdot, toes, kappa, target, method="flow")
    assert_allclose(exact.r, flow.r, atol=1e-12)
    # flow's H_p and h_phi are central differences (step 1e-6): error ~1e-10
    assert_allclose(exact.rdot, flow.rdot, atol=1e-8)
    residual = exact.h_phi + exact.H_p @ c_tilde(x[:2], toes, kappa)
    assert np.linalg.norm(residual) < 1e-15 + 1e-12 * np.linalg.norm(exact.h_phi)
    if k == 1:  # the CoM rotated about the toe by kappa e / |p - a|^2
        d = x[:2] - toes[0]
        angle = kappa * (x[2] - target) / (d @ d)
        assert_allclose(exact.r, plants.rotation(angle) @ d, atol=1e-15)


def test_series_converges_to_exact_and_is_identity_on_the_pitch_manifold():
    toes = np.array([[0.0, 0.0]])
    x, xdot = np.array([0.05, 0.28, -0.6]), np.array([-1.0, 0.3, 2.0])
    exact = virtual_com(x, xdot, toes, 0.01, -1.0)
    errors = [
        np.linalg.norm(virtual_com(x, xdot, toes, 0.01, -1.0, "series", k).r - exact.r)
        for k in (1, 2, 3, 4, 6)
    ]
    assert all(b < a for a, b in itertools.pairwise(errors))
    assert errors[-1] < 1e-12
    on = virtual_com(np.array([0.05, 0.28, -1.0]), xdot, toes, 0.01, -1.0)
    assert_allclose(on.r, [0.05, 0.28], atol=1e-15)  # property 2b: r = p - a on T


def continuous_closed_loop(model, backend, gains, command, y0, toes, t):
    """The closed loop with the backend evaluated at every stage (no ZOH), DOP853; ``gains``
    (k_p, k_d) of (15)."""
    backend.reset(model, standard_task(tuple(range(len(toes))), pitch_gains=gains))

    def rhs(time, y):
        state = plants.HybridState(
            time, y[:3], y[3:], (True,) * len(toes), toes, np.zeros((len(toes), 2))
        )
        tau = backend.compute(time, state, command).tau
        return np.concatenate((y[3:], model.stance_acceleration(y[:3], y[3:], toes, tau)))

    return solve_ivp(rhs, (0, t[-1]), y0, method="DOP853", t_eval=t, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------- pitch loop (17)
def closed_form_pitch(e0, edot0, kp, kd, inertia, t):
    """Solution of i eddot + kd edot + kp e = 0 (17)."""
    a = np.array([[0.0, 1.0], [-kp / inertia, -kd / inertia]])
    return np.array([scipy.linalg.expm(a * ti) @ [e0, edot0] for ti in t])[:, 0]


@pytest.mark.parametrize(
    ("backend", "robot"),
    [
        ("decoupled", "offset_hip_monoped"),
        ("decoupled", "spring_monoped"),
        ("decoupled", "raibert_hopper"),
        ("feedback_linearizing", "offset_hip_monoped"),
        ("feedback_linearizing", "spring_monoped"),
    ],
)
def test_pitch_follows_eq17_under_pinned_toes(backend, robot):
    """Continuous-time closed loop (the backend evaluated at every integrator stage, DOP853
    at rtol 1e-12): phi(t) - phi* matches the closed form of (17) to 1e-8 rad, also with a
    leg spring (the compliance term of (15) cancels its pitch moment)."""
    model = (
        ideal("offset_hip_monoped", leg_stiffness=800.0, leg_rest_length=0.32)
        if robot == "spring_monoped"
        else ideal(robot)
    )
    kp, kd = 30.0, 1.2
    phi_t = -0.7
    force = np.zeros(2) if robot == "raibert_hopper" else np.array([2.0, 35.0])
    command = TemplateCommand(
        "push", phi_t, "UA" if robot == "raibert_hopper" else "CFA", force=force
    )
    y0 = np.array([0.04, 0.28, -0.2, -0.8, -0.2, 0.5])
    t = np.linspace(0.0, 0.08, 41)
    sol = continuous_closed_loop(
        model, make_backend(backend), (kp, kd), command, y0, np.array([[0.0, 0.0]]), t
    )
    expected = closed_form_pitch(y0[2] - phi_t, y0[5], kp, kd, model.inertia, t)
    assert_allclose(sol.y[2] - phi_t, expected, atol=1e-8)


def test_without_compliance_cancellation_the_spring_disturbs_the_pitch():
    """The c_phi^T A^{dagger T} G_theta term of (15) matters when the leg has a spring off
    the CoM: dropping it leaves a pitch moment, so phiddot differs from (17) by exactly
    c_phi . f_0 / i_b."""
    model = ideal("offset_hip_monoped", leg_stiffness=800.0, leg_rest_length=0.32)
    state = random_stance(model, np.random.default_rng(3))
    command = TemplateCommand("push", -0.5, "CFA", force=np.array([0.0, 30.0]))
    out = []
    for cancel in (True, False):
        be = make_backend("decoupled", compliance_cancellation=cancel)
        be.reset(model, standard_task((0,), pitch_gains=(30.0, 1.2)))
        out.append(acceleration_from(model, state, be.compute(0.0, state, command).tau)[2])
    e, edot = state.x[2] + 0.5, state.xdot[2]
    assert out[0] == pytest.approx(-(30.0 * e + 1.2 * edot) / model.inertia, rel=1e-10)
    f0 = toe_forces_from(model, state, np.zeros(2))[0]
    c = plants.J @ (state.toes[0] - state.x[:2])
    assert out[1] - out[0] == pytest.approx(c @ f0 / model.inertia, rel=1e-9)
    assert abs(c @ f0) > 1e-3


# ---------------------------------------------------------------------- Prop. 1 structure
def test_prop1_pitch_input_makes_no_radial_toe_force():
    """c_phi^dagger u_phi is tangential at each toe: with F_T = 0 the (true) toe force of the
    decoupled efforts has no component along a - p. Prop. 3 with d != 0 does (its coupling)."""
    model = plants.offset_hip_monoped()
    rng = np.random.default_rng(7)
    command = TemplateCommand("wait", -1.0, "CFA", force=np.zeros(2))
    for _ in range(10):
        state = random_stance(model, rng)
        radial = state.toes[0] - state.x[:2]
        radial /= np.linalg.norm(radial)
        for name, coupled in (("decoupled", False), ("feedback_linearizing", True)):
            be = make_backend(name)
            be.reset(model, standard_task((0,), pitch_gains=(40.0, 2.0)))
            f = toe_forces_from(model, state, be.compute(0.0, state, command).tau)[0]
            if coupled:
                assert abs(f @ radial) > 1e-3 * np.linalg.norm(f)
            else:
                assert abs(f @ radial) <= 1e-10 * np.linalg.norm(f)


def test_decoupled_body_motion_does_not_depend_on_the_hip_offset():
    """With B = I the decoupled toe force depends only on the toe-CoM geometry and the
    command, so the closed-loop body trajectory is the same for any hip offset d.

    Continuous-time loop (integrator tolerance 1e-12): under the simulator's ZOH the held
    efforts meet a leg geometry that moves within the step, which depends on d, so there the
    trajectories agree only to O(control period)."""
    toes = np.array([[0.0, 0.0]])
    command = TemplateCommand("push", -1.0, "CFA", force=np.array([5.0, 45.0]))
    y0 = np.array([0.08, 0.27, 0.0, -1.5, -0.5, 0.0])
    t = np.linspace(0.0, 0.1, 51)
    runs = [
        continuous_closed_loop(
            ideal("offset_hip_monoped", hip_offsets=[d]),
            make_backend("decoupled"),
            (50.0, 2.45),
            command,
            y0,
            toes,
            t,
        )
        for d in [(0.1, 0.0), (-0.05, 0.03), (0.0, 0.0)]
    ]
    assert np.ptp(runs[0].y[2]) > 0.1  # the pitch really moved
    for run in runs[1:]:
        assert_allclose(run.y, runs[0].y, atol=1e-9)


def test_prop3_equals_prop1_for_a_leg_at_the_com():
    """Remark 6 / App. C: for d = 0, (42) gives Prop. 1's c_phi^dagger u_phi; for d != 0 not."""
    rng = np.random.default_rng(11)
    for d, same in (((0.0, 0.0), True), ((0.1, 0.02), False)):
        model = ideal("offset_hip_monoped", hip_offsets=[d])
        state = random_stance(model, rng)
        command = TemplateCommand("push", -0.8, "CFA", force=np.array([4.0, 50.0]))
        taus = []
        for name in ("decoupled", "feedback_linearizing"):
            be = make_backend(name)
            be.reset(model, standard_task((0,), pitch_gains=(25.0, 1.5)))
            taus.append(be.compute(0.0, state, command).tau)
        if same:
            assert_allclose(taus[1], taus[0], rtol=1e-12, atol=1e-12)
        else:
            assert np.max(np.abs(taus[1] - taus[0])) > 1e-3


@pytest.mark.parametrize("backend", ["decoupled", "feedback_linearizing", "traction_qp"])
def test_scalar_fast_path_equals_general_path(backend):
    """The one-leg scalar path computes the same efforts as the general numpy path."""
    model = plants.offset_hip_monoped()
    rng = np.random.default_rng(5)
    for _ in range(10):
        state = random_stance(model, rng)
        command = TemplateCommand("push", rng.uniform(-1, 0), "CFA", force=rng.uniform(-20, 60, 2))
        out = []
        for fast in (True, False):
            be = make_backend(backend)
            be.reset(model, standard_task((0,), pitch_gains=(30.0, 1.5)))
            be.fast = fast
            out.append(be.compute(0.0, state, command))
        assert_allclose(out[0].tau, out[1].tau, rtol=1e-9, atol=1e-9)
        assert_allclose(out[0].toe_forces, out[1].toe_forces, rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------- refusals
def test_decoupled_refuses_a_model_that_fails_prop1():
    model = plants.offset_hip_monoped(actuated=(False, True))
    be = make_backend("decoupled")
    support = be.supports(model, (0,), "UA")
    assert not support and "Prop. 1 fails" in support.reason
    be.reset(model, standard_task((0,)))
    state = plants.initial_state(model, [0.05, 0.27, 0.0], [0, 0, 0], toes=[[0.0, 0.0]])
    with pytest.raises(UnsupportedPairing, match=r"A_theta\^T c_phi in Im B"):
        be.compute(0.0, state, TemplateCommand("wait", -0.5, "UA"))


def test_pitch_target_nan_is_rejected():
    model = plants.offset_hip_monoped()
    state = plants.initial_state(model, [0.05, 0.27, 0.0], [0, 0, 0], toes=[[0.0, 0.0]])
    for name in ("decoupled", "feedback_linearizing", "traction_qp"):
        be = make_backend(name)
        be.reset(model, standard_task((0,)))
        with pytest.raises(ValueError, match="phi_target = nan"):
            be.compute(0.0, state, TemplateCommand("wait", math.nan, "CFA"))


@pytest.mark.parametrize(
    ("gains", "match"),
    [
        ((math.nan, 1.6), "pitch_gains: kp = nan N m/rad is out of range; allowed: >= 0 N m/rad"),
        ((20.0, -1.0), "pitch_gains: kd = -1 N m s/rad is out of range; allowed: >= 0 N m s/rad"),
        ((-2.0, 1.6), "pitch_gains: kp = -2 N m/rad is out of range; allowed: >= 0 N m/rad"),
        ((20.0,), "pitch_gains = (20.0,); allowed: (kp, kd)"),
    ],
)
def test_bad_pitch_gains_are_rejected_by_the_task(gains, match):
    """The pitch gains of (15) reach every pointwise backend through the task, validated
    there: the message names the field, the value and the range."""
    with pytest.raises(ControllerError, match=re.escape(match)):
        AnchoringTask((0,), 1e-3, gains)


@pytest.mark.parametrize(
    ("legs", "period", "match"),
    [
        ((), 1e-3, "legs = (); allowed: one or more leg indices >= 0"),
        ((-1,), 1e-3, "legs = (-1,); allowed: one or more leg indices >= 0"),
        ((0,), 0.0, "control_period = 0 s is out of range; allowed: > 0 s"),
    ],
)
def test_bad_task_is_rejected(legs, period, match):
    with pytest.raises(ControllerError, match=re.escape(match)):
        AnchoringTask(legs, period, (20.0, 1.6))


def test_pitch_gains_are_the_tasks():
    """The same backend instance anchors with the gains of each stance's task: (17) holds
    with the new gains after the next reset."""
    model = ideal("offset_hip_monoped")
    state = plants.initial_state(model, [0.05, 0.27, 0.2], [0, 0, 0.5], toes=[[0.0, 0.0]])
    command = TemplateCommand("wait", -0.5, "CFA", force=np.zeros(2))
    be = make_backend("decoupled")
    for kp, kd in ((20.0, 1.6), (55.0, 3.0)):
        be.reset(model, standard_task((0,), pitch_gains=(kp, kd)))
        phi_dd = acceleration_from(model, state, be.compute(0.0, state, command).tau)[2]
        assert phi_dd == pytest.approx(-(kp * 0.7 + kd * 0.5) / model.inertia, rel=1e-10)


@pytest.mark.parametrize(
    ("name", "option", "value", "match"),
    [
        ("decoupled", "compliance_cancellation", 1, "compliance_cancellation = 1; allowed"),
        ("feedback_linearizing", "compliance_cancellation", "no", "= 'no'; allowed: true"),
        ("decoupled", "kp", 20.0, "kp = 20.0: backend 'decoupled' has no option 'kp'"),
        ("decoupled", "compliance", True, "did you mean 'compliance_cancellation'?"),
    ],
)
def test_bad_pointwise_options_name_the_field(name, option, value, match):
    """Option errors name the field and the value; unknown keys (the pitch gains are no
    option: they come with the task) list the backend's options."""
    with pytest.raises(ControllerError, match=re.escape(match)):
        make_backend(name, **{option: value})


@pytest.mark.parametrize(
    ("name", "actuated", "legs", "template", "reason"),
    [
        ("decoupled", (False, True), (0,), "UA", "Prop. 1 fails: leg 0 has actuated joints"),
        ("traction_qp", (False, True), (0,), "UA", "Prop. 1 fails: leg 0 has actuated joints"),
        ("feedback_linearizing", (False, False), (0,), "UA", "Prop. 3 fails: no stance leg"),
        ("mpc", (True, True), (0, 0, 0), "FA", "mpc handles 1..2 stance legs, not 3"),
        ("decoupled", (True, True), (0, 0, 0, 0, 0), "CFA", "handles 1..4 stance legs, not 5"),
    ],
)
def test_refusals_follow_the_declared_capabilities(name, actuated, legs, template, reason):
    """``supports`` is the base class's, derived from each backend's capabilities
    (needs_prop1, needs_prop3, needs_full_actuation, templates, max_contacts), with the
    reason; the same models are accepted with both joints actuated."""
    be = make_backend(name)
    assert type(be).supports is AnchoringBackend.supports  # no backend overrides it
    model = plants.offset_hip_monoped(actuated=actuated)
    support = be.supports(model, legs, template)
    assert not support and reason in support.reason, support.reason
    assert be.supports(plants.offset_hip_monoped(), (0,), "CFA")
