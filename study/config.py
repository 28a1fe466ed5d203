"""Study configuration: frozen dataclasses loaded from TOML, with ``--set`` overrides.

A config file has one table per section; every key is a field of that section's dataclass
(units in each dataclass's docstring). Unknown sections and keys are errors with a close-match
suggestion; bad values are errors naming ``section.key``, the value and the allowed range::

    [monoped_leap]
    target_velocity = [-1.5, 2.5]   # m/s
    phi_target = -0.8               # rad

    [study]
    backends = ["decoupled", "mpc"]

``--set monoped_leap.target_velocity=-1.5,2.5`` does the same from the command line.
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from common.errors import ParameterError, check_range
from study.errors import ConfigError
from study.scenarios import BipedLeapConfig, HopperSlipConfig, MonopedLeapConfig

__all__ = [
    "ConfigError",
    "MPCOptions",
    "StudyConfig",
    "StudySettings",
    "TractionQPOptions",
    "apply_overrides",
    "load_config",
    "to_toml",
]

SCENARIOS = ("hopper_slip", "monoped_leap", "biped_leap")
#: The default backends of the study; any backend in the registry may be named.
BACKENDS = ("decoupled", "feedback_linearizing", "traction_qp", "mpc")


def registered_backends() -> tuple[str, ...]:
    """Every backend name in ``controllers``' registry (new backends join the study here)."""
    from controllers import available_backends

    return tuple(available_backends())


MONOPED_VARIANTS = ("improved", "paper", "paper_alpha", "paper_tuned")
BIPED_CASES = ("unlevel", "uneven")


def _choices(name: str, values, allowed) -> tuple[str, ...]:
    values = tuple(values)
    for v in values:
        if v not in allowed:
            close = difflib.get_close_matches(str(v), list(allowed), n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ParameterError(f"{name} contains {v!r}{hint} (allowed: {', '.join(allowed)})")
    if not values:
        raise ParameterError(f"{name} is empty; allowed: one or more of {', '.join(allowed)}")
    return values


@dataclass(frozen=True)
class StudySettings:
    """What ``python -m study compare`` runs.

    Attributes
    ----------
    scenarios : list of str
        Scenarios to run (hopper_slip, monoped_leap, biped_leap).
    backends : list of str
        Anchoring backends (decoupled, feedback_linearizing, traction_qp, mpc).
    traction_qp_solvers : list of str
        Solvers the traction QP is run with (daqp, osqp, clarabel).
    mpc_solvers : list of str
        Solvers the MPC is run with (daqp, osqp, clarabel, cvxpy).
    monoped_variants : list of str
        Template variants of monoped_leap: improved, paper (total momentum guard),
        paper_alpha (paper-literal alpha (31) guard), paper_tuned (paper guard, MPC with
        tuned push weights; MPC only).
    biped_cases : list of str
        biped_leap cases (unlevel, uneven).
    success_velocity_tol : float
        A leap succeeds when the liftoff velocity is within this of the target [m/s].
    success_pitch_tol : float
        ... and the pitch within this of phi* [rad] (also the hopper's criterion).
    deadline : float
        Control deadline for ``deadline_misses`` [s] (the 1 kHz period).
    seed : int
        Seed recorded with the results (the nominal study is deterministic).
    """

    scenarios: tuple[str, ...] = SCENARIOS
    backends: tuple[str, ...] = BACKENDS
    traction_qp_solvers: tuple[str, ...] = ("daqp", "osqp", "clarabel")
    mpc_solvers: tuple[str, ...] = ("daqp",)
    monoped_variants: tuple[str, ...] = MONOPED_VARIANTS
    biped_cases: tuple[str, ...] = BIPED_CASES
    success_velocity_tol: float = 0.1
    success_pitch_tol: float = 0.05
    deadline: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        for name, allowed in (
            ("scenarios", SCENARIOS),
            ("backends", registered_backends()),
            ("traction_qp_solvers", ("daqp", "osqp", "clarabel")),
            ("mpc_solvers", ("daqp", "osqp", "clarabel", "cvxpy")),
            ("monoped_variants", MONOPED_VARIANTS),
            ("biped_cases", BIPED_CASES),
        ):
            object.__setattr__(self, name, _choices(name, getattr(self, name), allowed))
        check_range("success_velocity_tol", self.success_velocity_tol, low=0.0, unit="m/s")
        check_range("success_pitch_tol", self.success_pitch_tol, low=0.0, unit="rad")
        check_range("deadline", self.deadline, low=0.0, unit="s")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed = {self.seed!r}; allowed: an integer >= 0")


@dataclass(frozen=True)
class TractionQPOptions:
    """Options of the ``traction_qp`` backend (Sec. III-B).

    Attributes
    ----------
    q_phi : float
        Pitch weight Q_phi [1/(N m)^2].
    q_v : float
        Template force weight Q_v [1/N^2].
    reg : float
        Relative regularization of the internal force [-].
    friction : bool
        Friction rows (29) on.
    """

    q_phi: float = 100.0
    q_v: float = 1.0
    reg: float = 1e-6
    friction: bool = True

    def __post_init__(self) -> None:
        check_range("q_phi", self.q_phi, low=0.0)
        check_range("q_v", self.q_v, low=0.0)
        check_range("reg", self.reg, low=0.0, low_inclusive=True)

    def options(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class MPCOptions:
    """Options of the ``mpc`` backend (App. D).

    Attributes
    ----------
    horizon : int
        N (paper: 100).
    dt : float
        MPC step [s] (paper: 1 ms).
    recompute_period : float
        Re-solve period [s] (paper: 10 ms).
    friction : bool
        Friction rows on (paper: on).
    form : {"fast", "paper"}
        QP form.
    cone : bool
        Cone coordinates (bound-constrained fast form).
    reference : {"constant", "rollout"}
        Reading of y*.
    tuned_push_weights : list of float
        Diagonal Q of the push mode for the ``paper_tuned`` variant, then R's (f_x, f_z).
    """

    horizon: int = 100
    dt: float = 1e-3
    recompute_period: float = 0.01
    friction: bool = True
    form: str = "fast"
    cone: bool = True
    reference: str = "constant"
    tuned_push_weights: tuple[float, ...] = (0.0, 0.0, 50.0, 2000.0, 2000.0, 10.0, 0.002, 0.002)

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ParameterError(f"horizon = {self.horizon!r}; allowed: an integer >= 1")
        check_range("dt", self.dt, low=0.0, unit="s")
        check_range("recompute_period", self.recompute_period, low=0.0, unit="s")
        if self.form not in ("fast", "paper"):
            raise ParameterError(f"form = {self.form!r}; allowed: fast, paper")
        if self.reference not in ("constant", "rollout"):
            raise ParameterError(f"reference = {self.reference!r}; allowed: constant, rollout")
        w = tuple(float(v) for v in self.tuned_push_weights)
        if len(w) != 8 or any(v < 0 for v in w):
            raise ParameterError(
                f"tuned_push_weights = {list(w)}; allowed: 8 values >= 0 (Q diagonal, R f_x, f_z)"
            )
        object.__setattr__(self, "tuned_push_weights", w)

    def options(self, tuned: bool = False) -> dict[str, Any]:
        opts = {
            k: getattr(self, k)
            for k in ("horizon", "dt", "recompute_period", "friction", "form", "cone", "reference")
        }
        if tuned:
            w = self.tuned_push_weights
            opts["q_push"], opts["r_push"] = w[:6], (*w[6:], 0.0)
        return opts


@dataclass(frozen=True)
class StudyConfig:
    """The fully resolved study config (saved as ``config.toml`` with the results)."""

    study: StudySettings = field(default_factory=StudySettings)
    hopper_slip: HopperSlipConfig = field(default_factory=HopperSlipConfig)
    monoped_leap: MonopedLeapConfig = field(default_factory=MonopedLeapConfig)
    biped_leap: BipedLeapConfig = field(default_factory=BipedLeapConfig)
    traction_qp: TractionQPOptions = field(default_factory=TractionQPOptions)
    mpc: MPCOptions = field(default_factory=MPCOptions)


def _coerce(section: str, key: str, value: Any, default: Any) -> Any:
    """Convert a TOML / --set value to the type of the field's default."""
    where = f"{section}.{key}"
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        raise ConfigError(f"{where} = {value!r}; allowed: true or false")
    if isinstance(default, tuple):
        items = value if isinstance(value, list | tuple) else [value]
        inner = default[0] if default else ""
        return tuple(_coerce(section, key, v, inner) for v in items)
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{where} = {value!r}; allowed: an integer")
    if isinstance(default, float):
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{where} = {value!r}; allowed: a number")
    if isinstance(default, str):
        if isinstance(value, str):
            return value
        raise ConfigError(f"{where} = {value!r}; allowed: a string")
    return value


def _with(config: StudyConfig, section: str, values: dict[str, Any]) -> StudyConfig:
    sections = {f.name for f in fields(StudyConfig)}
    if section not in sections:
        close = difflib.get_close_matches(section, sorted(sections), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(
            f"unknown config section {section!r}{hint} (allowed: {', '.join(sorted(sections))})"
        )
    current = getattr(config, section)
    known = {f.name: getattr(current, f.name) for f in fields(current) if f.init}
    changes = {}
    for key, value in values.items():
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.5)
            hint = f"; did you mean {section}.{close[0]}?" if close else ""
            raise ConfigError(f"unknown key {section}.{key}{hint}")
        changes[key] = _coerce(section, key, value, known[key])
    try:
        return replace(config, **{section: replace(current, **changes)})
    except ParameterError as err:
        raise ConfigError(f"{section}.{err}") from None


def _parse_scalar(text: str) -> Any:
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    return t.strip("\"'")


def apply_overrides(config: StudyConfig, overrides: list[str]) -> StudyConfig:
    """Apply ``section.key=value`` strings (values: numbers, true/false, strings; lists are
    comma-separated)."""
    for item in overrides:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"--set {item!r}: expected section.key=value")
        path, raw = item.split("=", 1)
        section, key = path.split(".", 1)
        parts = [p for p in raw.split(",")] if "," in raw else None
        value = [_parse_scalar(p) for p in parts] if parts is not None else _parse_scalar(raw)
        config = _with(config, section.strip(), {key.strip(): value})
    return config


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> StudyConfig:
    """Defaults, then the TOML file at ``path`` (if any), then ``overrides``."""
    config = StudyConfig()
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"--config {p}: no such file") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"--config {p}: malformed TOML: {err}") from None
        except OSError as err:
            raise ConfigError(f"--config {p}: {err.strerror}") from None
        for section, values in data.items():
            if not isinstance(values, dict):
                raise ConfigError(f"{p}: top-level key {section!r} must be a [section] table")
            config = _with(config, section, values)
    return apply_overrides(config, list(overrides or []))


def to_toml(config: StudyConfig) -> str:
    """The resolved config as TOML (every field, defaults included)."""
    lines = ["# anchoring-study: fully resolved configuration", ""]
    for f in fields(StudyConfig):
        section = getattr(config, f.name)
        lines.append(f"[{f.name}]")
        for sf in fields(section):
            if not sf.init:
                continue
            lines.append(f"{sf.name} = {_toml_value(getattr(section, sf.name))}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'
