"""The hybrid simulator's contact modes: per contact set, the stance sub-model, the guards
and their slots, the vector field and the witnesses under one held actuation.

Internal to :mod:`plants.simulator` (its module docstring has the method); ``KernelMode``
holds a mode's arrays for :func:`plants.period_kernel.period_kernel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from plants import kernels
from plants.contact import Guard, contact_witnesses
from plants.errors import SingularConfiguration
from plants.model import FloatingTorsoModel, StanceSolution

__all__ = ["WITNESS_CODES", "KernelMode", "Mode", "ModeSpec", "guard_slot"]


class Bounds(Protocol):
    """What a mode reads of :class:`plants.simulator.SimulationOptions` [m, m, rad]."""

    ground_height: float
    fall_height: float
    fall_pitch: float


class KernelMode(NamedTuple):
    """A contact mode's arrays for :func:`plants.period_kernel.period_kernel` (its docs)."""

    legs: np.ndarray
    actuators: np.ndarray
    stance: np.ndarray
    flight: np.ndarray
    guards: np.ndarray
    sides: np.ndarray


def guard_slot(code: int, leg: int, k: int) -> int:
    """A guard's fixed index in the loop's guard state: 3 j + code for leg j's touchdown (0),
    normal force (1) and friction margin (2) witnesses, 3 k and 3 k + 1 for the falls."""
    return 3 * leg + code if code <= 2 else 3 * k + code - 3


@dataclass(frozen=True)
class ModeSpec:
    """What depends only on the contact set: stance sub-model, actuator slice, guards."""

    contact: tuple[bool, ...]
    legs: tuple[int, ...]
    flight: tuple[int, ...]
    sub: FloatingTorsoModel | None
    actuators: np.ndarray | None
    guards: tuple[Guard, ...]
    kernel: np.ndarray | None
    #: per guard: its slot (:func:`guard_slot`), and (witness code, leg or index in ``legs``)
    slots: tuple[int, ...]
    witness_codes: tuple[tuple[int, int], ...]
    #: per slot, whether one of this mode's guards has it
    live: np.ndarray
    #: the compiled period's arrays (None on the Python path)
    kernel_mode: KernelMode | None

    @classmethod
    def build(
        cls, model: FloatingTorsoModel, contact: tuple[bool, ...], unilateral: bool
    ) -> ModeSpec:
        legs = tuple(j for j, c in enumerate(contact) if c)
        flight = tuple(j for j, c in enumerate(contact) if not c)
        guards = [Guard("touchdown", j, "falling", False, "toe_height") for j in flight]
        force_band = 1e-6 * max(model.mass * model.gravity, 1.0)  # [N]
        for j in legs:
            lift = "liftoff" if unilateral else "unilateral_violation"
            slip = "slip" if unilateral else "cone_violation"
            guards.append(Guard(lift, j, "falling", False, "normal_force", force_band))
            guards.append(Guard(slip, j, "falling", unilateral, "friction_margin", force_band))
        guards.append(Guard("fall", None, "falling", True, "height"))
        guards.append(Guard("fall", None, "rising", True, "pitch"))
        sub = model.restrict(legs) if legs else None
        actuators = model.actuator_slice(legs) if legs else None
        kernel = sub.kernel_legs if sub is not None else np.zeros((0, len(kernels.LEG_FIELDS)))
        codes = tuple(
            (WITNESS_CODES[g.witness], legs.index(g.leg) if g.leg in legs else (g.leg or 0))
            for g in guards
        )
        slots = tuple(guard_slot(WITNESS_CODES[g.witness], g.leg or 0, model.k) for g in guards)
        live = np.zeros(3 * model.k + 2, dtype=bool)
        live[list(slots)] = True
        kernel_mode = None
        if kernels.compiled() and kernel is not None:
            kernel_mode = KernelMode(
                kernel,
                np.zeros(0, dtype=np.int64) if actuators is None else actuators.astype(np.int64),
                np.array(legs, dtype=np.int64),
                np.array(flight, dtype=np.int64),
                np.array([(*c, slot) for c, slot in zip(codes, slots)], dtype=np.int64),
                np.array([(1.0 if g.direction == "falling" else -1.0, g.band) for g in guards]),
            )
        return cls(
            contact,
            legs,
            flight,
            sub,
            actuators,
            tuple(guards),
            kernel if kernels.compiled() else None,
            slots,
            codes,
            live,
            kernel_mode,
        )


#: Codes of the guard witnesses in :meth:`Mode.witnesses`.
WITNESS_CODES = {"toe_height": 0, "normal_force": 1, "friction_margin": 2, "height": 3, "pitch": 4}


class Mode:
    """The vector field and witnesses of one contact mode under one held actuation."""

    def __init__(
        self,
        spec: ModeSpec,
        model: FloatingTorsoModel,
        options: Bounds,
        toes: np.ndarray,
        flight_joints: np.ndarray,
        tau: np.ndarray,
    ) -> None:
        self.spec, self.model = spec, model
        self.legs, self.flight = spec.legs, spec.flight
        self.guards, self.sub = spec.guards, spec.sub
        self.sub_toes = toes[list(self.legs)] if self.legs else np.zeros((0, 2))
        self.sub_tau = tau[spec.actuators] if spec.actuators is not None else np.zeros(0)
        self.ground = options.ground_height
        self.mu = model.friction
        self.weight = model.mass * model.gravity  # [N]
        self.fall_height = options.fall_height
        self.fall_pitch = options.fall_pitch
        self.gravity = model.gravity
        # the compiled path (plants.kernels): the stance legs' table (empty in flight)
        self.kernel = spec.kernel
        self.body = model._body
        self.out_size = 3 + 10 * len(self.legs)
        # toe positions of flight legs in the body frame (hip offset + commanded pose) [m]
        self.flight_body = {}
        for j in self.flight:
            (hx, hz), leg = model.legs[j].hip_offset, model.legs[j]
            gx, gz = leg.kinematics.forward_xy(*flight_joints[j].tolist())
            self.flight_body[j] = (hx + gx, hz + gz)

    def solve(self, y: np.ndarray) -> StanceSolution | None:
        """The stance solution of (5)/(11) at ``y``; None in flight."""
        if self.sub is None:
            return None
        return self.sub.solve_stance(y[:3], y[3:], self.sub_toes, self.sub_tau, checked=True)

    def step(self, y: np.ndarray, h: float) -> tuple[np.ndarray, StanceSolution | None]:
        """:meth:`rk4` from ``y`` over ``h`` [s] and :meth:`solve` at its end, in one call of
        :func:`plants.kernels.rk4_kernel` when the compiled path is on."""
        if self.kernel is not None:
            y1, out = np.empty(6), np.empty(self.out_size)
            if not kernels.rk4_kernel(
                self.kernel, self.body, y, self.sub_toes, self.sub_tau, h, y1, out
            ):
                sol = None if self.sub is None else self.sub._stance_solution(out, True)
                return y1, sol
        y1 = self.rk4_python(y, h)
        if not all(map(math.isfinite, y1.tolist())):
            return y1, None  # the caller ends the trial (no solution at a non-finite state)
        return y1, self.solve(y1)

    def rk4(self, y: np.ndarray, h: float) -> np.ndarray:
        """One RK4 step of length ``h`` [s] from ``y`` (the compiled kernel when on)."""
        if self.kernel is not None:
            y1, out = np.empty(6), np.empty(self.out_size)
            if not kernels.rk4_kernel(
                self.kernel, self.body, y, self.sub_toes, self.sub_tau, h, y1, out
            ):
                return y1
        return self.rk4_python(y, h)

    def rhs(self, y: np.ndarray) -> np.ndarray:
        out = np.empty(6)
        out[:3] = y[3:]
        if self.sub is None:
            out[3:] = (0.0, -self.gravity, 0.0)
        else:
            out[3:] = self.sub.solve_stance(
                y[:3], y[3:], self.sub_toes, self.sub_tau, checked=True, full=False
            )
        return out

    def rk4_python(self, y: np.ndarray, h: float) -> np.ndarray:
        """Classical RK4 in Python (the reference of :func:`plants.kernels.rk4_kernel`)."""
        k1 = self.rhs(y)
        k2 = self.rhs(y + 0.5 * h * k1)
        k3 = self.rhs(y + 0.5 * h * k2)
        k4 = self.rhs(y + h * k3)
        return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def flight_toe(self, y: np.ndarray, j: int) -> tuple[float, float]:
        """World toe of flight leg ``j`` at ``y``: p + R(phi)(d_j + g_j) [m]."""
        bx, bz = self.flight_body[j]
        c, s = math.cos(y[2]), math.sin(y[2])
        return float(y[0]) + (c * bx - s * bz), float(y[1]) + (s * bx + c * bz)

    def check_branch(self, before: StanceSolution | None, after: StanceSolution | None) -> None:
        """Raise if a stance leg's inverse kinematics jumped branch between two samples.

        A leg that passes through its kinematic singularity between two RK4 samples (e.g. an
        RP shank length through 0) shows up as a jump of a revolute coordinate by ~pi.
        """
        if before is None or after is None:
            return
        for i, j in enumerate(self.legs):
            kin = self.model.legs[j].kinematics
            for q, unit in enumerate(kin.joint_units):
                if unit != "rad":
                    continue
                jump = after.theta[2 * i + q] - before.theta[2 * i + q]
                jump = (jump + math.pi) % (2 * math.pi) - math.pi
                if abs(jump) > 0.5 * math.pi:
                    raise SingularConfiguration(
                        f"leg {j}: passed through its kinematic singularity within one step "
                        f"({kin.joint_names[q]} angle jumped by {jump:.3g} rad; Assumption 1.2)"
                    )

    def witnesses(self, y: np.ndarray, sol: StanceSolution | None = None) -> list[float]:
        """Witness value of every guard, in ``self.guards`` order (``sol``: solve(y) if known)."""
        forces: list[list[float]] = []
        if self.legs:
            stance = sol if sol is not None else self.solve(y)
            assert stance is not None  # there are stance legs
            forces = stance.toe_forces.tolist()
        out = []
        for code, i in self.spec.witness_codes:  # (code, flight leg or index in self.legs)
            if code == 0:
                out.append(self.flight_toe(y, i)[1] - self.ground)
            elif code <= 2:
                fx, fz = forces[i]
                lift, slip = contact_witnesses(fx, fz, self.mu, self.weight)
                out.append(lift if code == 1 else slip)
            elif code == 3:
                out.append(float(y[1]) - self.fall_height)
            else:
                out.append(abs(float(y[2])) - self.fall_pitch)
        return out
