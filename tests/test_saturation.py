"""Saturation of the pointwise laws (decoupled (14)-(15), feedback_linearizing (42)) under the
actuator limits of the controller's own model: the priority (template first, then the pitch
input), its report, the scalar fast path against the general path, the torque-speed line, and
that the plant never has to clip what the laws command."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import plants
from controllers import Status, TemplateCommand, make_backend
from controllers.anchoring.pointwise import saturate
from controllers.conformance import standard_task
from controllers.tolerances import SATURATION_BACKOFF
from study.scenarios import get_scenario
from tests.test_anchoring import random_stance, toe_forces_from

POINTWISE = ["decoupled", "feedback_linearizing"]
#: Limits that bind often on random stances: the catalog's, a torque-speed line on top, and
#: small peaks that the template force alone exceeds.
LIMITS = {
    "catalog": {},
    "torque_speed": {"no_load_speed": (2.0, 20.0)},
    "small": {"effort_limit": (40.0, 2.0)},
}
#: Round-off of the 2 x 2 solves on both paths, relative to the efforts [-].
PATH_RTOL = 1e-9


def bounds_of(model, state):
    """The plant's available efforts at ``state`` (its own evaluation, plants.actuators)."""
    legs = list(state.stance_legs)
    sub = model.restrict(legs)
    speeds = sub.joint_velocities(state.x, state.xdot, state.toes[legs])
    return plants.effort_bounds(sub.effort_limits, sub.no_load_speeds, speeds[sub.actuator_joints])


def both_paths(backend, model, state, command, gains=(60.0, 3.0)):
    """The backend's result on its scalar fast path and on its general path."""
    out = []
    for fast in (True, False):
        be = make_backend(backend)
        be.reset(model, standard_task((0,), pitch_gains=gains))
        be.fast = fast
        out.append(be.compute(0.0, state, command))
    return out


def commands(rng, n=20):
    """CFA commands with pitch targets far from the random stances' pitch (large u_phi) and
    template forces up to ~8 body weights."""
    for _ in range(n):
        yield TemplateCommand(
            "push", rng.uniform(-1.5, 1.5), "CFA", force=rng.uniform([-60, -20], [60, 240])
        )


# ---------------------------------------------------------------------- the rule
def test_saturate_keeps_the_template_and_scales_the_pitch_input_as_far_as_it_fits():
    """Random effort pairs: the result is inside the bounds; when the template's part fits it
    is kept whole and r is the largest scale that fits (an actuator sits on its bound unless
    r = 1); otherwise s is the largest, with no pitch input; the count is the number of
    actuators the sum exceeded."""
    rng = np.random.default_rng(1)
    for _ in range(2000):
        m = int(rng.integers(1, 5))
        upper = rng.uniform(1.0, 10.0, m)
        lower = -rng.uniform(0.0, 10.0, m)
        t, p = rng.normal(0, 6, m), rng.normal(0, 10, m)
        sat = saturate(t.tolist(), p.tolist(), lower.tolist(), upper.tolist())
        tau = np.array(sat.tau)
        total = t + p
        assert sat.exceeded == int(np.sum((total < lower) | (total > upper)))
        assert np.all(tau >= lower) and np.all(tau <= upper)
        assert 0.0 <= sat.template_scale <= 1.0 and 0.0 <= sat.pitch_scale <= 1.0
        if not sat.exceeded:
            assert_allclose(tau, total, rtol=0, atol=0)
            continue
        on_bound = np.isclose(tau, upper, rtol=1e-12, atol=1e-12) | np.isclose(
            tau, lower, rtol=1e-12, atol=1e-12
        )
        if np.all((t >= lower) & (t <= upper)):
            assert sat.template_scale == 1.0
            assert_allclose(tau, t + sat.pitch_scale * p, rtol=1e-12, atol=1e-12)
        else:
            assert sat.pitch_scale == 0.0
            assert_allclose(tau, sat.template_scale * t, rtol=1e-12, atol=1e-12)
        assert on_bound.any()  # the largest scale: something binds


# ---------------------------------------------------------------------- the backends
@pytest.mark.parametrize("limits", LIMITS)
@pytest.mark.parametrize("backend", POINTWISE)
def test_saturated_law_respects_the_limits_and_reports_them(backend, limits):
    """With the limits on, every effort is inside the plant's own region (so the plant would
    not clip it), the count is the number of actuators the unlimited law exceeds, the
    template's radial toe force (decoupled: exactly F_T . e, Prop. 1) is kept whenever the
    template's efforts fit, and the pitch moment is the scaled u_phi (-r u_phi, (16))."""
    model = plants.offset_hip_monoped(**LIMITS[limits])
    ideal = plants.offset_hip_monoped(
        effort_limit=(math.inf, math.inf), no_load_speed=model.legs[0].no_load_speed
    )
    rng = np.random.default_rng(7)
    seen = {"pitch": 0, "template": 0}
    for command in commands(rng, 40):
        state = random_stance(model, rng)
        out = []
        for m in (model, ideal):
            be = make_backend(backend)
            be.reset(m, standard_task((0,), pitch_gains=(60.0, 3.0)))
            out.append(be.compute(0.0, state, command))
        res, free = out
        lower, upper = bounds_of(model, state)
        assert np.all(res.tau >= lower) and np.all(res.tau <= upper)  # the plant's region
        scale = 1.0 - SATURATION_BACKOFF  # the laws' region
        exceeded = int(np.sum((free.tau < scale * lower) | (free.tau > scale * upper)))
        assert res.extras["saturated"] == exceeded
        if not exceeded:
            assert res.status is Status.OK and res.fallback == ""
            assert_allclose(res.tau, free.tau, rtol=0, atol=0)
            continue
        assert res.status is Status.INFEASIBLE and "over their limits" in res.fallback
        r, s = res.extras["pitch_scale"], res.extras["template_scale"]
        assert res.u_phi == pytest.approx(r * free.u_phi, rel=1e-12, abs=1e-12)
        f = toe_forces_from(model, state, res.tau)[0]
        arm = state.toes[0] - state.x[:2]
        assert arm[0] * f[1] - arm[1] * f[0] == pytest.approx(-res.u_phi, abs=1e-9)  # (16)
        if s == 1.0:
            seen["pitch"] += 1
            if backend == "decoupled":
                e = -arm / np.linalg.norm(arm)
                assert f @ e == pytest.approx(command.force @ e, rel=1e-9, abs=1e-9)
        else:
            seen["template"] += 1
            assert r == 0.0
    assert seen["pitch"] > 0  # the cases exercise the rule's first branch
    if limits == "small":
        assert seen["template"] > 0  # ... and its second


@pytest.mark.parametrize("limits", LIMITS)
@pytest.mark.parametrize("backend", POINTWISE)
def test_scalar_fast_path_equals_general_path_under_limits(backend, limits):
    """The one-leg scalar path saturates exactly like the general numpy path: the same
    efforts, toe forces, applied inputs, status and report."""
    model = plants.offset_hip_monoped(**LIMITS[limits])
    rng = np.random.default_rng(5)
    saturated = 0
    for command in commands(rng):
        state = random_stance(model, rng)
        a, b = both_paths(backend, model, state, command)
        for name in ("tau", "toe_forces", "u_T"):
            assert_allclose(getattr(a, name), getattr(b, name), rtol=PATH_RTOL, atol=PATH_RTOL)
        assert a.u_phi == pytest.approx(b.u_phi, rel=PATH_RTOL, abs=PATH_RTOL)
        assert a.status is b.status and a.extras["saturated"] == b.extras["saturated"]
        for key in ("template_scale", "pitch_scale"):
            assert a.extras[key] == pytest.approx(b.extras[key], rel=PATH_RTOL, abs=PATH_RTOL)
        saturated += a.extras["saturated"] > 0
    assert saturated > 0


def test_hip_only_hopper_scales_its_pitch_input():
    """The hopper's one actuator is the hip (UA, no template input): a pitch demand beyond
    the 12 N m hip is scaled to the peak (minus the backoff), on both paths."""
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.28, 0.0], [0.0, 0.0, 0.0], toes=[[0.0, 0.0]])
    peak = model.legs[0].effort_limit[1]
    kp = 60.0
    u_phi = kp * (0.0 - (-1.0))  # (15) at rest, e = 1 rad: 60 N m, the hip torque with d = 0
    for res in both_paths("decoupled", model, state, TemplateCommand("passive", -1.0, "UA")):
        assert res.extras["saturated"] == 1 and res.extras["template_scale"] == 1.0
        assert abs(res.tau[0]) == pytest.approx(peak * (1 - SATURATION_BACKOFF), rel=1e-12)
        assert res.extras["pitch_scale"] == pytest.approx(abs(res.tau[0]) / u_phi, rel=1e-12)


@pytest.mark.parametrize("backend", POINTWISE)
def test_the_plant_never_clips_a_saturated_paper_leap(backend):
    """The paper's (30)-(34) leap asks for far more than the monoped's actuators (a servo
    step of hundreds of N at the wait -> push switch, a 50 N m pitch demand at touchdown):
    the laws saturate it themselves, so the plant applies exactly what they command."""
    run = get_scenario("monoped_leap").run(backend=backend, variant="paper")
    tr = run.trajectory
    stance = tr.contact[:, 0]
    assert np.nansum(tr.diagnostics["saturated"][stance] > 0) > 0
    assert not tr.saturated.any()
