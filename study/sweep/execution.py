"""Running sweep trials: one process, a local process pool or a Dask cluster, one code path.

A trial never raises: an exception becomes status ``error`` with its reason, and every
finished trial is stored at once in its own transaction (:mod:`study.sweep.store`).
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from common.files import write_atomic
from study.config import StudyConfig, apply_overrides
from study.sweep.perturb import MeasurementModel, perturbed_models
from study.sweep.spec import NOISE_CHANNELS, SPECIAL, SweepSpec, SweepTrial, definition, plan_sweep
from study.sweep.store import SweepStore

__all__ = ["SweepOutcome", "execute_trial", "run_sweep"]


def execute_trial(trial: SweepTrial) -> dict[str, Any]:
    """Run one sweep trial; never raises (an exception becomes status ``error``)."""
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

    special = {k: v for k, v in trial.params if k in SPECIAL}
    config = apply_overrides(StudyConfig(), trial.settings())
    true, own = perturbed_models(trial.scenario, special)
    noise = {c: float(special.get(f"noise.{c}", 0.0)) for c in NOISE_CHANNELS}
    delay = int(special.get("delay.steps", 0))  # checked >= 0 when the sweep file was read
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
    *,
    retry_errors: bool = False,
    window: int | None = None,
) -> SweepOutcome:
    """Run every trial of ``spec`` not yet stored in ``out_dir/results.sqlite``.

    Parameters
    ----------
    spec : SweepSpec
        The parsed sweep file.
    out_dir : path
        The results folder; its store must hold this sweep's definition or nothing
        (:class:`~study.sweep.store.StoreError` otherwise, before any trial runs).
    executor_factory : callable, optional
        Builds a ``concurrent.futures.Executor`` (process pool or a Dask client's executor);
        None runs in this process.
    progress : callable, optional
        ``progress(done, total, failures)`` after each stored trial.
    retry_errors : bool
        Run the trials stored with status ``error`` again.
    window : int, optional
        Trials in flight at once on the executor (default: twice its workers); finished
        futures are dropped as soon as their result is stored, so memory stays bounded.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trials = plan_sweep(spec)
    store = SweepStore(out, definition(spec))
    try:
        if retry_errors:
            store.forget_errors()
        done = store.keys()
        todo = [t for t in trials if t.key not in done]
        write_atomic(
            out / "sweep.json",
            json.dumps({**definition(spec), "trials": len(trials)}, indent=1, default=list),
        )
        start = time.perf_counter()
        executor = executor_factory() if executor_factory is not None else None
        try:
            if executor is None:
                results: Iterable[dict[str, Any]] = (execute_trial(t) for t in todo)
            else:
                results = _windowed(executor, todo, window or 2 * _workers(executor))
            _drain(results, store, progress, len(trials) - len(todo), len(trials))
        finally:
            if executor is not None:
                _shutdown(executor)
        errors = store.count_errors()
    finally:
        store.close()
    return SweepOutcome(
        len(trials), len(trials) - len(todo), len(todo), errors, time.perf_counter() - start
    )


def _workers(executor: Executor) -> int:
    """How many trials an executor runs at once (1 if it does not say)."""
    return max(1, int(getattr(executor, "_max_workers", 0) or getattr(executor, "workers", 1)))


def _windowed(
    executor: Executor, trials: list[SweepTrial], window: int
) -> Iterator[dict[str, Any]]:
    """Results in completion order, with at most ``window`` trials submitted at a time."""
    pending = iter(trials)
    running = {executor.submit(execute_trial, t) for t in itertools.islice(pending, window)}
    while running:
        finished, running = wait(running, return_when=FIRST_COMPLETED)
        for future in finished:
            yield future.result()
        running |= {
            executor.submit(execute_trial, t) for t in itertools.islice(pending, len(finished))
        }


def _drain(
    results: Iterable[dict[str, Any]],
    store: SweepStore,
    progress: Callable[[int, int, int], None] | None,
    finished: int,
    total: int,
) -> None:
    failures = 0
    for result in results:
        store.add(result)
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
