"""The compiled control period (``plants.period_kernel``) equals the simulator's Python loop.

``plants.simulator._Loop`` is the readable reference; the kernel repeats its operations in
the same order on the same stance kernels (``plants.kernels``), so the two agree to
round-off. Whole trials are compared field by field (states, joint coordinates, efforts,
toe forces and positions, contact flags and modes, events with their times and states,
diagnostics, contact extremes, final state) to TOL = 1e-12 of each field's scale: three
orders above the few ulps that an operation order change could leave. Against the
all-Python path (the stance dynamics in Python too, ``plants.kernels.use_compiled(False)``)
the per-step round-off of ~1e-16 relative grows at most with the loop's sensitivity over
these 0.3 s trials (tens of steps between events, the fastest unstable mode ~ sqrt(g / l) =
7 rad/s), far inside the same TOL.

The trials are a seeded battery of the three catalog robots on pinned and unilateral toes
under a deterministic wiggling controller (efforts that switch the contact: touchdowns,
liftoffs, slips, cone and unilateral violations, falls; flight poses; commanded releases;
torque-speed lines; several RK4 substeps per period), and the scenarios' default trials.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import plants
from plants import Actuation, SimulationOptions, kernels
from plants.simulator import _Loop
from study.scenarios import get_scenario

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason=kernels.NOTE)

TOL = 1e-12
SEED = 1303
TRIALS = 36
ROBOTS = ("offset_hip_monoped", "raibert_hopper", "sagittal_biped")


@contextmanager
def path(name: str) -> Iterator[None]:
    """``compiled``: the default compiled path; ``reference``: the Python loop on the
    compiled stance kernels; ``python``: everything in Python."""
    previous = kernels.use_compiled(name != "python")
    ready = _Loop.kernel_ready
    if name == "reference":
        _Loop.kernel_ready = lambda self: False  # type: ignore[method-assign]
    try:
        yield
    finally:
        _Loop.kernel_ready = ready  # type: ignore[method-assign]
        kernels.use_compiled(previous)


class Wiggle:
    """Efforts base + amp sin(2 pi f t + phase) per actuator in stance (a push around the
    weight on the shanks, a few N m on the hips), a swinging flight pose, and optionally a
    commanded release of every leg from ``release_at`` [s]; diagnostics whose keys differ
    between stance and flight."""

    def __init__(self, model: plants.FloatingTorsoModel, rng, release_at: float | None):
        scale = np.array([40.0, 3.0] * model.k)[: model.m]
        self.base = np.array([60.0, 0.0] * model.k)[: model.m] + rng.uniform(-1, 1) * scale
        self.amp = rng.uniform(0.0, 1.0, model.m) * scale
        self.freq, self.phase = rng.uniform(5.0, 30.0, model.m), rng.uniform(0.0, 6.0, model.m)
        self.rest = np.array([[leg.rest_length, 0.0] for leg in model.legs])
        self.release_at, self.m, self.k = release_at, model.m, model.k

    def __call__(self, s: plants.HybridState) -> Actuation:
        if not any(s.contact):
            pose = self.rest.copy()
            pose[:, 1] = 0.2 * math.sin(20.0 * s.t)
            return Actuation(
                np.zeros(self.m), flight_joints=pose, diagnostics={"swing": pose[0, 1]}
            )
        tau = self.base + self.amp * np.sin(2 * math.pi * self.freq * s.t + self.phase)
        release = (True,) * self.k if self.release_at and s.t >= self.release_at else None
        return Actuation(tau, release=release, diagnostics={"u": tau[0], "height": s.x[1]})


def battery() -> Iterator[tuple]:
    """(model, state, controller, options) of the seeded trials (module docstring)."""
    rng = np.random.default_rng(SEED)
    for trial in range(TRIALS):
        name = ROBOTS[trial % 3]
        params = {"no_load_speed": (3.0, 20.0)} if rng.random() < 0.5 else {}
        if rng.random() < 0.4:
            params["friction"] = float(rng.uniform(0.2, 0.8))
        model = getattr(plants, name)(**params)
        opts = SimulationOptions(
            t_final=0.3,
            contact_model="unilateral" if rng.random() < 0.6 else "pinned",
            substeps=int(rng.choice([1, 1, 3])),
        )
        x = np.array([0.0, rng.uniform(0.2, 0.4), rng.uniform(-0.2, 0.2)])
        xdot = rng.uniform(-1.0, 1.0, 3)
        if rng.random() < 0.5:  # from flight
            state = plants.initial_state(model, x, xdot)
        else:
            x[1] = 0.17 if name == "sagittal_biped" else 0.25
            toes = [
                [x[0] + leg.hip_offset[0] + rng.uniform(-0.05, 0.05), 0.0] for leg in model.legs
            ]
            state = plants.initial_state(model, x, xdot, toes=np.array(toes))
        release = 0.15 if rng.random() < 0.2 else None
        yield model, state, Wiggle(model, rng, release), opts


def close(got, want, what: str) -> None:
    want = np.asarray(want, dtype=float)
    scale = max(1.0, float(np.max(np.abs(want[np.isfinite(want)]), initial=0.0)))
    assert_allclose(got, want, rtol=0, atol=TOL * scale, err_msg=what)


def assert_same_trial(got: plants.Trajectory, want: plants.Trajectory) -> None:
    assert (got.termination, got.mode) == (want.termination, want.mode)
    assert [(e.name, e.leg, e.cause, e.terminal) for e in got.events] == [
        (e.name, e.leg, e.cause, e.terminal) for e in want.events
    ]
    for e, f in zip(got.events, want.events):
        close([e.t, *e.x, *e.xdot], [f.t, *f.x, *f.xdot], f"event {f.name}")
    assert_array_equal(got.contact, want.contact)
    for field in ("t", "x", "xdot", "theta", "theta_dot", "tau", "tau_commanded"):
        close(getattr(got, field), getattr(want, field), field)
    close(got.toe_forces, want.toe_forces, "toe_forces")
    close(got.toes, want.toes, "toes")
    assert got.diagnostics.keys() == want.diagnostics.keys()
    for key, column in want.diagnostics.items():
        if key.endswith("_time_s"):  # wall times
            assert_array_equal(np.isnan(got.diagnostics[key]), np.isnan(column))
        else:
            close(got.diagnostics[key], column, key)
    for a, b in zip(got.contact_extremes, want.contact_extremes):
        close(a, b, "contact_extremes")
    g, w = got.final_state, want.final_state
    close([g.t, *g.x, *g.xdot], [w.t, *w.x, *w.xdot], "final state")
    close(g.toes, w.toes, "final toes")
    assert g.contact == w.contact


def test_battery_compiled_period_equals_the_python_loop():
    events: set[str] = set()
    two_leg_stance = 0
    for model, state, controller, opts in battery():
        runs = {}
        for name in ("compiled", "reference", "python"):
            with path(name):
                runs[name] = plants.simulate(model, state, controller, opts)
        assert_same_trial(runs["compiled"], runs["reference"])
        assert_same_trial(runs["compiled"], runs["python"])
        events |= {f"{e.name}:{e.cause}" for e in runs["compiled"].events}
        two_leg_stance += int(runs["compiled"].contact.all(axis=1).sum() if model.k == 2 else 0)
    # the battery reaches every event of both contact models and the biped's double stance
    causes = {
        "touchdown:toe reached the ground",
        "liftoff:normal force crossed zero",
        "liftoff:commanded",
        "slip:tangential force left the friction cone",
        "cone_violation:tangential force left the friction cone",
        "unilateral_violation:normal force crossed zero",
    }
    assert causes <= events and any(e.startswith("fall:") for e in events)
    assert two_leg_stance > 100


@pytest.mark.parametrize(
    ("scenario", "contact_model"),
    [
        ("monoped_leap", None),
        ("biped_leap", None),
        ("hopper_slip", "pinned"),
        ("hopper_slip", "unilateral"),
    ],
)
def test_scenario_trial_compiled_period_equals_the_python_loop(scenario, contact_model):
    """The scenario's default trial with the decoupled backend (the improved leap for the
    monoped: the 263-period trial of the benchmarks; the hopper's unilateral touchdown slips
    at its first instant, the scenario's point)."""
    from dataclasses import replace

    spec = get_scenario(scenario)
    config = spec.default_config()
    if contact_model is not None:
        config = replace(config, contact_model=contact_model)
    variant = "improved" if scenario == "monoped_leap" else None
    runs = {}
    for name in ("compiled", "reference"):
        with path(name):
            runs[name] = spec.run(config, backend="decoupled", variant=variant).trajectory
    assert len(runs["reference"]) > 100 or runs["reference"].termination == "slip"
    assert_same_trial(runs["compiled"], runs["reference"])


@pytest.mark.parametrize("z0", [0.5 * 9.81 * 0.25**2, 0.3], ids=["at_sample", "between"])
def test_deferred_steps_end_the_trial_as_the_reference(z0, monkeypatch):
    """A zero-stiffness hopper free-falling onto its own toe (fall guard at -1 m) drives its
    shank through zero length, the RP leg's singularity, at a step boundary or between two
    samples: the kernel hands the step back (``STEP_DEFERRED``) and the reference ends the
    trial with the same ``singular`` event as the all-Python path."""
    from plants import period_kernel

    statuses = []
    run = _Loop.run_kernel

    def recorded(self, *args):
        statuses.append(run(self, *args))
        return statuses[-1]

    monkeypatch.setattr(_Loop, "run_kernel", recorded)
    model = plants.raibert_hopper(leg_stiffness=0.0)
    state = plants.initial_state(model, [0.0, z0, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=0.6, fall_height=-1.0)
    runs = {}
    for name in ("compiled", "python"):
        with path(name):
            runs[name] = plants.simulate(model, state, plants.hold_pose(model), opts)
    assert runs["compiled"].termination == "singular"
    assert period_kernel.STEP_DEFERRED in statuses
    assert_same_trial(runs["compiled"], runs["python"])


@pytest.mark.parametrize("early", [2e-10, 0.0, -2e-10])
def test_event_within_event_tol_of_a_control_instant(early):
    """A hopper dropped from rest so that its toe reaches the ground ``early`` [s] before
    the control instant t* = 10 ms (t* = sqrt(2 (z0 - rho0) / g)): the touchdown is located
    within event_tol of the period's end (or just after it) and must be applied all the
    same, on both paths, at t* to event_tol."""
    model = plants.raibert_hopper()
    t_star = 0.01 - early
    z0 = model.legs[0].rest_length + 0.5 * model.gravity * t_star**2
    state = plants.initial_state(model, [0.0, z0, 0.0], np.zeros(3))
    opts = SimulationOptions(t_final=0.02, contact_model="unilateral")
    runs = {}
    for name in ("compiled", "python"):
        with path(name):
            runs[name] = plants.simulate(model, state, plants.hold_pose(model), opts)
    touchdown = runs["compiled"].events_named("touchdown")
    assert len(touchdown) == 1 and abs(touchdown[0].t - t_star) <= opts.event_tol + 1e-15
    assert runs["compiled"].contact[-1, 0]
    assert_same_trial(runs["compiled"], runs["python"])
