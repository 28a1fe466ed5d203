"""Running sweep trials: one process, a local process pool or a Dask cluster, one code path.

A trial never raises: an exception becomes status ``error`` with its reason, and every
finished trial is stored at once in its own transaction (:mod:`study.sweep.store`). An
interruption stops a local pool's workers at once (:func:`study.workers.stop_pool`).
``limit`` runs a seeded subset of the plan (the same trials every time, for smoke tests;
every cell's nominal trial first, :func:`select`); :func:`estimate_sweep` says what a run
would do and about how long it would take. A run writes ``sweep.json`` (the definition,
the planned trials, each factor's nominal value and unit) before its trials and
``claims.json`` (the model-reliance claim judged from every stored trial,
:mod:`study.sweep.verdict`) after them.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from common.files import write_atomic
from study.claims import claims_json
from study.config import StudyConfig, apply_overrides
from study.sweep.factors import factor_units, nominal_values
from study.sweep.perturb import MeasurementModel, perturbed_models
from study.sweep.spec import NOISE_CHANNELS, SPECIAL, SweepSpec, SweepTrial, definition, plan_sweep
from study.sweep.store import SweepStore
from study.sweep.verdict import model_reliance_claim
from study.workers import stop_pool, uninterrupted

__all__ = [
    "SweepEstimate",
    "SweepOutcome",
    "estimate_sweep",
    "execute_trial",
    "run_sweep",
    "write_claims",
]

#: The random stream (:meth:`study.config.StudySettings.rng`) that picks ``limit`` trials.
SUBSET_STREAM = (2**31 - 1,)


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
    """What :func:`run_sweep` did: trials planned, selected (``limit``; else all), already
    stored among them, computed, stored with status ``error`` (all of the store) and the
    wall time of computing them [s] (executor start-up included, ``claims.json`` not)."""

    total: int
    selected: int
    skipped: int
    computed: int
    errors: int
    seconds: float


def select(spec: SweepSpec, trials: list[SweepTrial], limit: int | None) -> list[SweepTrial]:
    """The first ``limit`` trials of a seeded ranking of ``trials`` (:data:`SUBSET_STREAM`),
    in plan order: the same every time, and a smaller limit picks a subset of a larger
    one's trials. All of them without a limit.

    The ranking goes by parameter point, every cell's trial of a point together (so that
    cells are compared at the same points): the nominal point first (no swept value: what
    every change is measured from), then alternately a point of the random design and one
    of the rest (one factor at a time, grid), each drawn from its own seeded permutation,
    so a small subset still feeds both analyses of the report.
    """
    if limit is None or limit >= len(trials):
        return trials
    rng = apply_overrides(StudyConfig(), list(spec.base)).study.rng(*SUBSET_STREAM)
    points: dict[tuple, list[int]] = {}
    for i, t in enumerate(trials):
        points.setdefault(t.params, []).append(i)
    drawn = [p for p in points if "_sample" in dict(p)]
    rest = [p for p in points if p and "_sample" not in dict(p)]
    shuffled = [[group[j] for j in rng.permutation(len(group))] for group in (rest, drawn)]
    order = [(), *(p for pair in itertools.zip_longest(*shuffled) for p in pair if p)]
    ranked = [i for p in order for i in points.get(p, [])]
    return [trials[i] for i in sorted(ranked[:limit])]


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    executor_factory: Callable[[], Executor] | None = None,
    progress: Callable[[int, int, int], None] | None = None,
    *,
    retry_errors: bool = False,
    window: int | None = None,
    limit: int | None = None,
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
    limit : int, optional
        Run only this many trials of the plan, a seeded subset (:func:`select`); a later
        run without it completes the plan.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trials = plan_sweep(spec)
    chosen = select(spec, trials, limit)
    store = SweepStore(out, definition(spec))
    try:
        if retry_errors:
            store.forget_errors()
        done = store.keys()
        todo = [t for t in chosen if t.key not in done]
        write_atomic(out / "sweep.json", json.dumps(_described(spec, len(trials)), indent=1))
        start = time.perf_counter()
        executor = executor_factory() if executor_factory is not None else None
        try:
            if executor is None:
                results: Iterable[dict[str, Any]] = (execute_trial(t) for t in todo)
            else:
                results = _windowed(executor, todo, window or 2 * _workers(executor))
            _drain(results, store, progress, len(chosen) - len(todo), len(chosen))
        except BaseException:  # an interruption or a dead worker: stop at once
            if executor is not None:
                _stop(executor)
            raise
        if executor is not None:
            _shutdown(executor)
        errors = store.count_errors()
        seconds = time.perf_counter() - start  # the trials' wall time, pool start-up included
    finally:
        store.close()
    write_claims(out, spec, len(trials))
    return SweepOutcome(
        len(trials), len(chosen), len(chosen) - len(todo), len(todo), errors, seconds
    )


def _described(spec: SweepSpec, trials: int) -> dict[str, Any]:
    """``sweep.json``: the definition, the planned trials, and each factor's nominal value
    per scenario and unit (:mod:`study.sweep.factors`), which the report reads."""
    return json.loads(
        json.dumps(
            {
                **definition(spec),
                "trials": trials,
                "nominal": nominal_values(spec),
                "units": factor_units(spec),
            },
            default=list,
        )
    )


def write_claims(out: Path, spec: SweepSpec, trials: int) -> Path:
    """``out/claims.json``: the model-reliance claim judged from the trials stored so far
    (:func:`study.sweep.verdict.model_reliance_claim`), a list in compare's form."""
    config = apply_overrides(StudyConfig(), list(spec.base))
    plants = {s: str(config.section(s).plant) for s in spec.scenarios}
    claim = model_reliance_claim(out, nominal_values(spec), trials, plants)
    return write_atomic(out / "claims.json", json.dumps(claims_json([claim]), indent=1))


@dataclass(frozen=True)
class SweepEstimate:
    """What a sweep run would do (:func:`estimate_sweep`): trials planned, selected,
    already stored among them and to run, the estimated time on one worker [s] and how
    it was sampled."""

    planned: int
    selected: int
    stored: int
    todo: int
    seconds: float
    sample: str


def estimate_sweep(
    spec: SweepSpec, out_dir: Path | None, limit: int | None, retry_errors: bool = False
) -> SweepEstimate:
    """Plan the sweep, count what ``out_dir`` already stores (a store of another definition
    is refused, as a run would), and time one trial to run of each (backend, solver,
    variant) cell in this process, after one untimed warm-up trial (imports, caches): the
    estimate is the sum over the trials to run of their cell's time. Nothing is written."""
    trials = plan_sweep(spec)
    chosen = select(spec, trials, limit)
    done: set[str] = set()
    if out_dir is not None and (out_dir / "results.sqlite").is_file():
        store = SweepStore(out_dir, definition(spec), lock=False)
        try:
            done = store.keys() - (store.keys("error") if retry_errors else set())
        finally:
            store.close()
    todo = [t for t in chosen if t.key not in done]
    cost: dict[tuple[str, str, str], float] = {}
    if todo:
        execute_trial(todo[0])  # warm-up: the first trial of a process pays for its imports
    for trial in todo:
        cell = (trial.backend, trial.solver, trial.variant)
        if cell not in cost:
            cost[cell] = execute_trial(trial)["seconds"]
    seconds = sum(cost[(t.backend, t.solver, t.variant)] for t in todo)
    sample = ", ".join(f"{'/'.join(p for p in cell if p)} {s:.2f} s" for cell, s in cost.items())
    return SweepEstimate(
        len(trials), len(chosen), len(chosen) - len(todo), len(todo), seconds, sample or "none"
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
        with uninterrupted():  # an interruption never rolls back a finished trial
            store.add(result)
        finished += 1
        failures += result["status"] != "ok"
        if progress:
            progress(finished, total, failures)


def _stop(executor: Executor) -> None:
    """Stop at once: a process pool's workers are terminated, other executors shut down."""
    if isinstance(executor, ProcessPoolExecutor):
        stop_pool(executor)
    else:
        _shutdown(executor)


def _shutdown(executor: Executor) -> None:
    """Stop the executor; pending trials are cancelled where the executor supports it
    (concurrent.futures pools do; Dask's ClientExecutor has no ``cancel_futures``)."""
    import inspect

    if "cancel_futures" in inspect.signature(executor.shutdown).parameters:
        executor.shutdown(cancel_futures=True)
    else:
        executor.shutdown()
