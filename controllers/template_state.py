"""Template coordinates of a stance state: the virtual leg in polar form and its momenta.

Angles: psi = atan2(r_z, r_x) (counter-clockwise from +x), so rdot = rhodot rhat +
rho psidot J rhat and alpha = rho^2 psidot = (J r)^T rdot (31).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

from controllers.virtual_com import virtual_com
from plants import FloatingTorsoModel, HybridState

__all__ = ["TemplateState", "template_state"]


class TemplateState(NamedTuple):
    """Template state of one stance, relative to the toe centroid abar.

    Attributes
    ----------
    r, rdot : tuple of float
        Template CoM (virtual r of (12), or the physical p - abar) [m, m/s], (x, z).
    rho, rho_dot : float
        |r| [m] and its rate [m/s].
    psi, psi_dot : float
        Angle of r from +x [rad] and its rate [rad/s].
    alpha : float
        Angular momentum about the (virtual) toe per unit mass, (31) [m^2/s].
    ell : float
        Total angular momentum of the body about abar per unit mass,
        (p - abar) x pdot + kappa phidot [m^2/s]; only gravity changes it for one toe.
    rho_phys, rho_dot_phys, psi_phys : float
        The same polar coordinates for the physical CoM p - abar.
    coordinates : {"virtual", "physical"}
        Which CoM ``r`` describes.
    """

    r: tuple[float, float]
    rdot: tuple[float, float]
    rho: float
    rho_dot: float
    psi: float
    psi_dot: float
    alpha: float
    ell: float
    rho_phys: float
    rho_dot_phys: float
    psi_phys: float
    coordinates: str


def template_state(
    model: FloatingTorsoModel,
    state: HybridState,
    phi_target: float,
    coordinates: Literal["virtual", "physical"] = "virtual",
    method: str = "exact",
    order: int = 2,
    legs: tuple[int, ...] | None = None,
) -> TemplateState:
    """Template state of ``state`` (a stance) for the controller's ``model``.

    ``legs`` (the stance legs) is taken from ``state`` when not given.
    """
    if legs is None:
        legs = state.stance_legs
    px, pz, phi = state.x.tolist()
    vx, vz, w = state.xdot.tolist()
    if len(legs) == 1:
        ax, az = state.toes[legs[0]].tolist()
    else:
        ax, az = state.toes[list(legs)].mean(axis=0).tolist()
    dx, dz = px - ax, pz - az  # p - abar
    rho_p = math.hypot(dx, dz)
    kappa = model.kappa
    ell = dx * vz - dz * vx + kappa * w
    if coordinates == "physical":
        rx, rz, rvx, rvz = dx, dz, vx, vz
    elif len(legs) == 1 and method == "exact":
        # h = a + R(theta) (p - a), theta = kappa e / |p - a|^2 (controllers.virtual_com)
        e = phi - phi_target
        rho2 = rho_p * rho_p
        th = kappa * e / rho2
        thdot = kappa * w / rho2 - 2.0 * kappa * e * (dx * vx + dz * vz) / (rho2 * rho2)
        c, s = math.cos(th), math.sin(th)
        rx, rz = c * dx - s * dz, s * dx + c * dz
        rvx = c * vx - s * vz - rz * thdot
        rvz = s * vx + c * vz + rx * thdot
    else:
        toes = state.toes[list(legs)]
        vc = virtual_com(state.x, state.xdot, toes, kappa, phi_target, method, order)  # type: ignore[arg-type]
        rx, rz = vc.r.tolist()
        rvx, rvz = vc.rdot.tolist()
    rho = math.hypot(rx, rz)
    alpha = rx * rvz - rz * rvx
    return TemplateState(
        r=(rx, rz),
        rdot=(rvx, rvz),
        rho=rho,
        rho_dot=(rx * rvx + rz * rvz) / rho,
        psi=math.atan2(rz, rx),
        psi_dot=alpha / (rho * rho),
        alpha=alpha,
        ell=ell,
        rho_phys=rho_p,
        rho_dot_phys=(dx * vx + dz * vz) / rho_p,
        psi_phys=math.atan2(dz, dx),
        coordinates=coordinates,
    )
