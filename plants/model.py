"""The Assumption-1 floating-torso model: a massive planar torso on k massless legs (Sec. II).

Conventions (stated once here, checked in ``tests/test_model.py``):

* World frame (x, z), z up, gravity -g e_z; angles counter-clockwise;
  R(phi) = [[c, -s], [s, c]], J = [[0, -1], [1, 0]] so dR/dphi = J R.
* Body configuration x = (p_x, p_z, phi) [m, m, rad]; body velocity xdot.
* Toes ``toes`` are world-frame positions a_j, shape (k, 2) [m].
* theta stacks the legs' joint coordinates, leg after leg (n = 2k entries).
* tau has one entry per *actuator* (m of them), ordered like the joints they drive: per leg
  the shank (or first joint) then the hip (or second joint). B (n x m) places them in theta.
* lambda in (5) is the force the robot exerts on the ground (docs/errata.md E2).
  Everything public here reports ``toe_forces`` = -lambda, the force the ground exerts on
  the robot, so (5) reads M_x xddot + G_x = A_x^T f and A_theta^T f = G_theta - B tau.
* The potential gamma (4) is gravity m_b g p_z plus, per leg, a radial spring
  k_j (|g_j| - rho0_j)^2 / 2 on the hip-to-toe distance (24). Joint damping adds the
  non-potential generalized force C_j theta_dot_j to G_theta in the top row of (5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from common.errors import ParameterError, check_array, check_range
from plants import kernels
from plants.errors import SingularConfiguration
from plants.kinematics import LegKinematics

__all__ = ["FloatingTorsoModel", "J", "Leg", "StanceSolution", "place_toe", "rotation"]

#: The 90-degree rotation of (3): J v = (-v_z, v_x).
J = np.array([[0.0, -1.0], [1.0, 0.0]])

#: Below this |c_phi|^2 [m^2] the toes coincide with the CoM and (14) is undefined.
C_PHI_MIN_SQ = 1e-12


def rotation(phi: float) -> np.ndarray:
    """R(phi) = [[cos, -sin], [sin, cos]], body to world."""
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class Leg:
    """One massless leg.

    Parameters
    ----------
    kinematics : LegKinematics
        The leg's forward map g_j(theta_j) (e.g. the RP leg (20)).
    hip_offset : tuple of float
        d_j, CoM-to-hip vector in the body frame [m].
    actuated : tuple of bool
        Which of the two joints has an actuator (defines the leg's columns of B).
    stiffness : float
        Radial spring stiffness k_j [N/m] on the hip-to-toe distance; 0 for none.
    rest_length : float
        Spring rest length rho0_j [m]; also the nominal leg length.
    damping : tuple of float
        Viscous joint damping per joint [N s/m or N m s/rad].
    effort_limit : tuple of float
        Peak effort of each joint's actuator, tau_max [N or N m], > 0 (``inf``: unlimited);
        read only for actuated joints (:mod:`plants.actuators`).
    no_load_speed : tuple of float
        No-load speed qdot_0 of each joint's torque-speed line [m/s or rad/s], > 0
        (``inf``: a flat limit).
    """

    kinematics: LegKinematics
    hip_offset: tuple[float, float] = (0.0, 0.0)
    actuated: tuple[bool, bool] = (True, True)
    stiffness: float = 0.0
    rest_length: float = 0.3
    damping: tuple[float, float] = (0.0, 0.0)
    effort_limit: tuple[float, float] = (math.inf, math.inf)
    no_load_speed: tuple[float, float] = (math.inf, math.inf)

    def __post_init__(self) -> None:
        if not isinstance(self.kinematics, LegKinematics):
            raise ParameterError(
                f"kinematics = {self.kinematics!r} is not a plants.LegKinematics instance"
            )
        if self.kinematics.n_joints != 2:
            raise ParameterError(
                f"kinematics has {self.kinematics.n_joints} joints; allowed: 2 "
                "(a redundant massless leg has an indeterminate self-motion)"
            )
        d = check_array("hip_offset", self.hip_offset, (2,))
        object.__setattr__(self, "hip_offset", (float(d[0]), float(d[1])))
        if len(self.actuated) != 2:
            raise ParameterError(
                f"actuated = {self.actuated!r} must have 2 entries (one per joint)"
            )
        object.__setattr__(self, "actuated", tuple(bool(a) for a in self.actuated))
        check_range("leg_stiffness", self.stiffness, low=0.0, low_inclusive=True, unit="N/m")
        check_range("leg_rest_length", self.rest_length, low=0.0, unit="m")
        c = check_array("joint_damping", self.damping, (2,))
        if np.any(c < 0):
            raise ParameterError(f"joint_damping = {c.tolist()} is out of range; allowed: >= 0")
        object.__setattr__(self, "damping", (float(c[0]), float(c[1])))
        for name in ("effort_limit", "no_load_speed"):
            values = getattr(self, name)
            if len(values) != 2 or any(
                not isinstance(v, int | float) or isinstance(v, bool) or math.isnan(v) or v <= 0
                for v in values
            ):
                raise ParameterError(
                    f"{name} = {values!r} is out of range; allowed: 2 values > 0 (inf: none)"
                )
            object.__setattr__(self, name, (float(values[0]), float(values[1])))


class StanceSolution(NamedTuple):
    """Everything (5)/(11) determine at one stance state, in one pass.

    Attributes
    ----------
    theta : ndarray, shape (n,)
        Joint coordinates from inverse kinematics of (1).
    theta_dot : ndarray, shape (n,)
        Joint velocities keeping the toes fixed (from (2) with da/dt = 0).
    toe_forces : ndarray, shape (k, 2)
        Force the ground exerts on the robot at each toe [N] (= -lambda_j).
    xddot : ndarray, shape (3,)
        Body acceleration (11) [m/s^2, m/s^2, rad/s^2].
    leg_jacobians : ndarray, shape (k, 2, 2)
        World-frame leg Jacobians R(phi) D g_j, the diagonal blocks of A_theta (3).
    """

    theta: np.ndarray
    theta_dot: np.ndarray
    toe_forces: np.ndarray
    xddot: np.ndarray
    leg_jacobians: np.ndarray


@dataclass(frozen=True)
class FloatingTorsoModel:
    """Planar floating torso with massless legs (Assumption 1) and every Table 1 quantity.

    The model is a stateless description: every method takes the state explicitly. Methods
    taking ``toes`` assume every leg is in (sticking) contact; use :meth:`restrict` for a
    subset of legs.

    Parameters
    ----------
    mass : float
        Torso mass m_b [kg], > 0.
    inertia : float
        Torso rotational inertia i_b about the CoM [kg m^2], > 0.
    legs : tuple of Leg
        The k legs.
    gravity : float
        Gravitational acceleration g [m/s^2], >= 0.
    friction : float
        Coulomb friction coefficient mu [-], >= 0 (used by guards and controllers).
    name : str
        Label for reports.
    """

    mass: float
    inertia: float
    legs: tuple[Leg, ...]
    gravity: float = 9.81
    friction: float = 1.0
    name: str = "floating torso"
    _actuator_joints: np.ndarray = field(init=False, repr=False, compare=False)
    _actuator_of_joint: tuple[tuple[int, int], ...] = field(init=False, repr=False, compare=False)
    _effort_peaks: np.ndarray = field(init=False, repr=False, compare=False)
    _no_load_speeds: np.ndarray = field(init=False, repr=False, compare=False)
    _kernel_legs: np.ndarray | None = field(init=False, repr=False, compare=False)
    _body: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_range("mass", self.mass, low=0.0, unit="kg")
        check_range("inertia", self.inertia, low=0.0, unit="kg m^2")
        check_range("gravity", self.gravity, low=0.0, low_inclusive=True, unit="m/s^2")
        check_range("friction", self.friction, low=0.0, low_inclusive=True)
        legs = tuple(self.legs)
        if not legs or not all(isinstance(leg, Leg) for leg in legs):
            raise ParameterError(f"legs = {self.legs!r}; allowed: a non-empty sequence of Leg")
        object.__setattr__(self, "legs", legs)
        idx = [2 * j + i for j, leg in enumerate(legs) for i in range(2) if leg.actuated[i]]
        object.__setattr__(self, "_actuator_joints", np.array(idx, dtype=int))
        # per leg, the actuator index driving each joint (-1: passive), for the hot path
        of_joint = [
            tuple(idx.index(2 * j + i) if 2 * j + i in idx else -1 for i in range(2))
            for j in range(len(legs))
        ]
        object.__setattr__(self, "_actuator_of_joint", tuple(of_joint))
        peaks = [legs[i // 2].effort_limit[i % 2] for i in idx]
        speeds = [legs[i // 2].no_load_speed[i % 2] for i in idx]
        object.__setattr__(self, "_effort_peaks", np.array(peaks, dtype=float))
        object.__setattr__(self, "_no_load_speeds", np.array(speeds, dtype=float))
        object.__setattr__(self, "_kernel_legs", kernels.leg_table(legs, of_joint))
        object.__setattr__(self, "_body", np.array([self.mass, self.inertia, self.gravity]))

    # ------------------------------------------------------------------ sizes and constants
    @property
    def k(self) -> int:
        """Number of legs (contacts when all are in stance)."""
        return len(self.legs)

    @property
    def n(self) -> int:
        """Number of joints (2 per leg)."""
        return 2 * self.k

    @property
    def m(self) -> int:
        """Number of actuators."""
        return len(self._actuator_joints)

    @property
    def kappa(self) -> float:
        """kappa = i_b / m_b [m^2], the squared radius of gyration (Lemma 2)."""
        return self.inertia / self.mass

    @property
    def actuator_joints(self) -> np.ndarray:
        """Index into theta of the joint each actuator drives, shape (m,)."""
        return self._actuator_joints.copy()

    @property
    def effort_limits(self) -> np.ndarray:
        """Peak effort of each actuator, tau_max [N or N m], shape (m,) (inf: unlimited)."""
        return self._effort_peaks.copy()

    @property
    def no_load_speeds(self) -> np.ndarray:
        """No-load speed of each actuator's torque-speed line [m/s or rad/s], shape (m,)."""
        return self._no_load_speeds.copy()

    @property
    def kernel_legs(self) -> np.ndarray | None:
        """The legs as :func:`plants.kernels.leg_table` (None: a kinematics without a kernel).

        Read-only; the compiled paths pass it to the kernels as is.
        """
        return self._kernel_legs

    @property
    def has_effort_limits(self) -> bool:
        """Whether any actuator has a finite peak effort."""
        return bool(np.isfinite(self._effort_peaks).any())

    @property
    def B(self) -> np.ndarray:
        """Actuation matrix B (5), shape (n, m): column i selects actuator i's joint."""
        b = np.zeros((self.n, self.m))
        b[self._actuator_joints, np.arange(self.m)] = 1.0
        return b

    def M_x(self) -> np.ndarray:
        """Body inertia tensor (6), diag(m_b, m_b, i_b)."""
        return np.diag([self.mass, self.mass, self.inertia])

    def G_x(self, x: np.ndarray) -> np.ndarray:
        """D_x gamma = (0, m_b g, 0) [N, N, N m]: gravity, no pitch moment (Assumption 1.4)."""
        self._check_x(x)
        return np.array([0.0, self.mass * self.gravity, 0.0])

    def restrict(self, legs: Sequence[int]) -> FloatingTorsoModel:
        """The model with only the legs ``legs`` (e.g. the ones in contact); same torso."""
        legs = tuple(legs)
        if not legs or any(not 0 <= j < self.k for j in legs) or len(set(legs)) != len(legs):
            raise ParameterError(f"legs = {legs!r}; allowed: distinct indices in [0, {self.k})")
        return FloatingTorsoModel(
            mass=self.mass,
            inertia=self.inertia,
            legs=tuple(self.legs[j] for j in legs),
            gravity=self.gravity,
            friction=self.friction,
            name=self.name,
        )

    def actuator_slice(self, legs: Sequence[int]) -> np.ndarray:
        """Indices into tau of the actuators that belong to ``legs``, in order."""
        joint_leg = self._actuator_joints // 2
        return np.concatenate([np.flatnonzero(joint_leg == j) for j in legs]).astype(int)

    # ------------------------------------------------------------------ input checks
    def _check_x(self, x: object) -> np.ndarray:
        return check_array("x", x, (3,))

    def _check_toes(self, toes: object) -> np.ndarray:
        return check_array("toes", toes, (self.k, 2))

    def _check_tau(self, tau: object) -> np.ndarray:
        return check_array("tau", tau, (self.m,))

    def _check_stance_inputs(self, x, xdot, toes, tau):
        """Validate (x, xdot, toes, tau); one cheap pass in the common case."""
        f64 = np.float64
        if (
            type(x) is np.ndarray
            and type(xdot) is np.ndarray
            and type(toes) is np.ndarray
            and type(tau) is np.ndarray
            and x.dtype == f64
            and xdot.dtype == f64
            and toes.dtype == f64
            and tau.dtype == f64
            and x.shape == (3,)
            and xdot.shape == (3,)
            and toes.shape == (self.k, 2)
            and tau.shape == (len(self._actuator_joints),)
            and math.isfinite(sum(x.tolist()) + sum(xdot.tolist()) + sum(tau.tolist()) + toes.sum())
        ):
            return x, xdot, toes, tau
        # the authoritative checks (they name the bad field)
        return (
            self._check_x(x),
            check_array("xdot", xdot, (3,)),
            self._check_toes(toes),
            self._check_tau(tau),
        )

    # ------------------------------------------------------------------ kinematics
    def hip_to_toe(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """g_j = R(phi)^T (a_j - p) - d_j for every leg, body frame, shape (k, 2) [m]."""
        x, toes = self._check_x(x), self._check_toes(toes)
        return self._hip_to_toe(x, toes)

    def _hip_to_toe(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        rt = rotation(x[2]).T
        d = np.array([leg.hip_offset for leg in self.legs])
        return (toes - x[:2]) @ rt.T - d

    def joint_angles(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """Inverse kinematics of (1): stacked theta, shape (n,).

        Raises
        ------
        SingularConfiguration
            If a leg is at its kinematic singularity (e.g. RP shank length ~ 0).
        """
        x, toes = self._check_x(x), self._check_toes(toes)
        return self._joint_angles(x, toes)

    def _joint_angles(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        g = self._hip_to_toe(x, toes)
        theta = np.empty(self.n)
        for j, leg in enumerate(self.legs):
            th = leg.kinematics.inverse_xy(float(g[j, 0]), float(g[j, 1]))
            leg.kinematics.check_regular(*th, leg=j)
            theta[2 * j : 2 * j + 2] = th
        return theta

    def toe_positions(self, x: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Forward kinematics (1): a_j = p + R(phi)(d_j + g_j(theta_j)), shape (k, 2) [m]."""
        x = self._check_x(x)
        theta = check_array("theta", theta, (self.n,))
        r = rotation(x[2])
        return np.array(
            [
                x[:2] + r @ (np.asarray(leg.hip_offset) + leg.kinematics.forward(theta[2 * j :]))
                for j, leg in enumerate(self.legs)
            ]
        )

    @property
    def has_passive_forces(self) -> bool:
        """Whether any leg has a spring or joint damping (G_theta or C theta_dot nonzero)."""
        return any(leg.stiffness or any(leg.damping) for leg in self.legs)

    def leg_jacobians(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """World-frame leg Jacobians R(phi) D g_j (the blocks of A_theta (3)), shape (k, 2, 2).

        The lean kinematics-only part of :meth:`solve_stance` for controllers; inputs are
        assumed validated (finite, right shapes).
        """
        px, pz, phi = x.tolist()
        c, s = math.cos(phi), math.sin(phi)
        out = []
        for j, (leg, (ax, az)) in enumerate(zip(self.legs, toes.tolist())):
            rx, rz = ax - px, az - pz
            kin = leg.kinematics
            t0, t1 = kin.inverse_xy(
                c * rx + s * rz - leg.hip_offset[0], -s * rx + c * rz - leg.hip_offset[1]
            )
            kin.check_regular(t0, t1, leg=j)
            d00, d01, d10, d11 = kin.jacobian_entries(t0, t1)
            out.append(
                [[c * d00 - s * d10, c * d01 - s * d11], [s * d00 + c * d10, s * d01 + c * d11]]
            )
        return np.array(out)

    # ------------------------------------------------------------------ Table 1 quantities
    def A_theta(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """Contact Jacobian block (3): blockdiag_j(R(phi) D g_j), shape (2k, n)."""
        x, toes = self._check_x(x), self._check_toes(toes)
        theta, r = self._joint_angles(x, toes), rotation(x[2])
        a = np.zeros((2 * self.k, self.n))
        for j, leg in enumerate(self.legs):
            a[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = r @ leg.kinematics.jacobian(theta[2 * j :])
        return a

    def A_theta_dagger_T(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """(A_theta^dagger)^T of (8) = blockdiag(R D g_j^{-T}), shape (2k, n).

        A left inverse of A_theta^T: ``A_theta_dagger_T @ A_theta.T = I`` (docs/errata.md E3).
        """
        x, toes = self._check_x(x), self._check_toes(toes)
        theta, r = self._joint_angles(x, toes), rotation(x[2])
        a = np.zeros((2 * self.k, self.n))
        for j, leg in enumerate(self.legs):
            dg = leg.kinematics.jacobian(theta[2 * j :])
            a[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = r @ np.linalg.inv(dg).T
        return a

    def A_x(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """Contact Jacobian block (3): rows [I_2, J R(phi)(d_j + g_j)] = [I_2, J (a_j - p)]."""
        x, toes = self._check_x(x), self._check_toes(toes)
        a = np.zeros((2 * self.k, 3))
        for j in range(self.k):
            a[2 * j : 2 * j + 2, :2] = np.eye(2)
            a[2 * j : 2 * j + 2, 2] = J @ (toes[j] - x[:2])
        return a

    def c_phi(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """Pitch affordance vector (10): stacked c_j = J (a_j - p), shape (2k,) [m]."""
        x, toes = self._check_x(x), self._check_toes(toes)
        return ((toes - x[:2]) @ J.T).ravel()

    def c_phi_dagger(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """c_phi / |c_phi|^2, the right pseudo-inverse of c_phi^T (14) [1/m].

        Raises
        ------
        SingularConfiguration
            If every toe coincides with the CoM (c_phi = 0, footnote 5).
        """
        c = self.c_phi(x, toes)
        n2 = float(c @ c)
        if n2 < C_PHI_MIN_SQ:
            raise SingularConfiguration(
                f"|c_phi|^2 = {n2:.3g} m^2: the toes coincide with the CoM; "
                f"allowed: > {C_PHI_MIN_SQ:g} m^2 (footnote 5)"
            )
        return c / n2

    def e_c(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """Central-force direction (22): (1/k) stacked (p - a_j), shape (2k,) [m]."""
        x, toes = self._check_x(x), self._check_toes(toes)
        return ((x[:2] - toes) / self.k).ravel()

    def G_theta(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """D_theta gamma: radial-spring generalized forces, shape (n,) [N or N m]."""
        x, toes = self._check_x(x), self._check_toes(toes)
        return self._G_theta(self._joint_angles(x, toes))

    def _G_theta(self, theta: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n)
        for j, leg in enumerate(self.legs):
            if leg.stiffness:
                th = theta[2 * j : 2 * j + 2]
                g = leg.kinematics.forward(th)
                length = math.hypot(g[0], g[1])
                dlen = leg.kinematics.jacobian(th).T @ (g / length)
                out[2 * j : 2 * j + 2] = leg.stiffness * (length - leg.rest_length) * dlen
        return out

    # ------------------------------------------------------------------ dynamics (5), (11)
    def joint_velocities(self, x: np.ndarray, xdot: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """theta_dot keeping every toe fixed: A_theta theta_dot + A_x xdot = 0 (2), shape (n,)."""
        x, toes = self._check_x(x), self._check_toes(toes)
        xdot = check_array("xdot", xdot, (3,))
        return self.solve_stance(x, xdot, toes, np.zeros(self.m), checked=True).theta_dot

    def solve_stance(
        self,
        x: np.ndarray,
        xdot: np.ndarray,
        toes: np.ndarray,
        tau: np.ndarray,
        *,
        checked: bool = False,
        full: bool = True,
    ) -> StanceSolution:
        """Joint state, toe forces and body acceleration of (5)/(11) in one pass.

        With the compiled paths on (:func:`plants.kernels.compiled`) this is one call of
        :func:`plants.kernels.stance_kernel` (its arrays views of one buffer);
        :meth:`solve_stance_python` is the reference and raises the errors.

        Parameters
        ----------
        x, xdot : ndarray, shape (3,)
            Body configuration and velocity.
        toes : ndarray, shape (k, 2)
            Pinned toe positions [m].
        tau : ndarray, shape (m,)
            Actuator efforts [N or N m].
        checked : bool
            Skip input validation (callers that validated already, e.g. the simulator).
        full : bool
            False returns only ``xddot`` (a bare array), for integrators.
        """
        if not checked:
            x, xdot, toes, tau = self._check_stance_inputs(x, xdot, toes, tau)
        table = self._kernel_legs
        if table is not None and kernels.compiled():
            k = len(self.legs)
            out = np.empty(3 + 10 * k)
            y = np.concatenate((x, xdot))
            if not kernels.stance_kernel(table, self._body, y, toes, tau, out):
                return self._stance_solution(out, full)
        return self.solve_stance_python(x, xdot, toes, tau, full)

    def _stance_solution(self, out: np.ndarray, full: bool) -> StanceSolution:
        """The :class:`StanceSolution` views of a :func:`plants.kernels.stance_kernel` output."""
        if not full:
            return out[:3]  # type: ignore[return-value]
        n = 2 * len(self.legs)
        return StanceSolution(
            out[3 : 3 + n],
            out[3 + n : 3 + 2 * n],
            out[3 + 2 * n : 3 + 3 * n].reshape(-1, 2),
            out[:3],
            out[3 + 3 * n :].reshape(-1, 2, 2),
        )

    def solve_stance_python(
        self, x: np.ndarray, xdot: np.ndarray, toes: np.ndarray, tau: np.ndarray, full: bool = True
    ) -> StanceSolution:
        """:meth:`solve_stance` in Python on validated inputs (the readable reference of
        :func:`plants.kernels.stance_kernel`, and the path that raises its errors)."""
        px, pz, phi = x.tolist()
        vx, vz, w = xdot.tolist()
        tau_list = tau.tolist()
        toe_list = toes.tolist()
        c, s = math.cos(phi), math.sin(phi)
        theta: list[float] = []
        theta_dot: list[float] = []
        forces: list[list[float]] = []
        jacobians: list[list[list[float]]] = []
        fx_sum = fz_sum = moment = 0.0
        for j, (leg, (a0, a1)) in enumerate(zip(self.legs, self._actuator_of_joint)):
            kin = leg.kinematics
            rx, rz = toe_list[j]
            rx -= px
            rz -= pz
            # body-frame hip-to-toe vector g_j = R^T (a_j - p) - d_j, from (1)
            gx = c * rx + s * rz - leg.hip_offset[0]
            gz = -s * rx + c * rz - leg.hip_offset[1]
            t0, t1 = kin.inverse_xy(gx, gz)
            kin.check_regular(t0, t1, leg=j)
            d00, d01, d10, d11 = kin.jacobian_entries(t0, t1)
            det = d00 * d11 - d01 * d10
            # toe velocity zero (2): R Dg theta_dot = -(pdot + phidot J (a - p))
            ux, uz = w * rz - vx, -(vz + w * rx)
            bx, bz = c * ux + s * uz, -s * ux + c * uz
            td0, td1 = (d11 * bx - d01 * bz) / det, (d00 * bz - d10 * bx) / det
            # top row of (5): A_theta^T lambda = B tau - G_theta - C theta_dot
            e0 = (tau_list[a0] if a0 >= 0 else 0.0) - leg.damping[0] * td0
            e1 = (tau_list[a1] if a1 >= 0 else 0.0) - leg.damping[1] * td1
            if leg.stiffness:
                glen = math.hypot(gx, gz)
                spring = leg.stiffness * (glen - leg.rest_length) / glen
                e0 -= spring * (d00 * gx + d10 * gz)
                e1 -= spring * (d01 * gx + d11 * gz)
            # lambda_j = R Dg^{-T} e (8); the ground pushes the robot with f_j = -lambda_j
            yx, yz = (d11 * e0 - d10 * e1) / det, (d00 * e1 - d01 * e0) / det
            fx, fz = s * yz - c * yx, -(s * yx + c * yz)
            theta += (t0, t1)
            theta_dot += (td0, td1)
            forces.append([fx, fz])
            jacobians.append(
                [[c * d00 - s * d10, c * d01 - s * d11], [s * d00 + c * d10, s * d01 + c * d11]]
            )
            fx_sum += fx
            fz_sum += fz
            moment += rx * fz - rz * fx  # c_j . f_j, the pitch moment about the CoM (11)
        xddot = np.array(
            [fx_sum / self.mass, fz_sum / self.mass - self.gravity, moment / self.inertia]
        )
        if not full:
            return xddot  # type: ignore[return-value]
        return StanceSolution(
            np.array(theta), np.array(theta_dot), np.array(forces), xddot, np.array(jacobians)
        )

    def stance_acceleration(
        self, x: np.ndarray, xdot: np.ndarray, toes: np.ndarray, tau: np.ndarray
    ) -> np.ndarray:
        """Body acceleration xddot of (11) with every toe pinned, shape (3,).

        M_x xddot + G_x = -[I_bar; c_phi^T] A_theta^{dagger T} (B tau - G_theta - C theta_dot).
        """
        return self.solve_stance(x, xdot, toes, tau, full=False)  # type: ignore[return-value]

    def toe_forces(
        self,
        x: np.ndarray,
        toes: np.ndarray,
        tau: np.ndarray,
        xdot: np.ndarray | None = None,
    ) -> np.ndarray:
        """Force the ground exerts on the robot at each toe, -lambda_j, shape (k, 2) [N].

        ``xdot`` only matters with joint damping; it defaults to rest.
        """
        return self.solve_stance(x, np.zeros(3) if xdot is None else xdot, toes, tau).toe_forces

    def joint_forces_for_toe_forces(
        self, x: np.ndarray, toes: np.ndarray, forces: np.ndarray, xdot: np.ndarray | None = None
    ) -> np.ndarray:
        """Generalized joint forces B tau (n,) that make the ground push with ``forces`` (k, 2).

        Inverts the top row of (5): B tau = G_theta + C theta_dot - A_theta^T f. Only the
        actuated entries can be produced; :meth:`actuator_efforts` checks the rest.
        """
        forces = check_array("forces", forces, (self.k, 2))
        a_theta = self.A_theta(x, toes)
        need = self.G_theta(x, toes) - a_theta.T @ forces.ravel()
        if xdot is not None:
            damping = np.array([c for leg in self.legs for c in leg.damping])
            need += damping * self.joint_velocities(x, xdot, toes)
        return need

    def actuator_efforts(
        self,
        x: np.ndarray,
        toes: np.ndarray,
        forces: np.ndarray,
        xdot: np.ndarray | None = None,
        atol: float = 1e-9,
    ) -> np.ndarray:
        """Actuator efforts tau (m,) producing the toe forces ``forces``, if the legs can.

        Raises
        ------
        ParameterError
            If an unactuated joint would have to carry a generalized force (the forces are
            outside Im of the actuation, cf. Prop. 1's condition).
        """
        need = self.joint_forces_for_toe_forces(x, toes, forces, xdot)
        passive = np.setdiff1d(np.arange(self.n), self._actuator_joints)
        if passive.size and np.max(np.abs(need[passive])) > atol * (1 + np.max(np.abs(need))):
            raise ParameterError(
                f"toe forces {np.asarray(forces).tolist()} need generalized force "
                f"{need[passive].tolist()} on unactuated joints {passive.tolist()}; allowed: 0"
            )
        return need[self._actuator_joints]

    def flight_acceleration(self) -> np.ndarray:
        """Ballistic torso (no contact): xddot = (0, -g, 0)."""
        return np.array([0.0, -self.gravity, 0.0])

    # ------------------------------------------------------------------ conserved quantities
    def energy(self, x: np.ndarray, xdot: np.ndarray, toes: np.ndarray | None = None) -> float:
        """Kinetic + gravitational + (stance legs') spring energy [J]; ``toes`` None = flight."""
        x = self._check_x(x)
        xdot = check_array("xdot", xdot, (3,))
        e = 0.5 * self.mass * (xdot[0] ** 2 + xdot[1] ** 2) + 0.5 * self.inertia * xdot[2] ** 2
        e += self.mass * self.gravity * x[1]
        if toes is not None:
            g = self.hip_to_toe(x, toes)
            for j, leg in enumerate(self.legs):
                e += 0.5 * leg.stiffness * (float(np.hypot(*g[j])) - leg.rest_length) ** 2
        return float(e)

    def angular_momentum(self, x: np.ndarray, xdot: np.ndarray, point: np.ndarray) -> float:
        """Total angular momentum about a fixed ``point`` [kg m^2/s]: m (p - a) x pdot + i phidot.

        About a single pinned toe it obeys dL/dt = -m_b g (p - a)_x (only gravity has a moment).
        """
        x = self._check_x(x)
        xdot = check_array("xdot", xdot, (3,))
        point = check_array("point", point, (2,))
        rx, rz = x[0] - point[0], x[1] - point[1]
        return float(self.mass * (rx * xdot[1] - rz * xdot[0]) + self.inertia * xdot[2])

    def describe(self) -> dict[str, object]:
        """Parameters as a plain dict (for configs and provenance)."""
        return {
            "name": self.name,
            "mass": self.mass,
            "inertia": self.inertia,
            "gravity": self.gravity,
            "friction": self.friction,
            "legs": [
                {
                    "kinematics": repr(leg.kinematics),
                    "hip_offset": list(leg.hip_offset),
                    "actuated": list(leg.actuated),
                    "stiffness": leg.stiffness,
                    "rest_length": leg.rest_length,
                    "damping": list(leg.damping),
                    "effort_limit": list(leg.effort_limit),
                    "no_load_speed": list(leg.no_load_speed),
                }
                for leg in self.legs
            ],
        }


def place_toe(
    model: FloatingTorsoModel, x: np.ndarray, leg: int, toe_from_com: np.ndarray
) -> np.ndarray:
    """Joint coordinates putting leg ``leg``'s toe at ``p + toe_from_com`` (world) [m]."""
    c, s = math.cos(x[2]), math.sin(x[2])
    tx, tz = float(toe_from_com[0]), float(toe_from_com[1])
    d = model.legs[leg].hip_offset
    g = (c * tx + s * tz - d[0], -s * tx + c * tz - d[1])  # R^T (a - p) - d
    return np.array(model.legs[leg].kinematics.inverse_xy(*g))
