"""What ``python -m study bench`` reports about the compiled paths besides their timings.

* :func:`jit_compile_times`: the first call of every kernel (``plants.kernels``,
  ``controllers.anchoring.kernels``, ``controllers.templates.leap_kernel`` and
  ``servo_kernel``, the fused control step of ``controllers.fused``) in a fresh
  process, with an empty numba cache (``cold``: JIT compilation) and again with the cache
  that run left on disk (``warm``: loading the machine code), import time apart.
* :func:`fused_step_benchmarks`: the fused control step's kernel alone (called from Python
  and inside compiled code) and the floor of any step called from Python.
* :func:`operation_counts`: floating-point operations of one control step (``flops``: add,
  mul, div, sqrt; the transcendental calls and comparisons apart), counted by hand
  from the kernels' source (:data:`KERNEL_COUNTS`, line by line: every +, -, *, / on floats,
  sqrt and hypot, the transcendental calls, comparisons; integer index arithmetic and sign
  flips not counted), and from them an estimate for the paper's 180 MHz Cortex-M4 under the
  stated :data:`CORTEX_M4` cycle costs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from controllers.fused import FusedStep, fused_step
from plants import Actuation, HybridState
from plants.kernels import njit
from study.timing import Distribution

__all__ = [
    "CORTEX_M4",
    "KERNEL_COUNTS",
    "first_calls",
    "fused_step_benchmarks",
    "jit_compile_times",
    "operation_counts",
]

#: Operations of one kernel call, by hand from the source: add (+ and -), mul, div, sqrt
#: (hypot counted as 2 mul, 1 add, 1 sqrt), trig (sin, cos, atan2), cmp (comparisons and
#: finiteness tests). ``stance`` is :func:`plants.kernels.stance_kernel` for one RP leg
#: (the per-leg part: all but one sin/cos pair and the 3 divisions and 1 add of xddot);
#: the laws are :func:`controllers.anchoring.kernels.pointwise_kernel` without it (one
#: ``stance`` call inside each) on the flat-limit, unsaturated path.
KERNEL_COUNTS: dict[str, dict[str, int]] = {
    "stance_leg": {"add": 28, "mul": 40, "div": 4, "sqrt": 1, "trig": 3, "cmp": 6},
    "stance_body": {"add": 1, "mul": 0, "div": 3, "sqrt": 0, "trig": 2, "cmp": 0},
    "decoupled_1leg": {"add": 22, "mul": 33, "div": 4, "sqrt": 1, "trig": 0, "cmp": 21},
    "feedback_linearizing_1leg": {"add": 28, "mul": 44, "div": 8, "sqrt": 1, "trig": 0, "cmp": 23},
    "decoupled_2leg": {"add": 50, "mul": 63, "div": 7, "sqrt": 0, "trig": 0, "cmp": 30},
    # leap_stance_kernel without its Horner evaluations (4 of them, W mul + W add each)
    "leap_step": {"add": 13, "mul": 8, "div": 5, "sqrt": 0, "trig": 0, "cmp": 20},
    # template_state (physical coordinates) and F_T = u_c (cos psi, sin psi) of the leap,
    # counted on the Python reference (the fused step's leap_fused_step computes a subset)
    "template_state": {"add": 10, "mul": 17, "div": 3, "sqrt": 2, "trig": 4, "cmp": 0},
}

#: Cycle costs assumed for the 180 MHz Cortex-M4F of the paper: its FPv4-SP FPU does single
#: precision only (add/mul 1 cycle, VDIV and VSQRT 14, a libm sinf/cosf/atan2f ~60,
#: a compare-and-branch ~3); double precision runs in software (the run-time library's
#: __aeabi_dadd/dmul ~60 cycles, ddiv ~250, sqrt ~500, sin/cos/atan2 ~2000). Loads, stores
#: and calls are accounted for by ``overhead`` x the arithmetic (operands from on-chip SRAM,
#: 0 wait states).
CORTEX_M4: dict[str, Any] = {
    "clock_hz": 180e6,
    "single": {"add": 1, "mul": 1, "div": 14, "sqrt": 14, "trig": 60, "cmp": 3},
    "double_software": {"add": 60, "mul": 60, "div": 250, "sqrt": 500, "trig": 2000, "cmp": 10},
    "overhead": 2.0,
}


def _total(*parts: dict[str, int]) -> dict[str, int]:
    keys = KERNEL_COUNTS["stance_leg"].keys()
    return {k: sum(p[k] for p in parts) for k in keys}


def operation_counts(horner_width: int) -> dict[str, Any]:
    """Operations per control step (template + anchoring) of the pointwise laws and their
    Cortex-M4 estimate; ``horner_width`` W is the leap plan's polynomial length."""
    c = KERNEL_COUNTS
    horner = {"add": 4 * horner_width, "mul": 4 * horner_width}
    leap = _total(
        c["leap_step"], c["template_state"], {**dict.fromkeys(c["leap_step"], 0), **horner}
    )
    one = _total(c["stance_leg"], c["stance_body"])
    two = _total(c["stance_leg"], c["stance_leg"], c["stance_body"])
    laws = {
        "decoupled (1 leg) + improved leap template": _total(one, c["decoupled_1leg"], leap),
        "feedback_linearizing (1 leg) + improved leap template": _total(
            one, c["feedback_linearizing_1leg"], leap
        ),
        "decoupled (2 legs, anchoring only)": _total(two, c["decoupled_2leg"]),
    }
    m4 = CORTEX_M4
    out: dict[str, Any] = {
        "method": "counted by hand from the kernels' source (study.bench_compiled)",
        "assumptions": {k: v for k, v in m4.items()},
        "steps": {},
    }
    for name, ops in laws.items():
        flops = ops["add"] + ops["mul"] + ops["div"] + ops["sqrt"]
        row: dict[str, Any] = {"operations": ops, "flops": flops}
        for precision in ("single", "double_software"):
            cycles = m4["overhead"] * sum(ops[k] * m4[precision][k] for k in ops)
            row[f"cortex_m4_{precision}_us"] = cycles / m4["clock_hz"] * 1e6
        out["steps"][name] = row
    return out


def first_calls() -> dict[str, float]:
    """Wall time [s] of the first call of each kernel in this process, on the argument types
    of the 1 kHz loop (prints nothing; :func:`jit_compile_times` runs it in a subprocess)."""
    from controllers.anchoring import kernels as anchoring
    from controllers.templates.leap_kernel import LEAP_OUT, leap_stance_kernel
    from controllers.templates.servo_kernel import servo_scale_kernel
    from plants import kernels

    legs = np.array([[0.0, 0, 0, 0, 0.0, -0.05, 0, 1, 0, 0.3, 0, 0]])
    body = np.array([3.0, 0.03, 9.81])
    x, xdot, toes = np.array([0.0, 0.3, 0.0]), np.zeros(3), np.array([[0.05, 0.0]])
    y, tau = np.concatenate((x, xdot)), np.zeros(2)
    params = anchoring.kernel_parameters(
        anchoring.DECOUPLED,
        (3.0, 0.03, 9.81),
        (50.0, 2.0, True),
        np.array([0, 1]),
        np.array([], dtype=int),
        np.array([150.0, 12.0]),
        np.array([np.inf, np.inf]),
    )
    calls: dict[str, Callable[[], object]] = {
        "plants.stance_kernel": lambda: kernels.stance_kernel(
            legs, body, y, toes, tau, np.empty(13)
        ),
        "plants.rk4_kernel": lambda: kernels.rk4_kernel(
            legs, body, y, toes, tau, 1e-3, np.empty(6), np.empty(13)
        ),
        "anchoring.pointwise_kernel": lambda: anchoring.pointwise_kernel(
            params, legs, x, xdot, toes, np.array([0.0, 30.0]), 0.0, np.empty(12)
        ),
        "templates.leap_stance_kernel": lambda: leap_stance_kernel(
            np.zeros((4, 8)), np.zeros(21), np.ones(11), np.zeros(7), np.empty(LEAP_OUT)
        ),
        "templates.servo_scale_kernel": lambda: servo_scale_kernel(
            np.vstack((legs, legs)),
            body,
            x,
            xdot,
            np.array([[0.05, 0.0], [-0.05, 0.0]]),
            np.array([0.0, 30.0]),
            np.array([1.0, 1.0]),
            np.ones(5 + 2 * 4),  # k_p, k_d, phi*, keep, mu, then (peak, no-load) per actuator
            np.empty(2),
        ),
        "anchoring.traction_build_kernel": lambda: anchoring.traction_build_kernel(
            legs,
            x,
            xdot,
            toes,
            np.array([0.0, 30.0]),
            0.0,
            np.ones(8),
            np.array([0, 1]),
            np.zeros(3),
            np.zeros((5, 3)),
            np.empty(9),
        ),
    }
    calls.update(_fused_calls(legs, x, xdot, toes, params))
    out = {}
    for name, call in calls.items():
        t0 = time.perf_counter()
        call()
        out[name] = time.perf_counter() - t0
    return out


def _fused_calls(legs, x, xdot, toes, params) -> dict[str, Callable[[], object]]:
    """The fused control step's kernels (:mod:`controllers.fused`; every template and
    backend part compiles with them) on one-leg arguments of the loop's types."""
    from controllers import fused
    from controllers.anchoring import kernels as anchoring
    from controllers.interface import (
        BACKEND_POINTWISE,
        BACKEND_TRACTION_QP,
        TEMPLATE_IMPROVED_LEAP,
        FusedPart,
    )
    from controllers.templates.leap_kernel import leap_fused_params

    plan = (np.zeros((4, 8)), np.zeros(21))
    leap = leap_fused_params((False, False), 0.0, 0.0, plan, np.ones(11))
    template = FusedPart(TEMPLATE_IMPROVED_LEAP, leap, ("u_c",) * 7)
    actuators = np.array([0.0, 1.0])
    pointwise = FusedPart(
        BACKEND_POINTWISE, anchoring.fused_parameters(params, legs, actuators), ("u_phi",) * 5
    )
    step = fused.FusedStep(template, pointwise, (True,), (0,), 2)
    qp_params = anchoring.traction_fused_parameters(
        np.ones(8), np.array([0.0, 1.0]), -np.ones(2), np.ones(2)
    )
    traction = FusedPart(
        BACKEND_TRACTION_QP,
        anchoring.fused_parameters(qp_params, legs, actuators),
        ("u_phi",) * 5,
        qp=(lambda: None, lambda: None, np.zeros(3), np.zeros((5, 3))),
    )
    qp = fused.FusedStep(template, traction, (True,), (0,), 2)
    f, a = np.zeros(3), np.zeros((5, 3))

    def qp_step() -> None:
        out = np.empty(qp.size)
        fused.fused_qp_build(qp.params, x, xdot, toes, 0.0, out, f, a)
        fused.fused_qp_finish(qp.params, np.zeros(3), True, out)

    return {
        "fused.fused_step": lambda: fused.fused_step(
            step.params, x, xdot, toes, 0.0, np.empty(step.size)
        ),
        "fused.fused_qp_build+finish": qp_step,
    }


def _first_calls_in_subprocess(cache_dir: str) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir, "ANCHORING_COMPILED": "1"}
    code = (
        "import json; from study.bench_compiled import first_calls; "
        "print(json.dumps(first_calls()))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(run.stdout.strip().splitlines()[-1])


def jit_compile_times(measure: bool = True) -> dict[str, Any]:
    """First calls of every kernel in a fresh process, cold (empty numba cache) and warm (the
    cache the cold run wrote) [s], per kernel and in total; ``measure=False`` (``bench
    --quick``) skips the two compiling processes and says so."""
    from plants.kernels import HAVE_NUMBA, NOTE

    if not HAVE_NUMBA:
        return {"note": NOTE}
    if not measure:
        return {"note": "not measured (bench --quick)"}
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        cold = _first_calls_in_subprocess(cache)
        warm = _first_calls_in_subprocess(cache)
    return {
        "cold_s": cold,
        "warm_s": warm,
        "cold_total_s": sum(cold.values()),
        "warm_total_s": sum(warm.values()),
        "note": "first call of each kernel in a fresh process; cold: empty NUMBA_CACHE_DIR "
        "(JIT compilation), warm: the cache the cold run wrote (the project's cache: "
        "plants.kernels.cache_folder, keyed by the kernel sources)",
    }


@njit
def _no_op(params, x, xdot, toes, t, out) -> None:
    """A kernel that does nothing, with the fused step's argument types (the call's floor)."""
    return None


@njit
def _replay(params, xs, xdots, toes, times, out) -> None:
    """The fused step (:func:`controllers.fused.fused_step`) on every recorded state in
    order, inside compiled code (its compute time without the call from Python)."""
    for j in range(xs.shape[0]):
        fused_step(params, xs[j], xdots[j], toes[j], times[j], out)


def fused_step_benchmarks(
    step: FusedStep, states: Sequence[HybridState], passes: int, label: str
) -> list[Distribution]:
    """What the fused control step of one stance costs apart from its shell, replaying
    ``states`` (the steps after touchdown) ``passes`` times from the stance's packed
    ``step.params``:

    * ``step.fused_kernel.<label>``: the call of :func:`~controllers.fused.fused_step` from
      Python, one sample per state;
    * ``step.fused_kernel_compute.<label>``: the same steps inside compiled code
      (:func:`_replay`: one sample per pass, the mean over its states);
    * ``step.floor``: the least any such step can cost from Python: a compiled call that
      does nothing on the same arguments, its output array and the
      :class:`~plants.Actuation` with the step's diagnostics dict built as the shell
      builds it (:class:`~controllers.fused.FusedStep`).
    """
    clock = time.perf_counter
    kernel, floor, compute = [], [], []
    xs = np.array([s.x for s in states])
    xdots = np.array([s.xdot for s in states])
    toes = np.array([s.toes for s in states])
    times = np.array([s.t for s in states])
    keys = step.keys
    for _ in range(passes):
        params = step.params.copy()
        for s in states:
            out = np.empty(step.size)
            t0 = clock()
            fused_step(params, s.x, s.xdot, s.toes, s.t, out)
            kernel.append(clock() - t0)
        for s in states:
            t0 = clock()
            out = np.empty(step.size)
            _no_op(params, s.x, s.xdot, s.toes, s.t, out)
            diag = step.base.copy()
            diag["backend_time_s"] = clock()
            diag.update(zip(keys, out.tolist()[step.diag_slice]))
            Actuation(out[step.tau_slice], None, None, diag)
            floor.append(clock() - t0)
        params = step.params.copy()
        _replay(params, xs, xdots, toes, times, np.empty(step.size))  # compiled, warm
        params = step.params.copy()
        t0 = clock()
        _replay(params, xs, xdots, toes, times, np.empty(step.size))
        compute.append((clock() - t0) / len(states))
    return [
        Distribution.of(f"step.fused_kernel.{label}", np.array(kernel)),
        Distribution.of(f"step.fused_kernel_compute.{label}", np.array(compute)),
        Distribution.of("step.floor", np.array(floor)),
    ]
