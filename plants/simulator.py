"""Hybrid simulator: a closed loop at the control rate with zero-order-hold actuation.

Integration method
------------------
The continuous state is y = (x, xdot) in R^6; the toes of stance legs are parameters of the
mode (pinned), so the contact constraint (1) holds exactly by construction: joint angles are
recomputed from inverse kinematics, there is no constraint drift to stabilize. Between control
instants the actuation is held (ZOH), so the vector field is smooth on each control period and
classical fourth-order Runge-Kutta with h = control_period / substeps has global error O(h^4)
(``tests/test_simulator.py`` measures the order). Flight is ballistic, a quadratic in t that
RK4 integrates exactly. With the compiled paths on (:func:`plants.kernels.compiled`) one RK4
step and (11) at its end are one call of :func:`plants.kernels.rk4_kernel`; the Python
:meth:`plants.modes.Mode.rk4_python` is the reference (``tests/test_compiled.py``). A control
period is then one call of :func:`plants.period_kernel.period_kernel` as well (limits, the
guard check at the instant, the log row, the substeps and their events up to the next
control instant or to a located event); ``_Loop`` in Python is its readable reference
(``tests/test_period_kernel.py``), and it keeps the reset maps, the events' records and
every case the kernel hands back. The contact modes (guards, vector field, witnesses) are
:mod:`plants.modes`.

Events
------
After every RK4 step each active guard's witness (``plants.contact``) is compared with its
value at the step's start; a crossing in the guard's direction is located by Illinois
regula falsi on tau -> witness(RK4(y_start, tau)) to ``event_tol`` (default 1e-9 s, well
inside the required 1e-6 s), landing on the far side of the guard; the reset map is applied
and the rest of the step is integrated in the new mode with the same held actuation. Guards
crossing together resolve in guard order (liftoff before slip). A witness that jumps across
zero at a control instant (because the actuation or the contact set changed) fires at that
instant; a guard that starts inside its arming band is disarmed until it leaves it. A stance
leg whose inverse kinematics jumps branch between two samples (it passed through its
singularity) ends the trial with a ``singular`` event.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import NoReturn

import numpy as np
from numpy.typing import ArrayLike

from common.errors import ParameterError, check_array, check_range
from plants import kernels, period_kernel
from plants.actuators import effort_bounds, saturate
from plants.contact import ContactModel, Guard
from plants.errors import PlantError
from plants.model import FloatingTorsoModel, StanceSolution
from plants.modes import Mode, ModeSpec
from plants.trajectory import Trajectory
from plants.trial import (
    Actuation,
    Controller,
    HybridState,
    StopTrial,
    TrialLog,
    call_controller,
)

__all__ = [
    "Actuation",
    "Controller",
    "HybridState",
    "SimulationOptions",
    "hold_pose",
    "initial_state",
    "simulate",
]


def hold_pose(model: FloatingTorsoModel) -> Callable[[HybridState], Actuation]:
    """A trivial controller: zero effort in stance, legs held at their pose in flight."""
    zero = np.zeros(model.m)

    def controller(state: HybridState) -> Actuation:
        return Actuation(tau=zero)

    return controller


@dataclass(frozen=True)
class SimulationOptions:
    """Simulator settings (all SI).

    Attributes
    ----------
    t_final : float
        Simulated duration [s], > 0, rounded to a whole number of control periods: a run
        has :attr:`periods` = round(t_final * control_rate) periods (at least one) and ends at
        periods / control_rate (e.g. t_final = 0.0104 s at 1 kHz runs 10 periods, 0.010 s).
    control_rate : float
        Control (ZOH) rate [Hz], > 0; 1 kHz by default as in the paper.
    substeps : int
        RK4 steps per control period, >= 1.
    contact_model : {"pinned", "unilateral"}
        Bilateral sticking toes with violations recorded, or unilateral contact where a
        violation ends the stance (liftoff) or the trial (slip).
    ground_height : float
        Height of the flat ground [m].
    fall_height : float
        The trial ends if the CoM height p_z drops below this [m].
    fall_pitch : float
        The trial ends if |phi| exceeds this [rad].
    stop_on : collection of str
        Event names that end the simulation when they occur (e.g. ``{"liftoff"}``).
    event_tol : float
        Time tolerance of event location [s].
    """

    t_final: float = 1.0
    control_rate: float = 1000.0
    substeps: int = 1
    contact_model: ContactModel | str = ContactModel.PINNED
    ground_height: float = 0.0
    fall_height: float = 0.05
    fall_pitch: float = math.pi / 2
    stop_on: Collection[str] = ()
    event_tol: float = 1e-9

    def __post_init__(self) -> None:
        check_range("t_final", self.t_final, low=0.0, unit="s")
        check_range("control_rate", self.control_rate, low=0.0, unit="Hz")
        if not math.isfinite(self.t_final * self.control_rate):
            raise ParameterError(
                f"t_final * control_rate = {self.t_final:g} s * {self.control_rate:g} Hz is not "
                "a finite number of control periods; allowed: a finite product"
            )
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ParameterError(f"substeps = {self.substeps!r}; allowed: an integer >= 1")
        try:
            object.__setattr__(self, "contact_model", ContactModel(self.contact_model))
        except ValueError:
            allowed = ", ".join(m.value for m in ContactModel)
            raise ParameterError(
                f"contact_model = {self.contact_model!r}; allowed: {allowed}"
            ) from None
        check_range("ground_height", self.ground_height, unit="m")
        check_range("fall_height", self.fall_height, unit="m")
        check_range("fall_pitch", self.fall_pitch, low=0.0, unit="rad")
        check_range("event_tol", self.event_tol, low=0.0, high=1e-6, unit="s")

    @property
    def periods(self) -> int:
        """Control periods of a run: round(t_final * control_rate), at least 1."""
        return max(1, round(self.t_final * self.control_rate))


def initial_state(
    model: FloatingTorsoModel,
    x: ArrayLike,
    xdot: ArrayLike,
    *,
    toes: ArrayLike | None = None,
    flight_joints: ArrayLike | None = None,
    contact: tuple[bool, ...] | None = None,
    t: float = 0.0,
) -> HybridState:
    """Build a :class:`HybridState`, filling in what follows from kinematics.

    Parameters
    ----------
    model : FloatingTorsoModel
        The simulated robot.
    x, xdot : array_like, shape (3,)
        Body configuration and velocity.
    toes : array_like, shape (k, 2), optional
        Toe positions of stance legs (needed for legs in ``contact``).
    flight_joints : array_like, shape (k, 2), optional
        Pose of legs in flight; defaults to the rest length, leg angle 0.
    contact : tuple of bool, optional
        Legs in contact; defaults to all when ``toes`` is given, none otherwise.
    """
    x = check_array("x", x, (3,))
    xdot = check_array("xdot", xdot, (3,))
    if contact is None:
        contact = (toes is not None,) * model.k
    if len(contact) != model.k:
        raise ParameterError(f"contact has {len(contact)} entries; expected {model.k}")
    contact = tuple(bool(c) for c in contact)
    if flight_joints is None:
        flight_joints = np.array([[leg.rest_length, 0.0] for leg in model.legs])
    flight_joints = check_array("flight_joints", flight_joints, (model.k, 2)).copy()
    world = model.toe_positions(x, flight_joints.ravel())
    if any(contact):
        if toes is None:
            raise ParameterError("toes is required for legs in contact")
        toes = check_array("toes", toes, (model.k, 2))
        world[list(np.flatnonzero(contact))] = toes[list(np.flatnonzero(contact))]
        stance = model.restrict([j for j, c in enumerate(contact) if c])
        stance.joint_angles(x, world[list(np.flatnonzero(contact))])  # raises if singular
    return HybridState(t, x.copy(), xdot.copy(), contact, world, flight_joints)


def _locate(
    f: Callable[[float], float], guard: Guard, f_lo: float, f_hi: float, hi: float, tol: float
) -> float:
    """Smallest s in (0, hi] (to ``tol``) where ``guard`` has crossed, by Illinois regula falsi.

    The bracket [lo, hi] keeps f(lo) before and f(hi) past the crossing; the side of a trial
    point is decided by the sign of its witness value alone. Returns the upper end, a point
    where the event has happened, so the reset map is applied on the far side of the guard.
    """
    lo = 0.0
    side = 0
    for _ in range(200):
        if hi - lo <= tol:
            break
        s = period_kernel.illinois_point(lo, hi, f_lo, f_hi, tol)
        fs = f(s)
        lo, hi, f_lo, f_hi, side = period_kernel.illinois_bracket(
            lo, hi, f_lo, f_hi, side, s, fs, guard.past(fs)
        )
    return hi


def simulate(
    model: FloatingTorsoModel,
    state: HybridState,
    controller: Controller | Callable[[HybridState], Actuation],
    options: SimulationOptions | None = None,
    *,
    observe: Callable[[HybridState], HybridState] | None = None,
) -> Trajectory:
    """Run the closed loop from ``state`` and return the :class:`Trajectory`.

    Parameters
    ----------
    model : FloatingTorsoModel
        The *true* plant. Controllers must carry their own model.
    state : HybridState
        Initial hybrid state (see :func:`initial_state`).
    controller : Controller
        Called once per control period with the observed state.
    options : SimulationOptions
        Rates, contact model, guards.
    observe : callable, optional
        Maps the true state to what the controller sees (noise, delay); identity by default.

    Notes
    -----
    The run has ``options.periods`` control periods: ``t_final`` is rounded to a whole
    number of them (:class:`SimulationOptions`). A singular configuration
    (:class:`~plants.errors.SingularConfiguration`), invalid actuation or a non-finite state
    ends the trial with a terminal event that records the reason; the exception is not
    propagated. Other exceptions (programming errors) are.
    """
    return _Loop(model, state, controller, options or SimulationOptions(), observe).run()


#: Status of a period in ``_Loop.period`` beside the kernel's: the reference holds the
#: stance solution and witnesses at (t, y) and the next substep may go to the kernel.
_READY = 3


class _Loop:
    """One simulation run; holds the mutable hybrid state and the log.

    The guard state is kept per slot (:func:`plants.modes.guard_slot`): the last witness
    value, whether there is one (a guard that has none yet is new) and whether the guard is
    disarmed.
    """

    def __init__(self, model, state, controller, options, observe) -> None:
        self.model, self.controller, self.opt, self.observe = model, controller, options, observe
        self.y = np.concatenate((state.x, state.xdot)).astype(float)
        self.contact = tuple(state.contact)
        self.toes = np.array(state.toes, dtype=float, order="C")
        self.flight_joints = np.array(state.flight_joints, dtype=float, order="C")
        self.t = float(state.t)
        self.t0 = float(state.t)
        self.record = TrialLog(model, options.stop_on, options.periods)
        slots = 3 * model.k + 2
        self.last_w = np.zeros(slots)
        self.known = np.zeros(slots, dtype=bool)
        self.disarmed = np.zeros(slots, dtype=bool)
        self.specs: dict[tuple[bool, ...], ModeSpec] = {}
        self.mode: Mode | None = None
        self.fired = -1  # the guard the kernel located last (its index in the mode's order)
        peaks, no_load = model.effort_limits, model.no_load_speeds
        self.flat_limits = (
            None
            if np.any(np.isfinite(peaks) & np.isfinite(no_load))
            else effort_bounds(peaks, no_load, np.zeros(model.m))
        )
        self.fused = kernels.compiled() and model.kernel_legs is not None
        if self.fused:  # the compiled period's per-trial arrays (plants.period_kernel)
            self.tau = np.empty(model.m)
            self.limits = np.array([peaks, no_load]).reshape(2, model.m)
            self.work = np.empty(period_kernel.work_size(model.k, model.m))
            self.params = np.array(
                [
                    model.mass,
                    model.inertia,
                    model.gravity,
                    1.0 / (options.control_rate * options.substeps),
                    options.event_tol,
                    options.ground_height,
                    model.friction,
                    model.mass * model.gravity,
                    options.fall_height,
                    options.fall_pitch,
                    float(self.flat_limits is None),
                ]
            )

    def hybrid_state(self) -> HybridState:
        """A copy of the current hybrid state (what a controller is shown)."""
        return HybridState(
            self.t,
            self.y[:3].copy(),
            self.y[3:].copy(),
            self.contact,
            self.toes.copy(),
            self.flight_joints.copy(),
        )

    # -------------------------------------------------------------- events and resets
    def event(self, name: str, leg: int | None, cause: str, terminal: bool = False) -> None:
        self.record.event(name, self.t, leg, cause, terminal, self.y)

    def fail(self, name: str, cause: str) -> NoReturn:
        """Record a terminal event now and end the trial."""
        self.record.fail(name, self.t, cause, self.y)

    def spec(self) -> ModeSpec:
        """The (cached) description of the current contact mode."""
        spec = self.specs.get(self.contact)
        if spec is None:
            unilateral = self.opt.contact_model is ContactModel.UNILATERAL
            spec = self.specs[self.contact] = ModeSpec.build(self.model, self.contact, unilateral)
        return spec

    def new_mode(self, tau: np.ndarray) -> Mode:
        return Mode(self.spec(), self.model, self.opt, self.toes, self.flight_joints, tau)

    def limit(self, tau: np.ndarray) -> np.ndarray:
        """The plant's actuator limits (:mod:`plants.actuators`) applied to the command.

        Joint speeds are those of this instant: stance joints from (2) with the toes fixed,
        flight joints 0 (their efforts move nothing: massless legs).
        """
        model = self.model
        if self.flat_limits is not None:  # no finite torque-speed line: speeds do not matter
            return saturate(tau, self.flat_limits)
        speeds = np.zeros(self.model.m)
        spec = self.spec()
        if spec.sub is not None and spec.actuators is not None:
            toes = self.toes[list(spec.legs)]
            zero = np.zeros(spec.sub.m)
            sol = spec.sub.solve_stance(self.y[:3], self.y[3:], toes, zero, checked=True)
            speeds[spec.actuators] = sol.theta_dot[spec.sub.actuator_joints]
        return saturate(tau, effort_bounds(model.effort_limits, model.no_load_speeds, speeds))

    def stance_pose(self, leg: int) -> np.ndarray:
        """Joint coordinates of a stance leg now (kept as its pose when it leaves the ground)."""
        return self.model.restrict([leg]).joint_angles(self.y[:3], self.toes[[leg]])

    def reset(self, g: Guard) -> None:
        """Apply guard ``g``'s reset map (or record it) at the current (t, y)."""
        assert self.mode is not None
        leg = -1 if g.leg is None else g.leg  # whole-body guards (fall) carry no leg
        if g.name == "touchdown":
            self.toes[leg] = self.mode.flight_toe(self.y, leg)
            self.toes[leg, 1] = self.opt.ground_height
            self.contact = tuple(c or j == leg for j, c in enumerate(self.contact))
            self.event("touchdown", leg, "toe reached the ground")
        elif g.name == "liftoff":
            self.flight_joints[leg] = self.stance_pose(leg)
            self.contact = tuple(c and j != g.leg for j, c in enumerate(self.contact))
            self.event("liftoff", g.leg, "normal force crossed zero")
        elif g.witness == "normal_force":
            self.event(g.name, g.leg, "normal force crossed zero")
        elif g.witness == "friction_margin":
            self.event(g.name, g.leg, "tangential force left the friction cone", g.terminal)
        elif g.witness == "height":
            self.event("fall", None, f"CoM height fell below {self.opt.fall_height:g} m", True)
        else:
            self.event("fall", None, f"|pitch| exceeded {self.opt.fall_pitch:g} rad", True)

    def settle(self, tau: np.ndarray) -> tuple[StanceSolution | None, list[float]]:
        """Fire every guard that is already past zero at this instant, then arm the rest.

        A guard fires at an instant if its witness jumped across zero since the last
        interval (the actuation or the contact set changed), or if it is new and starts
        beyond the arming band on the far side. New guards inside the band are disarmed.
        """
        for _ in range(4 * len(self.model.legs) + 4):
            mode = self.mode = self.new_mode(tau)
            sol = mode.solve(self.y)
            w = mode.witnesses(self.y, sol)
            fired = None
            for i, (g, slot) in enumerate(zip(mode.guards, mode.spec.slots)):
                if self.disarmed[slot]:
                    continue
                if not self.known[slot]:
                    if g.past(w[i]) and abs(w[i]) > g.band:
                        fired = i
                        break
                elif g.crossed(self.last_w[slot], w[i]):
                    fired = i
                    break
            if fired is None:
                break
            self.last_w[mode.spec.slots[fired]] = w[fired]
            self.known[mode.spec.slots[fired]] = True
            self.reset(mode.guards[fired])
        for g, slot, wi in zip(mode.guards, mode.spec.slots, w):
            if not self.known[slot] and abs(wi) <= g.band:
                self.disarmed[slot] = True
        self.remember(w, sol)
        self.known &= mode.spec.live  # forget the guards of the modes left behind
        self.disarmed &= mode.spec.live
        return sol, w

    def remember(self, w: list[float], sol: StanceSolution | None) -> None:
        """Store witness values of the current mode; re-arm guards that left the band; update
        the realized contact extremes from the stance solution ``sol`` of the same state."""
        assert self.mode is not None
        if sol is not None:
            for (fx, fz), j in zip(sol.toe_forces.tolist(), self.mode.legs):
                self.record.contact_sample(j, fx, fz)
        spec = self.mode.spec
        for g, slot, wi in zip(spec.guards, spec.slots, w):
            self.last_w[slot] = wi
            self.known[slot] = True
            if self.disarmed[slot] and g.clear_of_band(wi):
                self.disarmed[slot] = False

    # -------------------------------------------------------------- one control period
    def log(
        self,
        tau: np.ndarray,
        tau_cmd: np.ndarray,
        sol: StanceSolution | None,
        act: Actuation,
        elapsed: float,
    ) -> None:
        assert self.mode is not None
        mode, k = self.mode, self.model.k
        theta = self.flight_joints.copy()
        theta_dot = np.zeros((k, 2))
        f_all = np.zeros((k, 2))
        if sol is not None:
            for i, j in enumerate(mode.legs):
                theta[j] = sol.theta[2 * i : 2 * i + 2]
                theta_dot[j] = sol.theta_dot[2 * i : 2 * i + 2]
                f_all[j] = sol.toe_forces[i]
        for j in mode.flight:
            self.toes[j] = mode.flight_toe(self.y, j)
        self.record.row(
            self.t,
            self.y,
            theta,
            theta_dot,
            tau,
            tau_cmd,
            f_all,
            self.toes,
            self.contact,
            act.diagnostics,
            elapsed,
        )

    def actuate(self) -> tuple[Actuation, np.ndarray, float]:
        """Call the controller; apply its releases, then its flight poses."""
        model = self.model
        hs = self.hybrid_state()
        act, elapsed = call_controller(self.controller, self.observe, hs, model, self.fail)
        if act.release is not None:
            for j in range(model.k):
                if act.release[j] and self.contact[j]:
                    self.flight_joints[j] = self.stance_pose(j)
                    self.contact = tuple(c and i != j for i, c in enumerate(self.contact))
                    self.event("liftoff", j, "commanded")
        if act.flight_joints is not None:
            for j in range(model.k):
                if not self.contact[j]:
                    self.flight_joints[j] = act.flight_joints[j]
        tau = act.tau  # validated: finite, shape (m,); read, never kept past this period
        if not (
            type(tau) is np.ndarray
            and tau.dtype == np.float64
            and tau.flags.c_contiguous
            and tau.flags.writeable
        ):
            tau = np.array(tau, dtype=float)
        return act, tau, elapsed

    def kernel_ready(self) -> bool:
        """Whether the compiled period can go on from here: it is on and the current mode is
        the one the last ``settle`` built (a commanded release changes it)."""
        return self.fused and self.mode is not None and self.mode.spec.contact == self.contact

    def run_kernel(self, tau_cmd: np.ndarray, tau: np.ndarray, t_end: float, start: bool) -> int:
        """:func:`plants.period_kernel.period_kernel` from (t, y) in the current mode."""
        mode = self.mode
        assert mode is not None and mode.spec.kernel_mode is not None
        km, record = mode.spec.kernel_mode, self.record
        status, self.t, self.fired = period_kernel.period_kernel(
            km.legs,
            mode.sub_toes,
            km.actuators,
            km.stance,
            km.flight,
            self.model.kernel_legs,
            km.guards,
            km.sides,
            self.flight_joints,
            self.toes,
            tau_cmd,
            tau,
            self.limits,
            self.last_w,
            self.known,
            self.disarmed,
            record.extremes,
            record.data,
            record.n,
            self.params,
            self.y,
            self.t,
            t_end,
            start,
            self.work,
        )
        return status

    def period(self, step: int) -> None:
        """One control period: the controller's actuation held to the next control instant,
        on the compiled period while it can go on, else on the reference below."""
        act, tau_cmd, elapsed = self.actuate()
        t_end = self.t0 + (step + 1) / self.opt.control_rate
        status = period_kernel.START_DEFERRED
        if self.kernel_ready():
            tau = self.tau
            status = self.run_kernel(tau_cmd, tau, t_end, True)
        sol: StanceSolution | None = None
        w: list[float] = []
        if status == period_kernel.START_DEFERRED:
            tau = self.limit(tau_cmd) if self.model.has_effort_limits else tau_cmd
            sol, w = self.settle(tau)
            self.log(tau, tau_cmd, sol, act, elapsed)
            status = _READY
        else:
            self.record.close_row(act.diagnostics, elapsed)
        while status != period_kernel.DONE:
            if status == period_kernel.EVENT:  # (located up to the period's very end)
                mode = self.mode = self.new_mode(tau)  # the kernel's mode, flight poses of now
                self.reset(mode.guards[self.fired])
                sol, w = self.settle(tau)
                status = _READY
            elif t_end - self.t <= 1e-12:
                break
            elif status == _READY and self.kernel_ready():
                status = self.run_kernel(tau_cmd, tau, t_end, False)
            else:
                if status == period_kernel.STEP_DEFERRED:  # the reference takes this substep
                    mode = self.mode = self.new_mode(tau)
                    sol = mode.solve(self.y)
                    w = mode.witnesses(self.y, sol)
                sol, w = self.substep(tau, t_end, sol, w)
                status = _READY
        self.t = t_end

    def substep(
        self, tau: np.ndarray, t_end: float, sol: StanceSolution | None, w: list[float]
    ) -> tuple[StanceSolution | None, list[float]]:
        """One RK4 substep towards ``t_end`` from (t, y), whose stance solution and witnesses
        are ``sol`` and ``w``; a crossing is located, its reset applied and the new mode
        settled. Returns the solution and witnesses at the new (t, y)."""
        opt, mode = self.opt, self.mode
        assert mode is not None
        h = 1.0 / (opt.control_rate * opt.substeps)
        dt = min(h, t_end - self.t)
        y1, sol1 = mode.step(self.y, dt)
        if not all(map(math.isfinite, y1.tolist())):
            self.event("invalid_input", None, "the state became non-finite", True)
        mode.check_branch(sol, sol1)
        w1 = mode.witnesses(y1, sol1)
        crossed = [
            i
            for i, (g, slot) in enumerate(zip(mode.guards, mode.spec.slots))
            if not self.disarmed[slot] and g.crossed(w[i], w1[i])
        ]
        if not crossed:
            self.y, self.t = y1, self.t + dt
            self.remember(w1, sol1)
            return sol1, w1
        y0 = self.y
        times = {}
        for i in crossed:

            def f(s: float, i: int = i, mode: Mode = mode, y0: np.ndarray = y0) -> float:
                return mode.witnesses(mode.rk4(y0, s))[i]

            times[i] = _locate(f, mode.guards[i], w[i], w1[i], dt, opt.event_tol)
        first = min(times.values())
        # guards crossing together (a toe unloading zeroes f_z and the friction margin at
        # once): the earliest in guard order wins, so liftoff beats slip
        best_i = min(i for i, s in times.items() if s <= first + 2 * opt.event_tol)
        self.y = mode.rk4(y0, times[best_i])
        self.t += times[best_i]
        self.last_w[mode.spec.slots[best_i]] = w1[best_i]
        self.known[mode.spec.slots[best_i]] = True
        self.reset(mode.guards[best_i])
        return self.settle(tau)

    def run(self) -> Trajectory:
        try:
            for step in range(self.opt.periods):
                self.period(step)
        except StopTrial:
            pass
        except (ParameterError, PlantError) as err:  # e.g. a singular configuration mid-trial
            self.record.event("singular", self.t, None, str(err), True, self.y, stop=False)
        return self.record.trajectory(self.hybrid_state())
