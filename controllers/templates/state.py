"""Template coordinates of a stance state: the virtual leg in polar form and its momenta.

Angles: psi = atan2(r_z, r_x) (counter-clockwise from +x), so rdot = rhodot rhat +
rho psidot J rhat and alpha = rho^2 psidot = (J r)^T rdot (31).
"""

from __future__ import annotations

import math
from typing import Literal

from controllers.interface import TemplateState
from controllers.templates.virtual_com import virtual_com
from plants import FloatingTorsoModel, HybridState

__all__ = ["template_state"]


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
        # h = a + R(theta) (p - a), theta = kappa e / |p - a|^2 (controllers.templates.virtual_com)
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
