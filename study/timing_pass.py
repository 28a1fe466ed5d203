"""The timing pass: each trial's controller replayed on its recorded states, in one process.

What is timed
-------------
Python wall clock (``time.perf_counter_ns``) of the trial's own control stack, rebuilt as the
closed loop built it (the scenario's config and variant, the controller's model, the
backend's options and solver), called on the hybrid states the closed loop showed it, step
by step. Nothing is simulated and nothing else runs in the process, so the numbers are the
controller's cost on this machine and not the closed loop's wall-clock jitter (2 worker
processes on 2 cores). The machine is recorded with the numbers (:func:`machine_info`).

Method
------
* **States.** Step i's :class:`~plants.HybridState` comes from the recorded trajectory: time,
  x, xdot, contact and the stance toes as logged (the controller saw no contact on a step
  whose logged template mode is ``flight``), flight toes and poses as held into the step
  (the previous step's logged values). The contact transitions are the closed loop's, so
  the backend resets, the template plans its stance and the MPC re-plans at the same steps.
  The step that ends a trial with a commanded release is not in the trajectory and is not
  replayed.
* **Template and anchoring shares.** Whole steps are timed in plain replays. The shares are
  timed in separate, instrumented replays: there the template controller's ``touchdown``
  and ``stance`` and the backend's ``reset`` and ``compute`` are shadowed by instance
  attributes that call them between two clock reads and add the time to the step's
  template / anchoring share; the stack's code is unchanged. A wrapped call costs about a
  Python call and two clock reads (``machine["wrapper_overhead_ns"]``), inside its share.
  The rest of a stance step (template state, virtual CoM, logging) is in ``stance`` but in
  neither share.
* **Same computation.** Every replay's efforts are compared with the recorded commanded
  efforts (``tau_commanded``, before the plant's actuator limits) and
  its re-plan steps with the recorded ``replanned`` (:class:`ReplayCheck`, tolerance
  :data:`TAU_RTOL` / :data:`TAU_ATOL`); a mismatch is a warning in the table.
* **Repeats.** One untimed warm-up replay of every trial, then R timed repeats
  (:data:`DEFAULT_REPEATS`) of a plain and an instrumented replay, interleaved (repeat r
  of every trial before repeat r + 1) so a slow spell of the machine spreads over the
  trials; a fresh stack for every replay and ``gc.collect()`` before it. The collector
  stays on during a replay, as in the loop, but what exists before the timed replays
  (recordings, imported modules) is frozen out of it (``gc.freeze``): a collection then
  scans what the controller allocated, not the size of the process's heap (a full
  collection of this process takes tens of ms).
* **Statistics.** Per repeat the median, p90, p99 and max of the phase's samples; the table
  gives their median over the R repeats with the interval [min, max] over the repeats
  (:class:`study.timing.RepeatedDistribution`: coverage 1 - 2^(1-R)).
* **Deadline misses.** Samples (steps x repeats) of a row's timed quantity longer than the
  scenario's control period, counted on the wall clock and, for whole steps, also on the
  thread's CPU time (``time.thread_time_ns``, read outside the wall-clock window), whose
  median, p90 and max are given too: a wall miss within budget on the CPU is the OS's
  (another process held the core), not the algorithm's. The closed loop's own counts on
  the same steps stand apart (``closed_loop_*``).

Phases (:data:`PHASES`): ``step``, ``flight``, ``stance``, ``touchdown`` time the whole stack
call; ``template`` the template controller's share; ``anchoring``, ``mpc_replan`` and
``mpc_between`` the backend's. A row is one trial and one phase: scenarios, backends,
solvers and variants are never pooled.

Output (:meth:`TimingTable.write`): ``timing.csv`` (one row per trial and phase,
:data:`COLUMNS`) and ``timing.json`` (rows, replay checks, machine, method). ``compare``
runs the pass after its trials, with its worker processes stopped, on the trajectories it
wrote (:func:`time_study`, through its :class:`~study.outputs.OutputFolder`); the timing
claims (:mod:`study.claims`) read its rows.
"""

from __future__ import annotations

import gc
import json
import math
import os
import platform
import time
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from common.files import write_atomic
from controllers import ControlStack
from controllers.stack import MODE_CODES
from plants import FloatingTorsoModel, HybridState
from study.config import StudyConfig, load_config
from study.outputs import OutputFolder
from study.runner import Trial, backend_options, plan_trials, provenance, trial_name
from study.scenarios import ScenarioRun, get_scenario
from study.scenarios.base import ORACLE
from study.timing import RepeatedDistribution, timer_info

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "COLUMNS",
    "DEFAULT_REPEATS",
    "PHASES",
    "TIMING_FILES",
    "Recording",
    "ReplayCheck",
    "TimingRow",
    "TimingTable",
    "machine_info",
    "time_results_folder",
    "time_study",
    "timing_pass",
]

#: Timed replays of every trial (after one warm-up): the [min, max] interval over 5 repeats
#: covers the median of a per-repeat statistic with probability 1 - 2^-4 = 93.75 %; the
#: default study's pass (34 trials) takes 11-20 s at 5 on a shared 2-core VM.
DEFAULT_REPEATS = 5
#: Untimed replays of every trial before the timed ones (imports, caches, solver setup code).
DEFAULT_WARMUP = 1
#: Replayed efforts must equal the recorded ones within |d tau| <= TAU_ATOL + TAU_RTOL |tau|
#: [N or N m]: the replay does the same floating-point operations on the same inputs, so
#: anything beyond round-off means it is not the closed loop's computation.
TAU_RTOL, TAU_ATOL = 1e-9, 1e-9

#: Phase -> (timed quantity, which steps): ``step`` is the whole stack call, ``template`` the
#: template controller's ``touchdown`` + ``stance``, ``anchoring`` the backend's ``reset`` +
#: ``compute``. The ``mpc_*`` phases exist for backends with a horizon.
PHASES: dict[str, tuple[str, str]] = {
    "step": ("step", "every control step"),
    "flight": ("step", "steps with no toe in contact (the template places the legs)"),
    "stance": ("step", "steps with a toe in contact"),
    "touchdown": (
        "step",
        "the first step of each stance: backend reset, template touchdown planning, first "
        "compute (for the MPC its first, cold re-plan)",
    ),
    "template": ("template", "stance steps: the template controller's touchdown and stance"),
    "anchoring": ("anchoring", "stance steps: the backend's reset and compute"),
    "mpc_replan": (
        "anchoring",
        "steps where the horizon backend re-planned (replanned == 1): relinearize, "
        "discretize, condense, solve, apply the plan's first force",
    ),
    "mpc_between": ("anchoring", "stance steps between re-plans: apply the stored plan"),
}

#: The environment variables that set the BLAS / OpenMP thread counts.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

_FLIGHT = float(MODE_CODES["flight"])


class _Log(NamedTuple):
    """What a trajectory logged, per step: time [s], x, xdot, contact, toes (k, 2) [m],
    joint coordinates, whether the template was in flight, efforts, re-plan flags (None
    when not logged), the closed loop's step and backend times [s]."""

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    contact: np.ndarray
    toes: np.ndarray
    theta: np.ndarray
    flight: np.ndarray
    tau: np.ndarray
    replanned: np.ndarray | None
    step_time_s: np.ndarray
    backend_time_s: np.ndarray


@dataclass(frozen=True, eq=False)
class Recording:
    """A finished closed-loop trial as the timing pass replays it.

    Attributes
    ----------
    trial : Trial
        Which trial.
    controller_model : FloatingTorsoModel
        The controller's own model.
    states : tuple of HybridState
        What the controller saw at each recorded step (module docstring).
    tau : ndarray, shape (n, m)
        The efforts it returned [N or N m].
    replanned : ndarray of bool, shape (n,), or None
        Steps where a horizon backend re-planned (None when none was logged).
    step_time_s, backend_time_s : ndarray, shape (n,)
        The closed loop's wall-clock step and backend times [s] (NaN where not logged).
    """

    trial: Trial
    controller_model: FloatingTorsoModel
    states: tuple[HybridState, ...]
    tau: np.ndarray
    replanned: np.ndarray | None
    step_time_s: np.ndarray
    backend_time_s: np.ndarray

    @classmethod
    def from_run(cls, run: ScenarioRun, trial: Trial | None = None) -> Recording:
        """From a :class:`~study.scenarios.ScenarioRun` (its trajectory and models); ``trial``
        when it ran from a drawn starting condition (default: the run's cell, the config's
        own values)."""
        tr = run.trajectory
        diag = tr.diagnostics
        nan = np.full(len(tr), np.nan)
        log = _Log(
            tr.t,
            tr.x,
            tr.xdot,
            tr.contact,
            tr.toes,
            tr.theta,
            diag.get("template_mode", nan) == _FLIGHT,
            tr.tau_commanded,  # what the controller computed (the plant may clip it)
            diag.get("replanned"),
            diag.get("controller_time_s", nan),
            diag.get("backend_time_s", nan),
        )
        trial = trial or Trial(run.scenario, run.backend, run.solver, run.variant)
        return cls._from_log(trial, run.controller_model, log)

    @classmethod
    def from_table(
        cls, trial: Trial, table: pd.DataFrame, controller_model: FloatingTorsoModel
    ) -> Recording:
        """From a stored trajectory table (``trajectories/<trial>.csv`` of a results folder,
        :func:`study.metrics.trajectory_table`) and the controller's model."""
        model = controller_model
        legs = range(model.k)
        joints = [
            f"theta{j}_{q}" for j, g in enumerate(model.legs) for q in g.kinematics.joint_names
        ]
        nan = np.full(len(table), np.nan)

        def column(name: str, scale: float = 1.0) -> np.ndarray:
            return table[name].to_numpy(float) * scale if name in table else nan

        log = _Log(
            column("t"),
            table[["px", "pz", "phi"]].to_numpy(float),
            table[["vx", "vz", "phidot"]].to_numpy(float),
            table[[f"contact_{j}" for j in legs]].to_numpy(bool),
            np.stack([table[[f"toe{j}_x", f"toe{j}_z"]].to_numpy(float) for j in legs], axis=1),
            table[joints].to_numpy(float),
            (table["mode"] == "flight").to_numpy(bool),
            table[[f"tau_cmd_{i}" for i in range(model.m)]].to_numpy(float),
            column("replanned") if "replanned" in table else None,
            column("step_time_us", 1e-6),
            column("backend_time_s"),
        )
        return cls._from_log(trial, model, log)

    @classmethod
    def _from_log(cls, trial: Trial, model: FloatingTorsoModel, log: _Log) -> Recording:
        """The states the controller saw, from what the trajectory logged: the logged
        contact unless the template was in flight, stance toes as logged, flight toes and
        poses as held into the step (the previous step's logged values)."""
        n, k = len(log.t), model.k
        contact = np.asarray(log.contact, bool) & ~np.asarray(log.flight, bool)[:, None]
        held = np.concatenate((log.theta[:1], log.theta[:-1])).reshape(n, k, 2)
        toes = np.where(
            contact[:, :, None], log.toes, np.concatenate((log.toes[:1], log.toes[:-1]))
        )
        states = tuple(
            HybridState(
                float(log.t[i]),
                log.x[i].copy(),
                log.xdot[i].copy(),
                tuple(contact[i].tolist()),
                toes[i].copy(),
                held[i].copy(),
            )
            for i in range(n)
        )
        plans = None if log.replanned is None else np.asarray(log.replanned, float) == 1.0
        return cls(
            trial,
            model,
            states,
            np.asarray(log.tau, float),
            plans,
            np.asarray(log.step_time_s, float),
            np.asarray(log.backend_time_s, float),
        )


def _build_stack(config: StudyConfig, trial: Trial, model: FloatingTorsoModel) -> ControlStack:
    """The trial's control stack as :func:`study.runner.run_trial` builds it (the scenario's
    config with the trial's drawn starting condition; the config's backend options with the
    variant's on top, then the trial's solver)."""
    spec = get_scenario(trial.scenario)
    cfg = replace(config.section(trial.scenario), **dict(trial.start))
    variant = spec.variant(trial.variant)
    options = backend_options(config, trial)
    solver = options.pop("solver", None)
    options.update(variant.options(cfg, trial.backend))
    if solver is not None:
        options["solver"] = solver
    return spec.control_stack(cfg, variant, model, trial.backend, options)


def _timed(method: Callable[..., Any], share: list[int], slot: int) -> Callable[..., Any]:
    """``method`` with its wall time [ns] added to ``share[slot]`` on every call."""
    clock = time.perf_counter_ns

    def call(*args: Any, **kwargs: Any) -> Any:
        start = clock()
        out = method(*args, **kwargs)
        share[slot] += clock() - start
        return out

    return call


def _instrument(stack: ControlStack, share: list[int]) -> None:
    """Time the stack's template (slot 0) and backend (slot 1) calls into ``share``."""
    for name in ("touchdown", "stance"):
        setattr(stack.template, name, _timed(getattr(stack.template, name), share, 0))
    for name in ("reset", "compute"):
        setattr(stack.backend, name, _timed(getattr(stack.backend, name), share, 1))


class _Replay(NamedTuple):
    """One replay of a recording: per step the whole call's wall and thread-CPU time, the
    template and anchoring shares (instrumented replays; else 0) [ns], the efforts, the
    re-plan flags and the solver iterations."""

    step_ns: np.ndarray
    cpu_ns: np.ndarray
    template_ns: np.ndarray
    anchoring_ns: np.ndarray
    tau: np.ndarray
    replanned: np.ndarray
    iterations: np.ndarray
    horizon: bool


def _replay(config: StudyConfig, rec: Recording, split: bool) -> _Replay:
    """Replay ``rec`` on a fresh stack; ``split``: time the template and backend calls."""
    stack = _build_stack(config, rec.trial, rec.controller_model)
    share = [0, 0]
    if split:
        _instrument(stack, share)
    n = len(rec.states)
    step, cpu, tpl, anc = (np.zeros(n, np.int64) for _ in range(4))
    tau = np.empty_like(rec.tau)
    replanned = np.zeros(n, bool)
    iterations = np.full(n, np.nan)
    wall, thread = time.perf_counter_ns, time.thread_time_ns
    gc.collect()
    for i, state in enumerate(rec.states):
        share[0] = share[1] = 0
        c0 = thread()
        t0 = wall()
        act = stack(state)
        t1 = wall()
        c1 = thread()
        step[i], cpu[i], tpl[i], anc[i] = t1 - t0, c1 - c0, share[0], share[1]
        tau[i] = act.tau
        diag = act.diagnostics
        replanned[i] = diag.get("replanned", 0.0) == 1.0
        iterations[i] = diag.get("iterations", math.nan)
    horizon = stack.backend.capabilities.horizon
    return _Replay(step, cpu, tpl, anc, tau, replanned, iterations, horizon)


class _Replays(NamedTuple):
    """The timed replays of one trial: plain (whole steps) and instrumented (shares)."""

    plain: list[_Replay]
    split: list[_Replay]


@dataclass(frozen=True)
class _TrialColumns:
    """The first columns of every result row: the trial's ``scenario``, ``backend``,
    ``solver``, ``variant`` and ``draw`` (its drawn starting condition; 0 without one), those
    of :class:`~study.runner.Trial`."""

    scenario: str
    backend: str
    solver: str
    variant: str
    draw: int

    @staticmethod
    def of(t: Trial) -> dict[str, Any]:
        """The columns of trial ``t``, by name."""
        return {f.name: getattr(t, f.name) for f in fields(_TrialColumns)}

    @property
    def label(self) -> str:
        """``scenario/backend/solver/variant`` and ``/d<draw>`` for a drawn one."""
        parts = [self.scenario, self.backend, self.solver, self.variant]
        return "/".join(parts) + (f"/d{self.draw:02d}" if self.draw else "")


@dataclass(frozen=True)
class ReplayCheck(_TrialColumns):
    """Whether a trial's replay is the closed loop's computation (after the trial's
    columns).

    Attributes
    ----------
    steps : int
        Steps replayed.
    tau_max_abs_error : float
        Largest |replayed - recorded| effort over the steps and repeats [N or N m].
    tau_match : bool
        Every effort within :data:`TAU_ATOL` + :data:`TAU_RTOL` |tau|.
    replans_match : bool or None
        The replay re-planned exactly at the recorded re-plan steps (None without a
        horizon backend).
    """

    steps: int
    tau_max_abs_error: float
    tau_match: bool
    replans_match: bool | None

    @property
    def ok(self) -> bool:
        """Efforts and re-plan steps both match."""
        return self.tau_match and self.replans_match is not False


@dataclass(frozen=True)
class TimingRow(_TrialColumns):
    """One trial x phase of the timing pass, after the trial's columns (flattened by
    :meth:`record`: :data:`COLUMNS`).

    Attributes
    ----------
    phase : str
        One of :data:`PHASES`.
    timed : {"step", "template", "anchoring"}
        The quantity: the whole stack call (timed in plain replays) or one layer's share
        (timed in instrumented replays).
    distribution : RepeatedDistribution
        Its median, p90, p99, max with their intervals over the repeats [us]; ``samples``
        (the ``steps`` column) is the phase's steps per repeat.
    control_period_us : float
        The scenario's control period, the deadline [us].
    deadline_misses : int
        Samples (steps x repeats) over the deadline, wall clock.
    cpu_deadline_misses : int or None
        Samples whose thread CPU time is over the deadline (whole steps; None for a share).
    cpu_median_us, cpu_p90_us, cpu_max_us : float
        The same statistics of the whole step's thread CPU time (median over the repeats;
        NaN for a share) [us]: what the step cost when the OS let the thread run (it also
        holds two clock reads, ~0.3 us). On a shared machine a long step's wall time grows
        with the other processes' time slices; its CPU time does not.
    closed_loop_median_us, closed_loop_max_us : float
        The closed loop's own wall-clock time of the quantity on the same steps (its
        ``controller_time_s`` or ``backend_time_s``; NaN for ``template``) [us].
    closed_loop_misses : int or None
        Those closed-loop times over the deadline (None for ``template``).
    iterations_median : float
        Median solver iterations on the phase's steps (``anchoring`` quantities; NaN
        otherwise; 0 for a backend without a solver).
    """

    phase: str
    timed: str
    distribution: RepeatedDistribution
    control_period_us: float
    deadline_misses: int
    cpu_deadline_misses: int | None
    cpu_median_us: float
    cpu_p90_us: float
    cpu_max_us: float
    closed_loop_median_us: float
    closed_loop_max_us: float
    closed_loop_misses: int | None
    iterations_median: float

    def record(self) -> dict[str, Any]:
        """The row as a flat dict in :data:`COLUMNS` order."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "distribution":
                dist = value.as_dict()
                dist.pop("name")
                out["steps"] = dist.pop("samples")
                out.update(dist)
            else:
                out[f.name] = value
        return out


def _columns() -> tuple[str, ...]:
    out: list[str] = []
    for f in fields(TimingRow):
        if f.name == "distribution":
            skip = ("name", "samples")
            out += ["steps", *(d.name for d in fields(RepeatedDistribution) if d.name not in skip)]
        else:
            out.append(f.name)
    return tuple(out)


#: Columns of ``timing.csv`` / :meth:`TimingTable.to_records` (times in us).
COLUMNS = _columns()


def _phase_steps(rec: Recording, rep: _Replay) -> dict[str, np.ndarray]:
    """Step indices of every phase with at least one step."""
    legs = [s.stance_legs for s in rec.states]
    stance = np.array([bool(lg) for lg in legs], dtype=bool)
    before = [(), *legs[:-1]]
    touchdown = np.array([bool(lg) and lg != b for lg, b in zip(legs, before)])
    masks = {
        "step": np.ones(len(legs), bool),
        "flight": ~stance,
        "stance": stance,
        "touchdown": touchdown,
        "template": stance,
        "anchoring": stance,
    }
    if rep.horizon:
        masks["mpc_replan"] = stance & rep.replanned
        masks["mpc_between"] = stance & ~rep.replanned
    return {name: np.flatnonzero(m) for name, m in masks.items() if m.any()}


def _misses(seconds: Iterable[np.ndarray], period: float) -> int:
    """Samples over ``period`` [s] in all of ``seconds``."""
    return sum(int(np.count_nonzero(s > period)) for s in seconds)


def _rows(config: StudyConfig, rec: Recording, runs: _Replays) -> list[TimingRow]:
    t = rec.trial
    period = config.section(t.scenario).control_period
    closed = {"step": rec.step_time_s, "anchoring": rec.backend_time_s}
    rows = []
    for phase, idx in _phase_steps(rec, runs.plain[0]).items():
        timed = PHASES[phase][0]
        whole = timed == "step"
        replays = runs.plain if whole else runs.split
        samples = [getattr(r, f"{timed}_ns")[idx] * 1e-9 for r in replays]
        loop = closed.get(timed)
        logged = loop[idx][np.isfinite(loop[idx])] if loop is not None else np.zeros(0)
        iters = runs.plain[0].iterations[idx]
        cpu_s = [r.cpu_ns[idx] * 1e-9 for r in replays]
        cpu = RepeatedDistribution.of("cpu", cpu_s) if whole else None
        rows.append(
            TimingRow(
                **_TrialColumns.of(t),
                phase=phase,
                timed=timed,
                distribution=RepeatedDistribution.of(f"{trial_name(t)}:{phase}", samples),
                control_period_us=period * 1e6,
                deadline_misses=_misses(samples, period),
                cpu_deadline_misses=_misses(cpu_s, period) if whole else None,
                cpu_median_us=cpu.median_us if cpu else math.nan,
                cpu_p90_us=cpu.p90_us if cpu else math.nan,
                cpu_max_us=cpu.max_us if cpu else math.nan,
                closed_loop_median_us=float(np.median(logged)) * 1e6 if logged.size else math.nan,
                closed_loop_max_us=float(logged.max()) * 1e6 if logged.size else math.nan,
                closed_loop_misses=_misses([logged], period) if loop is not None else None,
                iterations_median=(
                    float(np.nanmedian(iters))
                    if timed == "anchoring" and np.isfinite(iters).any()
                    else math.nan
                ),
            )
        )
    return rows


def _measured_delay(config: StudyConfig, trial: Trial) -> bool:
    """Whether ``trial`` ran with a measured compute delay (its applied commands depend on
    the compute times of that run, so no replay reproduces them)."""
    variant = get_scenario(trial.scenario).variant(trial.variant or None)
    delay = config.section(trial.scenario).compute_delay_model(variant.compute_delay)
    return delay is not None and delay.mode == "measured"


def _check(rec: Recording, runs: _Replays) -> ReplayCheck:
    """Compare every replay of ``rec`` with the closed loop's efforts and re-plans."""
    t = rec.trial
    replays = runs.plain + runs.split
    errors = [np.abs(r.tau - rec.tau) for r in replays]
    bound = TAU_ATOL + TAU_RTOL * np.abs(rec.tau)
    replans = None
    if rec.replanned is not None:
        replans = all(bool(np.array_equal(r.replanned, rec.replanned)) for r in replays)
    return ReplayCheck(
        **_TrialColumns.of(t),
        steps=len(rec.states),
        tau_max_abs_error=max(float(e.max(initial=0.0)) for e in errors),
        tau_match=all(bool(np.all(e <= bound)) for e in errors),
        replans_match=replans,
    )


def _wrapper_overhead_ns(calls: int = 20000) -> float:
    """Median extra wall time [ns] a :func:`_timed` wrapper adds to a call."""

    def noop() -> None:
        return None

    wrapped = _timed(noop, [0], 0)
    clock = time.perf_counter_ns
    out = []
    for fn in (noop, wrapped):
        gaps = np.empty(calls)
        for i in range(calls):
            a = clock()
            fn()
            gaps[i] = clock() - a
        out.append(float(np.median(gaps)))
    return out[1] - out[0]


def machine_info() -> dict[str, Any]:
    """What the timings ran on: CPU model, cores (and those this process may use), Python,
    platform, numpy and its BLAS, the BLAS thread variables, the timer
    (:func:`study.timing.timer_info`), the overhead of one timed layer call [ns], whether
    the garbage collector runs, the 1-minute load average, the git commit and the date."""
    prov = provenance(StudyConfig(), argv=[])
    deps: Any = np.show_config(mode="dicts")["Build Dependencies"]
    blas = deps.get("blas", {})
    return {
        "cpu": prov["cpu"],
        "cpu_count": prov["cpu_count"],
        "cpus_usable": len(os.sched_getaffinity(0)),
        "python": f"{platform.python_implementation()} {prov['python']}",
        "platform": prov["platform"],
        "numpy": np.__version__,
        "blas": f"{blas.get('name', '?')} {blas.get('version', '')}".strip(),
        "threads": {v: os.environ.get(v, "") for v in THREAD_VARIABLES},
        **timer_info(),
        "wrapper_overhead_ns": _wrapper_overhead_ns(),
        "gc_enabled": gc.isenabled(),
        "load_average_1min": os.getloadavg()[0],
        "git_commit": prov["git_commit"],
        "date": prov["date"],
    }


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass(frozen=True)
class TimingTable:
    """The timing pass's result (module docstring).

    Attributes
    ----------
    rows : tuple of TimingRow
        One per trial and phase, in trial order then :data:`PHASES` order.
    checks : tuple of ReplayCheck
        One per trial: the replay reproduced the closed loop's efforts and re-plans.
    machine : mapping
        :func:`machine_info`, plus ``load_average_1min_after`` and ``cpu_share`` (process
        CPU time / wall time of the timed replays; below 1 the process waited for a core).
    repeats, warmup : int
        Timed and untimed replays of every trial.
    elapsed_s : float
        Wall time of the whole pass [s].
    warnings : tuple of str
        What may make the numbers unrepresentative (BLAS threads not pinned, a replay that
        differs from its closed loop).
    """

    rows: tuple[TimingRow, ...]
    checks: tuple[ReplayCheck, ...]
    machine: Mapping[str, Any]
    repeats: int
    warmup: int
    elapsed_s: float
    warnings: tuple[str, ...] = ()

    def to_records(self) -> list[dict[str, Any]]:
        """One flat dict per row (:data:`COLUMNS`; times in us)."""
        return [r.record() for r in self.rows]

    def to_dataframe(self) -> pd.DataFrame:
        """The rows as a pandas DataFrame (:data:`COLUMNS`)."""
        import pandas as pd

        counts = {"cpu_deadline_misses": "Int64", "closed_loop_misses": "Int64"}
        return pd.DataFrame(self.to_records(), columns=list(COLUMNS)).astype(counts)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe: rows, checks, machine, method (NaN -> null)."""
        coverage = 1.0 - 2.0 ** (1 - self.repeats)
        return _json_safe(
            {
                "what": (
                    "Python wall clock (time.perf_counter_ns) of each trial's control stack "
                    "replayed on its recorded states in one process"
                ),
                "unit": "us",
                "statistic": (
                    f"per-repeat median/p90/p99/max; the median over {self.repeats} repeats, "
                    f"interval [min, max] over repeats (coverage {coverage:.4f})"
                ),
                "phases": {name: {"timed": q, "steps": s} for name, (q, s) in PHASES.items()},
                "repeats": self.repeats,
                "warmup": self.warmup,
                "elapsed_s": self.elapsed_s,
                "machine": dict(self.machine),
                "warnings": list(self.warnings),
                "checks": [asdict(c) for c in self.checks],
                "rows": self.to_records(),
            }
        )

    def files(self) -> dict[str, str]:
        """The text of ``timing.csv`` and ``timing.json``, by file name."""
        return {
            "timing.csv": self.to_dataframe().to_csv(index=False),
            "timing.json": json.dumps(self.to_dict(), indent=1, allow_nan=False),
        }

    def write(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Write ``timing.csv`` and ``timing.json`` into ``out_dir`` (atomically); returns
        their paths."""
        out = Path(out_dir)
        paths = [write_atomic(out / name, text) for name, text in self.files().items()]
        return paths[0], paths[1]


def timing_pass(
    config: StudyConfig,
    runs: Iterable[ScenarioRun | Recording],
    repeats: int = DEFAULT_REPEATS,
    warmup: int = DEFAULT_WARMUP,
) -> TimingTable:
    """Replay every trial's controller on its recorded states and time it (module docstring).

    Parameters
    ----------
    config : StudyConfig
        The config the trials ran with (scenario sections, backend options).
    runs : iterable of ScenarioRun or Recording
        The finished closed-loop trials (run without a measurement model: the replay feeds
        the recorded true states).
    repeats : int
        Timed replays of every trial, >= 1 (:data:`DEFAULT_REPEATS`).
    warmup : int
        Untimed replays of every trial first, >= 0.

    Returns
    -------
    TimingTable
        One row per trial and phase, the replay checks and the machine.
    """
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats = {repeats}, warmup = {warmup}; allowed: >= 1, >= 0")
    start = time.perf_counter()
    recs = [r if isinstance(r, Recording) else Recording.from_run(r) for r in runs]
    machine = machine_info()
    for _ in range(warmup):
        for rec in recs:
            _replay(config, rec, split=False)
    runs_of = [_Replays([], []) for _ in recs]
    gc.collect()
    gc.freeze()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        for _ in range(repeats):
            for rec, done in zip(recs, runs_of):
                done.plain.append(_replay(config, rec, split=False))
                done.split.append(_replay(config, rec, split=True))
    finally:
        gc.unfreeze()
    share = (time.process_time() - cpu0) / max(time.perf_counter() - wall0, 1e-12)
    rows = [row for rec, done in zip(recs, runs_of) for row in _rows(config, rec, done)]
    checks = tuple(_check(rec, done) for rec, done in zip(recs, runs_of))
    measured = {rec.trial: _measured_delay(config, rec.trial) for rec in recs}
    notes, expected = [], []
    for c, rec in zip(checks, recs):
        if c.ok:
            continue
        note = (
            f"{c.label}: the replay differs from the closed loop (max |d tau| = "
            f"{c.tau_max_abs_error:.3g}, re-plans match: {c.replans_match})"
        )
        if measured[rec.trial]:  # its delays were measured: a replay measures its own
            expected.append(f"{note}, as expected with a measured compute delay")
        else:
            notes.append(note)
    if machine["threads"]["OPENBLAS_NUM_THREADS"] != "1":
        notes.append("OPENBLAS_NUM_THREADS is not 1: BLAS threads add tail latency")
    for note in notes:
        warnings.warn(note, RuntimeWarning, stacklevel=2)
    notes += expected
    machine = {**machine, "load_average_1min_after": os.getloadavg()[0], "cpu_share": share}
    return TimingTable(
        tuple(rows),
        checks,
        machine,
        repeats,
        warmup,
        time.perf_counter() - start,
        tuple(notes),
    )


def time_results_folder(
    path: str | Path, repeats: int = DEFAULT_REPEATS, warmup: int = DEFAULT_WARMUP
) -> TimingTable:
    """:func:`timing_pass` on a results folder of ``python -m study compare``: its
    ``config.toml`` and every trial of it with a ``trajectories/<trial>.csv`` (the
    controller's model is the scenario's robot, as in the closed loop; the oracle's rows
    replay a plan and are left out)."""
    folder = Path(path)
    config = load_config(folder / "config.toml")
    return timing_pass(config, _recordings(config, folder), repeats, warmup)


def _recordings(config: StudyConfig, folder: Path, draws: int | None = None) -> list[Recording]:
    """Every trial of ``config`` with a control step in its ``trajectories/<trial>.csv`` in
    ``folder`` (the controller's model is the scenario's robot, as in the closed loop), the
    oracle's open-loop replays left out; of a case run from drawn starting conditions, its
    first ``draws`` (None: all)."""
    import pandas as pd

    recs = []
    for trial in plan_trials(config):
        csv = folder / "trajectories" / f"{trial_name(trial)}.csv"
        if not csv.is_file() or trial.backend == ORACLE:  # an open-loop replay: nothing to time
            continue
        if draws is not None and trial.draw >= draws:
            continue
        table = pd.read_csv(csv)
        if len(table):  # a trial that ended before its first control step has no state
            model = get_scenario(trial.scenario).robot()
            recs.append(Recording.from_table(trial, table, model))
    return recs


#: Files the timing pass of a compare run writes (:func:`time_study`).
TIMING_FILES = ("timing.json", "timing.csv")
#: Drawn starting conditions of a case that compare's pass replays: its first. The draws
#: change the initial state, not the controller's computation per step, and the default
#: study draws 10 per biped case (90 of its trials): all of them would triple the pass.
COMPARE_DRAWS = 1


def time_study(
    config: StudyConfig, out: OutputFolder, repeats: int, warmup: int = DEFAULT_WARMUP
) -> list[dict[str, Any]]:
    """The timing pass of a ``compare`` run, after its trials (the caller has stopped its
    worker processes, so nothing else of the study runs): every trial with a trajectory in
    ``out`` (of a case with drawn starting conditions its first :data:`COMPARE_DRAWS`)
    replayed (:func:`timing_pass`), written to ``timing.json`` and ``timing.csv``
    (:data:`TIMING_FILES`, claimed in ``outputs.json`` first).

    Parameters
    ----------
    config : StudyConfig
        The run's config.
    out : OutputFolder
        The run's folder (its ``trajectories/``).
    repeats : int
        Timed replays of every trial; 0 skips the pass (nothing is written).
    warmup : int
        Untimed replays of every trial first.

    Returns
    -------
    list of dict
        The rows (:data:`COLUMNS`; times in us), [] when skipped or when no trial has a
        trajectory.
    """
    recs = _recordings(config, out.path, COMPARE_DRAWS) if repeats > 0 else []
    if not recs:
        return []
    out.claim(*TIMING_FILES)
    table = timing_pass(config, recs, repeats, warmup)
    for name, text in table.files().items():
        out.write(name, text)
    return table.to_records()
