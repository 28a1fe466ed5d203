"""The scenario specs: each owns its description, and nothing else branches on a name."""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from controllers import available_backends
from controllers.errors import UnsupportedPairing
from study.errors import ConfigError
from study.scenarios import SCENARIOS, get_scenario
from study.scenarios.base import ScenarioConfig

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_config_field_is_documented_with_the_spec(name):
    """Each field of a scenario's Config is described in its docstring or its base's, the
    spec names its template class, its variants and its default variants."""
    spec = SCENARIOS[name]
    docs = (spec.Config.__doc__ or "") + (ScenarioConfig.__doc__ or "")
    for f in dataclasses.fields(spec.Config):
        assert re.search(rf"\b{f.name}\b.*:", docs), f.name
    assert spec.template_class in ("UA", "CFA", "FA")
    names = [v.name for v in spec.variants]
    assert set(spec.default_variants) <= set(names) and spec.summary and spec.figures


def test_unknown_scenario_and_variant_suggest_a_close_match():
    with pytest.raises(ConfigError, match="did you mean 'biped_leap'"):
        get_scenario("bipedleap")
    with pytest.raises(ValueError, match="did you mean 'paper'"):
        get_scenario("monoped_leap").variant("papr")


def test_paper_tuned_declares_what_it_overrides_and_where():
    spec = get_scenario("monoped_leap")
    tuned = spec.variant("paper_tuned")
    cfg = spec.default_config()
    assert tuned.options(cfg, "mpc") == {"q_push": cfg.tuned_q_push, "r_push": cfg.tuned_r_push}
    assert tuned.refusal("mpc") == "" and "mpc only" in tuned.refusal("decoupled")
    assert spec.variant("paper").options(cfg, "mpc") == {}
    with pytest.raises(UnsupportedPairing, match="mpc only"):
        spec.run(backend="decoupled", variant="paper_tuned")


def _names() -> set[str]:
    return set(SCENARIOS) | set(available_backends())


def _literal_names(node: ast.AST, names: set[str]) -> list[str]:
    """Scenario or backend names among the string constants of ``node`` (a tuple or set of
    them included)."""
    items = node.elts if isinstance(node, ast.Tuple | ast.List | ast.Set) else [node]
    return [i.value for i in items if isinstance(i, ast.Constant) and i.value in names]


def test_nothing_outside_its_owner_branches_on_a_scenario_or_backend_name():
    """No comparison of a scenario or backend name against a string literal in ``study/``
    (``x == "mpc"``, ``x in ("decoupled", ...)``) and no lookup of a literal-keyed table by
    a name (``{"hopper_slip": ...}[scenario]``): behaviour comes from the specs and the
    declared capabilities. The sweep is the integrator's (left out until it is split)."""
    names = _names()
    found = []
    for path in sorted((ROOT / "study").rglob("*.py")):
        if path.name == "sweep.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            hits: list[str] = []
            if isinstance(node, ast.Compare):
                for part in (node.left, *node.comparators):
                    hits += _literal_names(part, names)
            elif isinstance(node, ast.Subscript) and isinstance(node.value, ast.Dict):
                hits += [k for key in node.value.keys if key for k in _literal_names(key, names)]
            found += [f"{path.relative_to(ROOT)}:{node.lineno}: {h}" for h in hits]
    assert not found, found


def test_the_scenario_control_period_reaches_the_mpc():
    """At control_rate = 500 Hz the MPC re-plans every 10 ms = 5 control steps (when it
    assumed 1 kHz it waited 10 steps, 20 ms)."""
    spec = get_scenario("monoped_leap")
    cfg = dataclasses.replace(spec.default_config(), control_rate=500.0)
    run = spec.run(cfg, "mpc", variant="paper")
    replans = np.flatnonzero(run.trajectory.diagnostics["replanned"] == 1)
    assert run.trajectory.termination == "liftoff" and len(replans) >= 5
    assert np.diff(replans).max() == 5
