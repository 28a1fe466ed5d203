"""Shared machinery of the pointwise-in-time anchoring backends (Sec. III, App. C).

Sign convention (Table 1 calls lambda the ground reaction, but (5) needs the other sign):
lambda is the force the robot exerts on the ground, so (5) reads
A_theta^T lambda = B tau - G_theta; the ground pushes the robot with f = -lambda.
A backend chooses a *commanded* lambda_cmd (stacked, 2k) and applies B tau = A_theta^T lambda_cmd;
the compliance and damping forces of the legs then add lambda_0 = -A_theta^{dagger T}
(G_theta + C theta_dot), i.e. the predicted toe force on the robot is f = f_0 - lambda_cmd
with f_0 the toe force at zero effort.

Pitch-steadying law (15) with grad zeta := e (literally grad zeta = 2e for
zeta = e^2, but (18), footnote 4 and Lemma 2 need e):
u_phi = k_p e + k_d phidot + c_phi^T f_0, which with i_b phiddot = c_phi^T f = c_phi^T f_0 -
c_phi^T lambda_cmd and c_phi^T lambda_cmd = u_phi gives the closed loop (17):
i_b phiddot = -k_p e - k_d phidot. (Here c_phi^T A_theta^{dagger T} G_theta of (15) is
c_phi^T f_0, extended by the damping force, which the paper's model has not.)

Actuator limits (the controller's own model's ``effort_limits`` and torque-speed lines,
:mod:`plants.actuators`): every pointwise law here is a sum of two effort vectors, the
template's tau_T (the efforts of v~, which carry the template force F_T and with it the body's
weight) and the pitch input's tau_phi (the efforts of c_phi^dagger u_phi (14) or of (42)).
When tau_T + tau_phi leaves the available region, :func:`saturate` keeps the template's part
and scales the pitch input by the largest r in [0, 1] that fits; only if tau_T alone does not
fit it scales tau_T by the largest s in [0, 1] and drops the pitch input. Why this priority:
the template force holds the body up and is what keeps the toe loaded (a unilateral contact
lifts off or slips as soon as the normal force goes), and with Prop. 1 the virtual CoM (13)
and the physical CoM's radial motion do not feel u_phi at all, so scaling u_phi leaves the
template's dynamics exact and only slows the pitch loop (17) (a saturated PD on the pitch's
double integrator, which still converges); scaling the whole vector instead would cut the
support force whenever the pitch asks for too much, and keeping the pitch moment first would
drop the body on a leg whose hip cannot deliver it. The region is (1 - SATURATION_BACKOFF)
times the plant's, so round-off in the plant's own evaluation never clips a saturated command.
A saturated step reports status INFEASIBLE (the law as written cannot be realized), what was
done in ``fallback``, and in ``extras`` the number of actuators the law exceeded
(``saturated``) and the two scales (``template_scale`` s, ``pitch_scale`` r); ``u_phi`` and
``u_T`` are the applied ones.
"""

from __future__ import annotations

import math
import time
from abc import abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from controllers.anchoring import kernels
from controllers.errors import ControllerError, UnsupportedPairing, check_option_bool
from controllers.interface import (
    BACKEND_POINTWISE,
    AnchoringBackend,
    AnchoringTask,
    ControlResult,
    FusedPart,
    Status,
    TemplateCommand,
)
from controllers.tolerances import BASIS_RANK_RTOL, PASSIVE_EFFORT_RTOL, SATURATION_BACKOFF
from plants import FloatingTorsoModel, HybridState, SingularConfiguration, effort_bounds
from plants.kernels import compiled
from plants.model import C_PHI_MIN_SQ

__all__ = [
    "PointwiseBackend",
    "PointwiseOptions",
    "Saturation",
    "SingleLeg",
    "StanceGeometry",
    "saturate",
]

#: ``extras`` of a step within the limits (module docstring).
UNSATURATED = MappingProxyType({"saturated": 0.0, "template_scale": 1.0, "pitch_scale": 1.0})
#: The stack's diagnostics of a step without a solver.
NO_SOLVER = MappingProxyType({"build_time_s": 0.0, "solve_time_s": 0.0, "iterations": 0.0})


class Saturation(NamedTuple):
    """The efforts :func:`saturate` keeps.

    Attributes
    ----------
    tau : list of float
        s tau_T + r tau_phi, inside the bounds [N or N m].
    template_scale, pitch_scale : float
        s and r in [0, 1].
    exceeded : int
        Actuators whose unsaturated effort tau_T + tau_phi was outside its bounds.
    """

    tau: list[float]
    template_scale: float
    pitch_scale: float
    exceeded: int


def _largest_scale(base: Sequence[float], part: Sequence[float], lower, upper) -> float:
    """Largest r in [0, 1] with lower <= base + r part <= upper (``base`` inside them)."""
    r = 1.0
    for b, p, lo, hi in zip(base, part, lower, upper):
        if p > 0.0 and b + p > hi:
            r = min(r, (hi - b) / p)
        elif p < 0.0 and b + p < lo:
            r = min(r, (lo - b) / p)
    return max(r, 0.0)


def saturate(
    template: Sequence[float],
    pitch: Sequence[float],
    lower: Sequence[float],
    upper: Sequence[float],
) -> Saturation:
    """Template first, then as much of the pitch input as fits (module docstring).

    Parameters
    ----------
    template, pitch : sequence of float
        tau_T and tau_phi per actuator [N or N m].
    lower, upper : sequence of float
        Available efforts per actuator, lower <= 0 <= upper.
    """
    total = [t + p for t, p in zip(template, pitch)]
    exceeded = sum(1 for v, lo, hi in zip(total, lower, upper) if not lo <= v <= hi)
    if not exceeded:
        return Saturation(total, 1.0, 1.0, 0)
    if all(lo <= t <= hi for t, lo, hi in zip(template, lower, upper)):
        s, r = 1.0, _largest_scale(template, pitch, lower, upper)
    else:
        s, r = _largest_scale([0.0] * len(template), template, lower, upper), 0.0
    tau = [
        min(max(s * t + r * p, lo), hi)  # the clip only removes round-off
        for t, p, lo, hi in zip(template, pitch, lower, upper)
    ]
    return Saturation(tau, s, r, exceeded)


@dataclass(frozen=True)
class PointwiseOptions:
    """Options every pointwise backend has.

    Attributes
    ----------
    compliance_cancellation : bool
        Include the c_phi^T A_theta^{dagger T} G_theta term of (15) [-] (cancels the pitch
        moment of the leg springs and dampers).
    """

    compliance_cancellation: bool = True

    def __post_init__(self) -> None:
        check_option_bool("compliance_cancellation", self.compliance_cancellation)


def check_c_phi(c_sq: float) -> None:
    """Raise :class:`plants.SingularConfiguration` when |c_phi|^2 [m^2] is below the plant's
    C_PHI_MIN_SQ: every toe at the CoM, (14) undefined (footnote 5)."""
    if c_sq < C_PHI_MIN_SQ:
        raise SingularConfiguration(
            f"|c_phi|^2 = {c_sq:.3g} m^2: the toes coincide with the CoM; "
            f"allowed: > {C_PHI_MIN_SQ:g} m^2 (footnote 5)"
        )


class StanceGeometry(NamedTuple):
    """Per-step quantities of the stance legs, from the controller's model.

    Attributes
    ----------
    jacobians : ndarray, shape (k, 2, 2)
        World-frame leg Jacobians R D g_j (blocks of A_theta).
    passive : ndarray, shape (k, 2)
        Toe forces at zero effort f_0 = A_theta^{dagger T} (G_theta + C theta_dot) [N].
    c : ndarray, shape (2k,)
        Pitch affordance vector c_phi (10).
    c_sq : float
        |c_phi|^2 [m^2].
    radial : ndarray, shape (2,)
        Unit vector from the toe centroid to the CoM (the CFA force direction, (22)).
    bounds : (list of float, list of float)
        Available efforts (lower, upper) of the stance actuators at this state, from the
        own model's limits (:meth:`PointwiseBackend.bounds`) [N or N m].
    """

    jacobians: np.ndarray
    passive: np.ndarray
    c: np.ndarray
    c_sq: float
    radial: np.ndarray
    bounds: tuple[list[float], list[float]] = ([], [])


class SingleLeg(NamedTuple):
    """Scalar geometry of one stance leg: a - p [m], |c_phi|^2, world Jacobian R D g, pitch."""

    rx: float
    rz: float
    c_sq: float
    a00: float
    a01: float
    a10: float
    a11: float
    phi: float
    phidot: float


class PointwiseBackend(AnchoringBackend):
    """Base of ``decoupled``, ``feedback_linearizing`` and ``traction_qp``.

    Parameters
    ----------
    options : PointwiseOptions (or a subclass), optional
        The backend's ``Options``; its defaults if None. The pitch gains k_p [N m/rad] and
        k_d [N m s/rad] of (15) come with every stance's :class:`AnchoringTask`.
    """

    options: PointwiseOptions
    #: The law's code in :func:`controllers.anchoring.kernels.pointwise_kernel` (None: no
    #: compiled path).
    kernel_law: int | None = None

    def __init__(self, options: PointwiseOptions | None = None) -> None:
        super().__init__(options)
        self.legs: tuple[int, ...] = ()
        self.kp = self.kd = math.nan
        self._ready = False
        self.compiled = False

    # ------------------------------------------------------------------ lifecycle
    def reset(self, model: FloatingTorsoModel, task: AnchoringTask) -> None:
        legs = task.legs
        self.kp, self.kd = task.pitch_gains
        self.full_model = model
        self.model: FloatingTorsoModel = model.restrict(legs)
        self._ready = True
        self.legs = legs
        self.actuators = model.actuator_slice(legs)
        self.actuated = self.model.actuator_joints
        self.passive = np.setdiff1d(np.arange(self.model.n), self.actuated)
        self.fully_actuated = self.passive.size == 0
        self.has_passive_forces = self.model.has_passive_forces
        self._zero = np.zeros(self.model.m)
        self._no_force = np.zeros((len(legs), 2))
        self._leg_slice = slice(legs[0], legs[0] + 1) if len(legs) == 1 else list(legs)
        # scalar fast path: one stance leg, no spring or damping (the 1 kHz budget case);
        # the general numpy path is the reference (tests compare the two)
        self.fast = len(legs) == 1 and not self.has_passive_forces
        self._single_model = model.m == self.model.m
        # the own model's actuator region (module docstring): constant without a finite
        # torque-speed line, else evaluated from the joint speeds every step
        self._peaks = self.model.effort_limits
        self._no_load = self.model.no_load_speeds
        self.speed_limited = bool(np.any(np.isfinite(self._peaks) & np.isfinite(self._no_load)))
        scale = 1.0 - SATURATION_BACKOFF
        self._flat = ((-scale * self._peaks).tolist(), (scale * self._peaks).tolist())
        self._setup_kernel()

    def _setup_kernel(self) -> None:
        """Arguments of the compiled step (:mod:`controllers.anchoring.kernels`) when the
        switch (:func:`plants.kernels.compiled`), the law and the stance's structure allow."""
        model, k = self.model, len(self.legs)
        self.compiled = (
            compiled()
            and self.kernel_law is not None
            and model.kernel_legs is not None
            and kernels.kernel_structure(k, model.m)
        )
        if not self.compiled:
            return
        self._kernel_params = kernels.kernel_parameters(
            self.kernel_law,  # type: ignore[arg-type]
            (model.mass, model.inertia, model.gravity),
            (self.kp, self.kd, self.options.compliance_cancellation),
            self.actuated,
            self.passive,
            self._peaks,
            self._no_load,
        )
        self._toes_shape = (k, 2)
        self._out_size = kernels.OUT_HEAD + model.m + 4 * k

    def fused_anchoring(self) -> FusedPart | None:
        """The law as the fused step's backend part
        (:func:`~controllers.anchoring.kernels.pointwise_fused_step`) when its kernel is on."""
        legs = self.model.kernel_legs
        if not self.compiled or legs is None:
            return None
        params = kernels.fused_parameters(self._kernel_params, legs, self.actuator_indices())
        return FusedPart(BACKEND_POINTWISE, params, kernels.POINTWISE_FUSED_KEYS, NO_SOLVER)

    def actuator_indices(self) -> np.ndarray:
        """Indices of the stance actuators in the whole model's efforts."""
        return np.arange(self.full_model.m)[self.actuators]

    def single_leg(self, state: HybridState) -> SingleLeg:
        """Scalar geometry of the one stance leg (fast path; inputs validated here)."""
        j = self.legs[0]
        px, pz, phi = state.x.tolist()
        vx, vz, w = state.xdot.tolist()
        ax, az = state.toes[j].tolist()
        if not math.isfinite(px + pz + phi + vx + vz + w + ax + az):
            self.model._check_stance_inputs(state.x, state.xdot, state.toes[j : j + 1], self._zero)
        rx, rz = ax - px, az - pz  # a - p
        c, s = math.cos(phi), math.sin(phi)
        leg = self.model.legs[0]
        kin = leg.kinematics
        t0, t1 = kin.inverse_xy(
            c * rx + s * rz - leg.hip_offset[0], -s * rx + c * rz - leg.hip_offset[1]
        )
        kin.check_regular(t0, t1, leg=j)
        d00, d01, d10, d11 = kin.jacobian_entries(t0, t1)
        c_sq = rx * rx + rz * rz
        check_c_phi(c_sq)
        return SingleLeg(
            rx,
            rz,
            c_sq,
            c * d00 - s * d10,
            c * d01 - s * d11,
            s * d00 + c * d10,
            s * d01 + c * d11,
            phi,
            w,
        )

    def single_template_input(
        self, command: TemplateCommand, leg: SingleLeg
    ) -> tuple[float, float]:
        """v~ for one leg: -(F_T . e) e along e = (p - a)/|p - a| if both joints act, else 0."""
        if not self.fully_actuated:
            return 0.0, 0.0  # one actuator: Prop. 1 spends it on the pitch (UA)
        rho = math.sqrt(leg.c_sq)
        ex, ez = -leg.rx / rho, -leg.rz / rho
        fx, fz = self.template_force(command).tolist()
        fr = fx * ex + fz * ez
        return -fr * ex, -fr * ez

    def single_pitch_input(self, command: TemplateCommand, leg: SingleLeg) -> float:
        """u_phi of (15) (no compliance term on the fast path: G_theta = 0)."""
        phi_t = command.phi_target
        if not math.isfinite(phi_t):
            raise ControllerError(f"phi_target = {phi_t} is not finite; allowed: a finite angle")
        return self.kp * (leg.phi - phi_t) + self.kd * leg.phidot

    def single_efforts(self, g0: float, g1: float, why: str) -> np.ndarray:
        """Actuator efforts of one leg from its two generalized joint forces."""
        gen = np.array([g0, g1])
        return self.efforts(gen, why) if self.passive.size else gen

    def bounds(self, state: HybridState) -> tuple[list[float], list[float]]:
        """The own model's available efforts of the stance actuators at ``state`` (module
        docstring; the joint speeds from (2) only when a torque-speed line is finite)."""
        if not self.speed_limited:
            return self._flat
        legs = list(self.legs)
        speeds = self.model.joint_velocities(state.x, state.xdot, state.toes[legs])
        return self._speed_bounds(speeds[self.actuated])

    def single_bounds(self, state: HybridState, leg: SingleLeg) -> tuple[list[float], list[float]]:
        """:meth:`bounds` for one leg, the joint speeds from (2) in scalars:
        R Dg theta_dot = -(pdot + phidot J (a - p))."""
        if not self.speed_limited:
            return self._flat
        vx, vz, w = state.xdot.tolist()
        ux, uz = w * leg.rz - vx, -(vz + w * leg.rx)
        det = leg.a00 * leg.a11 - leg.a01 * leg.a10
        speeds = np.array(
            ((leg.a11 * ux - leg.a01 * uz) / det, (leg.a00 * uz - leg.a10 * ux) / det)
        )
        return self._speed_bounds(speeds[self.actuated])

    def _speed_bounds(self, speeds: np.ndarray) -> tuple[list[float], list[float]]:
        lower, upper = effort_bounds(self._peaks, self._no_load, speeds)
        scale = 1.0 - SATURATION_BACKOFF
        return (scale * lower).tolist(), (scale * upper).tolist()

    def saturation_report(self, sat: Saturation) -> tuple[Status, str, MappingProxyType]:
        """(status, fallback, extras) of a step (module docstring)."""
        if not sat.exceeded:
            return Status.OK, "", UNSATURATED
        what = (
            f"pitch input scaled by {sat.pitch_scale:.3g}, template force kept"
            if sat.template_scale == 1.0
            else f"template force scaled by {sat.template_scale:.3g}, no pitch input"
        )
        extras = {
            "saturated": float(sat.exceeded),
            "template_scale": sat.template_scale,
            "pitch_scale": sat.pitch_scale,
        }
        fallback = f"{sat.exceeded} actuator(s) over their limits: {what}"
        return Status.INFEASIBLE, fallback, MappingProxyType(extras)

    def single_result(
        self,
        start: float,
        tau: np.ndarray,
        u_phi: float,
        v: tuple[float, float],
        lam: tuple[float, float],
        **kwargs,
    ) -> ControlResult:
        """The result of a one-leg step with efforts ``tau`` and commanded lambda ``lam``
        (keyword fields of :class:`ControlResult` in ``kwargs``)."""
        tau = tau if self._single_model else self.full_tau(tau)
        u_t = np.array(v)
        forces = np.array(((-lam[0], -lam[1]),))
        if kwargs:
            return ControlResult(
                tau=tau,
                u_phi=u_phi,
                u_T=u_t,
                toe_forces=forces,
                total_time_s=time.perf_counter() - start,
                **kwargs,
            )
        # positional: the pointwise 1 kHz path (a NamedTuple built from keywords is slower)
        return ControlResult(
            tau, Status.OK, 0.0, 0.0, time.perf_counter() - start, u_phi, u_t, forces
        )

    def single_saturated_result(
        self,
        start: float,
        sat: Saturation,
        u_phi: float,
        v: tuple[float, float],
        lam_pitch: tuple[float, float],
    ) -> ControlResult:
        """The result of a one-leg step: ``u_phi``, the template input ``v`` (its commanded
        lambda) and the pitch input's commanded lambda, scaled as ``sat`` says."""
        tau = np.array(sat.tau)
        tau = tau if self._single_model else self.full_tau(tau)
        s, r = sat.template_scale, sat.pitch_scale
        u_t = np.array((s * v[0], s * v[1]))
        forces = np.array(
            (
                (
                    -(s * v[0] + r * lam_pitch[0]),
                    -(s * v[1] + r * lam_pitch[1]),
                ),
            )
        )
        status, fallback, extras = self.saturation_report(sat)
        # positional: the pointwise 1 kHz path (a NamedTuple built from keywords is slower)
        return ControlResult(
            tau,
            status,
            0.0,
            0.0,
            time.perf_counter() - start,
            r * u_phi,
            u_t,
            forces,
            None,
            0,
            fallback,
            extras,
        )

    # ------------------------------------------------------------------ shared pieces
    def geometry(self, state: HybridState) -> StanceGeometry:
        """Leg Jacobians, passive toe forces and the pitch affordance, from the own model."""
        model = self.model
        toes = state.toes[self._leg_slice]
        if self.has_passive_forces:
            sol = model.solve_stance(state.x, state.xdot, toes, self._zero)
            jac, passive = sol.leg_jacobians, sol.toe_forces
        else:
            model._check_stance_inputs(state.x, state.xdot, toes, self._zero)
            jac, passive = model.leg_jacobians(state.x, toes), self._no_force
        px, pz = state.x[:2].tolist()
        if len(self.legs) == 1:
            ax, az = toes[0].tolist()
            rx, rz = ax - px, az - pz  # a - p
            c = np.array([-rz, rx])
            c_sq = rx * rx + rz * rz
            dx, dz = -rx, -rz
        else:
            rel = toes - state.x[:2]
            c = np.column_stack((-rel[:, 1], rel[:, 0])).ravel()  # J (a_j - p)
            c_sq = float(c @ c)
            dx, dz = (-rel.sum(axis=0) / len(self.legs)).tolist()  # p - abar
        check_c_phi(c_sq)
        norm = math.hypot(dx, dz)
        radial = np.array([dx / norm, dz / norm])
        return StanceGeometry(jac, passive, c, c_sq, radial, self.bounds(state))

    def pitch_input(
        self, state: HybridState, command: TemplateCommand, geo: StanceGeometry
    ) -> float:
        """u_phi of (15) with grad zeta := e = phi - phi*."""
        phi_t = command.phi_target
        if not math.isfinite(phi_t):
            raise ControllerError(f"phi_target = {phi_t} is not finite; allowed: a finite angle")
        e = float(state.x[2]) - phi_t
        u = self.kp * e + self.kd * float(state.xdot[2])
        if self.options.compliance_cancellation:
            u += float(geo.c @ geo.passive.ravel())
        return u

    def template_force(self, command: TemplateCommand) -> np.ndarray:
        """The command's template force F_T, checked finite (a NaN never reaches the torques)."""
        force = np.asarray(command.force, dtype=float)
        if force.shape != (2,) or not all(map(math.isfinite, force.tolist())):
            raise ControllerError(
                f"force = {force.tolist()} N is not a finite planar force; allowed: 2 finite values"
            )
        return force

    def template_input(self, command: TemplateCommand, geo: StanceGeometry) -> np.ndarray:
        """v~ = E_T u_T (stacked, 2k): -I_bar v~ is the least-squares F_T with c_phi . v~ = 0.

        The minimum-norm solution inside the forces the actuators can reach; the free
        internal (squeezing) direction of two toes gets zero.
        """
        force = self.template_force(command)
        k = len(self.legs)
        if k == 1 and self.fully_actuated:
            # CFA: the only pitch-neutral toe force is along p - a (22)
            return -float(force @ geo.radial) * geo.radial
        basis = self._template_basis(geo)
        if basis.shape[1] == 0:
            return np.zeros(2 * k)
        i_bar = np.tile(np.eye(2), (1, k))
        z = -np.linalg.pinv(i_bar @ basis) @ force
        return basis @ z

    def _template_basis(self, geo: StanceGeometry) -> np.ndarray:
        """Orthonormal basis of F /\\ c_phi^perp, F = Im(A_theta^{dagger T} B) (Prop. 2)."""
        n = 2 * len(self.legs)
        if self.fully_actuated:
            reach = np.eye(n)
        else:
            blocks = [np.linalg.inv(a).T for a in geo.jacobians]  # R Dg^{-T}
            a_dag_t = np.zeros((n, n))
            for j, b in enumerate(blocks):
                a_dag_t[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = b
            reach = a_dag_t[:, self.actuated]
        c_hat = geo.c / math.sqrt(geo.c_sq)
        proj = reach - np.outer(c_hat, c_hat @ reach)
        u, s, _ = np.linalg.svd(proj, full_matrices=False)
        return u[:, s > BASIS_RANK_RTOL * max(1.0, s[0] if s.size else 1.0)]

    def joint_forces(self, geo: StanceGeometry, lam: np.ndarray) -> np.ndarray:
        """B tau = A_theta^T lambda_cmd, stacked over the stance legs' joints, shape (n,)."""
        out = np.empty(2 * len(self.legs))
        for j, a in enumerate(geo.jacobians):
            out[2 * j : 2 * j + 2] = a.T @ lam[2 * j : 2 * j + 2]
        return out

    def efforts(self, gen: np.ndarray, why: str) -> np.ndarray:
        """Actuator efforts from generalized joint forces; refuse what passive joints must carry."""
        if self.passive.size:
            bad = np.abs(gen[self.passive])
            if bad.max() > PASSIVE_EFFORT_RTOL * (1.0 + np.abs(gen).max()):
                raise UnsupportedPairing(
                    f"{self.name}: {why} needs {gen[self.passive].tolist()} on unactuated "
                    f"joints {self.passive.tolist()} of the stance legs; allowed: 0"
                )
        return gen[self.actuated]

    def full_tau(self, tau_stance: np.ndarray) -> np.ndarray:
        """Efforts for the whole model: zeros on legs in flight."""
        tau = np.zeros(self.full_model.m)
        tau[self.actuators] = tau_stance
        return tau

    def result(
        self,
        start: float,
        geo: StanceGeometry,
        lam: np.ndarray,
        tau_stance: np.ndarray,
        u_phi: float,
        v: np.ndarray,
        **kwargs,
    ) -> ControlResult:
        """The result of a general step with efforts ``tau_stance`` and commanded lambda
        ``lam`` (keyword fields of :class:`ControlResult` in ``kwargs``)."""
        forces = geo.passive - lam.reshape(-1, 2)
        return ControlResult(
            tau=self.full_tau(tau_stance),
            u_phi=u_phi,
            u_T=v,
            toe_forces=forces,
            total_time_s=time.perf_counter() - start,
            **kwargs,
        )

    def saturated_result(
        self,
        start: float,
        geo: StanceGeometry,
        sat: Saturation,
        u_phi: float,
        v: np.ndarray,
        lam_pitch: np.ndarray,
    ) -> ControlResult:
        """The result of a general step: ``u_phi``, the template input ``v`` (its commanded
        lambda) and the pitch input's commanded lambda, scaled as ``sat`` says."""
        s, r = sat.template_scale, sat.pitch_scale
        lam = s * v + r * lam_pitch
        status, fallback, extras = self.saturation_report(sat)
        return ControlResult(
            tau=self.full_tau(np.array(sat.tau)),
            status=status,
            u_phi=r * u_phi,
            u_T=s * v,
            toe_forces=geo.passive - lam.reshape(-1, 2),
            total_time_s=time.perf_counter() - start,
            fallback=fallback,
            extras=extras,
        )

    # ------------------------------------------------------------------ one control step
    def compute(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        """The pitch input (15) and the backend's anchoring of the template force: the scalar
        one-leg path when :attr:`fast`, else the general path."""
        start = time.perf_counter()
        self._check_ready()
        if self.compiled:
            res = self._compute_compiled(start, state, command)
            if res is not None:
                return res
        if self.fast:
            return self._compute_single(start, state, command)
        geo = self.geometry(state)
        return self._compute_general(start, command, geo, self.pitch_input(state, command, geo))

    def _compute_compiled(
        self, start: float, state: HybridState, command: TemplateCommand
    ) -> ControlResult | None:
        """The step in one call of :func:`~controllers.anchoring.kernels.pointwise_kernel`;
        None when the inputs or the state need the reference path (it validates, raises or
        handles the case)."""
        x, xdot, force = state.x, state.xdot, command.force
        toes = state.toes[self._leg_slice]
        if not (
            type(force) is np.ndarray
            and force.dtype == np.float64
            and force.shape == (2,)
            and x.shape == (3,)
            and xdot.shape == (3,)
            and toes.shape == self._toes_shape
            and toes.dtype == np.float64
        ):
            return None
        if not force.flags.writeable:  # a frozen default: numba types it apart (a 2nd compile)
            force = force.copy()
        out = np.empty(self._out_size)
        kernel: Callable[..., None] = kernels.pointwise_kernel
        kernel(
            self._kernel_params,
            self.model.kernel_legs,
            x,
            xdot,
            toes,
            force,
            command.phi_target,
            out,
        )
        status, u_phi, s, r, exceeded = out[:5].tolist()
        if status:
            return None
        m, head = self.model.m, kernels.OUT_HEAD
        stance_tau = out[head : head + m]
        tau = stance_tau if self._single_model else self.full_tau(stance_tau)
        u_t = out[head + m : head + m + 2 * len(self.legs)]
        forces = out[head + m + 2 * len(self.legs) :].reshape(-1, 2)
        if not exceeded:
            return ControlResult(
                tau, Status.OK, 0.0, 0.0, time.perf_counter() - start, u_phi, u_t, forces,
                None, 0, "", UNSATURATED,
            )  # fmt: skip
        sat = Saturation(stance_tau.tolist(), s, r, int(exceeded))
        status_, fallback, extras = self.saturation_report(sat)
        return ControlResult(
            tau, status_, 0.0, 0.0, time.perf_counter() - start, u_phi, u_t, forces,
            None, 0, fallback, extras,
        )  # fmt: skip

    @abstractmethod
    def _compute_general(
        self, start: float, command: TemplateCommand, geo: StanceGeometry, u_phi: float
    ) -> ControlResult:
        """The backend's anchoring for any number of legs (the readable reference path)."""

    @abstractmethod
    def _compute_single(
        self, start: float, state: HybridState, command: TemplateCommand
    ) -> ControlResult:
        """The same for one leg in scalars (tested equal to :meth:`_compute_general`)."""

    def _check_ready(self) -> None:
        if not self._ready:
            raise ControllerError(f"{self.name}: compute() called before reset()")
