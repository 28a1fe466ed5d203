"""A second, high-fidelity plant on MuJoCo that breaks Assumption 1: massive legs, soft
unilateral contact with Coulomb friction, joint limits, a fixed time step, and flight legs
moved by a servo instead of placed.

It runs the same robots (:mod:`plants.catalog`), controllers and closed loop as the exact
hybrid simulator and returns the same :class:`~plants.trajectory.Trajectory`:
:func:`simulate_mujoco` is :func:`plants.simulate` with a :class:`MujocoOptions`.
:func:`build_mjcf` is the MuJoCo model it builds. The ``mujoco`` package (the optional extra
``anchoring-study[mujoco]``) is imported only when a simulation starts, so importing this
package never needs it.
"""

from plants.mujoco.mjcf import FOOTHOLD_HALF_WIDTH, LegInertia, build_mjcf, leg_inertia
from plants.mujoco.options import IMPRATIO, SOLIMP, MujocoOptions
from plants.mujoco.simulator import import_mujoco, simulate_mujoco

__all__ = [
    "FOOTHOLD_HALF_WIDTH",
    "IMPRATIO",
    "SOLIMP",
    "LegInertia",
    "MujocoOptions",
    "build_mjcf",
    "import_mujoco",
    "leg_inertia",
    "simulate_mujoco",
]
