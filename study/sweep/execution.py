"""Running sweep trials: one process, a local process pool or a Dask cluster, one code path.

A trial never raises: an exception becomes status ``error`` with its reason, and every
finished trial is stored at once in its own transaction (:mod:`study.sweep.store`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from study.config import ConfigError, StudyConfig, apply_overrides
from study.sweep.perturb import MeasurementModel, perturbed_models
from study.sweep.spec import NOISE_CHANNELS, SPECIAL_KEYS, SweepSpec, SweepTrial, plan_sweep, to_set
from study.sweep.store import connect, count_errors, store_result, stored_keys

__all__ = ["SweepOutcome", "execute_trial", "run_sweep"]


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
        f"{k}={to_set(list(v) if isinstance(v, tuple) else v)}"
        for k, v in params.items()
        if k not in SPECIAL_KEYS and k != "_sample"
    ]
    config = apply_overrides(StudyConfig(), list(trial.base) + settings)
    true, own = perturbed_models(trial.scenario, special)
    noise = {c: float(special.get(f"noise.{c}", 0.0)) for c in NOISE_CHANNELS}
    delay = int(special.get("delay.steps", 0))
    if delay < 0:
        raise ConfigError(f"delay.steps = {delay}; allowed: >= 0")
    observe = None
    if any(noise.values()) or delay or special.get("mismatch.toe_x"):
        observe = MeasurementModel(
            float(special.get("mismatch.toe_x", 0.0)), noise, delay, trial.seed
        )
    cell = CompareTrial(trial.scenario, trial.backend, trial.solver, trial.variant)
    run = run_trial(config, cell, plant=true, controller_model=own, observe=observe)
    s = config.study
    row = summary_row(
        run, s.success_velocity_tol, s.success_pitch_tol, s.deadline, virtual_com_series(run)
    )
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()
    }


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
    con = connect(db)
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
        errors = count_errors(con)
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
        store_result(con, result)
        finished += 1
        failures += result["status"] != "ok"
        if progress:
            progress(finished, total, failures)


def _shutdown(executor: Executor) -> None:
    """Stop the executor; pending trials are cancelled where the executor supports it
    (concurrent.futures pools do; Dask's ClientExecutor has no ``cancel_futures``)."""
    import inspect

    if "cancel_futures" in inspect.signature(executor.shutdown).parameters:
        executor.shutdown(cancel_futures=True)
    else:
        executor.shutdown()
