"""``check_backend``: a conformance check every registered backend passes (as Gymnasium's
``check_env``). Raises ``AssertionError`` naming the first violation."""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import numpy as np

import plants
from controllers.interface import (
    AnchoringBackend,
    AnchoringTask,
    Capabilities,
    ControlResult,
    ProblemSize,
    Status,
    Support,
    TemplateCommand,
    TemplateReference,
)
from controllers.registry import make_backend

__all__ = ["check_backend", "check_declarations", "standard_case", "standard_task"]

#: Control period [s] and pitch gains (k_p [N m/rad], k_d [N m s/rad]) of (15) of the
#: standard task: the 1 kHz loop and moderate gains for the standard models.
STANDARD_CONTROL_PERIOD = 1e-3
STANDARD_PITCH_GAINS = (20.0, 1.6)
#: Determinism: repeated calls (warm solvers) and fresh instances must give the same efforts
#: to these relative / absolute [N or N m] tolerances, far above a warm-started solver's
#: stopping tolerance (<= 1e-9) and far below any physical effect.
DETERMINISM_RTOL, DETERMINISM_ATOL = 1e-7, 1e-9

_TOML_SCALARS = (bool, int, float, str)


def standard_task(
    legs: tuple[int, ...],
    control_period: float = STANDARD_CONTROL_PERIOD,
    pitch_gains: tuple[float, float] = STANDARD_PITCH_GAINS,
) -> AnchoringTask:
    """The :class:`AnchoringTask` of a stance on ``legs`` with the standard loop settings."""
    return AnchoringTask(tuple(legs), control_period, pitch_gains)


def standard_case(template: str = "CFA"):
    """(model, state, command) of a generic single-stance case for the given template."""
    if template == "FA":
        model = plants.sagittal_biped()
        toes = np.array([[0.22, 0.0], [-0.18, 0.0]])
        state = plants.initial_state(
            model, np.array([0.01, 0.17, 0.1]), np.array([-0.3, 0.2, 0.5]), toes=toes
        )
        force = np.array([-5.0, 70.0])
    else:
        model = plants.raibert_hopper() if template == "UA" else plants.offset_hip_monoped()
        state = plants.initial_state(
            model,
            np.array([0.05, 0.27, -0.3]),
            np.array([-1.2, -0.3, 1.0]),
            toes=np.array([[0.0, 0.0]]),
        )
        force = np.zeros(2) if template == "UA" else np.array([3.0, 40.0])
    target = np.array([0.0, 0.0, -0.6, -1.0, 1.5, 0.0])  # App. D's y* for horizon backends
    command = TemplateCommand(
        "push",
        -0.6,
        template,  # type: ignore[arg-type]
        force=force,
        reference=TemplateReference(target),
    )
    return model, state, command


def check_declarations(cls: type[AnchoringBackend]) -> None:
    """Check what a backend class declares: a name, :class:`Capabilities`, an ``Options``
    frozen dataclass whose every field has a TOML-representable default (bool, int, float,
    str or a tuple of float / str) and builds with no arguments, and ``study_solvers`` among
    ``solvers`` (both empty, or a ``solver`` option whose default is one of them)."""
    assert isinstance(cls.name, str) and cls.name, "name must be a non-empty str"
    caps = cls.capabilities
    assert isinstance(caps, Capabilities), "capabilities must be a Capabilities"
    assert caps.templates and caps.templates <= {"UA", "CFA", "FA"}, "bad template classes"
    assert caps.max_contacts >= 1, "max_contacts must be >= 1"
    assert caps.template_coordinates in ("virtual", "physical"), "bad template_coordinates"
    opts = cls.Options
    assert dataclasses.is_dataclass(opts) and isinstance(opts, type), "Options: a dataclass"
    default: Any = opts()
    fields = dataclasses.fields(opts)
    if fields:
        try:
            setattr(default, fields[0].name, getattr(default, fields[0].name))
        except dataclasses.FrozenInstanceError:
            pass
        else:
            raise AssertionError(f"{cls.name}.Options must be frozen")
    for f in fields:
        value = getattr(default, f.name)
        toml = isinstance(value, _TOML_SCALARS) or (
            isinstance(value, tuple) and all(isinstance(v, float | str) for v in value)
        )
        assert toml, f"{cls.name}.Options.{f.name} = {value!r} is not TOML-representable"
    assert set(cls.study_solvers) <= set(cls.solvers), "study_solvers must be among solvers"
    names = {f.name for f in fields}
    if cls.solvers:
        assert "solver" in names and default.solver in cls.solvers, "solver option"
    else:
        assert "solver" not in names, "a solver option without declared solvers"


def check_backend(backend: str | AnchoringBackend, **options) -> None:
    """Check one backend on every template class it declares it supports.

    Checks: the class's declarations (:func:`check_declarations`); ``supports`` answers with
    a reason;
    ``compute`` returns a :class:`ControlResult` with efforts of shape (m,), finite values,
    a :class:`Status`, non-negative times, and the same efforts for the same input
    (determinism, also on a fresh instance).
    """

    def build() -> AnchoringBackend:
        return (
            make_backend(backend, **options) if isinstance(backend, str) else copy.deepcopy(backend)
        )

    first = build()
    check_declarations(type(first))
    assert isinstance(first.options, type(first).Options), "options must be its Options"
    caps = first.capabilities
    for template in sorted(caps.templates):
        model, state, command = standard_case(template)
        legs = state.stance_legs
        support = first.supports(model, legs, template)
        assert isinstance(support, Support), "supports() must return a Support"
        if not support:
            assert support.reason, "a refusal must say why"
            continue
        results = []
        for instance in (first, build()):
            instance.reset(model, standard_task(legs))
            for _ in range(2):
                res = instance.compute(0.0, state, command)
                results.append(res)
        for res in results:
            assert isinstance(res, ControlResult), "compute() must return a ControlResult"
            assert isinstance(res.status, Status), f"status {res.status!r} is not a Status"
            tau = np.asarray(res.tau)
            assert tau.shape == (model.m,), f"tau shape {tau.shape}, expected ({model.m},)"
            assert np.all(np.isfinite(tau)), f"non-finite tau {tau}"
            assert np.asarray(res.toe_forces).shape == (len(legs), 2), "toe_forces shape"
            assert res.total_time_s >= 0 and res.build_time_s >= 0 and res.solve_time_s >= 0
            assert math.isnan(res.u_phi) or math.isfinite(res.u_phi), "u_phi must be finite"
            if res.problem is not None:
                assert isinstance(res.problem, ProblemSize)
                assert res.problem.variables > 0 and res.problem.nnz_objective > 0
        for res in results[1:]:
            np.testing.assert_allclose(
                res.tau,
                results[0].tau,
                rtol=DETERMINISM_RTOL,
                atol=DETERMINISM_ATOL,
                err_msg=f"{first.name}: compute() is not deterministic ({template})",
            )
