"""The comparison study: scenarios x backends x solvers x variants, run and written to disk.

Output directory layout (stable; tests and downstream users parse it):
``summary.csv``, ``summary.json`` (rows of :data:`study.metrics.SUMMARY_COLUMNS`),
``trajectories/<scenario>__<backend>[__<solver>][__<variant>].csv``, ``claims.json`` (the
numbers behind the paper-vs-study table), ``config.toml`` (resolved), ``provenance.json``,
and what :mod:`reports` renders: ``figures/``, ``report.html``, ``report.pdf``.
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
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import StudyError
from controllers import available_backends, make_backend
from study.config import StudyConfig, to_toml
from study.metrics import (
    SUMMARY_COLUMNS,
    skipped_row,
    summary_row,
    trajectory_table,
    virtual_com_series,
)
from study.scenarios import (
    run_biped_leap,
    run_hopper_slip,
    run_monoped_leap,
)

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
    """Every cell the config asks for, in a deterministic order."""
    s = config.study
    out = []
    for scenario in s.scenarios:
        variants = {
            "hopper_slip": ("",),
            "monoped_leap": s.monoped_variants,
            "biped_leap": s.biped_cases,
        }[scenario]
        for backend in s.backends:
            solvers = {"traction_qp": s.traction_qp_solvers, "mpc": s.mpc_solvers}.get(
                backend, ("",)
            )
            for solver in solvers:
                for variant in variants:
                    out.append(Trial(scenario, backend, solver, variant))
    return out


def _model_and_template(scenario: str):
    import plants

    if scenario == "hopper_slip":
        return plants.raibert_hopper(), "UA"
    if scenario == "monoped_leap":
        return plants.offset_hip_monoped(), "CFA"
    return plants.sagittal_biped(), "FA"


def support_reason(config: StudyConfig, trial: Trial) -> str:
    """Why a pairing cannot run ('' when it can)."""
    info = available_backends().get(trial.backend)
    if info is None:
        return f"unknown backend {trial.backend!r}"
    if not info.available:
        return info.reason
    if trial.variant == "paper_tuned" and trial.backend != "mpc":
        return "the tuned MPC push weights apply to mpc only (same as 'paper' here)"
    model, template = _model_and_template(trial.scenario)
    legs = tuple(range(model.k))
    options = _backend_options(config, trial)
    backend = make_backend(trial.backend, **options)
    support = backend.supports(model, legs, template)
    return "" if support else support.reason


def _backend_options(config: StudyConfig, trial: Trial) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    if trial.backend == "traction_qp":
        opts.update(config.traction_qp.options())
    if trial.backend == "mpc":
        opts.update(config.mpc.options(tuned=trial.variant == "paper_tuned"))
    if trial.solver:
        opts["solver"] = trial.solver
    return opts


def run_trial(config: StudyConfig, trial: Trial, **models):
    """Simulate one trial; returns the ScenarioRun. ``models``: optional ``plant``,
    ``controller_model`` and ``observe`` passed to the scenario (sweeps use them)."""
    opts = _backend_options(config, trial)
    solver = opts.pop("solver", None)
    if trial.scenario == "hopper_slip":
        return run_hopper_slip(
            config.hopper_slip, trial.backend, solver, backend_options=opts, **models
        )
    if trial.scenario == "monoped_leap":
        variant, momentum = {
            "improved": ("improved", "total"),
            "paper": ("paper", "total"),
            "paper_alpha": ("paper", "alpha"),
            "paper_tuned": ("paper", "total"),
        }[trial.variant]
        cfg = replace(config.monoped_leap, variant=variant, momentum=momentum)
        run = run_monoped_leap(cfg, trial.backend, solver, backend_options=opts, **models)
        return replace(run, variant=trial.variant)
    biped = replace(config.biped_leap, case=trial.variant)
    return run_biped_leap(biped, trial.backend, solver, backend_options=opts, **models)


def execute(config: StudyConfig, trial: Trial, out_dir: str | None) -> dict[str, Any]:
    """Run a trial (or record why not) and write its trajectory; returns its summary row."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    s = config.study
    reason = support_reason(config, trial)
    if reason:
        return skipped_row(trial.scenario, trial.backend, trial.solver, trial.variant, reason)
    try:
        run = run_trial(config, trial)
    except StudyError as err:  # a refusal or bad input found while building the trial
        return skipped_row(
            trial.scenario,
            trial.backend,
            trial.solver,
            trial.variant,
            f"{type(err).__name__}: {err}",
            status="failed",
        )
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
    """Numbers that are not trial rows: the MPC paper form's problem size at touchdown."""
    import plants
    from controllers import AnchoringTask, TemplateCommand, TemplateReference
    from study.scenarios import monoped_initial_state

    out: dict[str, Any] = {}
    if not available_backends()["mpc"].available:
        return out
    model = plants.offset_hip_monoped()
    cfg = replace(config.monoped_leap, time_before_touchdown=0.0)
    state = monoped_initial_state(model, cfg)
    backend = make_backend("mpc", **{**config.mpc.options(), "form": "paper"})
    backend.reset(model, AnchoringTask((0,), 1.0 / cfg.control_rate, (cfg.kp, cfg.kd)))
    target = np.array([0.0, float(state.x[1]), cfg.phi_target, 0.0, 0.0, 0.0])
    res = backend.compute(
        0.0,
        state,
        TemplateCommand("wait", cfg.phi_target, "CFA", reference=TemplateReference(target)),
    )
    size = res.problem
    if size is None:
        return out
    out["mpc_paper_form"] = {
        "variables": size.variables,
        "constraints": size.constraints,
        "nnz_H": size.nnz_paper,
        "horizon": config.mpc.horizon,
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
