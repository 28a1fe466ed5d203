"""Simulation output: the :class:`Trajectory` time series with events and diagnostics."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from plants.contact import Event

__all__ = ["ContactExtremes", "Trajectory"]


class ContactExtremes(NamedTuple):
    """The worst contact a trial realized, per leg, over every state the integrator accepted
    in stance (control instants, RK4 substep ends, states right after events) [N].

    A guard's zero crossing between those states is located as an event, so a violation is
    never missed; only the depth of one that starts and ends within one substep can be
    underestimated. ``inf`` for a leg that never stood.

    Attributes
    ----------
    min_normal_force : ndarray, shape (k,)
        Smallest f_z; negative means the toe pulled on the ground.
    min_friction_margin : ndarray, shape (k,)
        Smallest mu f_z - |f_x|; negative means the force left the friction cone.
    """

    min_normal_force: np.ndarray
    min_friction_margin: np.ndarray


@dataclass(frozen=True)
class Trajectory:
    """A simulated trial, one row per control step (the state at the step's start).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time [s].
    x, xdot : ndarray, shape (N, 3)
        Body configuration (p_x [m], p_z [m], phi [rad]) and its rate.
    theta : ndarray, shape (N, n)
        Joint coordinates: inverse kinematics for stance legs, the commanded pose in flight.
    theta_dot : ndarray, shape (N, n)
        Joint velocities of stance legs from (2) [m/s or rad/s]; 0 in flight.
    tau : ndarray, shape (N, m)
        Actuator efforts the plant applied, held over the step [N or N m] (after its
        actuator limits, :mod:`plants.actuators`).
    tau_commanded : ndarray, shape (N, m)
        What the controller asked for; differs from ``tau`` where an actuator saturated.
    toe_forces : ndarray, shape (N, k, 2)
        Force the ground exerts on each toe at the step's start [N]; 0 in flight.
    toes : ndarray, shape (N, k, 2)
        World toe positions [m] (pinned in stance).
    contact : ndarray of bool, shape (N, k)
        Which toes are in contact.
    mode : list of str
        Contact mode name per step (``flight``, ``stance``, ``stance[j]``).
    events : list of Event
        Hybrid events in time order.
    diagnostics : dict of str -> ndarray, shape (N,)
        Per-step scalars reported by the controller (NaN where a step did not report one).
    joint_names : list of str
        Column labels for ``theta``.
    termination : str
        Why the simulation stopped (``t_final`` or a terminal event's name).
    contact_extremes : ContactExtremes
        The worst realized normal force and friction margin per leg.
    final_state : plants.trial.HybridState
        The hybrid state where the simulation stopped (e.g. exactly at a ``stop_on`` event).
    """

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    tau: np.ndarray
    tau_commanded: np.ndarray
    toe_forces: np.ndarray
    toes: np.ndarray
    contact: np.ndarray
    mode: list[str]
    events: list[Event]
    diagnostics: Mapping[str, np.ndarray] = field(default_factory=dict)
    joint_names: list[str] = field(default_factory=list)
    termination: str = "t_final"
    contact_extremes: ContactExtremes | None = None
    final_state: Any = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def saturated(self) -> np.ndarray:
        """Per step and actuator, whether the plant clipped the command, shape (N, m)."""
        return self.tau != self.tau_commanded

    def events_named(self, name: str) -> list[Event]:
        """The events called ``name``, in time order."""
        return [e for e in self.events if e.name == name]

    def to_dataframe(self):  # -> pandas.DataFrame (pandas imported lazily)
        """One row per control step; columns ``t, mode, px, pz, phi, vx, vz, phidot``, joint
        coordinates and their rates ``<joint>_dot``, applied and commanded efforts ``tau_i``,
        ``tau_cmd_i``, toe forces ``f{j}_x, f{j}_z``, toe positions, contact
        flags and every diagnostic."""
        import pandas as pd

        cols: dict[str, object] = {"t": self.t, "mode": self.mode}
        for i, name in enumerate(("px", "pz", "phi")):
            cols[name] = self.x[:, i]
        for i, name in enumerate(("vx", "vz", "phidot")):
            cols[name] = self.xdot[:, i]
        for i, name in enumerate(self.joint_names):
            cols[name] = self.theta[:, i]
        for i, name in enumerate(self.joint_names):
            cols[f"{name}_dot"] = self.theta_dot[:, i]
        for i in range(self.tau.shape[1]):
            cols[f"tau_{i}"] = self.tau[:, i]
            cols[f"tau_cmd_{i}"] = self.tau_commanded[:, i]
        for j in range(self.toe_forces.shape[1]):
            cols[f"f{j}_x"] = self.toe_forces[:, j, 0]
            cols[f"f{j}_z"] = self.toe_forces[:, j, 1]
            cols[f"toe{j}_x"] = self.toes[:, j, 0]
            cols[f"toe{j}_z"] = self.toes[:, j, 1]
            cols[f"contact_{j}"] = self.contact[:, j]
        for name, values in self.diagnostics.items():
            cols[name] = values
        return pd.DataFrame(cols)
