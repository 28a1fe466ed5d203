"""The compiled paths (plants.kernels, controllers.anchoring.kernels) equal the Python ones.

Both evaluate the same formulas in double precision in (nearly) the same order, so they
differ by round-off: a few ulps of the largest intermediate, amplified by the conditioning of
the 2 x 2 leg solves (|det D g| >= ~0.05 m here). STEP_RTOL = 1e-12 of the value's scale
leaves three orders of magnitude above that. A whole trial integrates 10^3 steps of a stable
closed loop in which the step-to-step differences of 1e-15 relative can at most grow with
the loop's sensitivity over 0.5 s: TRIAL_ATOL = 1e-10 [m, rad and per s].
"""

from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

import plants
from controllers import AnchoringTask, TemplateCommand, make_backend
from plants import kernels
from study.scenarios import get_scenario

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason=kernels.NOTE)

STEP_RTOL = 1e-12
TRIAL_ATOL = 1e-10
RNG_SEED = 1302
SAMPLES = 200
ROBOTS = ("offset_hip_monoped", "raibert_hopper", "sagittal_biped")
#: Stance leg sets of each catalog robot: one leg and (the biped) two.
STANCES = {
    "offset_hip_monoped": ((0,),),
    "raibert_hopper": ((0,),),
    "sagittal_biped": ((0,), (1,), (0, 1)),
}
CASES = [(robot, legs) for robot in ROBOTS for legs in STANCES[robot]]


@contextmanager
def switch(flag: bool) -> Iterator[None]:
    """The compiled switch set to ``flag`` inside the block."""
    previous = kernels.use_compiled(flag)
    try:
        yield
    finally:
        kernels.use_compiled(previous)


def close(got, want, what: str) -> None:
    """Equal to STEP_RTOL of the larger of the value's scale and 1."""
    want = np.asarray(want, dtype=float)
    scale = max(1.0, float(np.max(np.abs(want)))) if want.size else 1.0
    assert_allclose(got, want, rtol=STEP_RTOL, atol=STEP_RTOL * scale, err_msg=what)


def robot(name: str, rng: np.random.Generator) -> plants.FloatingTorsoModel:
    """The catalog robot with random springs and dampers (the compiled stance dynamics
    must carry G_theta and C theta_dot too) and, half the time, a finite torque-speed line."""
    no_load = (3.0, 20.0) if rng.random() < 0.5 else (math.inf, math.inf)
    return getattr(plants, name)(
        leg_stiffness=float(rng.choice([0.0, rng.uniform(500.0, 3000.0)])),
        joint_damping=tuple(rng.uniform(0.0, 2.0, 2)) if rng.random() < 0.5 else (0.0, 0.0),
        no_load_speed=no_load,
    )


def random_state(model, legs, rng) -> plants.HybridState:
    """A non-singular stance of ``legs``, toes on the ground near the hips."""
    while True:
        x = np.array([rng.uniform(-0.1, 0.1), rng.uniform(0.15, 0.32), rng.uniform(-0.6, 0.6)])
        toes = np.array(
            [[x[0] + leg.hip_offset[0] + rng.uniform(-0.15, 0.15), 0.0] for leg in model.legs]
        )
        contact = tuple(j in legs for j in range(model.k))
        try:
            model.restrict(legs).joint_angles(x, toes[list(legs)])
        except plants.SingularConfiguration:
            continue
        return plants.initial_state(model, x, rng.uniform(-2.0, 2.0, 3), toes=toes, contact=contact)


@pytest.mark.parametrize(("name", "legs"), CASES)
def test_stance_kernel_equals_python(name, legs):
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(SAMPLES // 4):
        model = robot(name, rng)
        sub = model.restrict(legs)
        state = random_state(model, legs, rng)
        toes = state.toes[list(legs)]
        tau = rng.uniform(-30.0, 30.0, sub.m)
        want = sub.solve_stance_python(state.x, state.xdot, toes, tau)
        with switch(True):
            got = sub.solve_stance(state.x, state.xdot, toes, tau)
        for field in want._fields:
            close(getattr(got, field), getattr(want, field), field)


@pytest.mark.parametrize(("name", "legs"), CASES)
def test_rk4_kernel_equals_python(name, legs):
    """One RK4 step (:class:`plants.modes.Mode`) and the solution at its end."""
    from plants.modes import Mode, ModeSpec
    from plants.simulator import SimulationOptions

    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(SAMPLES // 4):
        model = robot(name, rng)
        state = random_state(model, legs, rng)
        tau = rng.uniform(-30.0, 30.0, model.m)
        modes = {}
        for flag in (False, True):
            with switch(flag):
                spec = ModeSpec.build(model, state.contact, unilateral=True)
                modes[flag] = Mode(
                    spec, model, SimulationOptions(), state.toes, state.flight_joints, tau
                )
        assert modes[False].kernel is None and modes[True].kernel is not None
        y = np.concatenate((state.x, state.xdot))
        y_ref, sol_ref = modes[False].step(y, 1e-3)
        y_got, sol_got = modes[True].step(y, 1e-3)
        close(y_got, y_ref, "y")
        close(modes[True].rk4(y, 1e-3), y_ref, "rk4")
        for field in sol_ref._fields:
            close(getattr(sol_got, field), getattr(sol_ref, field), field)


def test_kernel_singular_leg_raises_like_python():
    """A leg at its singularity: the kernel defers, the reference raises the same error."""
    model = plants.offset_hip_monoped()
    d = model.legs[0].hip_offset
    x = np.array([0.0, 0.3, 0.0])
    toes = np.array([[x[0] + d[0], x[1] + d[1]]])  # the toe at the hip
    with switch(True), pytest.raises(plants.SingularConfiguration, match="shank length"):
        model.solve_stance(x, np.zeros(3), toes, np.zeros(2))


def command(rng, template: str) -> TemplateCommand:
    force = rng.uniform([-80.0, 0.0], [80.0, 250.0])
    return TemplateCommand("push", float(rng.uniform(-0.3, 0.3)), template, force=force)  # type: ignore[arg-type]


@pytest.mark.parametrize("backend", ["decoupled", "feedback_linearizing"])
@pytest.mark.parametrize(("name", "legs"), CASES)
def test_pointwise_kernel_equals_python(backend, name, legs):
    """Efforts, u_phi, u_T, toe forces, status and saturation report of one step, on random
    robots (springs, dampers, torque-speed lines), states and template forces; large gains
    saturate a share of the steps."""
    rng = np.random.default_rng(RNG_SEED + 2)
    compiled_steps = 0
    for _ in range(SAMPLES // 4):
        model = robot(name, rng)
        state = random_state(model, legs, rng)
        task = AnchoringTask(legs, 1e-3, tuple(rng.uniform([0.0, 0.0], [400.0, 20.0])))
        template = "UA" if model.m < model.n else "CFA" if len(legs) == 1 else "FA"
        cmd = command(rng, template)
        results = {}
        for flag in (False, True):
            with switch(flag):
                b = make_backend(backend)
                b.reset(model, task)
                assert b.compiled is flag
                try:
                    results[flag] = b.compute(state.t, state, cmd)
                except Exception as err:  # the same error both ways
                    results[flag] = type(err).__name__ + str(err)
        want = results[False]
        if isinstance(want, str):
            assert results[True] == want
            continue
        got = b._compute_compiled(0.0, state, cmd)  # the kernel itself, no deferral
        assert got is not None
        compiled_steps += 1
        assert (got.status, got.fallback) == (want.status, want.fallback)
        assert got.extras.keys() == want.extras.keys()
        close([got.extras[k] for k in want.extras], [want.extras[k] for k in want.extras], "ex")
        close(got.tau, want.tau, "tau")
        close(got.u_phi, want.u_phi, "u_phi")
        close(got.u_T, want.u_T, "u_T")
        close(got.toe_forces, want.toe_forces, "toe_forces")
    assert compiled_steps >= SAMPLES // 8


@pytest.mark.parametrize("name", ["offset_hip_monoped", "sagittal_biped"])
def test_traction_qp_build_kernel_equals_python(name):
    """The one-leg traction QP's problem data (f, A) and its step, compiled vs Python."""
    pytest.importorskip("daqp")
    rng = np.random.default_rng(RNG_SEED + 3)
    for _ in range(SAMPLES // 4):
        model = getattr(plants, name)(no_load_speed=(3.0, 20.0))
        state = random_state(model, (0,), rng)
        task = AnchoringTask((0,), 1e-3, tuple(rng.uniform([0.0, 0.0], [400.0, 20.0])))
        cmd = command(rng, "CFA")
        backends = {}
        for flag in (False, True):
            with switch(flag):
                b = make_backend("traction_qp", solver="daqp")
                b.reset(model, task)
                assert b.compiled_build is flag
                backends[flag] = (b, b.compute(state.t, state, cmd))
        (ref, want), (fast, got) = backends[False], backends[True]
        close(fast.f, ref.f, "f")
        close(fast.A, ref.A, "A")
        assert fast._build_compiled(state, cmd) is not None  # the kernel, no deferral
        assert (got.status, got.fallback) == (want.status, want.fallback)
        close(got.tau, want.tau, "tau")
        close(got.toe_forces, want.toe_forces, "toe_forces")


def test_pointwise_kernel_defers_on_bad_input():
    """A non-finite target goes to the reference path, which names it."""
    model = plants.offset_hip_monoped()
    state = random_state(model, (0,), np.random.default_rng(RNG_SEED))
    with switch(True):
        b = make_backend("decoupled")
        b.reset(model, AnchoringTask((0,), 1e-3, (100.0, 5.0)))
        bad = TemplateCommand("push", math.nan, "CFA", force=np.array([0.0, 100.0]))
        with pytest.raises(Exception, match="phi_target = nan"):
            b.compute(0.0, state, bad)


@pytest.mark.parametrize(
    ("scenario", "backend"),
    [
        ("monoped_leap", "decoupled"),
        ("monoped_leap", "feedback_linearizing"),
        ("hopper_slip", "decoupled"),
        ("biped_leap", "decoupled"),
    ],
)
def test_whole_trial_compiled_equals_python(scenario, backend):
    """The scenario's default trial; the hopper's on pinned toes (on unilateral ones its
    default touchdown slips at once, the scenario's point, and there is no trial to compare)."""
    spec = get_scenario(scenario)
    config = spec.default_config()
    if scenario == "hopper_slip":
        config = replace(config, contact_model="pinned")
    runs = {}
    for flag in (False, True):
        with switch(flag):
            runs[flag] = spec.run(config, backend=backend).trajectory
    want, got = runs[False], runs[True]
    assert [e.name for e in got.events] == [e.name for e in want.events]
    assert got.t.shape == want.t.shape and want.t.size > 100
    assert_allclose(got.x, want.x, rtol=0, atol=TRIAL_ATOL)
    assert_allclose(got.xdot, want.xdot, rtol=0, atol=TRIAL_ATOL)
    force_scale = max(1.0, float(np.abs(want.toe_forces).max()))
    assert_allclose(got.toe_forces, want.toe_forces, rtol=0, atol=TRIAL_ATOL * force_scale)


def test_switch_off_by_environment():
    """ANCHORING_COMPILED=0 selects the Python paths and says so in the note."""
    code = "from plants import kernels; print(kernels.compiled(), kernels.NOTE)"
    env = {**os.environ, "ANCHORING_COMPILED": "0"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout
    assert out.startswith("False") and "ANCHORING_COMPILED=0" in out


def test_use_compiled_returns_previous_setting():
    with switch(False):
        assert not kernels.compiled()
        assert kernels.use_compiled(True) is False
        assert kernels.compiled()


def test_fa_servo_scale_kernel_equals_python():
    """The FA servo's per-step scale, compiled vs Python, on random biped double stances
    with torque-speed lines and random template forces (both branches of the rows)."""
    from controllers.templates.servo import FAServo

    rng = np.random.default_rng(RNG_SEED + 4)
    for _ in range(SAMPLES):
        model = plants.sagittal_biped(no_load_speed=(3.0, 20.0))
        state = random_state(model, (0, 1), rng)
        servo = FAServo(target_velocity=(-0.5, 1.75), pitch_gains=(300.0, 10.0))
        with switch(True):
            servo.touchdown(model, state, None)  # type: ignore[arg-type]
        assert servo._compiled
        support = np.array([0.0, model.mass * model.gravity])
        push = rng.uniform(-400.0, 400.0, 2)
        got = servo.servo_scale(state, support, push)
        want = servo.servo_scale_python(state, support, push)
        assert abs(got - want) <= STEP_RTOL


def test_the_leap_rollout_kernel_equals_its_python_reference():
    """ImprovedLeap's rollout (the MPC's reference every re-plan): the compiled loop and
    the Python one give the same horizon to round-off, in the wait and past the switch."""
    from test_leap_planner import task, touchdown_state

    from controllers.templates.leap_kernel import rollout_kernel, rollout_python
    from controllers.templates.leap_planner import plan_push

    plan = plan_push(touchdown_state(), task())
    for t0 in (0.0, 0.6 * plan.duration):
        times = t0 + 1e-3 * np.arange(101)
        profiles = np.array(plan.sample(times))[[1, 2, 0, 3]]
        state = np.array([0.35, 1.9, -0.4, 0.5])
        params = np.array([0.0, 0.0, 0.01, 9.81, 3.0, -1.0, 30.0, 0.4, plan.switch_time])
        got, ref = np.empty((101, 6)), np.empty((101, 6))
        rollout_kernel(state, params, times, profiles, 1e-3, got)
        rollout_python(state, params, times, profiles, 1e-3, ref)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_the_benchmarks_first_calls_run_every_kernel():
    """``bench``'s JIT timing calls each kernel once on loop-shaped arguments (in a fresh
    process there; here in this one): every kernel runs, none reads past its inputs."""
    from study.bench_compiled import first_calls

    times = first_calls()
    assert {"plants.stance_kernel", "templates.servo_scale_kernel"} <= set(times)
    assert all(t >= 0 for t in times.values())


#: Diagnostics that are wall times (differ from run to run, not compared).
TIMES = ("build_time_s", "solve_time_s", "backend_time_s", "controller_time_s")
#: The control steps of the fused path (:mod:`controllers.fused`): the scenario, its
#: variant, the backends with their options; a trial of each is compared.
FUSED_CASES = [
    ("monoped_leap", "improved", "decoupled", {}),
    ("monoped_leap", "improved", "feedback_linearizing", {}),
    ("monoped_leap", "improved", "traction_qp", {"solver": "daqp"}),
    ("monoped_leap", "paper", "decoupled", {}),
    ("monoped_leap", "paper_alpha", "feedback_linearizing", {}),
    ("monoped_leap", "paper_alpha", "traction_qp", {"solver": "daqp"}),
    ("biped_leap", None, "decoupled", {}),
    ("biped_leap", None, "feedback_linearizing", {}),
]


def close_diagnostics(got, want, what: str) -> None:
    """The same keys, and every value but the wall times equal to STEP_RTOL."""
    assert got.keys() == want.keys(), what
    for key in want.keys() - set(TIMES):
        close(got[key], want[key], f"{what}: {key}")


def recorded_stance(scenario: str, variant: str):
    """The controller's model and the stance states of the scenario's decoupled trial."""
    spec = get_scenario(scenario)
    run = spec.run(backend="decoupled", variant=variant)
    tr = run.trajectory
    states = [
        plants.HybridState(t, x, xd, tuple(c), toes, np.zeros_like(toes))
        for t, x, xd, c, toes in zip(tr.t, tr.x, tr.xdot, tr.contact, tr.toes)
        if c.any()
    ]
    return run.controller_model, states


@pytest.mark.parametrize(("scenario", "variant", "backend", "options"), FUSED_CASES)
def test_fused_step_equals_the_composed_python_path(scenario, variant, backend, options):
    """Replaying a recorded stance: the fused step (compiled switch on) and the composed
    Python path (off) give the same efforts, release and diagnostics at every step, and the
    fused kernel ran every step after touchdown (no deferral)."""
    if backend == "traction_qp":
        pytest.importorskip("daqp")
    spec = get_scenario(scenario)
    cfg = spec.default_config()
    model, states = recorded_stance(scenario, variant)
    stacks = {}
    for flag in (False, True):
        stacks[flag] = spec.control_stack(cfg, spec.variant(variant), model, backend, options)
    for i, state in enumerate(states):
        with switch(False):  # components read the switch at reset and touchdown
            want = stacks[False](state)
        with switch(True):
            got = stacks[True](state)
        assert stacks[False].fused_step is None
        assert stacks[True].fused_step is not None, i  # set at touchdown, no deferral
        close(got.tau, want.tau, f"tau at step {i}")
        assert got.release == want.release, i
        close_diagnostics(got.diagnostics, want.diagnostics, f"step {i}")
    flight = states[-1]._replace(contact=(False,) * len(states[-1].contact))
    for stack in stacks.values():
        stack(flight)  # the stance ends: the fused step's memory back onto the template
    for name in ("pushing", "final", "alpha_f", "t_prev"):
        if hasattr(stacks[False].template, name):
            assert getattr(stacks[True].template, name) == getattr(stacks[False].template, name)


@pytest.mark.parametrize(("scenario", "variant", "backend", "options"), FUSED_CASES)
def test_fused_whole_trial_equals_the_composed_python_path(scenario, variant, backend, options):
    """A whole closed-loop trial with the fused step equals the Python trial: the same events,
    the states and every logged diagnostic but the wall times to STEP_RTOL of their scale
    (the fused step evaluates the composed path's formulas in its order, so the trials
    differ by round-off that the stable loop does not grow: ~1e-15 here, far inside
    TRIAL_ATOL)."""
    if backend == "traction_qp":
        pytest.importorskip("daqp")
    spec = get_scenario(scenario)
    runs = {}
    for flag in (False, True):
        with switch(flag):
            runs[flag] = spec.run(backend=backend, variant=variant, backend_options=options)
    want, got = runs[False].trajectory, runs[True].trajectory
    assert [e.name for e in got.events] == [e.name for e in want.events]
    close(got.x, want.x, "x")
    close(got.xdot, want.xdot, "xdot")
    assert got.diagnostics.keys() == want.diagnostics.keys()
    for key in want.diagnostics.keys() - set(TIMES):
        w = np.asarray(want.diagnostics[key], dtype=float)
        scale = max(1.0, float(np.nanmax(np.abs(w)))) if np.isfinite(w).any() else 1.0
        assert_allclose(got.diagnostics[key], w, rtol=0, atol=STEP_RTOL * scale, err_msg=key)


def _non_finite(model, state):
    return state._replace(x=np.array([math.nan, *state.x[1:]])), plants.ParameterError


def _singular(model, state):
    """The toe at the hip: the leg's kinematic singularity (the backend's part defers after
    the template's ran)."""
    c, s = math.cos(state.x[2]), math.sin(state.x[2])
    dx, dz = model.legs[0].hip_offset
    hip = state.x[:2] + np.array([c * dx - s * dz, s * dx + c * dz])
    return state._replace(toes=hip.reshape(1, 2)), plants.SingularConfiguration


def stacks_into_the_stance(fraction: float):
    """The improved monoped leap's decoupled stacks on the Python path (False) and the
    compiled one (True), run through the first ``fraction`` of a recorded stance; returns
    (model, states, stacks, index of the next state)."""
    spec = get_scenario("monoped_leap")
    cfg = spec.default_config()
    model, states = recorded_stance("monoped_leap", "improved")
    stacks = {
        flag: spec.control_stack(cfg, spec.variant("improved"), model, "decoupled", {})
        for flag in (False, True)
    }
    late = int(fraction * len(states))
    for state in states[:late]:
        for flag, stack in stacks.items():
            with switch(flag):  # components read the switch at reset and touchdown
                stack(state)
    return model, states, stacks, late


@pytest.mark.parametrize("spoil", [_non_finite, _singular])
def test_fused_step_defers_to_the_composed_path_with_the_same_error(spoil):
    """A bad state late in the stance: the fused kernel defers (its template memory left as
    before the step), the composed path raises what the Python path raises, and the stance
    goes on on the composed path, equal to Python."""
    model, states, stacks, late = stacks_into_the_stance(0.75)  # pushing
    assert stacks[False].fused_step is None and stacks[True].fused_step is not None
    bad, error = spoil(model, states[late])
    errors = {}
    for flag, stack in stacks.items():
        with pytest.raises(error) as err:
            stack(bad)
        errors[flag] = str(err.value)
    assert errors[True] == errors[False]
    assert stacks[True].fused_step is None
    memory = [(s.template.pushing, s.template.final) for s in stacks.values()]  # type: ignore[attr-defined]
    assert memory[0] == memory[1]
    for state in states[late + 1 :]:
        want, got = stacks[False](state), stacks[True](state)
        close(got.tau, want.tau, f"tau at {state.t}")
        close_diagnostics(got.diagnostics, want.diagnostics, f"t = {state.t}")


def test_a_kernel_that_raises_leaves_the_template_memory_as_before_the_step(monkeypatch):
    """The fused kernel raises after advancing the template's memory (as numba's checks
    could): the step is the composed path's from the memory before it, equal to Python."""
    import controllers.fused as fused

    _, states, stacks, late = stacks_into_the_stance(0.5)
    step = stacks[True].fused_step
    assert step is not None
    start = step._template_slice.start
    before = step.params[start : start + 2].copy()

    def advance_then_raise(params, *args):
        params[start : start + 2] = 1.0 - params[start : start + 2]  # flip the push flags
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(fused, "fused_step", advance_then_raise)
    got, want = stacks[True](states[late]), stacks[False](states[late])
    assert_allclose(step.params[start : start + 2], before, rtol=0, atol=0)
    close(got.tau, want.tau, "tau of the deferred step")
    memory = [(s.template.pushing, s.template.final) for s in stacks.values()]  # type: ignore[attr-defined]
    assert memory[0] == memory[1]


def test_the_fused_step_needs_both_parts():
    """A template or a backend without a part keeps the composed path (the wait/push
    template (35); the MPC)."""
    from controllers import ControlStack
    from controllers.templates.waitpush import WaitPush

    spec = get_scenario("monoped_leap")
    cfg = spec.default_config()
    model, states = recorded_stance("monoped_leap", "improved")
    stacks = [
        ControlStack(
            model,
            WaitPush(),
            make_backend("decoupled"),
            control_period=1e-3,
            pitch_gains=cfg.pitch_gains,
        )
    ]
    if importlib.util.find_spec("casadi"):
        stacks.append(spec.control_stack(cfg, spec.variant("improved"), model, "mpc", {}))
    for stack in stacks:
        with switch(True):
            stack(states[0])
        assert stack.fused_step is None, type(stack.template).__name__
