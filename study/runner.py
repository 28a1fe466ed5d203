"""The comparison study: scenarios x backends x solvers x variants, run and written to disk.

Output directory layout (stable; tests and downstream users parse it):
``summary.csv``, ``summary.json`` (rows of :data:`study.metrics.SUMMARY_COLUMNS`),
``trajectories/<scenario>__<backend>[__<solver>][__<variant>].csv``, ``claims.json`` (the
numbers behind the paper-vs-study table), ``config.toml`` (resolved), ``provenance.json``,
``scenarios.json`` (what each scenario declares: template, variants, report figures), and
what :mod:`reports` renders: ``figures/``, ``report.html``, ``report.pdf``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import StudyError
from common.suggest import unknown_choice
from controllers import available_backends, make_backend
from plants import FloatingTorsoModel, HybridState
from study.config import StudyConfig, to_toml
from study.metrics import (
    SUMMARY_COLUMNS,
    skipped_row,
    summary_row,
    trajectory_table,
    virtual_com_series,
)
from study.scenarios import ScenarioRun, get_scenario

__all__ = ["Trial", "plan_trials", "provenance", "run_study", "trial_name"]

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
)


@dataclass(frozen=True)
class Trial:
    """One (scenario, backend, solver, variant) cell of the study."""

    scenario: str
    backend: str
    solver: str
    variant: str


def trial_name(t: Trial) -> str:
    """File stem of a trial's trajectory."""
    parts = [t.scenario, t.backend] + [p for p in (t.solver, t.variant) if p]
    return "__".join(parts)


def plan_trials(config: StudyConfig) -> list[Trial]:
    """Every cell the config asks for, in a deterministic order: scenarios, backends,
    solvers (the backend's section), variants (the scenario's section)."""
    s = config.study
    return [
        Trial(scenario, backend, solver, variant)
        for scenario in s.scenarios
        for backend in s.backends
        for solver in config.selected(backend)
        for variant in config.selected(scenario)
    ]


def support_reason(config: StudyConfig, trial: Trial) -> str:
    """Why a pairing cannot run ('' when it can): the backend is not available here, the
    variant does not apply to it, or the backend refuses the scenario's robot or template."""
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
    opts = backend_options(config, trial)
    solver = opts.pop("solver", None)
    return spec.run(
        config.section(trial.scenario),
        trial.backend,
        solver,
        variant=trial.variant,
        backend_options=opts,
        plant=plant,
        controller_model=controller_model,
        observe=observe,
    )


def execute(config: StudyConfig, trial: Trial, out_dir: str | None) -> dict[str, Any]:
    """Run a trial (or record why not) and write its trajectory; returns its summary row."""
    s = config.study
    identity = (trial.scenario, trial.backend, trial.solver, trial.variant)
    reason = support_reason(config, trial)
    if reason:
        return skipped_row(*identity, reason)
    try:
        run = run_trial(config, trial)
    except StudyError as err:  # a refusal or bad input found while building the trial
        return skipped_row(*identity, f"{type(err).__name__}: {err}", status="failed")
    virtual = virtual_com_series(run)
    row = summary_row(run, s.success_velocity_tol, s.success_pitch_tol, s.deadline, virtual)
    if out_dir is not None:
        table = trajectory_table(run, virtual)
        table.to_csv(Path(out_dir) / "trajectories" / f"{trial_name(trial)}.csv", index=False)
    return row


def _execute_star(args):
    return execute(*args)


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


def write_summary(rows: list[dict[str, Any]], out: Path) -> None:
    """``summary.csv`` and ``summary.json`` (NaN -> empty cell / null)."""
    import pandas as pd

    df = pd.DataFrame(rows, columns=SUMMARY_COLUMNS)
    df.to_csv(out / "summary.csv", index=False)
    clean = [{k: _json_safe(r.get(k)) for k in SUMMARY_COLUMNS} for r in rows]
    (out / "summary.json").write_text(json.dumps(clean, indent=1))


def claims(config: StudyConfig) -> dict[str, Any]:
    """Numbers that are not trial rows, from every scenario of the study
    (:meth:`study.scenarios.base.Scenario.claims`)."""
    out: dict[str, Any] = {}
    for name in config.study.scenarios:
        out.update(get_scenario(name).claims(config))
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
            "figures": list(spec.figures),
        }
    return out


def run_study(
    config: StudyConfig,
    out_dir: str | Path,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
    argv: list[str] | None = None,
) -> list[dict[str, Any]]:
    """Run every trial of ``config``, write the outputs to ``out_dir``; returns the rows."""
    out = Path(out_dir)
    (out / "trajectories").mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(to_toml(config))
    (out / "provenance.json").write_text(json.dumps(provenance(config, argv), indent=1))
    (out / "scenarios.json").write_text(json.dumps(scenario_manifest(config), indent=1))
    trials = plan_trials(config)
    args = [(config, t, str(out)) for t in trials]
    rows: list[dict[str, Any]] = []
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for i, row in enumerate(pool.map(_execute_star, args)):
                rows.append(row)
                if progress:
                    progress(i + 1, len(trials))
    else:
        for i, a in enumerate(args):
            rows.append(execute(*a))
            if progress:
                progress(i + 1, len(trials))
    write_summary(rows, out)
    (out / "claims.json").write_text(json.dumps(claims(config), indent=1))
    return rows
