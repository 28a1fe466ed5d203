"""The scenarios of the study, one module each, and their registry.

* :mod:`study.scenarios.hopper_slip` (Sec. IV-A, Fig. 3),
* :mod:`study.scenarios.monoped_leap` (Sec. IV-B, Fig. 4),
* :mod:`study.scenarios.biped_leap` (Sec. V-B, Fig. 6);

:mod:`study.scenarios.base` defines the spec every scenario fills in. The runner, the
metrics, the CLI, the benchmarks and the sweep find a scenario here by name.
"""

from __future__ import annotations

from typing import Any

from common.suggest import unknown_choice
from study.errors import ConfigError
from study.scenarios.base import Scenario, ScenarioConfig, ScenarioRun, Variant
from study.scenarios.biped_leap import BipedLeap, BipedLeapConfig
from study.scenarios.hopper_slip import HopperSlip, HopperSlipConfig
from study.scenarios.monoped_leap import MonopedLeap, MonopedLeapConfig

__all__ = [
    "SCENARIOS",
    "BipedLeapConfig",
    "HopperSlipConfig",
    "MonopedLeapConfig",
    "Scenario",
    "ScenarioConfig",
    "ScenarioRun",
    "Variant",
    "get_scenario",
    "register_scenario",
]

#: Every scenario by name, in the order the study runs them.
SCENARIOS: dict[str, Scenario[Any, Any]] = {
    s.name: s for s in (HopperSlip(), MonopedLeap(), BipedLeap())
}


def get_scenario(name: str) -> Scenario[Any, Any]:
    """The spec of scenario ``name``; :class:`ConfigError` with a close match if unknown."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(unknown_choice("scenario", name, SCENARIOS)) from None


def register_scenario(spec: Scenario[Any, Any]) -> None:
    """Add (or replace) a scenario: it joins ``compare``, ``sweep``, ``list`` and the config
    (its ``[name]`` section) by name, with no edit anywhere else."""
    SCENARIOS[spec.name] = spec
