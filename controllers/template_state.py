"""Template coordinates of a stance state: the virtual leg in polar form and its momenta.

Angles: psi = atan2(r_z, r_x) (counter-clockwise from +x), so rdot = rhodot rhat +
rho psidot J rhat and alpha = rho^2 psidot = (J r)^T rdot (31).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from controllers.virtual_com import virtual_com
from plants import FloatingTorsoModel, HybridState

__all__ = ["TemplateState", "template_state"]


@dataclass(frozen=True)
class TemplateState:
    """Template state of one stance, relative to the toe centroid abar.

    Attributes
    ----------
    r, rdot : ndarray, shape (2,)
        Template CoM (virtual r of (12), or the physical p - abar) [m, m/s].
    rho, rho_dot : float
        |r| [m] and its rate [m/s].
    psi, psi_dot : float
        Angle of r from +x [rad] and its rate [rad/s].
    alpha : float
        Angular momentum about the (virtual) toe per unit mass, (31) [m^2/s].
    ell : float
        Total angular momentum of the body about abar per unit mass,
        (p - abar) x pdot + kappa phidot [m^2/s]; only gravity changes it for one toe.
    coordinates : {"virtual", "physical"}
        Which CoM ``r`` describes.
    """

    r: np.ndarray
    rdot: np.ndarray
    rho: float
    rho_dot: float
    psi: float
    psi_dot: float
    alpha: float
    ell: float
    coordinates: str


def template_state(
    model: FloatingTorsoModel,
    state: HybridState,
    phi_target: float,
    coordinates: Literal["virtual", "physical"] = "virtual",
    method: str = "exact",
    order: int = 2,
) -> TemplateState:
    """Template state of ``state`` (a stance) for the controller's ``model``."""
    toes = state.toes[list(state.stance_legs)]
    abar = toes.mean(axis=0)
    x, xdot = state.x, state.xdot
    if coordinates == "virtual":
        vc = virtual_com(x, xdot, toes, model.kappa, phi_target, method, order)  # type: ignore[arg-type]
        r, rdot = vc.r, vc.rdot
    else:
        r, rdot = x[:2] - abar, xdot[:2].copy()
    rx, rz = float(r[0]), float(r[1])
    vx, vz = float(rdot[0]), float(rdot[1])
    rho = math.hypot(rx, rz)
    alpha = rx * vz - rz * vx
    d = x[:2] - abar
    ell = float(d[0] * xdot[1] - d[1] * xdot[0]) + model.kappa * float(xdot[2])
    return TemplateState(
        r=r,
        rdot=rdot,
        rho=rho,
        rho_dot=(rx * vx + rz * vz) / rho,
        psi=math.atan2(rz, rx),
        psi_dot=alpha / (rho * rho),
        alpha=alpha,
        ell=ell,
        coordinates=coordinates,
    )
