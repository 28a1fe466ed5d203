"""Benchmarks of the physics layer (issue: foundation).

* ``stance_acceleration``: one call of (11) for the one-leg offset monoped, public API with
  input validation.
* ``plants.simulate 0.2 s stance @ 1 kHz``: a whole 0.2 s pinned stance at 1 kHz (200
  control steps, RK4, guards, logging) with the zero-torque controller, wall time per run;
  with the compiled paths on, each control period is the controller call in Python and one
  call of :func:`plants.period_kernel.period_kernel`.
"""

from __future__ import annotations

import numpy as np

import plants
from study.timing import Distribution, sample

__all__ = ["bench_plants"]


def bench_plants(repeats: int = 20000, stance_runs: int = 30) -> list[Distribution]:
    """Run the plant benchmarks and return one :class:`Distribution` each."""
    model = plants.offset_hip_monoped()
    x = np.array([0.05, 0.28, 0.1])
    xdot = np.array([-1.5, -0.2, 0.3])
    toes = np.array([[0.0, 0.0]])
    tau = np.array([20.0, 1.0])
    accel = sample(lambda: model.stance_acceleration(x, xdot, toes, tau), repeats)

    state = plants.initial_state(model, [0.05, 0.28, 0.0], [-0.5, 0.0, 0.0], toes=toes)
    opts = plants.SimulationOptions(t_final=0.2, control_rate=1000.0)
    controller = plants.hold_pose(model)
    stance = sample(lambda: plants.simulate(model, state, controller, opts), stance_runs, 3)
    return [
        Distribution.of("plants.stance_acceleration (1 leg)", accel),
        Distribution.of("plants.simulate 0.2 s stance @ 1 kHz", stance),
    ]
