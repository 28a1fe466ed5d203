"""The MuJoCo plant: the closed loop of :func:`plants.simulate` on a robot with massive legs
and soft contact (:mod:`plants.mujoco.mjcf`, :class:`~plants.mujoco.MujocoOptions`).

The loop
--------
The controller is called at ``control_rate`` with a :class:`~plants.trial.HybridState`
measured from MuJoCo: the torso's (p_x, p_z, phi) and rates, the stance flags below, the toes
from forward kinematics (1) of the measured joints (the toe spheres' centres), and the
commanded flight poses. Its efforts are saturated by the actuator limits at the joint speeds of
that instant (:mod:`plants.actuators`) and held for the period (ZOH) on stance legs; the
actuators of legs in flight run the flight servo (:class:`~plants.mujoco.MujocoOptions`,
``servo_bandwidth``) every MuJoCo step, clipped to the same limits. MuJoCo integrates with
its ``implicitfast`` integrator (semi-implicit Euler, implicit in the joint damping) at
``timestep``. ``substeps`` and ``event_tol`` of :class:`~plants.SimulationOptions` belong to
the exact plant and are not used; ``contact_model`` must be ``"unilateral"`` (MuJoCo's contact
is unilateral with Coulomb friction; the ``pinned`` idealization is refused).

Contact, events and their resolution
------------------------------------
After every MuJoCo step the contacts of the state at the step's start are read (MuJoCo
computes them there): per toe the force of the ground on the robot (``mj_contactForce``,
rotated to the world frame, summed over the toe's contacts) and its normal component f_n.
A toe is *loaded* when f_n > delta = eps m_b g (eps = :data:`~plants.CONTACT_TOLERANCE`, the
project's one contact tolerance).

* ``touchdown`` (leg in flight): the toe is loaded. Armed only after the toe has been unloaded
  since its last liftoff, so a leg released by command while its toe still carries load does
  not land again until it has come off.
* ``liftoff`` (leg in stance): the toe has been unloaded for ``liftoff_dwell`` (a loaded toe
  that MuJoCo's contact drops for a step is not a flight phase), after it has been loaded in
  this stance or once it has no contact at all (a stance that starts with the toe at zero
  force is not lifted off before it loads). It is dated, and a ``stop_on`` ends the trial,
  at the first unloaded step; the leg's flight pose becomes its pose there. A commanded
  ``release`` is a ``liftoff`` at the control instant; the flight servo then holds the pose
  with an actuated shank shortened by ``release_lift``.
* ``slip`` (terminal): a loaded stance toe whose force is on the friction cone (MuJoCo's
  elliptic cone keeps it inside mu f_n, so what a rigid toe would need outside shows up as
  sliding) and whose contact point slides faster than ``slip_speed``, speeding up.
* ``fall``: p_z below ``fall_height`` or |phi| above ``fall_pitch`` (terminal).
* ``invalid_input``: a controller failure (as on the exact plant) or a MuJoCo instability
  warning (terminal).

Every event is located to one MuJoCo step: its time is the start of the first step at which
the condition holds (so a touchdown lags the toe's crossing of the ground by at most one
step), the new stance or flight actuation takes effect from the next step (a confirmed
liftoff's after its dwell), and a ``stop_on`` or terminal event ends the trial in the state
of the event. Stance toes start 1 um into the ground so that their contact carries load from
the first step.

Logged columns (:class:`~plants.trajectory.Trajectory`, one row per control step, the state
at its start): theta and theta_dot measured (stance and flight); tau the efforts applied at
the row's instant and tau_commanded the controller's (for legs in flight: the servo's
effort before and after its clip, so ``saturated`` means the same thing in both modes);
toe_forces MuJoCo's contact forces (also on a flight-mode toe that still touches); the
contact extremes over every MuJoCo step with the leg in stance and loaded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, NoReturn

import numpy as np

from common.errors import ParameterError
from plants.actuators import effort_bounds, saturate
from plants.contact import CONTACT_TOLERANCE, ContactModel
from plants.errors import PlantUnavailable
from plants.model import FloatingTorsoModel
from plants.mujoco.mjcf import build_mjcf, leg_inertia
from plants.mujoco.options import MujocoOptions
from plants.simulator import SimulationOptions
from plants.trajectory import Trajectory
from plants.trial import (
    Actuation,
    Controller,
    HybridState,
    StopTrial,
    TrialLog,
    call_controller,
)

__all__ = ["import_mujoco", "simulate_mujoco"]


class _Contacts(NamedTuple):
    """What MuJoCo's contacts say about each toe at one state.

    Attributes
    ----------
    forces : ndarray, shape (k, 2)
        World force of the ground on the toe (f_x, f_z) [N], summed over its contacts.
    normal : list of float
        Normal force [N] (>= 0).
    touching : list of bool
        Whether the toe has any contact with the terrain (active or at zero distance).
    slide : list of float
        Sliding speed of the contact point along the ground [m/s].
    on_cone : list of bool
        Whether the contact force is on the friction cone's surface (MuJoCo's ``CONE``
        state: the friction force is saturated, |f_t| = mu f_n).
    """

    forces: np.ndarray
    normal: list[float]
    touching: list[bool]
    slide: list[float]
    on_cone: list[bool]


#: A stance toe starts this far into the ground [m], so that its contact is active (carries
#: load) from the first step; at zero distance MuJoCo keeps the contact inactive for a step
#: and an effort on the leg would swing the unloaded toe.
_PRELOAD = 1e-6

#: Per actuator, the (lower, upper) efforts available over a control period [N or N m].
_Bounds = tuple[list[float], list[float]]

#: Below this distance from the ground a stance toe counts as standing on it [m] (round-off
#: of the toe positions a caller computes; a higher toe gets a foothold).
_ON_GROUND = 1e-9


def import_mujoco() -> Any:
    """The ``mujoco`` module, or :class:`~plants.errors.PlantUnavailable` naming the extra."""
    try:
        import mujoco
    except ImportError as err:
        raise PlantUnavailable(
            "the MuJoCo plant needs the 'mujoco' package: pip install 'anchoring-study[mujoco]'"
        ) from err
    return mujoco


def simulate_mujoco(
    model: FloatingTorsoModel,
    state: HybridState,
    controller: Controller | Callable[[HybridState], Actuation],
    options: SimulationOptions,
    mujoco: MujocoOptions | None = None,
    *,
    observe: Callable[[HybridState], HybridState] | None = None,
) -> Trajectory:
    """Run the closed loop of :func:`plants.simulate` on the MuJoCo plant (module docstring).

    Parameters
    ----------
    model : FloatingTorsoModel
        The *true* robot (RP legs); its torso, hips, springs, damping, friction and actuator
        limits go into the MJCF, :class:`~plants.mujoco.MujocoOptions` adds the rest.
    state : HybridState
        Initial state, as for the exact plant (:func:`plants.initial_state`): a leg in contact
        starts with its toe on the ground at its given position (joints from inverse
        kinematics, joint rates keeping the toe still; a toe above ``ground_height`` stands
        on a foothold); a leg in flight starts at its ``flight_joints`` pose, at rest
        relative to the torso.
    controller : Controller
        Called once per control period with the observed state.
    options : SimulationOptions
        ``t_final``, ``control_rate``, ``ground_height``, fall bounds and ``stop_on``;
        ``contact_model`` must be ``"unilateral"``.
    mujoco : MujocoOptions, optional
        Leg mass, contact, limits, time step, servo; the defaults if None.
    observe : callable, optional
        Maps the true state to what the controller sees (noise, delay); identity by default.

    Raises
    ------
    ParameterError
        For the pinned contact model, a ``timestep`` that does not divide the control period,
        non-RP legs, or an initial pose outside the joint limits or below the ground.
    PlantUnavailable
        If the ``mujoco`` package is not installed.
    """
    if options.contact_model is not ContactModel.UNILATERAL:
        raise ParameterError(
            f"contact_model = {str(options.contact_model)!r} is not available on the MuJoCo "
            "plant (its contact is unilateral with Coulomb friction; pinned toes are the exact "
            "plant's idealization); allowed: unilateral"
        )
    return _Loop(model, state, controller, options, mujoco or MujocoOptions(), observe).run()


def _steps_per_period(options: SimulationOptions, timestep: float) -> int:
    period = 1.0 / options.control_rate
    n = period / timestep
    if n < 1.0 - 1e-9 or abs(n - round(n)) > 1e-6 * n:
        hint = period / max(1, round(n))
        raise ParameterError(
            f"timestep = {timestep:g} s does not divide the control period {period:g} s; "
            f"allowed: the period / N for an integer N >= 1 (e.g. {hint:g} s)"
        )
    return round(n)


class _Leg:
    """Indices and servo gains of one leg in the compiled MuJoCo model."""

    def __init__(self, m: Any, model: FloatingTorsoModel, j: int, opt: MujocoOptions) -> None:
        leg = model.legs[j]
        joints = [m.joint(f"leg{j}_{name}") for name in ("shank", "hip")]
        self.qpos = [int(m.jnt_qposadr[jt.id]) for jt in joints]  # (shank, hip)
        self.dof = [int(m.jnt_dofadr[jt.id]) for jt in joints]
        self.range = [tuple(m.jnt_range[jt.id]) for jt in joints]
        self.toe = int(m.geom(f"toe{j}").id)
        inertia = leg_inertia(opt, leg.rest_length)
        w, zeta = opt.servo_bandwidth, opt.servo_damping_ratio
        #: per actuated joint: (actuator index, joint (0 shank, 1 hip), k_p, k_d)
        self.servo: list[tuple[int, int, float, float]] = []
        of_joint = model.actuator_joints.tolist()
        for q, inert in enumerate((inertia.mass, inertia.about_hip)):
            if leg.actuated[q]:
                i = of_joint.index(2 * j + q)
                self.servo.append((i, q, inert * w * w, 2.0 * zeta * inert * w))
        self.lift = opt.release_lift if leg.actuated[0] else 0.0


class _Loop:
    """One MuJoCo run: the compiled model, the hybrid mode of each leg, the log."""

    def __init__(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        controller: Callable[[HybridState], Actuation],
        options: SimulationOptions,
        mj_options: MujocoOptions,
        observe: Callable[[HybridState], HybridState] | None,
    ) -> None:
        self.n_sub = _steps_per_period(options, mj_options.timestep)
        mj = self.mj = import_mujoco()
        self.model, self.controller, self.opt, self.observe = model, controller, options, observe
        self.mjopt = mj_options
        self.dt = 1.0 / (options.control_rate * self.n_sub)
        ground = options.ground_height
        toes = np.asarray(state.toes, dtype=float)
        footholds = []
        for j, c in enumerate(state.contact):
            if c and toes[j, 1] > ground + _ON_GROUND:
                footholds.append((float(toes[j, 0]), float(toes[j, 1])))
            elif c and toes[j, 1] < ground - _ON_GROUND:
                raise ParameterError(
                    f"toes[{j}] z = {toes[j, 1]:g} m is below the ground; "
                    f"allowed: >= ground_height = {ground:g} m"
                )
        xml = build_mjcf(model, mj_options, ground_height=ground, footholds=footholds)
        self.m = mj.MjModel.from_xml_string(xml)
        self.d = mj.MjData(self.m)
        self.root_q = [int(self.m.jnt_qposadr[self.m.joint(n).id]) for n in _ROOT]
        self.root_v = [int(self.m.jnt_dofadr[self.m.joint(n).id]) for n in _ROOT]
        self.legs = [_Leg(self.m, model, j, mj_options) for j in range(model.k)]
        self.theta_q = [leg.qpos[q] for leg in self.legs for q in (0, 1)]
        self.theta_v = [leg.dof[q] for leg in self.legs for q in (0, 1)]
        self.act_v = [self.theta_v[i] for i in model.actuator_joints.tolist()]
        self.toe_of = {leg.toe: j for j, leg in enumerate(self.legs)}
        self.terrain = {
            int(self.m.geom(name).id)
            for name in ["ground"] + [f"foothold{i}" for i in range(len(footholds))]
        }
        self.warnings = [
            int(getattr(mj.mjtWarning, w)) for w in ("mjWARN_BADQPOS", "mjWARN_BADQVEL")
        ] + [int(mj.mjtWarning.mjWARN_BADQACC)]
        self.delta = CONTACT_TOLERANCE * model.mass * model.gravity  # [N]
        self.record = TrialLog(model, options.stop_on, options.periods)
        self.t0 = self.t = float(state.t)
        self.contact = tuple(bool(c) for c in state.contact)
        self.flight_joints = np.array(state.flight_joints, dtype=float)
        self.armed_touchdown = [not c for c in self.contact]
        self.armed_liftoff = [False] * model.k
        self.slide = [0.0] * model.k  # sliding speed of each toe at the last step [m/s]
        #: per stance leg, (t, qpos, qvel) of its first step without load, if unloaded now
        self.unloaded: list[tuple[float, np.ndarray, np.ndarray] | None] = [None] * model.k
        self.cone_state = int(mj.mjtConstraintState.mjCNSTRSTATE_CONE)
        self.f6 = np.zeros(6)
        self.vel6 = np.zeros(6)
        self.place(state, toes)

    # -------------------------------------------------------------- state in and out
    def place(self, state: HybridState, toes: np.ndarray) -> None:
        """Set MuJoCo's qpos/qvel from the hybrid state (see :func:`simulate_mujoco`)."""
        model, d = self.model, self.d
        x = np.asarray(state.x, dtype=float)
        xdot = np.asarray(state.xdot, dtype=float)
        d.qpos[self.root_q] = x
        d.qvel[self.root_v] = xdot
        for j, leg in enumerate(self.legs):
            if self.contact[j]:
                one = model.restrict([j])
                toe = toes[[j]] - (0.0, _PRELOAD)
                theta = one.joint_angles(x, toe)
                rate = one.joint_velocities(x, xdot, toe)
            else:
                theta, rate = self.flight_joints[j], np.zeros(2)
            for q, name in enumerate(("shank", "hip")):
                lo, hi = leg.range[q]
                if not lo <= theta[q] <= hi:
                    raise ParameterError(
                        f"leg {j} {name} = {theta[q]:g} at the start is outside the joint "
                        f"range; allowed: [{lo:g}, {hi:g}] (MujocoOptions)"
                    )
                d.qpos[leg.qpos[q]] = theta[q]
                d.qvel[leg.dof[q]] = rate[q]
        d.time = self.t
        self.mj.mj_forward(self.m, d)
        self.q, self.v = d.qpos.copy(), d.qvel.copy()

    def y(self) -> np.ndarray:
        """Body state (x, xdot) of the current state."""
        return np.concatenate((self.q[self.root_q], self.v[self.root_v]))

    def hybrid_state(self) -> HybridState:
        """The current state as the controller sees it (toes by forward kinematics (1))."""
        x, xdot = self.q[self.root_q], self.v[self.root_v]
        theta = self.q[self.theta_q]
        return HybridState(
            self.t,
            x,
            xdot,
            self.contact,
            self.model.toe_positions(x, theta),
            self.flight_joints.copy(),
        )

    def event(self, name: str, leg: int | None, cause: str, terminal: bool = False) -> None:
        """Record an event at the current state (:meth:`plants.trial.TrialLog.event`)."""
        self.record.event(name, self.t, leg, cause, terminal, self.y())

    def fail(self, name: str, cause: str) -> NoReturn:
        """Record a terminal event now and end the trial."""
        self.record.fail(name, self.t, cause, self.y())

    def set_contact(self, j: int, value: bool) -> None:
        """Put leg ``j`` in stance (True) or flight."""
        self.contact = tuple(value if i == j else c for i, c in enumerate(self.contact))

    # -------------------------------------------------------------- one MuJoCo step
    def actuate(self, tau: np.ndarray, tau_cmd: np.ndarray, bounds: _Bounds) -> np.ndarray:
        """Set ``ctrl``: the held efforts ``tau`` on stance legs, the flight servo on the
        others; return the commanded efforts (the controller's ``tau_cmd`` on stance legs,
        the servo's before its clip on legs in flight)."""
        ctrl = tau.copy()
        cmd = tau_cmd.copy()
        lower, upper = bounds
        for j, leg in enumerate(self.legs):
            if self.contact[j]:
                continue
            target = self.flight_joints[j]
            for i, q, kp, kd in leg.servo:
                u = kp * (target[q] - self.q[leg.qpos[q]]) - kd * self.v[leg.dof[q]]
                cmd[i] = u
                ctrl[i] = min(max(u, lower[i]), upper[i])
        self.d.ctrl[:] = ctrl
        return cmd

    def sense(self) -> _Contacts:
        """Contacts of the state at the last step's start (:class:`_Contacts`)."""
        mj, m, d = self.mj, self.m, self.d
        k = len(self.legs)
        forces = np.zeros((k, 2))
        normal = [0.0] * k
        touching = [False] * k
        slide = [0.0] * k
        on_cone = [False] * k
        if d.ncon == 0:
            return _Contacts(forces, normal, touching, slide, on_cone)
        geoms, frames = d.contact.geom, d.contact.frame
        points, addresses = d.contact.pos, d.contact.efc_address
        for i in range(d.ncon):
            g1, g2 = int(geoms[i, 0]), int(geoms[i, 1])
            if g2 in self.toe_of and g1 in self.terrain:
                j, sign = self.toe_of[g2], 1.0  # the force is geom1's on geom2
            elif g1 in self.toe_of and g2 in self.terrain:
                j, sign = self.toe_of[g1], -1.0
            else:
                continue
            touching[j] = True
            if addresses[i] < 0:  # in the list but not active (touching at zero distance)
                continue
            on_cone[j] |= int(d.efc_state[addresses[i]]) == self.cone_state
            mj.mj_contactForce(m, d, i, self.f6)
            fn, f1, f2 = self.f6[:3].tolist()
            n0, _, n2, a0, _, a2, b0, _, b2 = frames[i].tolist()
            forces[j, 0] += sign * (fn * n0 + f1 * a0 + f2 * b0)
            forces[j, 1] += sign * (fn * n2 + f1 * a2 + f2 * b2)
            normal[j] += fn
            # contact point velocity v + w x (p - c), along the in-plane tangent (n_z, -n_x)
            mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_GEOM, self.legs[j].toe, self.vel6, 0)
            _, wy, _, vx, _, vz = self.vel6.tolist()
            cx, _, cz = d.geom_xpos[self.legs[j].toe].tolist()
            px, _, pz = points[i].tolist()
            ux, uz = vx + wy * (pz - cz), vz - wy * (px - cx)
            slide[j] = abs(ux * n2 - uz * n0)
        return _Contacts(forces, normal, touching, slide, on_cone)

    def transitions(self, contacts: _Contacts) -> None:
        """Touchdown, liftoff, slip and fall at the current state (module docstring)."""
        opt = self.opt
        for j in range(len(self.legs)):
            loaded = contacts.normal[j] > self.delta
            if not self.contact[j]:
                if not loaded:
                    self.armed_touchdown[j] = True
                elif self.armed_touchdown[j]:
                    self.set_contact(j, True)
                    self.armed_liftoff[j] = True
                    self.event("touchdown", j, "toe contact force appeared")
            elif loaded:
                self.armed_liftoff[j] = True
                self.unloaded[j] = None
                speed, before = contacts.slide[j], self.slide[j]
                if contacts.on_cone[j] and speed > self.mjopt.slip_speed and speed > before:
                    cause = f"toe sliding on the friction cone at {speed:.3g} m/s, speeding up"
                    self.event("slip", j, cause, True)
            elif self.armed_liftoff[j] or not contacts.touching[j]:
                self.unloaded_for(j)
        self.slide = contacts.slide
        if self.q[self.root_q[1]] < opt.fall_height:
            self.fail("fall", f"CoM height fell below {opt.fall_height:g} m")
        if abs(self.q[self.root_q[2]]) > opt.fall_pitch:
            self.fail("fall", f"|pitch| exceeded {opt.fall_pitch:g} rad")

    def unloaded_for(self, j: int) -> None:
        """Stance leg ``j`` carries no load now: a ``liftoff`` once that has lasted
        ``liftoff_dwell``, dated and stated at the first unloaded step."""
        first = self.unloaded[j]
        if first is None:
            first = self.unloaded[j] = (self.t, self.q.copy(), self.v.copy())
        t0, q0, v0 = first
        if self.t - t0 < self.mjopt.liftoff_dwell - 0.5 * self.dt:
            return
        self.unloaded[j] = None
        self.flight_joints[j] = q0[self.legs[j].qpos]
        self.set_contact(j, False)
        self.armed_touchdown[j] = True
        y0 = np.concatenate((q0[self.root_q], v0[self.root_v]))
        try:
            self.record.event("liftoff", t0, j, "toe contact force vanished", False, y0)
        except StopTrial:  # the trial ends in the state of the event
            self.t, self.q, self.v = t0, q0, v0
            raise

    def warning_count(self) -> int:
        """How often MuJoCo has warned of a bad qpos, qvel or qacc (it then resets)."""
        number = self.d.warning.number
        return sum(int(number[w]) for w in self.warnings)

    def step(
        self, tau: np.ndarray, tau_cmd: np.ndarray, bounds: _Bounds
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One MuJoCo step from the current state, then its events; returns what the row
        of a control instant logs: applied and commanded efforts, toe forces."""
        mj, d = self.mj, self.d
        cmd = self.actuate(tau, tau_cmd, bounds)
        ctrl = d.ctrl.copy()
        before = self.warning_count()
        mj.mj_step(self.m, d)
        if self.warning_count() > before:
            self.fail(
                "invalid_input", "MuJoCo: the simulation became unstable (bad qpos/qvel/qacc)"
            )
        contacts = self.sense()
        self.transitions(contacts)
        for j in range(len(self.legs)):
            if self.contact[j] and contacts.normal[j] > self.delta:
                fx, fz = contacts.forces[j].tolist()
                self.record.contact_sample(j, fx, fz)
        return ctrl, cmd, contacts.forces

    # -------------------------------------------------------------- one control period
    def period(self, step: int) -> None:
        model, d = self.model, self.d
        start = self.t0 + step / self.opt.control_rate
        self.t, self.q, self.v = start, d.qpos.copy(), d.qvel.copy()
        state = self.hybrid_state()
        toes = state.toes.copy()
        act, elapsed = call_controller(self.controller, self.observe, state, model, self.fail)
        if act.release is not None:
            for j, leg in enumerate(self.legs):
                if act.release[j] and self.contact[j]:
                    pose = self.q[leg.qpos]
                    pose[0] -= leg.lift
                    self.flight_joints[j] = pose
                    self.set_contact(j, False)
                    self.armed_touchdown[j] = False
                    self.event("liftoff", j, "commanded")
        if act.flight_joints is not None:
            for j in range(model.k):
                if not self.contact[j]:
                    self.flight_joints[j] = act.flight_joints[j]
        tau_cmd = np.array(act.tau, dtype=float)
        limits = effort_bounds(model.effort_limits, model.no_load_speeds, self.v[self.act_v])
        tau = saturate(tau_cmd, limits)
        bounds = (limits.lower.tolist(), limits.upper.tolist())
        for i in range(self.n_sub):
            if i:
                self.t, self.q, self.v = start + i * self.dt, d.qpos.copy(), d.qvel.copy()
            ctrl, cmd, forces = self.step(tau, tau_cmd, bounds)
            if i == 0:
                self.record.row(
                    self.t,
                    self.y(),
                    self.q[self.theta_q],
                    self.v[self.theta_v],
                    ctrl,
                    cmd,
                    forces,
                    toes,
                    self.contact,
                    act.diagnostics,
                    elapsed,
                )

    def run(self) -> Trajectory:
        n_steps = self.opt.periods
        try:
            for step in range(n_steps):
                self.period(step)
            self.t = self.t0 + n_steps / self.opt.control_rate
            self.q, self.v = self.d.qpos.copy(), self.d.qvel.copy()
        except StopTrial:
            pass
        return self.record.trajectory(self.hybrid_state())


#: The torso's joints, in the order of x = (p_x, p_z, phi).
_ROOT = ("root_x", "root_z", "root_pitch")
