"""Robustness sweeps: model mismatch, sensor noise, delay, friction, touchdown state.

A sweep file (``sweeps/example.toml``) names the scenario, the (backend, solver, variant)
cells, the seeds, and the swept keys as a grid or as seeded uniform samples::

    [sweep]
    scenario = "monoped_leap"
    backends = ["decoupled", "traction_qp:daqp", "mpc:daqp"]
    variants = ["improved"]
    seeds = [0]
    samples = 0                      # > 0: that many random draws from [sweep.random]

    [sweep.grid]
    "mismatch.mass" = [-0.3, 0.0, 0.3]

    [sweep.random]
    "noise.phi" = [0.0, 0.02]

    [base]                           # --set-style keys applied to every trial
    "monoped_leap.contact_model" = "unilateral"

Swept keys are any study-config key (``monoped_leap.touchdown_velocity``, vectors as lists;
random ranges per component) or one of :data:`SPECIAL_KEYS`: ``mismatch.mass`` /
``mismatch.inertia`` / ``mismatch.rest_length`` (relative error of the *true plant* against
the controller's model, 0.1 = +10 %), ``mismatch.hip_offset_x`` / ``_z`` [m] (absolute),
``mismatch.toe_x`` [m] (error of the toe position estimate the controller sees),
``noise.<px|pz|phi|vx|vz|phidot>`` (std of white Gaussian measurement noise, SI units,
seeded per trial), ``delay.steps`` (whole control periods of measurement delay) and
``env.friction`` (the true ground's friction coefficient, known to the controller).

Every trial is keyed by a hash of its fully resolved definition and stored in
``DIR/results.sqlite`` in its own transaction as soon as it finishes; a re-run skips stored
trials, so an interrupted sweep resumes without recomputing or corrupting anything. A trial
that raises is stored with status ``error`` and its message. Execution goes through a
``concurrent.futures`` executor: a local process pool, or a Dask cluster's executor
(``--dask local`` or ``--scheduler tcp://host:port``) - the same code path.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import sqlite3
import time
import tomllib
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, as_completed
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from study.config import ConfigError, StudyConfig, apply_overrides

__all__ = [
    "SPECIAL_KEYS",
    "SweepSpec",
    "SweepTrial",
    "load_sweep",
    "plan_sweep",
    "run_sweep",
    "stored_keys",
]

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
    if key in SPECIAL_KEYS:
        return
    if "." not in key:
        raise ConfigError(
            f"swept key {key!r}: expected section.key or one of {', '.join(SPECIAL_KEYS)}"
        )
    section, name = key.split(".", 1)
    try:
        current = getattr(config, section)
    except AttributeError:
        import difflib

        close = difflib.get_close_matches(key, list(SPECIAL_KEYS), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"swept key {key!r} does not exist{hint}") from None
    names = [f.name for f in fields(current)]
    if name not in names:
        import difflib

        close = difflib.get_close_matches(name, names, n=1, cutoff=0.5)
        hint = f"; did you mean {section}.{close[0]}?" if close else ""
        raise ConfigError(f"swept key {key!r} does not exist{hint}")


def load_sweep(path: str | Path, config: StudyConfig | None = None) -> SweepSpec:
    """Parse and check a sweep file (unknown keys, empty ranges, bad cells are errors)."""
    from study.config import BIPED_CASES, MONOPED_VARIANTS, SCENARIOS, registered_backends

    backends = registered_backends()

    config = config or StudyConfig()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"--config {p}: no such file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"--config {p}: malformed TOML: {err}") from None
    unknown = set(data) - {"sweep", "base"}
    if unknown:
        raise ConfigError(f"{p}: unknown section(s) {sorted(unknown)}; allowed: sweep, base")
    sweep = data.get("sweep")
    if not isinstance(sweep, dict):
        raise ConfigError(f"{p}: missing [sweep] table")
    allowed = {"scenario", "backends", "variants", "seeds", "samples", "grid", "random"}
    bad = set(sweep) - allowed
    if bad:
        raise ConfigError(
            f"{p}: unknown key(s) sweep.{sorted(bad)[0]}; allowed: {', '.join(sorted(allowed))}"
        )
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
        for v in variants:
            cells.append((backend, solver, v))
    seeds = sweep.get("seeds", [0])
    if not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise ConfigError(f"sweep.seeds = {seeds!r}; allowed: a non-empty list of integers >= 0")
    grid = sweep.get("grid", {})
    rnd = sweep.get("random", {})
    samples = sweep.get("samples", 0)
    if not isinstance(samples, int) or samples < 0:
        raise ConfigError(f"sweep.samples = {samples!r}; allowed: an integer >= 0")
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
    base = data.get("base", {})
    base_items = tuple(f"{k}={_to_set(v)}" for k, v in base.items())
    apply_overrides(config, list(base_items))  # fail now on bad base keys
    return SweepSpec(
        scenario, tuple(cells), tuple(seeds), dict(grid), dict(rnd), samples, base_items
    )


def _to_set(value: Any) -> str:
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


# ----------------------------------------------------------------------------- execution
class _Observer:
    """Measurement model: toe estimate error, seeded white noise, whole-period delay."""

    def __init__(self, toe_x: float, noise: dict[str, float], delay: int, seed: int) -> None:
        self.toe_x = toe_x
        self.std = np.array([noise.get(c, 0.0) for c in NOISE_CHANNELS])
        self.delay = delay
        self.rng = np.random.default_rng(seed)
        self.buffer: list = []

    def __call__(self, state):
        x, xdot = state.x, state.xdot
        if self.std.any():
            n = self.rng.normal(0.0, 1.0, 6) * self.std
            x, xdot = x + n[:3], xdot + n[3:]
        toes = state.toes
        if self.toe_x:
            toes = toes.copy()
            toes[:, 0] += self.toe_x
        seen = state._replace(x=x, xdot=xdot, toes=toes)
        self.buffer.append(seen)
        if len(self.buffer) > self.delay + 1:
            self.buffer.pop(0)
        old = self.buffer[0]
        # contact is known at once (the toe switch); the continuous state comes late
        return old._replace(t=state.t, contact=state.contact, toes=seen.toes)


def _models(scenario: str, special: dict[str, Any]):
    import plants

    factory = {
        "hopper_slip": plants.raibert_hopper,
        "monoped_leap": plants.offset_hip_monoped,
        "biped_leap": plants.sagittal_biped,
    }[scenario]
    nominal = factory()
    friction = special.get("env.friction")
    own = factory() if friction is None else factory(friction=float(friction))
    legs = tuple(
        replace(
            leg,
            hip_offset=(
                leg.hip_offset[0] + special.get("mismatch.hip_offset_x", 0.0),
                leg.hip_offset[1] + special.get("mismatch.hip_offset_z", 0.0),
            ),
            rest_length=leg.rest_length * (1 + special.get("mismatch.rest_length", 0.0)),
        )
        for leg in own.legs
    )
    true = plants.FloatingTorsoModel(
        mass=nominal.mass * (1 + special.get("mismatch.mass", 0.0)),
        inertia=nominal.inertia * (1 + special.get("mismatch.inertia", 0.0)),
        legs=legs,
        gravity=nominal.gravity,
        friction=own.friction,
        name=nominal.name,
    )
    return true, own


def execute_trial(trial: SweepTrial) -> dict[str, Any]:
    """Run one sweep trial; never raises (an exception becomes status ``error``)."""
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    start = time.perf_counter()
    out: dict[str, Any] = {"key": trial.key, "trial": asdict(trial)}
    try:
        out["row"] = _run(trial)
        out["status"] = "ok"
        out["error"] = ""
    except Exception as err:  # recorded with its reason; the sweep goes on
        out["row"] = None
        out["status"] = "error"
        out["error"] = f"{type(err).__name__}: {err}"
    out["seconds"] = time.perf_counter() - start
    return out


def _run(trial: SweepTrial) -> dict[str, Any]:
    from study.metrics import summary_row, virtual_com_series
    from study.runner import Trial as CompareTrial
    from study.runner import run_trial

    params = dict(trial.params)
    special = {k: v for k, v in params.items() if k in SPECIAL_KEYS}
    settings = [
        f"{k}={_to_set(list(v) if isinstance(v, tuple) else v)}"
        for k, v in params.items()
        if k not in SPECIAL_KEYS and k != "_sample"
    ]
    config = apply_overrides(StudyConfig(), list(trial.base) + settings)
    true, own = _models(trial.scenario, special)
    noise = {c: float(special.get(f"noise.{c}", 0.0)) for c in NOISE_CHANNELS}
    delay = int(special.get("delay.steps", 0))
    if delay < 0:
        raise ConfigError(f"delay.steps = {delay}; allowed: >= 0")
    observe = None
    if any(noise.values()) or delay or special.get("mismatch.toe_x"):
        observe = _Observer(float(special.get("mismatch.toe_x", 0.0)), noise, delay, trial.seed)
    cell = CompareTrial(trial.scenario, trial.backend, trial.solver, trial.variant)
    run = run_trial(config, cell, plant=true, controller_model=own, observe=observe)
    s = config.study
    row = summary_row(
        run, s.success_velocity_tol, s.success_pitch_tol, s.deadline, virtual_com_series(run)
    )
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()
    }


# ----------------------------------------------------------------------------- store
_SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    key TEXT PRIMARY KEY,
    scenario TEXT, backend TEXT, solver TEXT, variant TEXT, seed INTEGER,
    params TEXT,         -- JSON object of the swept values
    status TEXT,         -- ok | error
    error TEXT,
    row TEXT,            -- JSON summary row (study.metrics.SUMMARY_COLUMNS)
    seconds REAL,        -- wall time of the trial [s]
    finished REAL        -- unix time
)
"""


def _connect(path: Path) -> sqlite3.Connection:
    con = sqlite3.connect(path, timeout=30)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute(_SCHEMA)
    return con


def stored_keys(path: Path) -> set[str]:
    """Keys of the trials already in the store."""
    if not path.exists():
        return set()
    con = _connect(path)
    try:
        return {k for (k,) in con.execute("SELECT key FROM trials")}
    finally:
        con.close()


def _store(con: sqlite3.Connection, result: dict[str, Any]) -> None:
    t = result["trial"]
    with con:  # one transaction per finished trial
        con.execute(
            "INSERT OR IGNORE INTO trials VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
            (
                result["key"],
                t["scenario"],
                t["backend"],
                t["solver"],
                t["variant"],
                t["seed"],
                json.dumps(dict(t["params"]), default=list),
                result["status"],
                result["error"],
                json.dumps(result["row"]),
                result["seconds"],
                time.time(),
            ),
        )


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did."""

    total: int
    skipped: int
    computed: int
    errors: int
    seconds: float


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    executor_factory: Callable[[], Executor] | None = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> SweepOutcome:
    """Run every trial of ``spec`` not yet stored in ``out_dir/results.sqlite``.

    ``executor_factory`` builds a ``concurrent.futures.Executor`` (process pool or a Dask
    client's executor); None runs in this process. ``progress(done, total, failures)``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    db = out / "results.sqlite"
    trials = plan_sweep(spec)
    done = stored_keys(db)
    todo = [t for t in trials if t.key not in done]
    con = _connect(db)
    (out / "sweep.json").write_text(
        json.dumps(
            {
                "scenario": spec.scenario,
                "cells": spec.cells,
                "grid": spec.grid,
                "random": spec.random,
                "samples": spec.samples,
                "seeds": spec.seeds,
                "base": spec.base,
                "trials": len(trials),
            },
            indent=1,
            default=list,
        )
    )
    start = time.perf_counter()
    finished = len(trials) - len(todo)
    executor = executor_factory() if executor_factory is not None else None
    try:
        if executor is None:
            results: Iterable[dict[str, Any]] = (execute_trial(t) for t in todo)
        else:
            futures = [executor.submit(execute_trial, t) for t in todo]
            results = (f.result() for f in as_completed(futures))
        _drain(results, con, progress, finished, len(trials))
        errors = _count_errors(con)
    finally:
        if executor is not None:
            _shutdown(executor)
        con.close()
    return SweepOutcome(
        len(trials), len(trials) - len(todo), len(todo), errors, time.perf_counter() - start
    )


def _drain(results, con, progress, finished, total) -> None:
    failures = 0
    for result in results:
        _store(con, result)
        finished += 1
        failures += result["status"] != "ok"
        if progress:
            progress(finished, total, failures)


def _count_errors(con: sqlite3.Connection) -> int:
    return int(con.execute("SELECT COUNT(*) FROM trials WHERE status != 'ok'").fetchone()[0])


def _shutdown(executor: Executor) -> None:
    """Stop the executor; pending trials are cancelled where the executor supports it
    (concurrent.futures pools do; Dask's ClientExecutor has no ``cancel_futures``)."""
    import inspect

    if "cancel_futures" in inspect.signature(executor.shutdown).parameters:
        executor.shutdown(cancel_futures=True)
    else:
        executor.shutdown()
