"""Study configuration: the owners' frozen dataclasses, loaded from TOML, with ``--set``
overrides.

The config has one table per section and every section belongs to its owner:

* ``[study]``: :class:`StudySettings` (what ``compare`` runs and how it is scored);
* ``[<scenario>]`` for every scenario of :data:`study.scenarios.SCENARIOS`: the fields of the
  scenario's ``Config`` (units in its docstring), plus, for a scenario with variants, the
  study-level key ``variants`` (which of them ``compare`` runs; default: the scenario's
  default variants);
* ``[<backend>]`` for every backend of the controllers' registry: the fields of the
  backend's ``Options`` (its own module), plus, for a backend with solvers, the study-level
  key ``solvers`` (which solvers ``compare`` runs; default: the backend's
  ``study_solvers``). The per-trial ``solver`` option is set from it.

::

    [study]
    backends = ["decoupled", "mpc"]

    [monoped_leap]
    target_velocity = [-1.5, 2.5]   # m/s
    variants = ["improved"]

    [mpc]
    solvers = ["daqp", "osqp"]
    horizon = 50

``--set monoped_leap.target_velocity=-1.5,2.5`` does the same from the command line. Values
are checked against the field's type (a bool is not a number, 1.5 is not an integer) and then
by the owner's dataclass; unknown sections and keys are errors with a close-match
suggestion, bad values name ``section.key``, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import ParameterError, check_range
from common.suggest import did_you_mean, unknown_choice
from common.toml import read_toml, toml_value
from controllers import available_backends
from controllers.errors import BackendUnavailable
from controllers.registry import backend_class
from study.errors import ConfigError, check_choices
from study.scenarios import SCENARIOS

__all__ = [
    "ConfigError",
    "Section",
    "StudyConfig",
    "StudySettings",
    "apply_overrides",
    "known_key",
    "load_config",
    "to_toml",
]

#: The default backends of the study; any registered backend may be named.
BACKENDS = ("decoupled", "feedback_linearizing", "traction_qp", "mpc")

#: Keys of earlier versions and where they went (for the unknown-key message).
MOVED = {
    "study.traction_qp_solvers": "traction_qp.solvers",
    "study.mpc_solvers": "mpc.solvers",
    "study.monoped_variants": "monoped_leap.variants",
    "study.biped_cases": "biped_leap.variants",
    "monoped_leap.variant": "monoped_leap.variants",
    "monoped_leap.momentum": "monoped_leap.variants (paper_alpha: the literal alpha)",
    "biped_leap.case": "biped_leap.variants",
    "mpc.tuned_push_weights": "monoped_leap.tuned_q_push and monoped_leap.tuned_r_push",
}


def registered_backends() -> tuple[str, ...]:
    """Every backend name in the controllers' registry (new backends join the study here)."""
    return tuple(available_backends())


@dataclass(frozen=True)
class StudySettings:
    """``[study]``: what ``python -m study compare`` runs and how a trial is scored.

    Attributes
    ----------
    scenarios : tuple of str
        Scenarios to run (any of :data:`study.scenarios.SCENARIOS`).
    backends : tuple of str
        Anchoring backends (any registered backend).
    success_velocity_tol : float
        A leap succeeds when the liftoff velocity is within this of the target [m/s], > 0.
    success_pitch_tol : float
        ... and the pitch within this of phi* [rad], > 0 (also the hopper's criterion).
    deadline : float
        Control deadline for ``deadline_misses`` [s], > 0 (the 1 kHz period).
    oracle : bool
        Also run the trajectory-optimization oracle of every scenario that defines one (a
        ``backend = "oracle"`` row: not a feedback controller, the best any controller could
        do on the same model and limits).
    seed : int
        Root seed of every random draw of the study, >= 0 (:meth:`rng`); the nominal
        comparison draws none and records it in ``provenance.json``.
    """

    scenarios: tuple[str, ...] = tuple(SCENARIOS)
    backends: tuple[str, ...] = BACKENDS
    success_velocity_tol: float = 0.1
    success_pitch_tol: float = 0.05
    deadline: float = 1e-3
    seed: int = 0
    oracle: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenarios", check_choices("scenarios", self.scenarios, SCENARIOS))
        object.__setattr__(
            self, "backends", check_choices("backends", self.backends, registered_backends())
        )
        check_range("success_velocity_tol", self.success_velocity_tol, low=0.0, unit="m/s")
        check_range("success_pitch_tol", self.success_pitch_tol, low=0.0, unit="rad")
        check_range("deadline", self.deadline, low=0.0, unit="s")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed = {self.seed!r}; allowed: an integer >= 0")

    def rng(self, *stream: int) -> np.random.Generator:
        """The generator of one random stream of the study (e.g. a sweep trial's draws),
        seeded by (``seed``, ``*stream``): the same stream gives the same draws."""
        return np.random.default_rng([self.seed, *stream])


@dataclass(frozen=True)
class Section:
    """One ``[table]`` of the config: its owner's dataclass and a study-level selection.

    Attributes
    ----------
    params : dataclass instance
        :class:`StudySettings`, a scenario's ``Config`` or a backend's ``Options``.
    select_key : str
        The study-level key of the section (``variants``, ``solvers``), '' if none.
    selected : tuple of str
        Its value: what ``compare`` runs.
    allowed : tuple of str
        What it may contain (the scenario's variants, the backend's solvers).
    hidden : tuple of str
        Fields of ``params`` the study sets per trial (a backend's ``solver``).
    """

    params: Any
    select_key: str = ""
    selected: tuple[str, ...] = ()
    allowed: tuple[str, ...] = ()
    hidden: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.select_key:
            chosen = check_choices(self.select_key, self.selected, self.allowed)
            object.__setattr__(self, "selected", chosen)

    def keys(self) -> dict[str, Any]:
        """Every key of the section and its value (the selection last)."""
        out = {
            f.name: getattr(self.params, f.name)
            for f in fields(self.params)
            if f.init and f.name not in self.hidden
        }
        if self.select_key:
            out[self.select_key] = self.selected
        return out

    def hint(self, key: str) -> Any:
        """The type of ``key``."""
        return tuple[str, ...] if key == self.select_key else _hints(self.params)[key]

    def with_values(self, values: Mapping[str, Any]) -> Section:
        """A copy with ``values`` (already of the keys' types), validated by the owner."""
        changes = {k: v for k, v in values.items() if k != self.select_key}
        selected = values.get(self.select_key, self.selected) if self.select_key else ()
        params = dataclasses.replace(self.params, **changes) if changes else self.params
        return dataclasses.replace(self, params=params, selected=tuple(selected))


def _scenario_section(name: str) -> Section:
    spec = SCENARIOS[name]
    if not spec.has_variants:
        return Section(spec.default_config())
    allowed = tuple(v.name for v in spec.variants)
    return Section(spec.default_config(), "variants", spec.default_variants, allowed)


def _backend_section(name: str) -> Section | None:
    try:
        cls = backend_class(name)
    except BackendUnavailable:
        return None
    if not cls.solvers:
        return Section(cls.Options())
    return Section(cls.Options(), "solvers", cls.study_solvers, cls.solvers, ("solver",))


def default_sections() -> dict[str, Section]:
    """Every section at its defaults: study, the scenarios, the available backends."""
    out = {"study": Section(StudySettings())}
    out.update((name, _scenario_section(name)) for name in SCENARIOS)
    for name in registered_backends():
        section = _backend_section(name)
        if section is not None:
            out[name] = section
    return out


@dataclass(frozen=True)
class StudyConfig:
    """The fully resolved study config (saved as ``config.toml`` with the results).

    Attributes
    ----------
    sections : dict of str to Section
        ``study``, every scenario and every available backend, in that order (module
        docstring); read them with :meth:`section`, :meth:`selected` and
        :meth:`backend_options`.
    """

    sections: dict[str, Section] = field(default_factory=default_sections)

    @property
    def study(self) -> StudySettings:
        """The ``[study]`` settings."""
        return self.sections["study"].params  # type: ignore[no-any-return]

    def _get(self, name: str) -> Section:
        try:
            return self.sections[name]
        except KeyError:
            info = available_backends().get(name)
            if info is not None and not info.available:
                raise ConfigError(f"[{name}]: backend {name!r} {info.reason}") from None
            raise ConfigError(unknown_choice("config section", name, self.sections)) from None

    def section(self, name: str) -> Any:
        """The dataclass of section ``name`` (:class:`StudySettings`, a scenario's
        ``Config``, a backend's ``Options``); :class:`ConfigError` if unknown."""
        return self._get(name).params

    def selected(self, name: str) -> tuple[str, ...]:
        """What ``compare`` runs of section ``name``: a scenario's variants, a backend's
        solvers; ``("",)`` for one without (or a backend not available here)."""
        section = self.sections.get(name)
        if section is None or not section.select_key:
            return ("",)
        return section.selected

    def backend_options(self, name: str) -> dict[str, Any]:
        """Keyword options of backend ``name`` for ``make_backend`` (the per-trial
        ``solver`` aside)."""
        section = self._get(name)
        return {
            f.name: getattr(section.params, f.name)
            for f in fields(section.params)
            if f.name not in section.hidden
        }

    def replace(self, name: str, **values: Any) -> StudyConfig:
        """A copy with keys of section ``name`` changed (values already typed; checked by
        the section's owner)."""
        section = self._get(name)
        unknown = set(values) - set(section.keys())
        if unknown:
            known_key(self, f"{name}.{sorted(unknown)[0]}")
        try:
            new = section.with_values(values)
        except ParameterError as err:
            raise ConfigError(f"{name}.{err}") from None
        return StudyConfig({**self.sections, name: new})


# ----------------------------------------------------------------------------- keys
def known_key(config: StudyConfig, key: str) -> None:
    """Check that ``section.key`` is a key of ``config``; :class:`ConfigError` naming a close
    match (or where a key of an earlier version went) otherwise."""
    if key in MOVED:
        raise ConfigError(f"unknown key {key}: it moved to {MOVED[key]}")
    if "." not in key:
        raise ConfigError(f"{key!r}: expected section.key")
    section, name = key.split(".", 1)
    keys = config._get(section).keys()
    if name not in keys:
        # a key is a path, written unquoted
        hint = did_you_mean(key, [f"{section}.{k}" for k in keys]).replace("'", "")
        raise ConfigError(f"unknown key {key}{hint}")


def _hints(params: Any) -> dict[str, Any]:
    """The field types of a dataclass instance (resolved annotations)."""
    return typing.get_type_hints(type(params))


_INT = re.compile(r"[+-]?\d+")


def _scalar(where: str, value: Any, hint: Any, text: bool) -> Any:
    """``value`` as a ``hint`` scalar; from ``--set`` text when ``text``, else a TOML value."""
    if hint is str:
        if isinstance(value, str):
            return value.strip().strip("\"'") if text else value
        raise ConfigError(f"{where} = {value!r}; allowed: a string")
    if hint is bool:
        if text and str(value).strip().lower() in ("true", "false"):
            return str(value).strip().lower() == "true"
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where} = {value!r}; allowed: true or false")
    if hint is int:
        if text and _INT.fullmatch(str(value).strip()):
            return int(value)
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{where} = {value!r}; allowed: an integer")
    if hint is float:
        if text:
            try:
                return float(value)
            except ValueError:
                pass
        elif isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{where} = {value!r}; allowed: a number")
    raise ConfigError(f"{where}: values of type {hint} cannot be set from a config")


def _typed(where: str, value: Any, hint: Any, text: bool) -> Any:
    """``value`` (a TOML value, or ``--set`` text when ``text``) as a value of ``hint``."""
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if text:
            items: Any = [] if value.strip() == "" else value.split(",")
        else:
            items = value if isinstance(value, list) else None
        if items is None:
            raise ConfigError(f"{where} = {value!r}; allowed: a list")
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[X, ...]
            args = (args[0],) * len(items)
        elif len(items) != len(args):
            raise ConfigError(f"{where} = {value!r}; allowed: {len(args)} values")
        return tuple(_scalar(where, v, a, text) for v, a in zip(items, args))
    return _scalar(where, value, hint, text)


def _set(config: StudyConfig, section: str, values: Mapping[str, Any], text: bool) -> StudyConfig:
    current = config._get(section)
    typed = {}
    for key, value in values.items():
        known_key(config, f"{section}.{key}")
        typed[key] = _typed(f"{section}.{key}", value, current.hint(key), text)
    return config.replace(section, **typed)


def apply_overrides(config: StudyConfig, overrides: list[str]) -> StudyConfig:
    """Apply ``section.key=value`` strings (values: numbers, true/false, strings; lists are
    comma-separated), each checked against the key's type; each section's owner then checks
    its new values together (a later value of a key wins), so keys that depend on each other
    (``plant = mujoco`` with its ``leg_mass``) can be set in any order."""
    by_section: dict[str, dict[str, str]] = {}
    for item in overrides:
        path, eq, raw = item.partition("=")
        if not eq or "." not in path:
            raise ConfigError(f"--set {item!r}: expected section.key=value")
        section, key = (p.strip() for p in path.split(".", 1))
        by_section.setdefault(section, {})[key] = raw
    for section, values in by_section.items():
        config = _set(config, section, values, text=True)
    return config


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> StudyConfig:
    """Defaults, then the TOML file at ``path`` (if any), then ``overrides``."""
    config = StudyConfig()
    if path is not None:
        data = read_toml(path, "--config", error=ConfigError)
        for section, values in data.items():
            if not isinstance(values, dict):
                raise ConfigError(f"{path}: top-level key {section!r} must be a [section] table")
            config = _set(config, section, values, text=False)
    return apply_overrides(config, list(overrides or []))


def to_toml(config: StudyConfig) -> str:
    """The resolved config as TOML (every key, defaults included)."""
    lines = ["# anchoring-study: fully resolved configuration", ""]
    for name, section in config.sections.items():
        lines.append(f"[{name}]")
        lines += [f"{key} = {toml_value(value)}" for key, value in section.keys().items()]
        lines.append("")
    return "\n".join(lines)
