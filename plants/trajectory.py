"""Simulation output: the :class:`Trajectory` time series with events and diagnostics."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plants.contact import Event

__all__ = ["Trajectory"]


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
    tau : ndarray, shape (N, m)
        Actuator efforts held over the step [N or N m].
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
    final_state : plants.simulator.HybridState
        The hybrid state where the simulation stopped (e.g. exactly at a ``stop_on`` event).
    """

    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    theta: np.ndarray
    tau: np.ndarray
    toe_forces: np.ndarray
    toes: np.ndarray
    contact: np.ndarray
    mode: list[str]
    events: list[Event]
    diagnostics: Mapping[str, np.ndarray] = field(default_factory=dict)
    joint_names: list[str] = field(default_factory=list)
    termination: str = "t_final"
    final_state: Any = None

    def __len__(self) -> int:
        return len(self.t)

    def events_named(self, name: str) -> list[Event]:
        """The events called ``name``, in time order."""
        return [e for e in self.events if e.name == name]

    def to_dataframe(self):  # -> pandas.DataFrame (pandas imported lazily)
        """One row per control step; columns ``t, mode, px, pz, phi, vx, vz, phidot``, joint
        angles, torques ``tau_i``, toe forces ``f{j}_x, f{j}_z``, toe positions, contact
        flags and every diagnostic."""
        import pandas as pd

        cols: dict[str, object] = {"t": self.t, "mode": self.mode}
        for i, name in enumerate(("px", "pz", "phi")):
            cols[name] = self.x[:, i]
        for i, name in enumerate(("vx", "vz", "phidot")):
            cols[name] = self.xdot[:, i]
        for i, name in enumerate(self.joint_names):
            cols[name] = self.theta[:, i]
        for i in range(self.tau.shape[1]):
            cols[f"tau_{i}"] = self.tau[:, i]
        for j in range(self.toe_forces.shape[1]):
            cols[f"f{j}_x"] = self.toe_forces[:, j, 0]
            cols[f"f{j}_z"] = self.toe_forces[:, j, 1]
            cols[f"toe{j}_x"] = self.toes[:, j, 0]
            cols[f"toe{j}_z"] = self.toes[:, j, 1]
            cols[f"contact_{j}"] = self.contact[:, j]
        for name, values in self.diagnostics.items():
            cols[name] = values
        return pd.DataFrame(cols)
