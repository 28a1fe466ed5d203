"""The MPC fast path's benchmark summary (``bench.json``'s ``mpc_fast_path``).

:func:`fast_path_summary` sets the fast path's re-plan (``mpc.recompute.fast.riccati``) beside
the dense path's (``mpc.recompute.fast.daqp``), both timed in the same interleaved closed-loop
runs of :func:`study.bench._horizon_benchmarks`: whole re-plan (relinearization, stage data
or condensing, solve, reading out the plan), solve only, the cold first re-plan of a stance,
the ratios dense / fast, and the issue's targets at N = 100 (re-plan median <= 100 us,
p90 <= 500 us, cold <= 1 ms) with whether they are met. The compiled kernels' one-time cost
is measured apart (:func:`jit_times`): compiling them into an empty numba cache, then
loading them from it, each in a fresh process. Operation counts per re-plan (flops from
the factorization dimensions and the Riccati passes of each solve,
:func:`controllers.solvers.riccati.stage_flops`) do not depend on the machine: the basis of
a microcontroller estimate.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from typing import Any

import numpy as np

from study.timing import Distribution

__all__ = ["TARGETS_US", "fast_path_summary", "jit_times"]

#: The issue's targets for the fast path at N = 100 [us] (a benchmark, not a timed test).
TARGETS_US = {"recompute_median": 100.0, "recompute_p90": 500.0, "cold": 1000.0}

#: What a fresh process runs to compile or load the kernels (prints the seconds it took).
_PREPARE = (
    "from controllers.anchoring.mpc_riccati import RiccatiPlanner; print(RiccatiPlanner.prepare())"
)


def _prepare_seconds(env: dict[str, str]) -> float | None:
    """Seconds :meth:`RiccatiPlanner.prepare` takes in a fresh process (None if it failed)."""
    run = subprocess.run([sys.executable, "-c", _PREPARE], env=env, capture_output=True, text=True)
    return float(run.stdout.split()[-1]) if run.returncode == 0 else None


def jit_times(compile_too: bool = True) -> dict[str, float | None]:
    """Seconds to compile the fast path's kernels into an empty numba cache (``compile_s``;
    None when not measured: ~15 s, skipped by ``bench --quick``) and to load them from the
    cache (``cache_load_s``), each in a fresh process (numba's own import excluded)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    if not compile_too:  # the project's own cache (written by any earlier run)
        _prepare_seconds(env)  # fill it if empty
        return {"compile_s": None, "cache_load_s": _prepare_seconds(env)}
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        compile_s = _prepare_seconds(env)
        return {"compile_s": compile_s, "cache_load_s": _prepare_seconds(env)}


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, float)
    if not a.size:
        return {}
    p50, p90, p99 = np.percentile(a, [50, 90, 99])
    return {"median": float(p50), "p90": float(p90), "p99": float(p99), "max": float(a.max())}


def fast_path_summary(
    results: list[Distribution],
    operations: dict[str, list[float]],
    jit: dict[str, float | None],
    fast: str = "fast.riccati",
    dense: str = "fast.daqp",
) -> dict[str, Any]:
    """The ``mpc_fast_path`` entry (module docstring) from the horizon benchmarks.

    Parameters
    ----------
    results : list of Distribution
        Including ``mpc.{recompute,solve,cold}.<fast>`` and ``.<dense>``.
    operations : dict
        Per fast-path re-plan: ``riccati_flops`` and ``riccati_passes`` lists.
    jit : dict
        :func:`jit_times`.
    """
    by_name = {r.name: r for r in results}
    out: dict[str, Any] = {"timed": {}, "ratio_dense_over_fast": {}}
    for kind in ("recompute", "solve", "cold"):
        f, d = by_name.get(f"mpc.{kind}.{fast}"), by_name.get(f"mpc.{kind}.{dense}")
        if f is None or d is None:
            continue
        out["timed"][kind] = {"fast": f.as_dict(), "dense": d.as_dict()}
        out["ratio_dense_over_fast"][kind] = {
            "median": d.median_us / f.median_us,
            "p90": d.p90_us / f.p90_us,
        }
    recompute, cold = by_name.get(f"mpc.recompute.{fast}"), by_name.get(f"mpc.cold.{fast}")
    load = jit.get("cache_load_s")
    if recompute is not None and cold is not None:
        measured = {
            "recompute_median": recompute.median_us,
            "recompute_p90": recompute.p90_us,
            "cold": cold.median_us,
        }
        out["targets_us"] = TARGETS_US
        out["measured_us"] = measured
        out["met"] = {k: bool(measured[k] <= TARGETS_US[k]) for k in TARGETS_US}
        out["cold_with_jit_cache_load_us"] = None if load is None else cold.median_us + load * 1e6
    out["jit"] = jit
    out["operations_per_replan"] = {k: _stats(v) for k, v in operations.items()}
    return out
