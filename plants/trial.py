"""The closed-loop interface both plants share, and the record of one trial.

Both the exact hybrid simulator (:mod:`plants.simulator`) and the MuJoCo plant
(:mod:`plants.mujoco`) run the same loop: a controller called at the control rate with a
:class:`HybridState`, returning an :class:`Actuation` held over the period (ZOH). What they
record is the same too, so it lives here once: :func:`call_controller` (the controller call,
its timing and the terminal events of a failing controller) and :class:`TrialLog` (events,
one row per control step, diagnostics, realized contact extremes, and the
:class:`~plants.trajectory.Trajectory` assembled from them).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Collection, Mapping
from types import MappingProxyType
from typing import NamedTuple, NoReturn, Protocol

import numpy as np

from common.errors import ParameterError, StudyError, check_array
from plants.contact import Event, mode_name
from plants.errors import PlantError
from plants.model import FloatingTorsoModel
from plants.trajectory import ContactExtremes, Trajectory

__all__ = [
    "Actuation",
    "Controller",
    "HybridState",
    "StopTrial",
    "TrialLog",
    "call_controller",
    "row_columns",
    "validated_actuation",
]


class HybridState(NamedTuple):
    """The full hybrid state a plant carries and hands to controllers.

    Attributes
    ----------
    t : float
        Time [s].
    x, xdot : ndarray, shape (3,)
        Body configuration (p_x, p_z, phi) and velocity.
    contact : tuple of bool
        Per leg, whether it is in stance (exact plant: its toe is pinned to the ground).
    toes : ndarray, shape (k, 2)
        World toe positions [m]. Exact plant: pinned for stance legs, from the commanded pose
        in flight. MuJoCo plant: the measured toe (sphere centre) of every leg.
    flight_joints : ndarray, shape (k, 2)
        Commanded joint coordinates of each leg while it is in flight.
    """

    t: float
    x: np.ndarray
    xdot: np.ndarray
    contact: tuple[bool, ...]
    toes: np.ndarray
    flight_joints: np.ndarray

    @property
    def stance_legs(self) -> tuple[int, ...]:
        """Indices of legs in contact."""
        return tuple(j for j, c in enumerate(self.contact) if c)


class Actuation(NamedTuple):
    """What a controller returns each control step.

    Attributes
    ----------
    tau : ndarray, shape (m,)
        Actuator efforts [N or N m], held for one control period; entries of legs in flight
        are ignored (exact plant: massless legs; MuJoCo plant: the flight servo drives them).
    flight_joints : ndarray, shape (k, 2), optional
        Joint coordinates to place legs that are in flight; None keeps the previous pose.
    release : tuple of bool, optional
        Per leg, request liftoff now (a commanded ``liftoff`` event).
    diagnostics : mapping of str to float
        Scalars to log in the trajectory (e.g. ``u_phi``, solve times).
    """

    tau: np.ndarray
    flight_joints: np.ndarray | None = None
    release: tuple[bool, ...] | None = None
    diagnostics: Mapping[str, float] = MappingProxyType({})


class Controller(Protocol):
    """Anything called once per control step with the (measured) hybrid state."""

    def __call__(self, state: HybridState) -> Actuation: ...


class StopTrial(Exception):
    """Internal: the trial ended (a terminal event or one named in ``stop_on``)."""


def validated_actuation(act: object, model: FloatingTorsoModel) -> Actuation:
    """``act`` if it is an :class:`Actuation` of the right shapes for ``model``.

    Raises
    ------
    ParameterError
        Naming the bad field.
    """
    if not isinstance(act, Actuation):
        raise ParameterError(f"controller returned {type(act).__name__}; expected Actuation")
    check_array("tau", act.tau, (model.m,))
    if act.flight_joints is not None:
        check_array("flight_joints", act.flight_joints, (model.k, 2))
    if act.release is not None and len(act.release) != model.k:
        raise ParameterError(f"release has {len(act.release)} entries; expected {model.k}")
    return act


def call_controller(
    controller: Callable[[HybridState], Actuation],
    observe: Callable[[HybridState], HybridState] | None,
    state: HybridState,
    model: FloatingTorsoModel,
    fail: Callable[[str, str], NoReturn],
) -> tuple[Actuation, float]:
    """Call ``controller`` on what it observes of ``state``; return its actuation and wall time.

    Parameters
    ----------
    controller : callable
        The controller under test.
    observe : callable or None
        Maps the true state to the measured one; not part of the controller time.
    state : HybridState
        The true state at this control instant.
    model : FloatingTorsoModel
        The plant (for the shapes of the actuation).
    fail : callable
        Records a terminal event ``(name, cause)`` and ends the trial: ``invalid_input`` for
        a :class:`ParameterError` or :class:`PlantError` (a bad actuation included),
        ``controller_error`` for any other :class:`StudyError`.

    Returns
    -------
    act : Actuation
        The validated actuation.
    elapsed : float
        Wall time of the controller call [s].
    """
    try:
        seen = observe(state) if observe else state  # not part of the controller time
        start = time.perf_counter()
        act = controller(seen)
        elapsed = time.perf_counter() - start
        act = validated_actuation(act, model)
    except (ParameterError, PlantError) as err:
        fail("invalid_input", f"controller: {err}")
    except StudyError as err:
        fail("controller_error", f"{type(err).__name__}: {err}")
    return act, elapsed


def row_columns(k: int, m: int) -> dict[str, slice]:
    """Columns of one :class:`TrialLog` row for ``k`` legs and ``m`` actuators: ``t`` [s],
    ``y`` = (x, xdot), ``theta`` and ``theta_dot`` (2 k), ``tau`` and ``tau_cmd`` (m), the
    toe forces ``f`` and positions ``toes`` (2 k, leg after leg), ``contact`` flags (k, 1.0 in
    stance). :func:`plants.period_kernel.period_kernel` writes rows in this order."""
    sizes = {"t": 1, "y": 6, "theta": 2 * k, "theta_dot": 2 * k, "tau": m, "tau_cmd": m}
    sizes.update({"f": 2 * k, "toes": 2 * k, "contact": k})
    columns, start = {}, 0
    for name, size in sizes.items():
        columns[name] = slice(start, start + size)
        start += size
    return columns


class _Diagnostics(NamedTuple):
    """Consecutive rows whose diagnostics had the same keys in the same order."""

    start: int
    keys: tuple[str, ...]
    rows: list[list[float]]


class TrialLog:
    """Events, one row per control step, diagnostics and contact extremes of one trial.

    Rows are stored in one preallocated array (:func:`row_columns`); a controller's
    diagnostics are kept as runs of rows with the same keys (a mode's diagnostics have the
    same keys every step) and become columns, NaN where a row did not report a key, when the
    :class:`~plants.trajectory.Trajectory` is assembled.

    Parameters
    ----------
    model : FloatingTorsoModel
        The simulated plant (sizes, friction, joint names).
    stop_on : collection of str
        Event names that end the trial (:class:`StopTrial` is raised after recording them).
    steps : int
        Most rows the trial logs (its number of control periods), >= 1.
    """

    def __init__(self, model: FloatingTorsoModel, stop_on: Collection[str], steps: int) -> None:
        self.model, self.stop_on = model, stop_on
        self.events: list[Event] = []
        self.termination = "t_final"
        self.columns = row_columns(model.k, model.m)
        self.data = np.empty((steps, self.columns["contact"].stop))
        #: rows logged so far (the next row's index)
        self.n = 0
        #: realized extremes over stance [N]: smallest normal force, smallest friction margin
        self.extremes = np.full((2, model.k), math.inf)
        self.min_normal, self.min_margin = self.extremes
        self._diagnostics: list[_Diagnostics] = []
        self._keys: tuple[str, ...] | None = None

    def event(
        self,
        name: str,
        t: float,
        leg: int | None,
        cause: str,
        terminal: bool,
        y: np.ndarray,
        *,
        stop: bool = True,
    ) -> None:
        """Record an event at time ``t`` [s] with body state ``y`` = (x, xdot).

        A terminal event, or one in ``stop_on``, sets the termination and (with ``stop``)
        raises :class:`StopTrial`.
        """
        self.events.append(
            Event(name, t, leg, cause, terminal, tuple(y[:3].tolist()), tuple(y[3:].tolist()))
        )
        if terminal or name in self.stop_on:
            self.termination = name
            if stop:
                raise StopTrial

    def fail(self, name: str, t: float, cause: str, y: np.ndarray) -> NoReturn:
        """Record a terminal whole-body event ``name`` and end the trial (:class:`StopTrial`)."""
        self.event(name, t, None, cause, True, y, stop=False)
        raise StopTrial

    def contact_sample(self, leg: int, fx: float, fz: float) -> None:
        """Fold one stance toe force of the ground on leg ``leg`` [N] into the extremes."""
        self.min_normal[leg] = min(self.min_normal[leg], fz)
        self.min_margin[leg] = min(self.min_margin[leg], self.model.friction * fz - abs(fx))

    def row(
        self,
        t: float,
        y: np.ndarray,
        theta: np.ndarray,
        theta_dot: np.ndarray,
        tau: np.ndarray,
        tau_cmd: np.ndarray,
        forces: np.ndarray,
        toes: np.ndarray,
        contact: tuple[bool, ...],
        diagnostics: Mapping[str, float],
        elapsed: float,
    ) -> None:
        """Log one control step (the arrays are copied) and :meth:`close_row` it."""
        out, c = self.data[self.n], self.columns
        out[0] = t
        out[c["y"]] = y
        out[c["theta"]] = theta.ravel()
        out[c["theta_dot"]] = theta_dot.ravel()
        out[c["tau"]] = tau
        out[c["tau_cmd"]] = tau_cmd
        out[c["f"]] = forces.ravel()
        out[c["toes"]] = toes.ravel()
        out[c["contact"]] = contact
        self.close_row(diagnostics, elapsed)

    def close_row(self, diagnostics: Mapping[str, float], elapsed: float) -> None:
        """Complete row :attr:`n` (its numbers already in :attr:`data`) with the controller's
        scalars ``diagnostics`` and ``elapsed`` [s], logged as ``controller_time_s``.

        The values are kept as given (floats, :class:`Actuation`'s contract) and converted
        to float when :meth:`diagnostics` is called.
        """
        keys = tuple(diagnostics)
        if keys != self._keys:
            self._keys = keys
            self._diagnostics.append(_Diagnostics(self.n, keys, []))
        self._diagnostics[-1].rows.append([*diagnostics.values(), elapsed])
        self.n += 1

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The diagnostics of the rows so far as columns (NaN where a row had no such key)."""
        columns: dict[str, np.ndarray] = {}
        for start, keys, rows in self._diagnostics:
            block = np.array(rows, dtype=float).reshape(len(rows), len(keys) + 1)
            for i, key in enumerate((*keys, "controller_time_s")):  # the measured time wins
                if key not in columns:
                    columns[key] = np.full(self.n, math.nan)
                columns[key][start : start + len(rows)] = block[:, i]
        return columns

    def trajectory(self, final_state: HybridState) -> Trajectory:
        """The :class:`~plants.trajectory.Trajectory` of the rows and events so far."""
        model, c, k, n = self.model, self.columns, self.model.k, self.n
        data = self.data[:n]
        contact = data[:, c["contact"]] > 0.5
        codes = contact @ (1 << np.arange(k))  # one integer per contact set
        modes = {
            code: mode_name(tuple(bool(code >> j & 1) for j in range(k)))
            for code in set(codes.tolist())
        }
        names = [
            f"theta{j}_{q}" for j, leg in enumerate(model.legs) for q in leg.kinematics.joint_names
        ]
        return Trajectory(
            t=data[:, 0].copy(),
            x=data[:, 1:4].copy(),
            xdot=data[:, 4:7].copy(),
            theta=data[:, c["theta"]].copy(),
            theta_dot=data[:, c["theta_dot"]].copy(),
            tau=data[:, c["tau"]].copy(),
            tau_commanded=data[:, c["tau_cmd"]].copy(),
            toe_forces=data[:, c["f"]].reshape(n, k, 2).copy(),
            toes=data[:, c["toes"]].reshape(n, k, 2).copy(),
            contact=contact,
            mode=[modes[code] for code in codes.tolist()],
            events=self.events,
            diagnostics=self.diagnostics(),
            joint_names=names,
            termination=self.termination,
            contact_extremes=ContactExtremes(self.min_normal.copy(), self.min_margin.copy()),
            final_state=final_state,
        )
