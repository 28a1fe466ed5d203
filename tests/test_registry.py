"""Backend registry, availability errors and the conformance check on every backend."""

from __future__ import annotations

import dataclasses
import importlib.util
import re

import pytest
from solver_tolerances import solver_params

import controllers
from controllers import (
    BackendUnavailable,
    ControllerError,
    UnknownBackend,
    available_backends,
    backend_class,
    make_backend,
)
from controllers.anchoring.mpc import MPCBackend
from controllers.anchoring.traction_qp import TractionQPBackend
from controllers.conformance import check_backend, check_declarations
from controllers.solvers import SOLVERS, make_solver


def test_registry_lists_the_pointwise_backends():
    names = set(available_backends())
    assert {"decoupled", "feedback_linearizing", "traction_qp"} <= names
    for info in available_backends().values():
        assert info.summary and ":" in info.entry_point


def test_unknown_backend_suggests_a_close_name():
    with pytest.raises(
        UnknownBackend, match=r"unknown backend 'decoupld'; did you mean 'decoupled'\?"
    ):
        make_backend("decoupld")
    with pytest.raises(UnknownBackend) as info:
        make_backend("zzz")
    assert "did you mean" not in str(info.value) and "(allowed: decoupled, " in str(info.value)


def hide_module(monkeypatch, module: str) -> None:
    """Make ``module`` look not installed to the registries' availability probes."""
    real = importlib.util.find_spec

    def fake(name, *args, **kwargs):
        return None if name == module else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", fake)


def test_missing_dependency_names_the_extra(monkeypatch):
    hide_module(monkeypatch, "daqp")
    info = available_backends()["traction_qp"]
    assert not info.available and "anchoring-study[qp]" in info.reason
    with pytest.raises(BackendUnavailable, match=r"pip install 'anchoring-study\[qp\]'"):
        make_backend("traction_qp")
    # a different error class from 'unknown'
    assert not issubclass(BackendUnavailable, UnknownBackend)


def test_unknown_solver_option_suggests():
    with pytest.raises(UnknownBackend, match=r"unknown solver 'osqpp'; did you mean 'osqp'\?"):
        make_backend("traction_qp", solver="osqpp")


@pytest.mark.parametrize("name", sorted(available_backends()))
def test_every_registered_backend_conforms(name):
    if not available_backends()[name].available:
        pytest.skip(available_backends()[name].reason)
    check_backend(name)


@pytest.mark.parametrize("solver", solver_params(TractionQPBackend.solvers))
def test_traction_qp_conforms_with_every_solver(solver):
    check_backend("traction_qp", solver=solver)


@pytest.mark.parametrize("solver", solver_params(MPCBackend.solvers))
def test_mpc_conforms_with_every_solver(solver):
    check_backend("mpc", solver=solver)


@pytest.mark.parametrize("name", sorted(available_backends()))
def test_every_backend_declares_options_and_solvers(name):
    """Each backend owns its description: Options (frozen, defaults, TOML types), the
    solvers it accepts and the study's default solvers (the registry only points at it)."""
    if not available_backends()[name].available:
        pytest.skip(available_backends()[name].reason)
    cls = backend_class(name)
    check_declarations(cls)
    assert cls.name == name
    fast = importlib.util.find_spec("numba") is not None  # the MPC's fast path
    expected = {
        "traction_qp": ("daqp", "osqp", "clarabel"),
        "mpc": ("riccati",) if fast else ("daqp",),
    }
    assert cls.study_solvers == expected.get(name, ())


def test_unknown_option_names_backend_key_suggestion_and_options():
    fields = [f.name for f in dataclasses.fields(backend_class("mpc").Options)]
    with pytest.raises(ControllerError) as info:
        make_backend("mpc", horizn=50)
    msg = str(info.value)
    assert msg.startswith("horizn = 50: backend 'mpc' has no option 'horizn'")
    assert "did you mean 'horizon'?" in msg and f"(options: {', '.join(fields)})" in msg


def test_backend_class_unknown_and_unavailable(monkeypatch):
    with pytest.raises(UnknownBackend, match=re.escape("did you mean 'mpc'?")):
        backend_class("mcp")
    hide_module(monkeypatch, "daqp")
    with pytest.raises(BackendUnavailable, match=re.escape("pip install 'anchoring-study[qp]'")):
        backend_class("mpc")


def test_solver_registry_unknown_and_unavailable(monkeypatch):
    with pytest.raises(UnknownBackend, match=re.escape("unknown solver 'osqpp'; did you mean")):
        make_solver("osqpp")
    hide_module(monkeypatch, "osqp")
    with pytest.raises(
        BackendUnavailable, match=re.escape("solver 'osqp' needs osqp: pip install")
    ):
        make_solver("osqp")
    assert not SOLVERS["osqp"].available and SOLVERS["daqp"].available


def test_conformance_check_can_fail():
    """A backend returning efforts of the wrong shape is caught."""
    from controllers.anchoring.decoupled import DecoupledBackend

    class Broken(DecoupledBackend):
        def compute(self, t, state, command):
            return super().compute(t, state, command)._replace(tau=[0.0])

    with pytest.raises(AssertionError, match="tau shape"):
        check_backend(Broken())


def test_public_api_is_exported():
    for name in (
        "make_backend",
        "available_backends",
        "ControlStack",
        "TemplateCommand",
        "ControlResult",
        "virtual_com",
        "Status",
    ):
        assert hasattr(controllers, name)


def test_a_newly_registered_backend_joins_the_study(monkeypatch):
    """The README's extension path: register a backend and the study can run it by name."""
    from controllers import registry
    from controllers.registry import BackendInfo
    from study.config import load_config
    from study.runner import Trial, execute

    monkeypatch.setitem(
        registry._REGISTRY,
        "toy",
        BackendInfo(
            "toy", "controllers.anchoring.decoupled:DecoupledBackend", summary="a renamed decoupled"
        ),
    )
    config = load_config(overrides=["study.backends=toy", "study.scenarios=monoped_leap"])
    assert config.study.backends == ("toy",)
    row = execute(config, Trial("monoped_leap", "toy", "", "improved")).row
    assert row["status"] == "ok" and row["success"]


def test_a_newly_registered_scenario_joins_the_study():
    """The README's other extension path: one spec (here the hopper's under a new name) plus
    one register_scenario call, and the config, compare and its summary know it by name."""
    from study import scenarios
    from study.config import load_config
    from study.runner import Trial, execute
    from study.scenarios.hopper_slip import HopperSlip

    class Toy(HopperSlip):
        name = "toy_hop"
        summary = "the hopper under another name"

    scenarios.register_scenario(Toy())
    try:
        config = load_config(
            overrides=[
                "study.scenarios=toy_hop",
                "toy_hop.phi_target=-0.9",
                "toy_hop.contact_model=pinned",
            ]
        )
        assert config.section("toy_hop").phi_target == -0.9
        row = execute(config, Trial("toy_hop", "decoupled", "", "")).row
    finally:
        del scenarios.SCENARIOS["toy_hop"]
    assert row["scenario"] == "toy_hop" and row["status"] == "ok"
    assert row["pitch_target"] == -0.9
