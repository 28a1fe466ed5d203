"""Leg kinematics g_j(theta_j): body-frame hip-to-toe vector of one massless leg (Sec. II).

Conventions (stated in ``plants.model``): body frame (x forward, z up); a leg angle is measured from
the body's -z axis, positive *clockwise* in the (x, z) plane as drawn with x right and z up
(a positive hip angle swings the toe backward, to -x), the opposite sense of the pitch phi;
so the RP leg (20) is g(theta) = theta_1 (-sin theta_2, -cos theta_2) (a right-handed rotation
about +y of the downward unit vector). ``tests/test_model.py`` checks the sense.

Only 2-DoF legs are admitted: with massless links a kinematically redundant leg has an
inertia-free self-motion, so (5) does not determine its joint motion nor, for a generic
torque, a toe force. Assumption 1.2 (D g_j full rank) then makes each D g_j square and
invertible, and A_theta^{dagger T} of (8) is blockdiag(R D g_j^{-T}) (docs/errata.md E3).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from common.errors import ParameterError, check_range
from plants.errors import SingularConfiguration

__all__ = ["LegKinematics", "RPLeg", "TwoLinkLeg"]


class LegKinematics(ABC):
    """Interface of one leg's kinematics: forward map, Jacobian, inverse map.

    Subclasses implement a 2-DoF map g: R^2 -> R^2 [m] in the body frame, relative to the hip.
    """

    #: Names of the two joints, in the order of theta (and of the torques that drive them).
    joint_names: tuple[str, str]
    #: SI unit of each joint coordinate.
    joint_units: tuple[str, str]
    #: SI unit of the generalized force on each joint.
    effort_units: tuple[str, str]
    n_joints: int = 2

    # The three maps are implemented on Python floats (the 1 kHz path calls them on one or
    # two legs, where numpy's per-call overhead would dominate); the array methods wrap them.
    @abstractmethod
    def forward_xy(self, t0: float, t1: float) -> tuple[float, float]:
        """g(theta) [m] as two floats."""

    @abstractmethod
    def jacobian_entries(self, t0: float, t1: float) -> tuple[float, float, float, float]:
        """Entries (d00, d01, d10, d11) of D g(theta); column i is dg/dtheta_i."""

    @abstractmethod
    def inverse_xy(self, gx: float, gz: float) -> tuple[float, float]:
        """Joint coordinates theta with g(theta) = (gx, gz)."""

    def forward(self, theta: np.ndarray) -> np.ndarray:
        """Body-frame hip-to-toe vector g(theta) [m], shape (2,)."""
        return np.array(self.forward_xy(float(theta[0]), float(theta[1])))

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """D g(theta), shape (2, 2); column i is dg/dtheta_i."""
        return np.array(self.jacobian_entries(float(theta[0]), float(theta[1]))).reshape(2, 2)

    def inverse(self, g: np.ndarray) -> np.ndarray:
        """Joint coordinates theta with forward(theta) = g."""
        return np.array(self.inverse_xy(float(g[0]), float(g[1])))

    @abstractmethod
    def singularity_margin(self, t0: float, t1: float) -> float:
        """A distance to the kinematic singularity [m]; 0 at it."""

    def check_regular(self, t0: float, t1: float, leg: int = 0, tol: float = 1e-6) -> None:
        """Raise :class:`SingularConfiguration` if theta is within ``tol`` of a singularity."""
        margin = self.singularity_margin(t0, t1)
        if not margin > tol:
            raise SingularConfiguration(
                f"leg {leg}: {self.singularity_description} = {margin:.3g} "
                f"is at the kinematic singularity; allowed: > {tol:g} (Assumption 1.2)"
            )

    #: What :meth:`singularity_margin` measures, used in error messages.
    singularity_description: str = "singularity margin"


class RPLeg(LegKinematics):
    """Revolute-prismatic leg (20): theta = (leg length [m], leg angle [rad]).

    g(theta) = theta_1 (-sin theta_2, -cos theta_2); singular at theta_1 = 0 (det D g = -theta_1).
    The generalized forces are the shank force along the leg [N] (positive extends) and the hip
    torque [N m].
    """

    joint_names = ("shank", "hip")
    joint_units = ("m", "rad")
    effort_units = ("N", "N m")
    singularity_description = "shank length theta_1 [m]"

    def forward_xy(self, t0: float, t1: float) -> tuple[float, float]:
        return -t0 * math.sin(t1), -t0 * math.cos(t1)

    def jacobian_entries(self, t0: float, t1: float) -> tuple[float, float, float, float]:
        s, c = math.sin(t1), math.cos(t1)
        return -s, -t0 * c, -c, t0 * s

    def inverse_xy(self, gx: float, gz: float) -> tuple[float, float]:
        return math.hypot(gx, gz), math.atan2(-gx, -gz)

    def singularity_margin(self, t0: float, t1: float) -> float:
        return t0

    def __repr__(self) -> str:
        return "RPLeg()"


class TwoLinkLeg(LegKinematics):
    """Two revolute joints: hip angle theta_1 from the body's -z axis and knee angle theta_2.

    g(theta) = -l1 (sin t1, cos t1) - l2 (sin(t1 + t2), cos(t1 + t2)); det D g = l1 l2 sin t2,
    singular with the knee straight or folded. ``knee = +1`` picks the inverse-kinematics
    branch with theta_2 > 0.

    Parameters
    ----------
    thigh, shin : float
        Link lengths l1, l2 [m], both > 0.
    knee : {+1, -1}
        Sign of the knee angle chosen by :meth:`inverse`.
    """

    joint_names = ("hip", "knee")
    joint_units = ("rad", "rad")
    effort_units = ("N m", "N m")
    singularity_description = "|sin(knee angle)| * min(l1, l2) [m]"

    def __init__(self, thigh: float, shin: float, knee: int = 1) -> None:
        self.thigh = check_range("thigh", thigh, low=0.0, unit="m")
        self.shin = check_range("shin", shin, low=0.0, unit="m")
        if knee not in (1, -1):
            raise ParameterError(f"knee = {knee!r} is not allowed; allowed: +1 or -1")
        self.knee = knee

    def forward_xy(self, t0: float, t1: float) -> tuple[float, float]:
        l1, l2, t01 = self.thigh, self.shin, t0 + t1
        return -(l1 * math.sin(t0) + l2 * math.sin(t01)), -(l1 * math.cos(t0) + l2 * math.cos(t01))

    def jacobian_entries(self, t0: float, t1: float) -> tuple[float, float, float, float]:
        l1, l2, t01 = self.thigh, self.shin, t0 + t1
        c01, s01 = l2 * math.cos(t01), l2 * math.sin(t01)
        return -(l1 * math.cos(t0) + c01), -c01, l1 * math.sin(t0) + s01, s01

    def inverse_xy(self, gx: float, gz: float) -> tuple[float, float]:
        l1, l2 = self.thigh, self.shin
        c2 = (gx * gx + gz * gz - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        if not -1.0 <= c2 <= 1.0:
            raise SingularConfiguration(
                f"toe distance {math.hypot(gx, gz):.4g} m is outside the reachable annulus "
                f"[{abs(l1 - l2):.4g}, {l1 + l2:.4g}] m of the two-link leg"
            )
        t2 = self.knee * math.acos(c2)
        t1 = math.atan2(-gx, -gz) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
        return t1, t2

    def singularity_margin(self, t0: float, t1: float) -> float:
        return abs(math.sin(t1)) * min(self.thigh, self.shin)

    def __repr__(self) -> str:
        return f"TwoLinkLeg(thigh={self.thigh}, shin={self.shin}, knee={self.knee})"
