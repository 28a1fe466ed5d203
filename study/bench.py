"""``python -m study bench``: every timing benchmark in one process, interleaved.

* ``plants.*``: one call of (11) for one leg; a whole 0.2 s stance at 1 kHz (zero torque).
* ``step.<backend>[.<solver>]``: one 1 kHz control step (template + anchoring, one leg) of the
  improved CFA leap, replaying the states of a recorded ``monoped_leap`` stance; backends are
  interleaved state by state so they see the same machine load. ``qp.<solver>``: the traction
  QP's solver time inside those steps.
* ``mpc.recompute.<form>.<solver>``: one MPC re-plan at N = 100 in the closed loop of
  ``monoped_leap`` (relinearize at the measured state, condense, update, warm-started solve),
  over the stance; ``mpc.cold.*``: the first re-plan at touchdown, setup included;
  ``step.mpc``: the MPC's control steps between re-plans.

Ratios are medians relative to ``step.decoupled``. Run with ``OPENBLAS_NUM_THREADS=1``
(``python -m study`` pins it before numpy loads).
"""

from __future__ import annotations

import platform
import time
from typing import Any

import numpy as np

from study.timing import Distribution

__all__ = ["print_table", "run_benchmarks"]


def _stance_states():
    from study.scenarios import run_monoped_leap

    run = run_monoped_leap(backend="decoupled")
    tr = run.trajectory
    import plants

    states = [
        plants.HybridState(t, x, xd, tuple(c), toes, np.zeros((1, 2)))
        for t, x, xd, c, toes in zip(tr.t, tr.x, tr.xdot, tr.contact, tr.toes)
        if c.any()
    ]
    return run.controller_model, states


def _step_benchmarks(passes: int) -> list[Distribution]:
    from controllers import ControlStack, make_backend
    from study.scenarios import MonopedLeapConfig, monoped_leap_template

    model, states = _stance_states()
    cfg = MonopedLeapConfig()
    names = [
        ("decoupled", None),
        ("feedback_linearizing", None),
        ("traction_qp", "daqp"),
        ("traction_qp", "osqp"),
        ("traction_qp", "clarabel"),
    ]
    steps: dict[str, list[float]] = {}
    solves: dict[str, list[float]] = {}
    clock = time.perf_counter
    for _ in range(passes):
        stacks = {}
        for backend, solver in names:
            opts: dict[str, Any] = {}
            if solver:
                opts["solver"] = solver
            template = monoped_leap_template(cfg)
            stack = ControlStack(
                model,
                template,
                make_backend(backend, **opts),
                control_period=1.0 / cfg.control_rate,
                pitch_gains=(cfg.kp, cfg.kd),
            )
            stack(states[0])  # touchdown: reset + plan (not a steady 1 kHz step)
            stacks[(backend, solver)] = stack
        for state in states[1:]:
            for key, stack in stacks.items():
                t0 = clock()
                act = stack(state)
                dt = clock() - t0
                label = "step." + ".".join(k for k in key if k)
                steps.setdefault(label, []).append(dt)
                if key[1]:
                    solves.setdefault(f"qp.{key[1]}", []).append(act.diagnostics["solve_time_s"])
    out = [Distribution.of(k, np.array(v)) for k, v in steps.items()]
    out += [Distribution.of(k, np.array(v)) for k, v in solves.items()]
    return out


def _mpc_benchmarks(runs: int) -> list[Distribution]:
    from study.scenarios import MonopedLeapConfig, run_monoped_leap

    cfg = MonopedLeapConfig(variant="paper", momentum="total")
    variants = [("fast", "daqp"), ("paper", "osqp"), ("paper", "clarabel")]
    recompute: dict[str, list[float]] = {}
    cold: dict[str, list[float]] = {}
    steps: list[float] = []
    for _ in range(runs):
        for form, solver in variants:  # interleaved run by run
            run = run_monoped_leap(cfg, "mpc", solver, backend_options={"form": form})
            d = run.trajectory.diagnostics
            sel = np.flatnonzero(d["replanned"] == 1)
            total = d["backend_time_s"][sel]
            key = f"{form}.{solver}"
            cold.setdefault(f"mpc.cold.{key}", []).append(float(total[0]))
            recompute.setdefault(f"mpc.recompute.{key}", []).extend(total[1:].tolist())
            if (form, solver) == ("fast", "daqp"):
                other = np.isfinite(d["replanned"]) & (d["replanned"] == 0)
                steps.extend(d["controller_time_s"][other].tolist())
    out = [Distribution.of(k, np.array(v)) for k, v in recompute.items()]
    out += [Distribution.of(k, np.array(v)) for k, v in cold.items()]
    out.append(Distribution.of("step.mpc.daqp (between re-plans)", np.array(steps)))
    return out


def _plant_benchmarks(repeats: int, runs: int) -> list[Distribution]:
    from study.bench_plants import bench_plants

    return bench_plants(repeats=repeats, stance_runs=runs)


def run_benchmarks(repeats: int = 2000, quick: bool = False) -> dict[str, Any]:
    """Run all benchmarks; returns the ``bench.json`` payload."""
    passes, runs, stance = (1, 1, 3) if quick else (6, 5, 20)
    results = _plant_benchmarks(repeats if not quick else 200, stance)
    results += _step_benchmarks(passes)
    results += _mpc_benchmarks(runs)
    base = next(r for r in results if r.name == "step.decoupled").median_us
    rows = []
    for r in results:
        d: dict[str, Any] = r.as_dict()
        d["ratio_to_decoupled"] = r.median_us / base
        rows.append(d)
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "unit": "us",
        "results": rows,
    }


def print_table(payload: dict[str, Any]) -> None:
    rows = payload["results"]
    width = max(len(r["name"]) for r in rows)
    print(
        f"{'benchmark':<{width}}  {'n':>6}  {'median':>9}  {'p90':>9}  {'p99':>9}  "
        f"{'max':>9}  {'x decoupled':>11}   [us]"
    )
    for r in rows:
        print(
            f"{r['name']:<{width}}  {r['samples']:>6}  {r['median_us']:>9.1f}  "
            f"{r['p90_us']:>9.1f}  {r['p99_us']:>9.1f}  {r['max_us']:>9.1f}  "
            f"{r['ratio_to_decoupled']:>11.2f}"
        )
