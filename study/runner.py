"""The comparison study: scenarios x backends x solvers x variants x starting conditions, run
and written to disk.

Output directory layout (stable; tests and downstream users parse it):
``summary.csv``, ``summary.json`` (rows of :data:`study.metrics.SUMMARY_COLUMNS`),
``trajectories/<scenario>__<backend>[__<solver>][__<variant>][__d<draw>].csv``,
``horizons/<same>.csv`` (a horizon backend's predictions at each re-plan,
:func:`study.metrics.horizon_table`),
``cases.csv`` / ``cases.json`` (each case run from several drawn starting conditions: success
fraction with its confidence interval and error quantiles, :mod:`study.cases`),
``claims.json`` (the paper's claims judged on this run), ``config.toml`` (resolved),
``provenance.json``,
``scenarios.json`` (what each scenario declares: template, variants, report figures), and
what :mod:`reports` renders: ``figures/``, ``report.html``, ``report.pdf``; ``outputs.json``
lists every file the run wrote (:mod:`study.outputs`).

Every trial is isolated: whatever it raises becomes its row (status ``failed`` for the
project's own errors while building it, ``error`` with ``Type: message`` for anything else)
and the study goes on. Every file is written atomically; ``config.toml``,
``provenance.json`` (with ``planned_trials``), ``scenarios.json`` and an empty summary
first, then after each finished trial its trajectory and the whole ``summary.csv`` /
``summary.json`` so far (rows in plan order), so an interrupted run keeps every finished
trial; then the caller's timing pass (``compare``: ``timing.json``, ``timing.csv``),
``cases`` and ``claims.json`` last.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import zlib
from collections.abc import Callable, Generator, Mapping, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from common.errors import StudyError
from common.suggest import unknown_choice
from controllers import available_backends, make_backend
from controllers.registry import backend_class
from plants import FloatingTorsoModel, HybridState
from study.cases import CASE_COLUMNS, case_rows
from study.claims import Claim, Comparison, build_claims, claims_json, fig3_values
from study.config import StudyConfig, to_toml
from study.metrics import (
    SUMMARY_COLUMNS,
    horizon_table,
    skipped_row,
    summary_row,
    trajectory_table,
    virtual_com_series,
)
from study.outputs import OutputFolder
from study.scenarios import ScenarioRun, get_scenario
from study.scenarios.base import ORACLE
from study.workers import process_pool, stop_pool, uninterrupted

__all__ = [
    "Trial",
    "TrialOutcome",
    "execute",
    "plan_trials",
    "provenance",
    "run_study",
    "starting_conditions",
    "trial_name",
]

PACKAGES = (
    "numpy",
    "scipy",
    "casadi",
    "pandas",
    "matplotlib",
    "osqp",
    "clarabel",
    "daqp",
    "cvxpy",
    "jinja2",
    "weasyprint",
    "mujoco",
    "numba",
)


@dataclass(frozen=True)
class Trial:
    """One (scenario, backend, solver, variant, starting condition) cell of the study.

    Attributes
    ----------
    scenario, backend, solver, variant : str
        The cell ('' for no solver / no variant).
    draw : int
        Index of the starting condition among the variant's draws
        (:meth:`study.scenarios.base.Scenario.draws`), 0 without draws.
    start : tuple of (str, value) pairs
        The drawn starting condition as overrides of the scenario's config fields; empty:
        the config's own values (a scenario without draws, the sweeps, :func:`study.run`).
    """

    scenario: str
    backend: str
    solver: str
    variant: str
    draw: int = 0
    start: tuple[tuple[str, Any], ...] = ()

    @property
    def start_text(self) -> str:
        """The drawn starting condition as ``key=value`` pairs ('' without one): the
        ``start`` column of the summary."""
        return " ".join(f"{k}={_shown(v)}" for k, v in self.start)


def _shown(value: Any) -> str:
    """A drawn value in ``start``: numbers to 6 significant digits, pairs as ``(a, b)``."""
    if isinstance(value, tuple | list):
        return "(" + ", ".join(_shown(v) for v in value) + ")"
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def trial_name(t: Trial) -> str:
    """File stem of a trial's trajectory: ``<scenario>__<backend>[__<solver>][__<variant>]``
    and ``__d<draw>`` (two digits at least) for a drawn starting condition."""
    parts = [t.scenario, t.backend] + [p for p in (t.solver, t.variant) if p]
    if t.start:
        parts.append(f"d{t.draw:02d}")
    return "__".join(parts)


def _stream(*names: str) -> int:
    """A stable 32-bit random-stream id of ``names`` (the same in every process and run)."""
    return zlib.crc32("/".join(names).encode())


def starting_conditions(
    config: StudyConfig, scenario: str, variant: str
) -> tuple[tuple[tuple[str, Any], ...], ...]:
    """The starting conditions ``variant`` of ``scenario`` runs from
    (:meth:`~study.scenarios.base.Scenario.draws`), drawn from the study's seed and a stream
    of (scenario, variant) alone, so every backend and solver gets the same draws (a paired
    comparison) and a run with more draws keeps the first ones."""
    spec = get_scenario(scenario)
    cfg = config.section(scenario)
    rng = config.study.rng(_stream(scenario, variant))
    return tuple(tuple(sorted(d.items())) for d in spec.draws(cfg, spec.variant(variant), rng))


def plan_trials(config: StudyConfig) -> list[Trial]:
    """Every cell the config asks for, in a deterministic order: scenarios, backends,
    solvers (the backend's section), variants (the scenario's section)."""
    s = config.study
    starts = {
        (scenario, variant): starting_conditions(config, scenario, variant)
        for scenario in s.scenarios
        for variant in config.selected(scenario)
    }
    trials = [
        Trial(scenario, backend, solver, variant, i, start)
        for scenario in s.scenarios
        for backend in s.backends
        for solver in config.selected(backend)
        for variant in config.selected(scenario)
        for i, start in enumerate(starts[scenario, variant])
    ]
    if s.oracle:
        for scenario in s.scenarios:
            variants = config.selected(scenario)
            if not get_scenario(scenario).oracle_per_variant:
                variants = variants[:1]  # the variants share the initial state
            trials += [
                Trial(scenario, ORACLE, "ipopt", v, i, start)
                for v in variants
                for i, start in enumerate(starts[scenario, v])
            ]
    return trials


def support_reason(config: StudyConfig, trial: Trial) -> str:
    """Why a pairing cannot run ('' when it can): the backend is not available here, the
    variant does not apply to it, or the backend refuses the scenario's robot or template."""
    if trial.backend == ORACLE:
        spec = get_scenario(trial.scenario)
        cfg = config.section(trial.scenario)
        task = spec.oracle_task(cfg, spec.variant(trial.variant), spec.robot())
        return "" if task is not None else f"{trial.scenario} defines no oracle task"
    info = available_backends().get(trial.backend)
    if info is None:
        return unknown_choice("backend", trial.backend, available_backends())
    if not info.available:
        return info.reason
    spec = get_scenario(trial.scenario)
    reason = spec.variant(trial.variant).refusal(trial.backend)
    if reason:
        return reason
    model = spec.robot()
    backend = make_backend(trial.backend, **backend_options(config, trial))
    support = backend.supports(model, tuple(range(model.k)), spec.template_class)
    return "" if support else support.reason


def backend_options(config: StudyConfig, trial: Trial) -> dict[str, Any]:
    """The backend's options of ``config`` with the trial's solver."""
    opts = config.backend_options(trial.backend) if trial.backend in config.sections else {}
    if trial.solver:
        opts["solver"] = trial.solver
    return opts


def run_trial(
    config: StudyConfig,
    trial: Trial,
    *,
    plant: FloatingTorsoModel | None = None,
    controller_model: FloatingTorsoModel | None = None,
    observe: Callable[[HybridState], HybridState] | None = None,
) -> ScenarioRun:
    """Simulate one trial (:meth:`study.scenarios.base.Scenario.run`); sweeps pass a
    mismatched ``plant`` / ``controller_model`` and a measurement model ``observe``."""
    spec = get_scenario(trial.scenario)
    cfg = replace(config.section(trial.scenario), **dict(trial.start))
    if trial.backend == ORACLE:  # not a feedback controller: its own run
        return spec.run_oracle(
            cfg,
            variant=trial.variant,
            plant=plant,
            controller_model=controller_model,
        )
    opts = backend_options(config, trial)
    solver = opts.pop("solver", None)
    return spec.run(
        cfg,
        trial.backend,
        solver,
        variant=trial.variant,
        backend_options=opts,
        plant=plant,
        controller_model=controller_model,
        observe=observe,
    )


@dataclass(frozen=True)
class TrialOutcome:
    """What one trial left: its summary row and its trajectory table as CSV text (None when
    it did not simulate)."""

    row: dict[str, Any]
    trajectory: str | None = None
    horizons: str | None = None


def _reason(err: BaseException) -> str:
    """``Type: message`` on one line."""
    return " ".join(f"{type(err).__name__}: {err}".split())


def execute(config: StudyConfig, trial: Trial) -> TrialOutcome:
    """Run a trial (or record why not); never raises an ``Exception`` (module docstring)."""
    outcome = _execute(config, trial)
    outcome.row.update(draw=trial.draw, start=trial.start_text)
    return outcome


def _execute(config: StudyConfig, trial: Trial) -> TrialOutcome:
    s = config.study
    identity = (trial.scenario, trial.backend, trial.solver, trial.variant)
    try:
        reason = support_reason(config, trial)
        if reason:
            return TrialOutcome(skipped_row(*identity, reason))
        run = run_trial(config, trial)
    except StudyError as err:  # a refusal or bad input found while building the trial
        return TrialOutcome(skipped_row(*identity, _reason(err), status="failed"))
    except Exception as err:  # anything else: recorded with its reason, the study goes on
        return TrialOutcome(skipped_row(*identity, _reason(err), status="error"))
    try:
        virtual = virtual_com_series(run)
        row = summary_row(run, s.success_velocity_tol, s.success_pitch_tol, s.deadline, virtual)
        table = trajectory_table(run, virtual).to_csv(index=False)
        plans = horizon_table(run)
    except Exception as err:  # the metrics of this trial failed: so did the trial
        return TrialOutcome(skipped_row(*identity, _reason(err), status="error"))
    return TrialOutcome(row, table, None if plans is None else plans.to_csv(index=False))


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(config: StudyConfig, argv: list[str] | None = None) -> dict[str, Any]:
    """Package versions, git commit, CPU, Python, date, seed, command line."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "git_commit": _git_commit(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": _cpu(),
        "cpu_count": os.cpu_count(),
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS", ""),
        "seed": config.study.seed,
        "command": " ".join(argv if argv is not None else sys.argv),
        "packages": versions,
    }


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def summary_files(rows: list[dict[str, Any]]) -> tuple[str, str]:
    """The text of ``summary.csv`` and ``summary.json`` (NaN -> empty cell / null)."""
    csv = pd.DataFrame(rows, columns=SUMMARY_COLUMNS).to_csv(index=False)
    clean = [{k: _json_safe(r.get(k)) for k in SUMMARY_COLUMNS} for r in rows]
    return csv, json.dumps(clean, indent=1)


def claims(config: StudyConfig) -> dict[str, Any]:
    """Numbers that are not trial rows, from every scenario of the study
    (:meth:`study.scenarios.base.Scenario.claims`); a scenario whose claims raise is listed
    under ``errors`` with the reason."""
    out: dict[str, Any] = {}
    errors: dict[str, str] = {}
    for name in config.study.scenarios:
        try:
            out.update(get_scenario(name).claims(config))
        except Exception as err:  # recorded (the report shows it); the other claims stay
            errors[name] = _reason(err)
    if errors:
        out["errors"] = errors
    return out


def scenario_manifest(config: StudyConfig) -> dict[str, Any]:
    """What each scenario of the study declares (``scenarios.json``): summary, template
    class, variants run, report figures."""
    out = {}
    for name in config.study.scenarios:
        spec = get_scenario(name)
        out[name] = {
            "summary": spec.summary,
            "template": spec.template_class,
            "variants": [v for v in config.selected(name) if v],
            "axes": {
                v: spec.variant(v).axis for v in config.selected(name) if spec.variant(v).axis
            },
            "figures": list(spec.figures),
        }
    return out


class Submission(NamedTuple):
    """The plan indices in the order the worker processes get them
    (:func:`submission_order`)."""

    #: Trials whose backend is built once ahead, alone (:func:`warm_up`).
    warm: list[int]
    #: Every trial, in the order submitted.
    order: list[int]


def submission_order(trials: Sequence[Trial]) -> Submission:
    """The order of a study on worker processes: first a warm-up of each horizon backend
    (:func:`warm_up`: the MPC's constructor compiles its Riccati kernels, the largest), then
    each other backend's first trial, the other trials in the plan's order, and the horizon
    backends' trials last.

    On a cold numba cache the workers then compile *different* kernels at once (the MPC's
    while another worker compiles the pointwise step's and the push planner's and runs
    trials), and a kernel another worker is compiling is waited for and loaded, not compiled
    twice (:mod:`plants.compile_lock`); with a warm cache the order changes nothing but which
    rows finish first (the summary is in plan order either way).
    """

    def horizon(name: str) -> bool:
        try:
            return bool(backend_class(name).capabilities.horizon)
        except StudyError:
            return False

    warm: dict[tuple[str, str], int] = {}
    heads: dict[str, int] = {}
    later: list[int] = []
    for i, trial in enumerate(trials):
        if horizon(trial.backend):
            warm.setdefault((trial.backend, trial.solver), i)
            later.append(i)
        else:
            heads.setdefault(trial.backend, i)
    leading = list(heads.values())
    chosen = {*leading, *later}
    rest = [i for i in range(len(trials)) if i not in chosen]
    return Submission(list(warm.values()), leading + rest + later)


def warm_up(config: StudyConfig, trial: Trial) -> None:
    """Build ``trial``'s backend and drop it: a backend's constructor loads its solver and
    compiles (or loads from numba's cache) its kernels. A backend that cannot be built is
    left to the trial, whose row records why."""
    try:
        make_backend(trial.backend, **backend_options(config, trial))
    except Exception:  # the trial records the same failure with its reason
        return


def _outcomes(
    config: StudyConfig, trials: list[Trial], jobs: int
) -> Generator[tuple[int, TrialOutcome], None, None]:
    """(plan index, outcome) of every trial in completion order, on ``jobs`` worker
    processes (:func:`study.workers.process_pool`) or in this one; an interruption stops
    the workers at once."""
    if jobs <= 1:
        for index, trial in enumerate(trials):
            yield index, execute(config, trial)
        return
    pool = process_pool(jobs)
    try:
        plan = submission_order(trials)
        for i in plan.warm:
            pool.submit(warm_up, config, trials[i])
        futures = {pool.submit(execute, config, trials[i]): i for i in plan.order}
        for future in as_completed(futures):
            yield futures.pop(future), future.result()
    except BaseException:  # an interruption, a write failure of the caller, a dead worker
        stop_pool(pool)
        raise
    pool.shutdown()


def run_study(
    config: StudyConfig,
    out: OutputFolder,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
    argv: list[str] | None = None,
    timing: Callable[[], Sequence[Mapping[str, Any]]] | None = None,
) -> list[dict[str, Any]]:
    """Run every trial of ``config`` and write the outputs to ``out`` as they finish (module
    docstring); returns the rows in plan order.

    Parameters
    ----------
    config : StudyConfig
        The resolved config.
    out : OutputFolder
        The prepared ``--out`` folder.
    jobs : int
        Worker processes (1: this process); the caller caps it
        (:func:`study.workers.worker_count`).
    progress : callable, optional
        ``progress(done, total)`` after each finished trial.
    argv : list of str, optional
        The command line recorded in ``provenance.json``.
    timing : callable, optional
        The timing pass (``compare``: :func:`study.timing_pass.time_study`), called after
        the trials with the workers stopped and before ``claims.json``; its rows feed the
        timing claims.
    """
    trials = plan_trials(config)
    names = [f"trajectories/{trial_name(t)}.csv" for t in trials]
    horizons = [f"horizons/{trial_name(t)}.csv" for t in trials]
    out.claim("config.toml", "provenance.json", "scenarios.json", "summary.csv", "summary.json")
    out.claim(*names, "cases.csv", "cases.json", "claims.json")
    out.write("config.toml", to_toml(config))
    record = {**provenance(config, argv), "planned_trials": len(trials)}
    out.write("provenance.json", json.dumps(record, indent=1))
    out.write("scenarios.json", json.dumps(scenario_manifest(config), indent=1))
    rows: dict[int, dict[str, Any]] = {}
    for name, text in zip(("summary.csv", "summary.json"), summary_files([])):
        out.write(name, text)  # no rows yet: nothing of an earlier run can be read as this one
    generator = _outcomes(config, trials, jobs)
    try:
        for index, outcome in generator:
            rows[index] = outcome.row
            csv, data = summary_files([rows[i] for i in sorted(rows)])
            with uninterrupted():  # a trial is recorded whole or not at all
                if outcome.trajectory is not None:
                    out.write(names[index], outcome.trajectory)
                if outcome.horizons is not None:
                    out.write(horizons[index], outcome.horizons)
                out.write("summary.csv", csv)
                out.write("summary.json", data)
            if progress:
                progress(len(rows), len(trials))
    finally:
        generator.close()  # stops the workers if the loop above ended early
    ordered = [rows[i] for i in sorted(rows)]
    timed = timing() if timing is not None else ()
    cases = case_rows(ordered)
    out.write("cases.csv", pd.DataFrame(cases, columns=CASE_COLUMNS).to_csv(index=False))
    out.write("cases.json", json.dumps([{k: _json_safe(v) for k, v in c.items()} for c in cases]))
    judged = paper_claims(config, ordered, out.path, timed)
    out.write("claims.json", json.dumps(claims_json(judged)))
    return ordered


def _axis(row: Mapping[str, Any]) -> str:
    """The study axis of a row's variant ('' for the paper's experiment)."""
    try:
        return get_scenario(row["scenario"]).variant(row["variant"] or None).axis
    except StudyError:  # an unknown variant (a renamed one in an old output): not an axis
        return ""


def paper_claims(
    config: StudyConfig,
    rows: list[dict[str, Any]],
    directory: Path,
    timing: Sequence[Mapping[str, Any]] = (),
) -> list[Claim]:
    """The paper's claims judged on this run (:mod:`study.claims`): the summary ``rows``, the
    scenarios' own numbers (:func:`claims`), the stored trajectories, the timing pass's
    ``timing`` rows (when it ran) and, when the hopper is studied, the Fig. 3 grid; a
    scenario whose numbers could not be computed is a claim "not testable here" that says
    why."""
    import pandas as pd

    extra = claims(config)
    # the paper's experiment only: variants along another study axis (latency, re-plan
    # rate) change what the claims are about
    rows = [r for r in rows if not _axis(r)]
    timing = [r for r in timing if not _axis(r)]

    def trajectory(scenario: str, backend: str, solver: str, variant: str) -> Any:
        path = (
            directory
            / "trajectories"
            / f"{trial_name(Trial(scenario, backend, solver, variant))}.csv"
        )
        return pd.read_csv(path) if path.is_file() else None

    fig3, grid = (None, "")
    if any("fig3" in get_scenario(n).figures for n in config.study.scenarios):
        try:
            fig3, grid = fig3_values(config)
        except Exception as err:  # recorded with the other errors; the rest stays
            extra.setdefault("errors", {})["hopper_slip (Fig. 3 grid)"] = _reason(err)
    judged = build_claims(rows, extra, trajectory, fig3, grid, cpu=_cpu(), timing=timing)
    for where, reason in extra.get("errors", {}).items():
        judged.append(
            Claim(
                f"not_computed_{where.split()[0]}",
                where,
                "the numbers of this scenario's claims",
                "-",
                "-",
                {},
                Comparison("not_testable", None, None, "their computation raised"),
                notes=f"not computed: {reason}",
            ).judged()
        )
    return judged
