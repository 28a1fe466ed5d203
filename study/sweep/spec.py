"""The sweep file: its cells, swept keys and seeds, and the trials it plans (keyed by hash)."""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from common.suggest import closest, did_you_mean
from common.toml import read_toml
from study.config import ConfigError, StudyConfig, apply_overrides

__all__ = [
    "NOISE_CHANNELS",
    "SPECIAL_KEYS",
    "SweepSpec",
    "SweepTrial",
    "load_sweep",
    "plan_sweep",
    "to_set",
]

#: Swept keys that are not study-config keys (see :mod:`study.sweep`).
SPECIAL_KEYS = (
    "mismatch.mass", "mismatch.inertia", "mismatch.rest_length", "mismatch.hip_offset_x",
    "mismatch.hip_offset_z", "mismatch.toe_x", "noise.px", "noise.pz", "noise.phi",
    "noise.vx", "noise.vz", "noise.phidot", "delay.steps", "env.friction",
)  # fmt: skip
NOISE_CHANNELS = ("px", "pz", "phi", "vx", "vz", "phidot")


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file."""

    scenario: str
    cells: tuple[tuple[str, str, str], ...]  # (backend, solver, variant)
    seeds: tuple[int, ...]
    grid: dict[str, list[Any]]
    random: dict[str, list[Any]]
    samples: int
    base: tuple[str, ...]  # --set-style overrides


@dataclass(frozen=True)
class SweepTrial:
    """One trial: a cell, a parameter point and a seed."""

    scenario: str
    backend: str
    solver: str
    variant: str
    params: tuple[tuple[str, Any], ...]
    seed: int
    base: tuple[str, ...]

    @property
    def key(self) -> str:
        """Hash of the fully resolved trial definition (the store's primary key)."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _check_key(key: str, config: StudyConfig) -> None:
    """A swept key is a special key or an existing ``section.key`` of the study config."""
    if key in SPECIAL_KEYS:
        return
    if "." not in key:
        raise ConfigError(
            f"swept key {key!r}: expected section.key or one of {', '.join(SPECIAL_KEYS)}"
        )
    section, name = key.split(".", 1)
    current = getattr(config, section, None)
    if current is None:
        hint = did_you_mean(key, SPECIAL_KEYS, cutoff=0.6)
        raise ConfigError(f"swept key {key!r} does not exist{hint}")
    names = [f.name for f in fields(current)]
    if name not in names:
        close = closest(name, names)
        hint = f"; did you mean {section}.{close}?" if close else ""
        raise ConfigError(f"swept key {key!r} does not exist{hint}")


_SWEEP_KEYS = ("scenario", "backends", "variants", "seeds", "samples", "grid", "random")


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


def _cells(sweep: dict[str, Any]) -> tuple[str, tuple[tuple[str, str, str], ...]]:
    """The scenario and its (backend, solver, variant) cells."""
    from study.config import BIPED_CASES, MONOPED_VARIANTS, SCENARIOS, registered_backends

    scenario = sweep.get("scenario", "monoped_leap")
    if scenario not in SCENARIOS:
        raise ConfigError(f"sweep.scenario = {scenario!r}; allowed: {', '.join(SCENARIOS)}")
    variants_allowed = {
        "hopper_slip": ("",),
        "monoped_leap": MONOPED_VARIANTS,
        "biped_leap": BIPED_CASES,
    }[scenario]
    variants = tuple(sweep.get("variants", [variants_allowed[0]]))
    for v in variants:
        if v not in variants_allowed:
            names = ", ".join(repr(x) for x in variants_allowed)
            raise ConfigError(f"sweep.variants contains {v!r}; allowed for {scenario}: {names}")
    backends = registered_backends()
    cells = []
    for entry in sweep.get("backends", ["decoupled"]):
        backend, _, solver = str(entry).partition(":")
        if backend not in backends:
            raise ConfigError(
                f"sweep.backends contains {entry!r}; allowed: "
                f"{', '.join(backends)} (optionally backend:solver)"
            )
        if not solver and backend in ("traction_qp", "mpc"):
            solver = "daqp"
        cells.extend((backend, solver, v) for v in variants)
    return scenario, tuple(cells)


def _check_ranges(
    grid: dict[str, Any], rnd: dict[str, Any], samples: int, config: StudyConfig
) -> None:
    for key, values in grid.items():
        _check_key(key, config)
        if not isinstance(values, list) or not values:
            raise ConfigError(f"sweep.grid.{key} = {values!r} is empty; allowed: a non-empty list")
    for key, rng in rnd.items():
        _check_key(key, config)
        pairs = rng if rng and isinstance(rng[0], list) else [rng]
        for pair in pairs:
            if (
                len(pair) != 2
                or not all(isinstance(v, int | float) for v in pair)
                or not (pair[0] <= pair[1])
            ):
                raise ConfigError(
                    f"sweep.random.{key} = {rng!r}; allowed: [low, high] with low <= high "
                    "(a list of them for vector keys)"
                )
            if pair[0] == pair[1] and samples:
                raise ConfigError(f"sweep.random.{key} = {rng!r} is an empty range")
    if rnd and samples == 0:
        raise ConfigError("sweep.random is given but sweep.samples = 0; set samples > 0")


def load_sweep(path: str | Path, config: StudyConfig | None = None) -> SweepSpec:
    """Parse and check a sweep file (unknown keys, empty ranges, bad cells are errors)."""
    config = config or StudyConfig()
    p = Path(path)
    data = read_toml(p, "--config", ConfigError)
    sweep = _sweep_table(data, p)
    scenario, cells = _cells(sweep)
    seeds = sweep.get("seeds", [0])
    if not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise ConfigError(f"sweep.seeds = {seeds!r}; allowed: a non-empty list of integers >= 0")
    grid = sweep.get("grid", {})
    rnd = sweep.get("random", {})
    samples = sweep.get("samples", 0)
    if not isinstance(samples, int) or samples < 0:
        raise ConfigError(f"sweep.samples = {samples!r}; allowed: an integer >= 0")
    _check_ranges(grid, rnd, samples, config)
    base_items = tuple(f"{k}={to_set(v)}" for k, v in data.get("base", {}).items())
    apply_overrides(config, list(base_items))  # fail now on bad base keys
    return SweepSpec(scenario, cells, tuple(seeds), dict(grid), dict(rnd), samples, base_items)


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


def plan_sweep(spec: SweepSpec) -> list[SweepTrial]:
    """Every trial: cells x grid points (x random samples) x seeds, in a fixed order."""
    keys = sorted(spec.grid)
    grid_points = (
        [dict(zip(keys, combo)) for combo in itertools.product(*(spec.grid[k] for k in keys))]
        if keys
        else [{}]
    )
    points: list[dict[str, Any]] = []
    for gp in grid_points:
        if spec.samples:
            for i in range(spec.samples):
                rng = np.random.default_rng([i, len(points)])
                draw = {k: _draw(rng, spec.random[k]) for k in sorted(spec.random)}
                points.append({**gp, **draw, "_sample": i})
        else:
            points.append(gp)
    trials = []
    for backend, solver, variant in spec.cells:
        for point in points:
            for seed in spec.seeds:
                params = tuple(
                    sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in point.items())
                )
                trials.append(
                    SweepTrial(spec.scenario, backend, solver, variant, params, seed, spec.base)
                )
    return trials
