"""The control stack: the virtual-CoM options, the per-stance task, the reference request."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import plants
from controllers import (
    AnchoringBackend,
    Capabilities,
    ControlResult,
    ControlStack,
    TemplateCommand,
    TemplateController,
    make_backend,
)
from controllers.interface import AnchoringTask


class Recorder(TemplateController):
    """A CFA template controller that records what the stack hands it."""

    template = "CFA"

    def __init__(self, phi_target: float = -1.0) -> None:
        self.phi_target = phi_target
        self.states: list = []
        self.touchdowns = 0
        self.asked: list[bool] = []

    def flight(self, model, state):
        return TemplateCommand("flight", self.phi_target, "CFA", flight_joints=state.flight_joints)

    def touchdown(self, model, state, ts):
        self.touchdowns += 1

    def stance(self, model, state, ts, *, reference=False):
        self.states.append(ts)
        self.asked.append(reference)
        return TemplateCommand("wait", self.phi_target, "CFA", force=np.array([0.0, 30.0]))


class RecordingBackend(AnchoringBackend):
    """Zero efforts; records its resets. ``horizon`` is set per subclass."""

    name = "recording"
    capabilities = Capabilities(frozenset({"CFA"}), 2, False, False)

    def __init__(self) -> None:
        self.resets: list[tuple[int, ...]] = []

    def reset(self, model, task):
        self.resets.append(task.legs)
        self.m = model.m

    def compute(self, t, state, command):
        return ControlResult(tau=np.zeros(self.m))


class HorizonBackend(RecordingBackend):
    name = "recording_horizon"
    capabilities = Capabilities(frozenset({"CFA"}), 2, False, False, horizon=True)


def stance_state(e: float = 0.6):
    """One-leg stance of the offset-hip monoped with pitch error ``e`` about phi* = -1."""
    model = plants.offset_hip_monoped()
    state = plants.initial_state(
        model, [0.05, 0.28, -1.0 + e], [-1.2, -0.3, 1.0], toes=np.array([[0.0, 0.0]])
    )
    return model, state


def stack_for(model, template, backend, **options) -> ControlStack:
    return ControlStack(
        model, template, backend, control_period=1e-3, pitch_gains=(50.0, 2.45), **options
    )


def test_series_order_changes_the_virtual_com_by_the_predicted_amount():
    """Lemma 2's series of order K is the Taylor polynomial of h = a + R(theta)(p - a),
    theta = kappa e / |p - a|^2 (one leg): the stack's K = 1 template state is (I + theta J) d
    and differs from the exact map's by rho |e^{i theta} - 1 - i theta| ~ rho theta^2 / 2,
    K = 2 by ~ rho theta^3 / 6. Fails if the stack ignores virtual_method or series_order."""
    model, state = stance_state()
    d = state.x[:2] - state.toes[0]
    rho = float(np.hypot(*d))
    theta = model.kappa * 0.6 / rho**2
    r = {}
    for key, options in {
        "exact": {},
        1: {"virtual_method": "series", "series_order": 1},
        2: {"virtual_method": "series", "series_order": 2},
    }.items():
        rec = Recorder()
        stack_for(model, rec, RecordingBackend(), **options)(state)
        r[key] = np.array(rec.states[0].r)
    rot = plants.rotation(theta)
    assert_allclose(r["exact"], rot @ d, atol=1e-15)
    assert_allclose(r[1], d + theta * (plants.J @ d), atol=1e-15)
    z = complex(math.cos(theta), math.sin(theta))
    gap1 = rho * abs(z - 1 - 1j * theta)
    gap2 = rho * abs(z - 1 - 1j * theta + theta**2 / 2)
    assert np.linalg.norm(r[1] - r["exact"]) == pytest.approx(gap1, rel=1e-9)
    assert np.linalg.norm(r[2] - r["exact"]) == pytest.approx(gap2, rel=1e-6)
    assert gap1 == pytest.approx(rho * theta**2 / 2, rel=theta)
    assert gap2 == pytest.approx(rho * theta**3 / 6, rel=theta)


def test_stack_resets_with_one_task_per_change_of_contact_set():
    """reset once per stance with (legs, control period, pitch gains); touchdown with it;
    a flight phase in between starts a new stance."""
    model, state = stance_state()
    rec, backend = Recorder(), RecordingBackend()
    stack = stack_for(model, rec, backend)
    stack(state)
    stack(state._replace(t=0.001))
    assert backend.resets == [(0,)] and rec.touchdowns == 1
    assert stack.task == AnchoringTask((0,), 1e-3, (50.0, 2.45))
    stack(state._replace(contact=(False,)))
    stack(state._replace(t=0.01))
    assert backend.resets == [(0,), (0,)] and rec.touchdowns == 2


@pytest.mark.parametrize(("backend", "asked"), [(RecordingBackend, False), (HorizonBackend, True)])
def test_stack_asks_for_the_reference_exactly_for_horizon_backends(backend, asked):
    model, state = stance_state()
    rec = Recorder()
    stack = stack_for(model, rec, backend())
    stack(state)
    stack(state._replace(t=0.001))
    assert rec.asked == [asked, asked]


def test_pointwise_backend_gets_no_reference_from_the_leap(monkeypatch):
    """The leap builds its horizon reference only when asked (pointwise backends never read
    it), and the decoupled stack does not ask."""
    from controllers.templates.leap import PaperLeap

    model, state = stance_state()
    backend = make_backend("decoupled")
    compute, seen = backend.compute, []

    def recording_compute(t, s, command):
        seen.append(command.reference)
        return compute(t, s, command)

    monkeypatch.setattr(backend, "compute", recording_compute)
    stack_for(model, PaperLeap(), backend)(state)
    assert seen == [None]


def test_stack_rejects_bad_options():
    model, _ = stance_state()
    with pytest.raises(ValueError, match="unknown virtual_method 'seris'; did you mean 'series'"):
        stack_for(model, Recorder(), RecordingBackend(), virtual_method="seris")
    with pytest.raises(ValueError, match="series_order = -1"):
        stack_for(model, Recorder(), RecordingBackend(), series_order=-1)
    parts = (model, Recorder(), RecordingBackend())
    with pytest.raises(ValueError, match="control_period = 0"):
        ControlStack(*parts, control_period=0.0, pitch_gains=(1.0, 1.0))
    with pytest.raises(ValueError, match=r"pitch_gains has shape \(3,\)"):
        ControlStack(*parts, control_period=1e-3, pitch_gains=(1.0, 2.0, 3.0))  # type: ignore[arg-type]


def test_the_problem_size_travels_in_the_trajectory_not_in_stack_state():
    """A solver-based backend's ProblemSize is logged per step; the last one is read back
    from the diagnostics (no side channel through the stack's attributes)."""
    from controllers.interface import ProblemSize, problem_from_columns

    size = ProblemSize(6, 7, 8, 9, 11)

    class Sized(RecordingBackend):
        def compute(self, t, state, command):
            return ControlResult(tau=np.zeros(self.m), problem=size)

    model, state = stance_state()
    stack = stack_for(model, Recorder(), Sized())
    diag = stack(state).diagnostics
    columns = {k: np.array([v]) for k, v in diag.items()}
    assert problem_from_columns(columns) == size
    assert problem_from_columns({}) is None
    assert not hasattr(stack, "last_problem")
