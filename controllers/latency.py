"""Compute latency in the loop: the control stack's command applied after a compute delay.

A real controller samples the state at control instant k, computes, and its command reaches
the actuators only when the computation is done. :class:`DelayedStack` is a
:class:`~controllers.stack.ControlStack` whose command computed at step k is applied from
step k + d_k, with d_k = ceil(t_k / T) whole control periods (T the control period) and t_k
the step's compute time in one of three models (:class:`ComputeDelay`):

* ``fixed``: t_k = ``delay_s`` at every step (e.g. the paper's ~120 ms MATLAB MPC solve, Sec.
  IV-B): a pure input delay of ceil(delay_s / T) periods.
* ``measured``: t_k is the step's own wall-clock compute time on this machine (the stack's
  call, timed with ``clock``). Any computation takes time, so d_k >= 1: the command of
  instant k is applied from k + 1 at the earliest. This mode **depends on the machine and
  its load**: two runs differ, and the delays actually applied are logged per step (below)
  so a reader sees what the trial ran with. One-time costs (imports, caches, solver set-up)
  are not latency: the study warms the controller up first
  (:meth:`study.scenarios.base.Scenario.run`).
* ``cost``: t_k = ``step_s`` + ``solve_s`` [step k solved] + ``iteration_s`` iterations_k,
  from the backend's own counters of the step (a solve as ``study.metrics`` counts them: a
  re-plan of a horizon backend, a solver call with a positive solve time of a pointwise one;
  the solver iterations it reported): machine independent and reproducible.

What "applied from step k + d_k" means here:

* Every step starts a computation on the state of its own instant (the stack is called every
  period, as without latency: its template and backend see the same states); the plant holds
  the newest command that has arrived (zero-order hold, as an actuator holds its set point).
* Commands arrive in the order they were computed: arrival a_k = max(k + d_k, a_{k-1}). A cheap
  step after a slow one cannot overtake it: the MPC's steps between re-plans read the plan the
  slow re-plan made, so they cannot deliver it before the re-plan itself has arrived. This
  is close to one processor that skips the instants it is busy for: there the first command
  after a slow one is computed from the state at the instant it is free, here from the state
  one period earlier.
* Hybrid modes: each command belongs to the contact set of its instant. On a change of contact
  set (touchdown, liftoff) the pending and the held commands are dropped: a flight command
  (leg placement, no effort) means nothing for a stance leg, a stance command's efforts
  nothing for a leg in flight, so no stale command of the old mode is applied in the new one.
  Until the first command of the new contact set arrives (and at the start of a trial) the
  plant gets **zero effort**, the legs keep their poses and nothing is released. Zero, not the
  previous command: the previous command was computed for another mode; at touchdown the two
  agree on the efforts anyway (a flight command's efforts are zero).
* d_k = 0 at every step (``fixed`` with ``delay_s`` = 0, ``cost`` with zero costs) applies
  each command at its own step: exactly the undelayed loop.

Diagnostics per step, on top of the stack's (which describe the computation of this step, so
solve counts, statuses and timings stay those of the computations): ``applied_delay_periods``
a_k - k, the delay applied to the command computed now (ordering included), and
``command_age_periods``, how many periods ago the command the plant holds was computed (NaN
while zero effort waits for a command of the contact set) [control periods].
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from common.errors import ParameterError, check_range
from common.suggest import unknown_choice
from controllers.stack import ControlStack
from plants import Actuation, HybridState

__all__ = [
    "DELAY_MODES",
    "ROUND_OFF",
    "CommandQueue",
    "ComputeDelay",
    "DelayedStack",
    "Pending",
    "periods",
]

#: The compute-delay models (module docstring).
DELAY_MODES = ("fixed", "measured", "cost")

#: A delay within this many periods of a whole number of periods is that number (0.007 s /
#: 1 ms is 7.000000000000001 in floating point, not 8 periods).
ROUND_OFF = 1e-9


def periods(seconds: float, period: float) -> int:
    """Whole control periods a computation of ``seconds`` [s] takes: ceil(seconds / period),
    up to :data:`ROUND_OFF`; 0 for no time."""
    return max(0, math.ceil(seconds / period - ROUND_OFF))


@dataclass(frozen=True)
class ComputeDelay:
    """How long each control step's computation takes (module docstring).

    Attributes
    ----------
    mode : {"fixed", "measured", "cost"}
        The model of t_k.
    delay_s : float
        ``fixed``: t_k [s], >= 0.
    step_s, solve_s, iteration_s : float
        ``cost``: per step, per solve and per solver iteration [s], >= 0.
    """

    mode: str
    delay_s: float = 0.0
    step_s: float = 0.0
    solve_s: float = 0.0
    iteration_s: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in DELAY_MODES:
            raise ParameterError(unknown_choice("mode", self.mode, DELAY_MODES))
        for name in ("delay_s", "step_s", "solve_s", "iteration_s"):
            value = check_range(name, getattr(self, name), low=0.0, low_inclusive=True, unit="s")
            object.__setattr__(self, name, value)

    def seconds(self, diagnostics: Mapping[str, float], elapsed: float) -> float:
        """t_k [s] of a step whose stack call took ``elapsed`` [s] and logged
        ``diagnostics``."""
        if self.mode == "fixed":
            return self.delay_s
        if self.mode == "measured":
            return elapsed
        iterations = float(diagnostics.get("iterations", 0.0))
        if not math.isfinite(iterations):
            iterations = 0.0
        solved = 1.0 if _solved(diagnostics) else 0.0
        return self.step_s + self.solve_s * solved + self.iteration_s * iterations


def _solved(diagnostics: Mapping[str, float]) -> bool:
    """Whether the step was a solve: a horizon backend's re-plan (``replanned`` logged), else
    a solver call with a positive solve time."""
    replanned = diagnostics.get("replanned")
    if replanned is not None:
        return replanned == 1.0
    solve = float(diagnostics.get("solve_time_s", 0.0))
    return math.isfinite(solve) and solve > 0.0


class Pending(NamedTuple):
    """A computed command: the step it arrives at, the step it was computed at, and its
    actuation (efforts, leg poses, release; no diagnostics)."""

    arrival: int
    computed: int
    actuation: Actuation


class CommandQueue:
    """The commands between the computation and the plant (module docstring): in order,
    each for the contact set of its instant, the newest arrived one held."""

    def __init__(self) -> None:
        self._pending: deque[Pending] = deque()
        self._held: Pending | None = None
        self._contact: tuple[int, ...] | None = None
        self._last_arrival = -1

    def push(self, step: int, contact: tuple[int, ...], act: Actuation, delay: int) -> int:
        """Queue ``act``, computed at ``step`` for the stance legs ``contact``, to arrive
        ``delay`` periods later (not before the command queued before it); a new contact set
        drops what was pending and held. Returns its arrival step."""
        if contact != self._contact:
            self._pending.clear()
            self._held, self._contact, self._last_arrival = None, contact, -1
        arrival = max(step + delay, self._last_arrival)
        self._last_arrival = arrival
        tau = np.array(act.tau, dtype=float)  # a copy: a backend may reuse its buffers
        joints = None if act.flight_joints is None else np.array(act.flight_joints, float)
        self._pending.append(Pending(arrival, step, Actuation(tau, joints, act.release)))
        return arrival

    def applied(self, step: int) -> Pending | None:
        """The command the plant holds at ``step``: the newest arrived by then (None: none of
        the current contact set yet)."""
        while self._pending and self._pending[0].arrival <= step:
            self._held = self._pending.popleft()
        return self._held


class DelayedStack(ControlStack):
    """A :class:`~controllers.stack.ControlStack` whose commands reach the plant after their
    compute delay (module docstring).

    Parameters
    ----------
    *args, **kwargs
        Those of :class:`~controllers.stack.ControlStack`.
    delay : ComputeDelay
        The model of each step's compute time.
    clock : callable, optional
        Time source [s] of the ``measured`` mode (default :func:`time.perf_counter`; tests
        pass a stub).

    Attributes
    ----------
    step : int
        Control steps so far (the stack is called once per control period).
    """

    def __init__(
        self,
        *args: Any,
        delay: ComputeDelay,
        clock: Callable[[], float] = time.perf_counter,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.delay, self.clock = delay, clock
        self.queue = CommandQueue()
        self.step = 0
        self._zero_effort = np.zeros(self.model.m)

    def __call__(self, state: HybridState) -> Actuation:
        start = self.clock()
        computed = super().__call__(state)
        elapsed = self.clock() - start
        k = self.step
        self.step += 1
        d = periods(self.delay.seconds(computed.diagnostics, elapsed), self.control_period)
        arrival = self.queue.push(k, state.stance_legs, computed, d)
        held = self.queue.applied(k)
        diag = dict(computed.diagnostics)
        diag["applied_delay_periods"] = float(arrival - k)
        if held is None:  # nothing of this contact set yet: zero effort, poses kept
            diag["command_age_periods"] = math.nan
            return Actuation(tau=self._zero_effort.copy(), diagnostics=diag)
        diag["command_age_periods"] = float(k - held.computed)
        act = held.actuation
        return Actuation(act.tau.copy(), act.flight_joints, act.release, diag)
