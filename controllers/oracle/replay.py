"""Open-loop replay of an oracle plan in the simulator (the oracle's validation, not a
feedback controller)."""

from __future__ import annotations

import numpy as np

from controllers.errors import ControllerError
from controllers.oracle.solve import OraclePlan
from plants import Actuation, HybridState

__all__ = ["OpenLoopReplay"]


class OpenLoopReplay:
    """A ``plants.Controller`` that plays an :class:`OraclePlan`'s efforts back.

    At a control instant t in stance it holds tau_k with
    k = round((t - plan.start_time) / plan.control_period); at k = N it releases every
    stance leg of the plan (``Actuation(release=...)``, a commanded liftoff) with zero
    efforts. In flight (and after the plan) it returns zero efforts. Run it with the plan's
    control rate and substeps: ``SimulationOptions(control_rate=1 / plan.control_period,
    substeps=task.substeps)``.

    Parameters
    ----------
    plan : OraclePlan
        The plan to replay.
    """

    def __init__(self, plan: OraclePlan) -> None:
        if not isinstance(plan, OraclePlan):
            raise ControllerError(f"plan = {type(plan).__name__}; expected an OraclePlan")
        self.plan = plan
        self._zero = np.zeros(plan.tau.shape[1])

    def __call__(self, state: HybridState) -> Actuation:
        """The plan's effort for this control instant, or the release after its last one."""
        plan = self.plan
        if not state.stance_legs:
            return Actuation(tau=self._zero)
        k = round((state.t - plan.start_time) / plan.control_period)
        if 0 <= k < plan.steps:
            return Actuation(tau=plan.tau[k].copy())
        if k >= plan.steps:
            release = tuple(j in plan.stance_legs for j in range(len(state.contact)))
            return Actuation(tau=self._zero, release=release)
        return Actuation(tau=self._zero)
