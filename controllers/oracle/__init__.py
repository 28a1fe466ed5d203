"""The trajectory-optimization oracle: the best liftoff any controller could do (issue 10).

Not a feedback controller: from one stance state it optimizes the held efforts of the whole
stance on the controller's own Assumption-1 model, under the friction cone, the actuator
limits and the scenario's geometric limits, and says how close to the target any controller
could get. Its plan replays open loop in the simulator.

* :class:`OracleTask`: target, weights, control grid and limits.
* :func:`solve_oracle` -> :class:`OraclePlan`: the multiple-shooting solve (IPOPT).
* :class:`OpenLoopReplay`: a ``plants.Controller`` playing a plan back.
* :func:`stance_function`: the CasADi port of (5)/(11) it plans with.
"""

from controllers.oracle.dynamics import interval_function, stance_function
from controllers.oracle.replay import OpenLoopReplay
from controllers.oracle.solve import OraclePlan, solve_oracle
from controllers.oracle.task import OracleTask

__all__ = [
    "OpenLoopReplay",
    "OraclePlan",
    "OracleTask",
    "interval_function",
    "solve_oracle",
    "stance_function",
]
