"""What the optimization-based backends (``traction_qp``, ``mpc``) share about realizability:
the friction margin option and the actuator limits of a stance as constraint rows.

Both plan inside the cone of mu_c = (1 - friction_margin) mu of the controller's model
(:data:`~controllers.tolerances.FRICTION_MARGIN` says why) and bound the stance legs'
efforts by the controller's model's actuator limits (:mod:`plants.actuators`): the peak
effort, derated by the torque-speed line at the joint speed where that line is finite.
Actuators with an unlimited peak get no row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import check_option_range
from controllers.tolerances import MAX_FRICTION_MARGIN
from plants import effort_bounds

__all__ = ["StanceLimits", "check_friction_margin"]


def check_friction_margin(value: float) -> float:
    """The ``friction_margin`` option [-], from 0 to MAX_FRICTION_MARGIN, or
    :class:`~controllers.errors.ControllerError`."""
    return check_option_range(
        "friction_margin", value, low=0.0, low_inclusive=True, high=MAX_FRICTION_MARGIN
    )


@dataclass(frozen=True)
class StanceLimits:
    """The limited actuators of one stance.

    Attributes
    ----------
    limited : ndarray of int
        Indices into the stance legs' efforts of the actuators with a finite peak (none when
        the limits are off).
    peaks : ndarray
        Their peak efforts tau_max [N or N m].
    no_load : ndarray
        Their no-load speeds qdot_0 [m/s or rad/s] (inf: a flat limit).
    """

    limited: np.ndarray
    peaks: np.ndarray
    no_load: np.ndarray

    @classmethod
    def of(cls, peaks: np.ndarray, no_load: np.ndarray, on: bool) -> StanceLimits:
        """From the stance actuators' peaks and no-load speeds; ``on`` False: none."""
        limited = np.flatnonzero(np.isfinite(peaks)) if on else np.zeros(0, dtype=int)
        return cls(limited, np.asarray(peaks, float)[limited], np.asarray(no_load, float)[limited])

    @property
    def speed_limited(self) -> bool:
        """Whether some bound follows the joint speed (a finite torque-speed line)."""
        return bool(np.isfinite(self.no_load).any())

    def bounds(self, speeds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) efforts of the limited actuators at their joint ``speeds``
        [m/s or rad/s] (:func:`plants.effort_bounds`); the peaks without a speed."""
        if speeds is None or not self.speed_limited:
            return -self.peaks, self.peaks.copy()
        out = effort_bounds(self.peaks, self.no_load, speeds)
        return out.lower, out.upper
