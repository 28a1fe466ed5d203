"""What each swept factor is when nothing is perturbed, and its unit: the numbers a report
needs to measure every change from a cell's own nominal trial.

A factor is a swept key (:mod:`study.sweep.spec`); a vector key (``touchdown_velocity``, an
(x, z) pair) is two factors, ``key[x]`` and ``key[z]``, because one factor at a time moves
one component. The nominal value of a special key is "no perturbation" (0 for mismatches,
noise and delay) except ``env.friction``, whose nominal is the catalog robot's mu; a config
key's nominal is its value after the sweep's ``[base]``. Units of config keys are read from
the scenario's ``Config`` docstring (the ``[unit]`` of the field's entry, numpydoc form).
"""

from __future__ import annotations

import re
from typing import Any

from study.config import StudyConfig, apply_overrides
from study.sweep.spec import SPECIAL, SweepSpec

__all__ = ["COMPONENTS", "factor_units", "nominal_values"]

#: Component names of a vector key (every vector config key is a planar (x, z) pair).
COMPONENTS = ("x", "z")


def _swept(spec: SweepSpec) -> list[str]:
    return sorted({*spec.grid, *spec.random, *spec.oat})


def _config_value(config: StudyConfig, key: str) -> Any:
    section, _, name = key.partition(".")
    return getattr(config.section(section), name)


def nominal_values(spec: SweepSpec) -> dict[str, dict[str, float]]:
    """Scenario -> factor -> its nominal value (module docstring), for every swept factor
    that concerns the scenario.

    Units are the factor's (:func:`factor_units`).
    """
    from study.scenarios import SCENARIOS, get_scenario

    config = apply_overrides(StudyConfig(), list(spec.base))
    out: dict[str, dict[str, float]] = {}
    for scenario in spec.scenarios:
        values: dict[str, float] = {}
        for key in _swept(spec):
            owner = key.split(".", 1)[0]
            if owner in SCENARIOS and owner != scenario:
                continue
            if key == "env.friction":
                values[key] = float(get_scenario(scenario).robot().friction)
            elif key in SPECIAL:
                values[key] = 0.0
            else:
                value = _config_value(config, key)
                if isinstance(value, tuple | list):
                    values.update(
                        {f"{key}[{c}]": float(v) for c, v in zip(COMPONENTS, value, strict=True)}
                    )
                else:
                    values[key] = float(value)
        out[scenario] = values
    return out


def _docstring_unit(cls: type, name: str) -> str:
    """The unit of field ``name`` in the numpydoc ``Parameters``/``Attributes`` entries of
    ``cls`` or its bases: the i-th ``[...]`` of an entry naming i-th ``name`` (``a, b :``)."""
    for klass in cls.__mro__:
        doc = klass.__doc__ or ""
        for match in re.finditer(r"^(\s*)([\w, ]+) :[^\n]*\n((?:\1\s+[^\n]*\n?)*)", doc, re.M):
            names = [n.strip() for n in match.group(2).split(",")]
            if name in names:
                units = re.findall(r"\[([^\]]+)\]", match.group(3))
                if len(units) == len(names):
                    return units[names.index(name)]
                return units[0] if len(names) == 1 and units else ""
    return ""


def factor_units(spec: SweepSpec) -> dict[str, str]:
    """Factor -> unit for every swept factor ("" when the docstring gives none); a vector
    key's components share the key's unit."""
    config = apply_overrides(StudyConfig(), list(spec.base))
    out: dict[str, str] = {}
    for key in _swept(spec):
        if key in SPECIAL:
            out[key] = SPECIAL[key].unit
            continue
        section, _, name = key.partition(".")
        unit = _docstring_unit(type(config.section(section)), name)
        value = _config_value(config, key)
        if isinstance(value, tuple | list):
            out.update({f"{key}[{c}]": unit for c in COMPONENTS})
        else:
            out[key] = unit
    return out
