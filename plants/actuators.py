"""Actuator limits: peak effort per joint and an optional torque-speed line.

Each actuated joint of a :class:`~plants.model.Leg` has a peak effort tau_max (``effort_limit``:
N for a prismatic shank, N m for a revolute hip) and a no-load speed qdot_0 (``no_load_speed``:
m/s or rad/s). The available effort follows the DC-motor line while the actuator does positive
work (motoring: effort and joint velocity of the same sign),

    |tau| <= tau_max * max(0, 1 - |qdot| / qdot_0),

and the full peak while it brakes (effort against the velocity). ``no_load_speed = inf``
(the catalog default) keeps a flat limit. The plant saturates what it is given at each control
instant from the joint velocities of that instant (as a motor driver clamps its current
command), and holds the saturated effort over the period like any other (ZOH).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["EffortBounds", "effort_bounds", "saturate"]


class EffortBounds(NamedTuple):
    """Available efforts per actuator at one instant [N or N m], ``lower <= tau <= upper``."""

    lower: np.ndarray
    upper: np.ndarray


def _available(peak: float, speed: float, no_load: float) -> tuple[float, float]:
    """(lower, upper) available effort of one actuator at joint speed ``speed`` (an unlimited
    peak stays unlimited whatever the line: inf x 0 has no physical meaning)."""
    if math.isinf(no_load) or math.isinf(peak):
        return -peak, peak
    derated = peak * max(0.0, 1.0 - abs(speed) / no_load)
    if speed > 0:  # positive effort does positive work: derated; negative effort brakes
        return -peak, derated
    if speed < 0:
        return -derated, peak
    return -peak, peak


def effort_bounds(
    peaks: np.ndarray, no_load_speeds: np.ndarray, joint_speeds: np.ndarray
) -> EffortBounds:
    """Bounds of each actuator from its peak, no-load speed and joint speed (module docs).

    Parameters
    ----------
    peaks, no_load_speeds, joint_speeds : ndarray, shape (m,)
        Per actuator: tau_max [N or N m], qdot_0 [m/s or rad/s] and qdot of its joint.
    """
    pairs = [_available(p, v, q0) for p, v, q0 in zip(peaks, joint_speeds, no_load_speeds)]
    lower, upper = (
        (np.array(c, dtype=float) for c in zip(*pairs))
        if pairs
        else (
            np.zeros(0),
            np.zeros(0),
        )
    )
    return EffortBounds(lower, upper)


def saturate(tau: np.ndarray, bounds: EffortBounds) -> np.ndarray:
    """``tau`` clipped to ``bounds`` (the efforts the actuators deliver)."""
    return np.minimum(np.maximum(tau, bounds.lower), bounds.upper)
