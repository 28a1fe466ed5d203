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


class TrialLog:
    """Events, one row per control step, diagnostics and contact extremes of one trial.

    Parameters
    ----------
    model : FloatingTorsoModel
        The simulated plant (sizes, friction, joint names).
    stop_on : collection of str
        Event names that end the trial (:class:`StopTrial` is raised after recording them).
    """

    def __init__(self, model: FloatingTorsoModel, stop_on: Collection[str]) -> None:
        self.model, self.stop_on = model, stop_on
        self.events: list[Event] = []
        self.termination = "t_final"
        self.rows: dict[str, list] = {
            k: []
            for k in ("t", "y", "theta", "theta_dot", "tau", "tau_cmd", "f", "toes", "c", "mode")
        }
        self.min_normal = np.full(model.k, math.inf)  # realized extremes over stance [N]
        self.min_margin = np.full(model.k, math.inf)
        self.diag: dict[str, list[float]] = {}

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
        """Append one control step (arrays are stored as given: pass copies).

        ``diagnostics`` are the controller's scalars; ``elapsed`` [s] is logged as
        ``controller_time_s``. A key missing in some rows is NaN there.
        """
        r = self.rows
        r["t"].append(t)
        r["y"].append(y)
        r["theta"].append(theta)
        r["theta_dot"].append(theta_dot)
        r["tau"].append(tau)
        r["tau_cmd"].append(tau_cmd)
        r["f"].append(forces)
        r["toes"].append(toes)
        r["c"].append(contact)
        r["mode"].append(mode_name(contact))
        n = len(r["t"])
        values = dict(diagnostics)
        values["controller_time_s"] = elapsed
        for key in self.diag.keys() | values.keys():
            column = self.diag.setdefault(key, [math.nan] * (n - 1))
            column.append(float(values.get(key, math.nan)))

    def trajectory(self, final_state: HybridState) -> Trajectory:
        """The :class:`~plants.trajectory.Trajectory` of the rows and events so far."""
        model, r = self.model, self.rows
        n, k = len(r["t"]), model.k
        ys = np.array(r["y"]).reshape(n, 6)
        names = [
            f"theta{j}_{q}" for j, leg in enumerate(model.legs) for q in leg.kinematics.joint_names
        ]
        return Trajectory(
            t=np.array(r["t"]),
            x=ys[:, :3],
            xdot=ys[:, 3:],
            theta=np.array(r["theta"]).reshape(n, model.n),
            theta_dot=np.array(r["theta_dot"]).reshape(n, model.n),
            tau=np.array(r["tau"]).reshape(n, model.m),
            tau_commanded=np.array(r["tau_cmd"]).reshape(n, model.m),
            toe_forces=np.array(r["f"]).reshape(n, k, 2),
            toes=np.array(r["toes"]).reshape(n, k, 2),
            contact=np.array(r["c"], dtype=bool).reshape(n, k),
            mode=r["mode"],
            events=self.events,
            diagnostics={key: np.array(v) for key, v in self.diag.items()},
            joint_names=names,
            termination=self.termination,
            contact_extremes=ContactExtremes(self.min_normal.copy(), self.min_margin.copy()),
            final_state=final_state,
        )
