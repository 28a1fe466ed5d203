"""Template controllers for the UA hopper (passive SLIP) and the FA double stance (Sec. V-B)."""

from __future__ import annotations

import math

import numpy as np

from common.errors import check_array, check_range
from controllers.errors import ControllerError
from controllers.interface import (
    TEMPLATE_FA_SERVO,
    FusedPart,
    TemplateCommand,
    TemplateController,
    TemplateReference,
    TemplateState,
)
from controllers.templates.rollouts import servo_rollout, slip_rollout
from controllers.templates.servo_kernel import (
    SERVO_FUSED_KEYS,
    servo_scale_kernel,
)
from plants import FloatingTorsoModel, HybridState, effort_bounds, place_toe
from plants.kernels import compiled

__all__ = ["FAServo", "PassiveTemplate", "check_margin", "feasible_interval", "hold_leg_pose"]


def hold_leg_pose(model: FloatingTorsoModel, state: HybridState, angle: float, length: float):
    """Flight poses putting every toe at ``length`` from the CoM, ``angle`` from straight down."""
    toe = length * np.array([math.sin(angle), -math.cos(angle)])
    return np.array([place_toe(model, state.x, j, toe) for j in range(model.k)])


class PassiveTemplate(TemplateController):
    """UA template (Prop. 2.1): no CoM input; the natural compliance makes it SLIP (26).

    Parameters
    ----------
    phi_target : float
        phi* [rad] (Sec. IV-A: -1).
    touchdown_angle, touchdown_length : float
        Flight leg placement: CoM-to-toe angle from straight down [rad] and length [m].
    release_at_rest : float or None
        Release the leg when the template leg length rho reaches this [m] while extending
        (the SLIP liftoff); None keeps the toe until the simulation ends.
    """

    template = "UA"

    def __init__(
        self,
        phi_target: float = -1.0,
        touchdown_angle: float = -0.2,
        touchdown_length: float = 0.3,
        release_at_rest: float | None = 0.3,
    ) -> None:
        self.phi_target = check_range("phi_target", phi_target, unit="rad")
        self.td_angle = check_range("touchdown_angle", touchdown_angle, low=-1.5, high=1.5)
        self.td_length = check_range("touchdown_length", touchdown_length, low=0.0, unit="m")
        self.release_at = (
            None
            if release_at_rest is None
            else check_range("release_at_rest", release_at_rest, low=0.0, unit="m")
        )

    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        joints = hold_leg_pose(model, state, self.td_angle, self.td_length)
        return TemplateCommand("flight", self.phi_target, "UA", flight_joints=joints)

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        release = self.release_at is not None and ts.rho >= self.release_at and ts.rho_dot > 0
        ref = self._reference(model, state) if reference else None
        return TemplateCommand("passive", self.phi_target, "UA", reference=ref, release=release)

    def _reference(self, model: FloatingTorsoModel, state: HybridState) -> TemplateReference:
        """y* for horizon backends: the SLIP (26) rolled out from the body state
        (:func:`~controllers.templates.rollouts.slip_rollout`) at phi*; the constant target
        is the SLIP's rest posture over the toe at phi*."""
        j = state.stance_legs[0]
        toe, leg = state.toes[j], model.legs[j]
        target = np.array([toe[0], toe[1] + leg.rest_length, self.phi_target, 0.0, 0.0, 0.0])
        fn = slip_rollout(
            toe, leg.stiffness, leg.rest_length, model.mass, model.gravity, self.phi_target
        )
        return TemplateReference(target, rollout_fn=fn)


class FAServo(TemplateController):
    """FA template in double stance: servo the CoM velocity to a takeoff target (Sec. V-B),
    within the actuator limits and the friction cone.

    F_T = m_b g e_z + sigma m_b k_v (v* - rdot): the weight's support and the velocity servo
    scaled by the largest sigma in [0, 1] for which the predicted efforts stay inside
    (1 - effort_margin) of the actuators' region (:mod:`plants.actuators`, the torque-speed
    line included) and every predicted toe force inside the cone of mu_ctrl = (1 -
    friction_margin) mu. Every such row is affine in sigma, so the feasible sigma form an
    interval (:func:`feasible_interval`); a servo that pushes down can be what keeps a toe in
    the cone (more normal force while the pitch input pushes sideways), so the interval need
    not contain 0. If no sigma satisfies every row, the actuators' rows win (the anchoring
    would saturate otherwise). The prediction is the input-decoupled anchoring's on the
    controller's own model: the template force carried by the minimum-norm pitch-neutral
    toe forces (Prop. 2: sum f_j = F_T, sum (a_j - p) x f_j = 0), the pitch input (15)
    u_phi = k_p e + k_d phidot by f = -c_phi u_phi / |c_phi|^2 (14), the efforts
    tau = -A_theta^T f (5) (leg springs and dampers, which the catalog biped has not, are
    not predicted). So the servo asks for as much acceleration as the legs can deliver and
    never for more: a saturation-aware servo, exact while sigma = 1.

    The leap is released when the template velocity is within ``tolerance`` of v*, or when a
    leg reaches ``max_leg_length`` (then the error at release is what the stroke allowed).

    Parameters
    ----------
    target_velocity : (float, float)
        Takeoff velocity v* [m/s] (Fig. 6: (-0.5, 1.75)).
    phi_target : float
        phi* [rad] (level: 0).
    k_v : float
        Velocity servo bandwidth [1/s], > 0.
    tolerance : float
        Release when |rdot - v*| < tolerance [m/s].
    max_leg_length : float
        Release when any stance hip-to-toe distance exceeds this [m].
    flight_length : float
        Leg length held in flight [m].
    pitch_gains : (float, float)
        (k_p, k_d) of the anchoring's pitch loop (15) [N m/rad, N m s/rad], >= 0, for the
        pitch input's share of the efforts.
    effort_margin : float
        Headroom kept on every actuator [-], in [0, 1).
    friction_margin : float
        mu_ctrl = (1 - friction_margin) mu [-], in [0, 1).
    """

    template = "FA"

    def __init__(
        self,
        target_velocity=(-0.5, 1.75),
        phi_target: float = 0.0,
        k_v: float = 25.0,
        tolerance: float = 0.02,
        max_leg_length: float = 0.34,
        flight_length: float = 0.2,
        pitch_gains: tuple[float, float] = (72.0, 4.8),
        effort_margin: float = 0.1,
        friction_margin: float = 0.1,
    ) -> None:
        self.target = check_array("target_velocity", target_velocity, (2,)).copy()
        self.phi_target = check_range("phi_target", phi_target, unit="rad")
        self.k_v = check_range("k_v", k_v, low=0.0, unit="1/s")
        self.tolerance = check_range("tolerance", tolerance, low=0.0, unit="m/s")
        self.max_length = check_range("max_leg_length", max_leg_length, low=0.0, unit="m")
        self.flight_length = check_range("flight_length", flight_length, low=0.0, unit="m")
        gains = check_array("pitch_gains", pitch_gains, (2,))
        self.kp = check_range("kp", gains[0], low=0.0, low_inclusive=True, unit="N m/rad")
        self.kd = check_range("kd", gains[1], low=0.0, low_inclusive=True, unit="N m s/rad")
        self.effort_margin = check_margin("effort_margin", effort_margin)
        self.friction_margin = check_margin("friction_margin", friction_margin)
        self._legs: list[int] = []
        self._compiled = False  # the compiled servo scale, set at touchdown

    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        joints = np.array([[self.flight_length, 0.0]] * model.k)
        return TemplateCommand("flight", self.phi_target, "FA", flight_joints=joints)

    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        """Keep the stance legs' model and the constant rows of the prediction."""
        legs = state.stance_legs
        if len(legs) < 2:
            raise ControllerError(f"FAServo needs double stance; legs in contact: {list(legs)}")
        self._legs = list(legs)
        self._sub = sub = model.restrict(legs)
        k = len(legs)
        mu = (1.0 - self.friction_margin) * model.friction
        self._cone = np.zeros((2 * k, 2 * k))
        for j in range(k):
            self._cone[2 * j, 2 * j : 2 * j + 2] = (1.0, -mu)  # f_x - mu f_z <= 0
            self._cone[2 * j + 1, 2 * j : 2 * j + 2] = (-1.0, -mu)  # -f_x - mu f_z <= 0
        self._cone_bounds = (np.full(2 * k, -math.inf), np.zeros(2 * k))
        self._zero = np.zeros(sub.m)
        self._balance = np.vstack((np.tile(np.eye(2), k), np.zeros(2 * k)))
        self._select = np.eye(3)[:, :2]
        # the compiled servo scale (servo_kernel): fully actuated stance legs with a kernel
        self._compiled = compiled() and sub.kernel_legs is not None and sub.m == sub.n
        limits = np.column_stack((sub.effort_limits, sub.no_load_speeds)).ravel()
        gains = (self.kp, self.kd, self.phi_target, 1.0 - self.effort_margin, mu)
        self._kernel_params = np.array([*gains, *limits])

    def fused_stance(
        self, model: FloatingTorsoModel, state: HybridState, coordinates: str, method: str
    ) -> FusedPart | None:
        """The servo as the fused step's template part
        (:func:`~controllers.templates.servo_kernel.servo_fused_step`), when its compiled
        scale is on and the template coordinates are physical or the exact virtual CoM."""
        sub = self._sub
        if not self._compiled or sub.kernel_legs is None:
            return None
        if coordinates == "virtual" and method != "exact":
            return None
        target = self.target.tolist()
        head = [0.0, 0.0, self.k_v, model.mass, model.gravity, self.tolerance, self.max_length]
        head += [self.phi_target, *target, model.kappa, float(coordinates == "virtual")]
        hips = [leg.hip_offset for leg in sub.legs]
        params = np.concatenate(
            (
                head,
                (self._kernel_params.size,),
                sub._body,
                self._kernel_params,
                np.ravel(hips),
                sub.kernel_legs.ravel(),
            )
        )
        return FusedPart(TEMPLATE_FA_SERVO, params, SERVO_FUSED_KEYS)

    def servo_scale(self, state: HybridState, support: np.ndarray, servo: np.ndarray) -> float:
        """The largest feasible sigma in [0, 1] for F_T = support + sigma servo [N] (class
        docstring), from the stance legs' model kept at :meth:`touchdown`; one call of
        :func:`~controllers.templates.servo_kernel.servo_scale_kernel` when compiled."""
        if self._compiled:
            sub, out = self._sub, np.empty(2)
            toes = state.toes[self._legs]
            servo_scale_kernel(
                sub.kernel_legs, sub._body, state.x, state.xdot, toes, support, servo,
                self._kernel_params, out,
            )  # fmt: skip
            if not out[0]:
                return float(out[1])
        return self.servo_scale_python(state, support, servo)

    def servo_scale_python(
        self, state: HybridState, support: np.ndarray, servo: np.ndarray
    ) -> float:
        """:meth:`servo_scale` in Python (the readable reference of the kernel)."""
        sub, toes = self._sub, state.toes[self._legs]
        sol = sub.solve_stance(state.x, state.xdot, toes, self._zero)
        rel = toes - state.x[:2]
        c = np.column_stack((-rel[:, 1], rel[:, 0])).ravel()  # c_j = J (a_j - p)
        rows = self._balance.copy()  # sum f_j = F, sum c_j . f_j = 0
        rows[2] = c
        split = rows.T @ np.linalg.solve(rows @ rows.T, self._select)  # min-norm toe forces
        u_phi = self.kp * (float(state.x[2]) - self.phi_target) + self.kd * float(state.xdot[2])
        pitch = -c * (u_phi / float(c @ c))
        k = len(self._legs)
        effort = np.zeros((2 * k, 2 * k))  # tau = -A_theta^T f, leg by leg
        for j, jac in enumerate(sol.leg_jacobians):
            effort[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = -jac.T
        effort = effort[sub.actuator_joints]
        speeds = sol.theta_dot[sub.actuator_joints]
        lower, upper = effort_bounds(sub.effort_limits, sub.no_load_speeds, speeds)
        keep = 1.0 - self.effort_margin
        base, part = split @ support + pitch, split @ servo
        lo, hi = feasible_interval(effort @ base, effort @ part, keep * lower, keep * upper)
        lo_c, hi_c = feasible_interval(self._cone @ base, self._cone @ part, *self._cone_bounds)
        if max(lo, lo_c) <= min(hi, hi_c):
            return min(hi, hi_c)
        return max(hi, 0.0)  # no sigma meets every row: the actuators' rows win

    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        if list(state.stance_legs) != self._legs:
            raise ControllerError(
                f"FAServo: stance on legs {list(state.stance_legs)} without its touchdown()"
            )
        m = model.mass
        err = self.target - np.asarray(ts.rdot)
        support = np.array([0.0, m * model.gravity])
        servo = m * self.k_v * err
        sigma = self.servo_scale(state, support, servo)
        force = support + sigma * servo
        lengths = np.linalg.norm(self._sub.hip_to_toe(state.x, state.toes[self._legs]), axis=1)
        release = bool(np.hypot(*err) < self.tolerance or lengths.max() >= self.max_length)
        ref = None
        if reference:
            fn = servo_rollout(
                self.target, self.k_v, self.phi_target, self.tolerance, model.gravity
            )
            ref = TemplateReference(
                np.array([0.0, 0.0, self.phi_target, self.target[0], self.target[1], 0.0]), fn
            )
        return TemplateCommand(
            "servo",
            self.phi_target,
            "FA",
            force=force,
            reference=ref,
            release=release,
            diagnostics={
                "velocity_error": float(np.hypot(*err)),
                "max_leg_length": float(lengths.max()),
                "servo_scale": sigma,
            },
        )


def feasible_interval(
    base: np.ndarray, part: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> tuple[float, float]:
    """(lo, hi): the sigma in [0, 1] with lower <= base + sigma part <= upper row by row form
    the interval [lo, hi] (empty when lo > hi)."""
    lo, hi = 0.0, 1.0
    for b, p, low, up in zip(base.tolist(), part.tolist(), lower.tolist(), upper.tolist()):
        if p > 0.0:
            hi, lo = min(hi, (up - b) / p), max(lo, (low - b) / p)
        elif p < 0.0:
            hi, lo = min(hi, (low - b) / p), max(lo, (up - b) / p)
        elif not low <= b <= up:
            return 1.0, 0.0
    return lo, hi


def check_margin(name: str, value: float) -> float:
    """A margin in [0, 1) [-], or :class:`~controllers.errors.ControllerError` naming it."""
    margin = float(value)
    if not 0.0 <= margin < 1.0:
        raise ControllerError(f"{name} = {value!r} is out of range; allowed: [0, 1)")
    return margin
