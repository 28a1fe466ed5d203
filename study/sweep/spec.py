"""The sweep file: its cells, swept keys and seeds, and the trials it plans (keyed by hash)."""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from common.suggest import did_you_mean, unknown_choice
from common.toml import read_toml
from study.config import ConfigError, StudyConfig, apply_overrides, known_key

__all__ = [
    "MAX_SAMPLES",
    "MAX_TRIALS",
    "NOISE_CHANNELS",
    "SPECIAL",
    "SPECIAL_KEYS",
    "SpecialKey",
    "SweepSpec",
    "SweepTrial",
    "code_stamp",
    "definition",
    "load_sweep",
    "plan_sweep",
    "to_set",
]


@dataclass(frozen=True)
class SpecialKey:
    """A swept key that is not a study-config key: what it perturbs and its allowed values.

    Attributes
    ----------
    name : str
        ``group.name`` as written in a sweep file.
    unit : str
        Unit of its values ("-" for relative errors).
    low : float or None
        Lower bound (None: any finite value).
    low_inclusive : bool
        Whether ``low`` itself is allowed.
    integer : bool
        Whole numbers only (never drawn at random).
    """

    name: str
    unit: str
    low: float | None = None
    low_inclusive: bool = True
    integer: bool = False

    def check(self, value: Any, where: str) -> None:
        """Raise ConfigError unless ``value`` is allowed (bools and fractions never coerced)."""
        kind = "an integer" if self.integer else "a number"
        types = (int,) if self.integer else (int, float)
        bound = ""
        if self.low is not None:
            bound = f" {'>=' if self.low_inclusive else '>'} {self.low:g}"
        if isinstance(value, bool) or not isinstance(value, types) or not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}; allowed: {kind}{bound} [{self.unit}]")
        if self.low is not None and (
            value < self.low or (value == self.low and not self.low_inclusive)
        ):
            raise ConfigError(
                f"{where} = {value!r} is out of range; allowed: {kind}{bound} [{self.unit}]"
            )


NOISE_CHANNELS = ("px", "pz", "phi", "vx", "vz", "phidot")
_NOISE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")

#: Swept keys that are not study-config keys (see :mod:`study.sweep`), by name.
SPECIAL: dict[str, SpecialKey] = {
    k.name: k
    for k in (
        SpecialKey("mismatch.mass", "-", -1.0, False),
        SpecialKey("mismatch.inertia", "-", -1.0, False),
        SpecialKey("mismatch.rest_length", "-", -1.0, False),
        SpecialKey("mismatch.hip_offset_x", "m"),
        SpecialKey("mismatch.hip_offset_z", "m"),
        SpecialKey("mismatch.toe_x", "m"),
        *(SpecialKey(f"noise.{c}", u, 0.0) for c, u in zip(NOISE_CHANNELS, _NOISE_UNITS)),
        SpecialKey("delay.steps", "control periods", 0.0, integer=True),
        SpecialKey("env.friction", "-", 0.0),
    )
}
SPECIAL_KEYS = tuple(SPECIAL)

#: Bounds on the size of a sweep (memory and time; a bigger study is several sweeps).
MAX_SAMPLES = 100_000
MAX_TRIALS = 1_000_000


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file.

    Attributes
    ----------
    scenarios : tuple of str
        The scenarios swept (``[sweep] scenario``: one name or a list).
    cells : tuple of (scenario, backend, solver, variant)
        Every pairing that runs (unsupported ones are in ``skipped``).
    seeds : tuple of int
        Seeds of the trials whose measurement noise uses them.
    grid, random, oat : dict
        Swept keys: full factorial, seeded uniform draws (``samples`` of them), and one
        factor at a time (each value alone, the others at the base; the base point too).
    samples : int
        Random draws per grid point.
    base : tuple of str
        ``--set``-style overrides applied to every trial.
    skipped : tuple of (scenario, backend, solver, variant, reason)
        Pairings the sweep file names that cannot run, and why.
    """

    scenarios: tuple[str, ...]
    cells: tuple[tuple[str, str, str, str], ...]
    seeds: tuple[int, ...]
    grid: dict[str, list[Any]]
    random: dict[str, list[Any]]
    samples: int
    base: tuple[str, ...]
    oat: dict[str, list[Any]] = field(default_factory=dict)
    skipped: tuple[tuple[str, str, str, str, str], ...] = ()


@dataclass(frozen=True)
class SweepTrial:
    """One trial: a cell, a parameter point and a seed, keyed by its resolved definition.

    ``key`` is the store's primary key: a hash of the cell, the swept values, the seed, the
    fully resolved study config the trial runs with (every default after the base and swept
    overrides) and the code stamp (:func:`code_stamp`), so two trials share a key only if
    they compute the same thing with the same code.
    """

    scenario: str
    backend: str
    solver: str
    variant: str
    params: tuple[tuple[str, Any], ...]
    seed: int
    base: tuple[str, ...]
    key: str = field(default="", compare=False)

    def settings(self) -> list[str]:
        """The ``--set`` overrides of this trial: the base, then the swept config keys."""
        swept = [
            f"{k}={to_set(list(v) if isinstance(v, tuple) else v)}"
            for k, v in self.params
            if k not in SPECIAL and k != "_sample"
        ]
        return [*self.base, *swept]

    def keyed(self) -> SweepTrial:
        """This trial with its ``key`` computed (module docstring)."""
        definition = {
            "cell": [self.scenario, self.backend, self.solver, self.variant],
            "params": [[k, list(v) if isinstance(v, tuple) else v] for k, v in self.params],
            "seed": self.seed,
            "config": _resolved(tuple(self.settings())),
            "code": code_stamp(),
        }
        blob = json.dumps(definition, sort_keys=True, default=str)
        return replace(self, key=hashlib.sha256(blob.encode()).hexdigest()[:32])


@functools.lru_cache(maxsize=4096)
def _resolved(settings: tuple[str, ...]) -> str:
    """The fully resolved config (as TOML) of a trial's overrides; trials of different cells
    at the same point share it."""
    from study.config import to_toml

    return to_toml(apply_overrides(StudyConfig(), list(settings)))


@functools.cache
def code_stamp() -> str:
    """Hash of the source of every package a trial's result depends on (common, plants,
    controllers, study): results computed by other code are never mixed with these."""
    import common
    import controllers
    import plants
    import study

    digest = hashlib.sha256()
    for package in (common, plants, controllers, study):
        root = Path(str(package.__file__)).resolve().parent
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root.parent)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _check_key(key: str, config: StudyConfig) -> None:
    """A swept key is a special key or an existing ``section.key`` of the study config."""
    if key in SPECIAL:
        return
    if "." not in key:
        raise ConfigError(
            f"swept key {key!r}: expected section.key or one of {', '.join(SPECIAL_KEYS)}"
        )
    if key.split(".", 1)[0] not in config.sections:
        hint = did_you_mean(key, SPECIAL_KEYS, cutoff=0.6)
        raise ConfigError(f"swept key {key!r} does not exist{hint}")
    try:
        known_key(config, key)
    except ConfigError as err:
        raise ConfigError(f"swept key {key!r} does not exist: {err}") from None


_SWEEP_KEYS = (
    "scenario", "backends", "variants", "seeds", "samples", "grid", "random", "oat",
)  # fmt: skip


def _sweep_table(data: dict[str, Any], where: Path) -> dict[str, Any]:
    unknown = set(data) - {"sweep", "base"}
    if unknown:
        raise ConfigError(f"{where}: unknown section(s) {sorted(unknown)}; allowed: sweep, base")
    sweep = data.get("sweep")
    if not isinstance(sweep, dict):
        raise ConfigError(f"{where}: missing [sweep] table")
    bad = set(sweep) - set(_SWEEP_KEYS)
    if bad:
        key = sorted(bad)[0]
        raise ConfigError(
            f"{where}: unknown key sweep.{key}{did_you_mean(key, _SWEEP_KEYS)} "
            f"(allowed: {', '.join(_SWEEP_KEYS)})"
        )
    return sweep


def _scenario_variants(sweep: dict[str, Any]) -> dict[str, tuple[str, ...]]:
    """Each swept scenario and its variants (``variants``: a list for one scenario, a table
    scenario -> list for several; default: each scenario's default variants)."""
    from study.scenarios import SCENARIOS

    names = sweep.get("scenario", "monoped_leap")
    names = [names] if isinstance(names, str) else names
    if not isinstance(names, list) or not names:
        raise ConfigError(f"sweep.scenario = {names!r}; allowed: a scenario name or a list")
    for name in names:
        if not isinstance(name, str) or name not in SCENARIOS:
            raise ConfigError(f"sweep.scenario: {unknown_choice('scenario', name, SCENARIOS)}")
    chosen = sweep.get("variants")
    if chosen is None:
        table = {n: list(SCENARIOS[n].default_variants) for n in names}
    elif isinstance(chosen, list) and len(names) == 1:
        table = {names[0]: chosen}
    elif isinstance(chosen, dict):
        extra = sorted(set(chosen) - set(names))
        if extra:
            raise ConfigError(f"sweep.variants names {extra[0]!r}, not a swept scenario")
        table = {n: chosen.get(n, list(SCENARIOS[n].default_variants)) for n in names}
    else:
        raise ConfigError(
            f"sweep.variants = {chosen!r}; allowed: a list of names (one scenario) or a table "
            "scenario = [names]"
        )
    out = {}
    for name, variants in table.items():
        allowed = tuple(v.name for v in SCENARIOS[name].variants)
        if not isinstance(variants, list) or not variants:
            raise ConfigError(f"sweep.variants of {name} = {variants!r}; allowed: a non-empty list")
        for v in variants:
            if v not in allowed:
                what = unknown_choice(f"{name} variant", v, allowed)
                raise ConfigError(f"sweep.variants: {what}")
        out[name] = tuple(variants)
    return out


def _backend_solvers(sweep: dict[str, Any]) -> list[tuple[str, str]]:
    """The (backend, solver) entries (``backend`` or ``backend:solver``; a backend without
    a solver named runs with its first study solver)."""
    from controllers.registry import available_backends, backend_class

    entries = sweep.get("backends", ["decoupled"])
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"sweep.backends = {entries!r}; allowed: a non-empty list of names")
    out = []
    for entry in entries:
        backend, _, solver = str(entry).partition(":")
        registered = available_backends()
        if backend not in registered:
            raise ConfigError(
                f"sweep.backends: {unknown_choice('backend', backend, registered)} "
                "(optionally backend:solver)"
            )
        cls = backend_class(backend)
        if solver and solver not in cls.solvers:
            accepted = cls.solvers or ("none",)
            raise ConfigError(
                f"sweep.backends: {unknown_choice(f'{backend} solver', solver, accepted)}"
            )
        if not solver and cls.study_solvers:
            solver = cls.study_solvers[0]
        out.append((backend, solver))
    return out


def _cells(sweep: dict[str, Any], config: StudyConfig) -> tuple[tuple, tuple]:
    """The runnable (scenario, backend, solver, variant) cells and the skipped ones with
    their reason (a backend that refuses a scenario's robot or template, a variant that
    does not apply to it)."""
    from study.runner import Trial, support_reason

    cells, skipped = [], []
    pairs = _backend_solvers(sweep)
    for scenario, variants in _scenario_variants(sweep).items():
        for backend, solver in pairs:
            for variant in variants:
                reason = support_reason(config, Trial(scenario, backend, solver, variant))
                cell = (scenario, backend, solver, variant)
                if reason:
                    skipped.append((*cell, reason))
                else:
                    cells.append(cell)
    if not cells:
        why = skipped[0][-1] if skipped else "nothing named"
        raise ConfigError(f"the sweep has no runnable cell ({why})")
    return tuple(cells), tuple(skipped)


def _table(sweep: dict[str, Any], name: str) -> dict[str, Any]:
    value = sweep.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(
            f"sweep.{name} = {value!r}; allowed: a table [sweep.{name}] of key = values"
        )
    return value


def _check_value(key: str, value: Any, config: StudyConfig, base: list[str]) -> None:
    """One swept value, checked as strictly as ``compare`` checks it (before any work)."""
    where = f"sweep value {key} = {value!r}"
    if key in SPECIAL:
        SPECIAL[key].check(value, f"sweep value {key}")
        return
    try:
        apply_overrides(config, [*base, f"{key}={to_set(value)}"])
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


def _check_grid(
    grid: dict[str, Any], config: StudyConfig, base: list[str], table: str = "grid"
) -> None:
    for key, values in grid.items():
        _check_key(key, config)
        if not isinstance(values, list) or not values:
            empty = " is empty" if values == [] else ""
            raise ConfigError(
                f"sweep.{table}.{key} = {values!r}{empty}; allowed: a non-empty list of values"
            )
        for v in values:
            _check_value(key, v, config, base)


def _check_random(rnd: dict[str, Any], samples: int, config: StudyConfig, base: list[str]) -> None:
    for key, rng in rnd.items():
        _check_key(key, config)
        if key in SPECIAL and SPECIAL[key].integer:
            raise ConfigError(f"sweep.random.{key}: whole numbers are swept in [sweep.grid]")
        vector = isinstance(rng, list) and bool(rng) and isinstance(rng[0], list)
        pairs = rng if vector else [rng]
        for pair in pairs:
            if (
                not isinstance(pair, list)
                or len(pair) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair)
                or not (pair[0] <= pair[1])
            ):
                raise ConfigError(
                    f"sweep.random.{key} = {rng!r}; allowed: [low, high] with low <= high "
                    "(a list of them for vector keys)"
                )
            if pair[0] == pair[1] and samples:
                raise ConfigError(f"sweep.random.{key} = {rng!r} is an empty range")
        for end in (0, 1):  # both corners of the box must be allowed values
            corner = [pair[end] for pair in pairs]
            _check_value(key, corner if vector else corner[0], config, base)
    if rnd and samples == 0:
        raise ConfigError("sweep.random is given but sweep.samples = 0; set samples > 0")


def _seeds(sweep: dict[str, Any]) -> tuple[int, ...]:
    seeds = sweep.get("seeds", [0])
    if (
        not isinstance(seeds, list)
        or not seeds
        or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds)
    ):
        raise ConfigError(f"sweep.seeds = {seeds!r}; allowed: a non-empty list of integers >= 0")
    return tuple(seeds)


def _samples(sweep: dict[str, Any]) -> int:
    samples = sweep.get("samples", 0)
    if isinstance(samples, bool) or not isinstance(samples, int) or not 0 <= samples <= MAX_SAMPLES:
        raise ConfigError(
            f"sweep.samples = {samples!r}; allowed: an integer from 0 to {MAX_SAMPLES}"
        )
    return samples


def load_sweep(path: str | Path, config: StudyConfig | None = None) -> SweepSpec:
    """Parse and check a sweep file (unknown keys, empty ranges, bad cells are errors)."""
    config = config or StudyConfig()
    p = Path(path)
    data = read_toml(p, "--config", ConfigError)
    sweep = _sweep_table(data, p)
    seeds, samples = _seeds(sweep), _samples(sweep)
    grid, rnd, oat = _table(sweep, "grid"), _table(sweep, "random"), _table(sweep, "oat")
    # one design per key within the factorial part; one factor at a time is its own design
    # (a key may be both there and in the random one)
    for a_name, a, b_name, b in (("grid", grid, "random", rnd), ("grid", grid, "oat", oat)):
        both = sorted(set(a) & set(b))
        if both:
            raise ConfigError(
                f"sweep key {both[0]!r} is in both [sweep.{a_name}] and [sweep.{b_name}]"
            )
    base = data.get("base", {})
    if not isinstance(base, dict):
        raise ConfigError(f"{p}: base = {base!r}; allowed: a [base] table of section.key = value")
    base_items = tuple(f"{k}={to_set(v)}" for k, v in base.items())
    apply_overrides(config, list(base_items))  # fail now on bad base keys
    _check_grid(grid, config, list(base_items))
    _check_grid(oat, config, list(base_items), "oat")
    _check_random(rnd, samples, config, list(base_items))
    cells, skipped = _cells(sweep, apply_overrides(config, list(base_items)))
    scenarios = tuple(dict.fromkeys(c[0] for c in cells))
    spec = SweepSpec(
        scenarios, cells, seeds, dict(grid), dict(rnd), samples, base_items, dict(oat), skipped
    )
    total = planned_count(spec)
    if total > MAX_TRIALS:
        raise ConfigError(
            f"the sweep plans {total} trials; allowed: at most {MAX_TRIALS} (split it)"
        )
    return spec


def to_set(value: Any) -> str:
    """A TOML value as the right-hand side of a ``--set key=value`` string."""
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _draw(rng: np.random.Generator, spec: list[Any]) -> Any:
    if spec and isinstance(spec[0], list):
        return [float(rng.uniform(lo, hi)) for lo, hi in spec]
    return float(rng.uniform(spec[0], spec[1]))


def definition(spec: SweepSpec) -> dict[str, Any]:
    """What a results store is for: the resolved sweep file and the code stamp."""
    return {
        "sweep": {
            "scenarios": list(spec.scenarios),
            "cells": [list(c) for c in spec.cells],
            "skipped": [list(c) for c in spec.skipped],
            "oat": spec.oat,
            "seeds": list(spec.seeds),
            "grid": spec.grid,
            "random": spec.random,
            "samples": spec.samples,
            "base": list(spec.base),
        },
        "code": code_stamp(),
    }


def _grid_points(spec: SweepSpec) -> list[dict[str, Any]]:
    keys = sorted(spec.grid)
    if not keys:
        return [{}]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(spec.grid[k] for k in keys))]


def _oat_points(spec: SweepSpec) -> list[dict[str, Any]]:
    """One factor at a time: each value of each key alone (the base point first)."""
    if not spec.oat:
        return []
    return [{}] + [{k: v} for k in sorted(spec.oat) for v in spec.oat[k]]


def planned_count(spec: SweepSpec) -> int:
    """Trials the spec plans before identical definitions are merged (an upper bound)."""
    factorial = bool(spec.grid or spec.random or not spec.oat)
    points = math.prod(len(v) for v in spec.grid.values()) * max(spec.samples, 1) * factorial
    points += len(_oat_points(spec))
    return len(spec.cells) * points * len(spec.seeds)


def _own(params: dict[str, Any], scenario: str) -> dict[str, Any]:
    """The swept values that concern ``scenario``: another scenario's keys change nothing
    it computes, so they are dropped (and the trials they would duplicate merge)."""
    from study.scenarios import SCENARIOS

    return {
        k: v
        for k, v in params.items()
        if k.split(".", 1)[0] not in SCENARIOS or k.split(".", 1)[0] == scenario
    }


def _uses_seed(point: dict[str, Any]) -> bool:
    """Whether anything random in the trial uses its seed (measurement noise)."""
    return any(k.startswith("noise.") and v for k, v in point.items())


def plan_sweep(spec: SweepSpec) -> list[SweepTrial]:
    """Every distinct trial: cells x grid points (x random samples) x seeds, in a fixed order.

    Seeds only multiply trials whose measurement noise uses them; without noise every seed
    would repeat the same deterministic trial, so those trials keep seed 0 and identical
    definitions are planned once.
    """
    study = apply_overrides(StudyConfig(), list(spec.base)).study
    points: list[dict[str, Any]] = []
    if spec.grid or spec.random or not spec.oat:
        for gp in _grid_points(spec):
            if spec.samples:
                for i in range(spec.samples):
                    rng = study.rng(i, len(points))  # seeded by study.seed
                    draw = {k: _draw(rng, spec.random[k]) for k in sorted(spec.random)}
                    points.append({**gp, **draw, "_sample": i})
            else:
                points.append(gp)
    points += _oat_points(spec)
    trials: dict[str, SweepTrial] = {}
    for scenario, backend, solver, variant in spec.cells:
        for point in points:
            own = _own(point, scenario)
            params = tuple(
                sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in own.items())
            )
            for seed in spec.seeds if _uses_seed(own) else (0,):
                trial = SweepTrial(scenario, backend, solver, variant, params, seed, spec.base)
                keyed = trial.keyed()
                trials.setdefault(keyed.key, keyed)
    return list(trials.values())
