"""``python -m study bench``: every timing benchmark in one process, interleaved.

* ``plants.*``: one call of (11) for one leg; a whole 0.2 s stance at 1 kHz (zero torque).
* ``step.<backend>[.<solver>]``: one 1 kHz control step (template + anchoring, one leg) of the
  improved CFA leap, replaying the states of a recorded ``monoped_leap`` stance, for every
  registered backend without a horizon that anchors CFA, with each of its study solvers;
  backends are interleaved state by state so they see the same machine load, the order
  rotated by one cell each state.
  ``qp.<solver>``: the solver time inside those steps.
* ``step.fused_kernel.decoupled``, ``step.fused_kernel_compute.decoupled``, ``step.floor``:
  the fused control step's kernel (:mod:`controllers.fused`) alone, called from Python and
  inside compiled code, and the floor of any step called from Python (a compiled no-op on
  the same arguments plus the :class:`~plants.Actuation` and its diagnostics;
  :func:`study.bench_compiled.fused_step_benchmarks`).
* ``loop.<backend>[.<solver>]``: the same steps inside whole closed-loop trials (one
  controller between simulator steps, as in a real loop; the interleaved replay keeps ten
  controllers' code and data competing for the caches).
* ``mpc.recompute.<form>.<solver>`` (:data:`HORIZON_CASES`): one MPC re-plan at N = 100 in
  the closed loop of ``monoped_leap`` (relinearize at the measured state, condense or build
  the stage data, update, warm-started solve, read out the plan), over the stance;
  ``mpc.solve.*``: the solve alone in those re-plans; ``mpc.cold.*``: the first re-plan at
  touchdown, setup included; ``step.mpc.daqp``: the MPC's control steps between re-plans.
  ``solver="riccati"`` is the stage-structured fast path; ``mpc_fast_path`` in the payload
  sets it beside the dense daqp path of the same runs (ratios, the targets, the kernels'
  compile and cache-load times, flops per re-plan: :mod:`study.bench_mpc`).

With the compiled paths on (:mod:`plants.kernels`), the plant and step benchmarks run on both
paths, the Python reference named ``<benchmark>.python`` with its ``python_over_compiled``
ratio; ``compiled`` holds the JIT compile times (cold and warm cache,
:mod:`study.bench_compiled`) and the operation counts per control step with a Cortex-M4
estimate. Ratios are medians relative to ``step.decoupled``. Run with ``OPENBLAS_NUM_THREADS=1``
(``python -m study`` pins it before numpy loads); ``timed_on`` says what the numbers were
timed on (:func:`study.timing_pass.machine_info`: CPU, Python, BLAS and its threads, timer).
"""

from __future__ import annotations

import platform
import time
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

import plants
from controllers import available_backends
from controllers.anchoring.mpc_riccati import RICCATI
from controllers.registry import backend_class
from plants import kernels
from study.bench_mpc import fast_path_summary, jit_times
from study.scenarios import get_scenario
from study.timing import Distribution
from study.timing_pass import machine_info

__all__ = ["HORIZON_CASES", "print_table", "run_benchmarks"]

#: The scenario whose recorded stance the benchmarks replay, and the variants of its
#: template controller for the pointwise steps and for the horizon re-plans.
SCENARIO, STEP_VARIANT, HORIZON_VARIANT = "monoped_leap", "improved", "paper"
#: The backend whose median control step the ratios are relative to.
REFERENCE = "decoupled"
#: Suffix of a benchmark's name on the Python reference path (the compiled path unsuffixed).
PYTHON_SUFFIX = ".python"
#: The horizon backend re-plans timed: (backend, options, solver); the options' values name
#: the benchmark (``<backend>.recompute.<values>.<solver>``); the first also times the
#: steps between re-plans.
HORIZON_CASES: tuple[tuple[str, dict[str, Any], str], ...] = (
    ("mpc", {"form": "fast"}, "daqp"),
    ("mpc", {"form": "fast"}, "riccati"),
    ("mpc", {"form": "paper"}, "osqp"),
    ("mpc", {"form": "paper"}, "clarabel"),
)


class _Stance(NamedTuple):
    """A recorded stance: the controller's model and the stance states in time order."""

    model: plants.FloatingTorsoModel
    states: list[plants.HybridState]


def _stance_states() -> _Stance:
    run = get_scenario(SCENARIO).run(backend=REFERENCE)
    tr = run.trajectory
    states = [
        plants.HybridState(t, x, xd, tuple(c), toes, np.zeros((1, 2)))
        for t, x, xd, c, toes in zip(tr.t, tr.x, tr.xdot, tr.contact, tr.toes)
        if c.any()
    ]
    return _Stance(run.controller_model, states)


def _pointwise_cells(model: plants.FloatingTorsoModel) -> list[tuple[str, str | None]]:
    """(backend, solver) of every available backend without a horizon that anchors the
    scenario's template on ``model``, with each of its study solvers."""
    spec = get_scenario(SCENARIO)
    cells: list[tuple[str, str | None]] = []
    for name, info in available_backends().items():
        cls = backend_class(name)
        if not info.available or cls.capabilities.horizon:
            continue
        if spec.template_class not in cls.capabilities.templates:
            continue
        cells += [(name, solver) for solver in cls.study_solvers or (None,)]
    return cells


def _step_benchmarks(passes: int) -> list[Distribution]:
    """Every cell's control step on the default path (compiled when
    :func:`plants.kernels.compiled`) and, when that is compiled, on the Python reference
    path too (``<label>.python``), all interleaved state by state."""
    spec = get_scenario(SCENARIO)
    cfg = spec.default_config()
    model, states = _stance_states()
    cells = _pointwise_cells(model)
    steps: dict[str, list[float]] = {}
    solves: dict[str, list[float]] = {}
    clock = time.perf_counter
    paths = (True, False) if kernels.compiled() else (False,)
    for _ in range(passes):
        stacks = {}
        for backend, solver in cells:
            opts = {"solver": solver} if solver else {}
            for flag in paths:
                previous = kernels.use_compiled(flag)  # read at reset and touchdown
                stack = spec.control_stack(cfg, spec.variant(STEP_VARIANT), model, backend, opts)
                stack(states[0])  # touchdown: reset + plan (not a steady 1 kHz step)
                kernels.use_compiled(previous)
                stacks[(backend, solver, flag)] = stack
        cells_in_order = list(stacks.items())
        for i, state in enumerate(states[1:]):
            # each state starts with the next cell: no cell always follows the same one
            # (the first after the slowest Python cell found its code evicted every time)
            shift = i % len(cells_in_order)
            for (backend, solver, flag), stack in cells_in_order[shift:] + cells_in_order[:shift]:
                t0 = clock()
                act = stack(state)
                dt = clock() - t0
                label = "step." + ".".join(k for k in (backend, solver) if k)
                python = PYTHON_SUFFIX if flag != paths[0] else ""
                steps.setdefault(label + python, []).append(dt)
                if solver:
                    key = f"qp.{solver}{python}"
                    solves.setdefault(key, []).append(act.diagnostics["solve_time_s"])
    out = [Distribution.of(k, np.array(v)) for k, v in steps.items()]
    out += [Distribution.of(k, np.array(v)) for k, v in solves.items()]
    return out


def _fused_benchmarks(passes: int) -> list[Distribution]:
    """The fused step's kernel alone and the floor of a step called from Python
    (:func:`study.bench_compiled.fused_step_benchmarks`), on the decoupled stack's replayed
    stance (none with the compiled paths off)."""
    from study.bench_compiled import fused_step_benchmarks

    if not kernels.compiled():
        return []
    spec = get_scenario(SCENARIO)
    model, states = _stance_states()
    stack = spec.control_stack(
        spec.default_config(), spec.variant(STEP_VARIANT), model, REFERENCE, {}
    )
    stack(states[0])  # touchdown: reset, plan, the fused step packed
    step = stack.fused_step
    if step is None:
        return []
    return fused_step_benchmarks(step, states[1:], passes, REFERENCE)


def _loop_benchmarks(runs: int) -> list[Distribution]:
    """``loop.<backend>[.<solver>]``: the control steps of whole closed-loop trials
    (``controller_time_s`` of the stance steps after touchdown), one controller between
    simulator steps as in a real loop, on the default and (``.python``) the reference path."""
    spec = get_scenario(SCENARIO)
    model = _stance_states().model
    cells = [c for c in _pointwise_cells(model) if c[1] in (None, "daqp")]
    paths = (True, False) if kernels.compiled() else (False,)
    steps: dict[str, list[float]] = {}
    for _ in range(runs):
        for backend, solver in cells:
            for flag in paths:
                previous = kernels.use_compiled(flag)
                try:
                    tr = spec.run(backend=backend, solver=solver, variant=STEP_VARIANT).trajectory
                finally:
                    kernels.use_compiled(previous)
                stance = np.flatnonzero(tr.contact.any(axis=1))[1:]  # touchdown: reset + plan
                label = "loop." + ".".join(k for k in (backend, solver) if k)
                label += PYTHON_SUFFIX if flag != paths[0] else ""
                steps.setdefault(label, []).extend(
                    tr.diagnostics["controller_time_s"][stance].tolist()
                )
    return [Distribution.of(k, np.array(v)) for k, v in steps.items()]


def _horizon_benchmarks(runs: int, operations: dict[str, list[float]]) -> list[Distribution]:
    """The horizon cases' re-plans (module docstring); fills ``operations`` with the fast
    path's per-re-plan diagnostics (``riccati_flops``, ``riccati_passes``)."""
    spec = get_scenario(SCENARIO)
    recompute: dict[str, list[float]] = {}
    solve: dict[str, list[float]] = {}
    cold: dict[str, list[float]] = {}
    steps: list[float] = []
    cases = [c for c in HORIZON_CASES if available_backends()[c[0]].available]
    if not RICCATI.available:  # the fast path needs numba (the 'fast' extra)
        cases = [c for c in cases if c[2] != RICCATI.name]
    for _ in range(runs):
        for i, (backend, options, solver) in enumerate(cases):  # interleaved run by run
            run = spec.run(
                backend=backend, solver=solver, variant=HORIZON_VARIANT, backend_options=options
            )
            d = run.trajectory.diagnostics
            sel = np.flatnonzero(d["replanned"] == 1)
            total = d["backend_time_s"][sel]
            key = ".".join([*map(str, options.values()), solver])
            cold.setdefault(f"{backend}.cold.{key}", []).append(float(total[0]))
            recompute.setdefault(f"{backend}.recompute.{key}", []).extend(total[1:].tolist())
            solves = d["solve_time_s"][sel[1:]].tolist()
            solve.setdefault(f"{backend}.solve.{key}", []).extend(solves)
            for name in ("riccati_flops", "riccati_passes"):
                if name in d:
                    operations.setdefault(name, []).extend(d[name][sel].tolist())
            if i == 0:
                other = np.isfinite(d["replanned"]) & (d["replanned"] == 0)
                steps.extend(d["controller_time_s"][other].tolist())
    out = [Distribution.of(k, np.array(v)) for k, v in recompute.items()]
    out += [Distribution.of(k, np.array(v)) for k, v in solve.items()]
    out += [Distribution.of(k, np.array(v)) for k, v in cold.items()]
    if cases:
        backend, _, solver = cases[0]
        label = f"step.{backend}.{solver} (between re-plans)"
        out.append(Distribution.of(label, np.array(steps)))
    return out


def _plant_benchmarks(repeats: int, runs: int) -> list[Distribution]:
    """The plant benchmarks on the default path and, when that is compiled, on the Python
    reference path (``<label>.python``)."""
    from study.bench_plants import bench_plants

    out = bench_plants(repeats=repeats, stance_runs=runs)
    if kernels.compiled():
        kernels.use_compiled(False)
        try:
            python = bench_plants(repeats=repeats, stance_runs=runs)
        finally:
            kernels.use_compiled(True)
        out += [replace(d, name=d.name + PYTHON_SUFFIX) for d in python]
    return out


def run_benchmarks(repeats: int = 2000, quick: bool = False) -> dict[str, Any]:
    """Run all benchmarks; returns the ``bench.json`` payload."""
    passes, runs, stance = (1, 1, 3) if quick else (6, 5, 20)
    results = _plant_benchmarks(repeats if not quick else 200, stance)
    results += _step_benchmarks(passes)
    results += _fused_benchmarks(passes)
    results += _loop_benchmarks(runs)
    operations: dict[str, list[float]] = {}
    horizon = _horizon_benchmarks(runs, operations)
    results += horizon
    base = next(r for r in results if r.name == f"step.{REFERENCE}").median_us
    medians = {r.name: r.median_us for r in results}
    rows = []
    for r in results:
        d: dict[str, Any] = r.as_dict()
        d["ratio_to_decoupled"] = r.median_us / base
        if r.name.endswith(PYTHON_SUFFIX):  # the same benchmark on the compiled path
            d["python_over_compiled"] = r.median_us / medians[r.name[: -len(PYTHON_SUFFIX)]]
        rows.append(d)
    payload = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "timed_on": machine_info(),
        "unit": "us",
        "results": rows,
        "compiled": _compiled_section(measure_jit=not quick),
    }
    if operations:  # the fast path ran
        jit = jit_times(compile_too=not quick)
        payload["mpc_fast_path"] = fast_path_summary(horizon, operations, jit)
    return payload


def _compiled_section(measure_jit: bool = True) -> dict[str, Any]:
    """The compiled paths: whether on (and why not), JIT compile times cold and warm, and
    the operation counts per control step with the Cortex-M4 estimate."""
    from controllers.templates.leap_kernel import plan_arrays
    from study.bench_compiled import jit_compile_times, operation_counts

    spec = get_scenario(SCENARIO)
    model, states = _stance_states()
    stack = spec.control_stack(
        spec.default_config(), spec.variant(STEP_VARIANT), model, REFERENCE, {}
    )
    stack(states[0])  # touchdown: the plan whose polynomial length the counts use
    width = plan_arrays(stack.template.plan)[0].shape[1]  # type: ignore[attr-defined]
    return {
        "on": kernels.compiled(),
        "note": kernels.NOTE,
        "jit": jit_compile_times(measure_jit),
        "operations": operation_counts(width),
    }


def print_table(payload: dict[str, Any]) -> None:
    rows = payload["results"]
    width = max(len(r["name"]) for r in rows)
    print(
        f"{'benchmark':<{width}}  {'n':>6}  {'median':>9}  {'p90':>9}  {'p99':>9}  "
        f"{'max':>9}  {'x decoupled':>11}  {'py/compiled':>11}   [us]"
    )
    for r in rows:
        ratio = r.get("python_over_compiled")
        print(
            f"{r['name']:<{width}}  {r['samples']:>6}  {r['median_us']:>9.1f}  "
            f"{r['p90_us']:>9.1f}  {r['p99_us']:>9.1f}  {r['max_us']:>9.1f}  "
            f"{r['ratio_to_decoupled']:>11.2f}  {'' if ratio is None else f'{ratio:.2f}':>11}"
        )
    comp = payload.get("compiled", {})
    jit = comp.get("jit", {})
    if "cold_total_s" in jit:
        print(
            f"JIT: first calls {jit['cold_total_s']:.2f} s with a cold numba cache, "
            f"{jit['warm_total_s']:.3f} s warm"
        )
    elif comp.get("note"):
        print(f"compiled paths off: {comp['note']}")
    for name, step in comp.get("operations", {}).get("steps", {}).items():
        print(
            f"ops/step {name}: {step['flops']} flops ({step['operations']}); Cortex-M4 est. "
            f"{step['cortex_m4_single_us']:.1f} us single, "
            f"{step['cortex_m4_double_software_us']:.0f} us double (software)"
        )
    fast = payload.get("mpc_fast_path")
    if fast:
        ratios = ", ".join(
            f"{kind} x{r['median']:.1f} (p90 x{r['p90']:.1f})"
            for kind, r in fast["ratio_dense_over_fast"].items()
        )
        jit = {k: "n/a" if v is None else f"{v:.3f} s" for k, v in fast["jit"].items()}
        print(f"MPC fast path vs dense daqp (median): {ratios}")
        print(
            f"  kernels: compile {jit['compile_s']}, cache load {jit['cache_load_s']};"
            f" targets met: {fast.get('met', {})}"
        )
