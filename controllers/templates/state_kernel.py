"""Compiled template coordinates: :func:`controllers.templates.state.template_state` (the
readable reference) for the fused control step (:mod:`controllers.fused`), on scalars.

The virtual CoM is the exact map of :mod:`controllers.templates.virtual_com`: for one toe the
CoM rotated about it by kappa e / |p - a|^2 (as ``template_state`` writes it), for k toes
h = abar + R(omega e) (p - abar), omega = kappa / (|p - abar|^2 + S / k) (as ``_exact``).
"""

from __future__ import annotations

import math

from plants.kernels import njit

__all__ = ["template_coordinates"]


@njit
def template_coordinates(x, xdot, toes, kappa: float, phi_target: float, virtual: bool):
    """(r_x, r_z [m], rdot_x, rdot_z [m/s], rho [m], rho_dot [m/s], psi [rad], alpha
    [m^2/s], ell [m^2/s], rho_phys [m], rho_dot_phys [m/s], psi_phys [rad]) of the stance
    with the toes ``toes`` (k, 2): the fields of :class:`~controllers.interface.TemplateState`
    for the virtual CoM (``virtual``) or the physical one, relative to the toe centroid."""
    k = toes.shape[0]
    ax = az = 0.0
    for j in range(k):
        ax += toes[j, 0]
        az += toes[j, 1]
    if k > 1:
        ax, az = ax / k, az / k
    vx, vz, w = xdot[0], xdot[1], xdot[2]
    dx, dz = x[0] - ax, x[1] - az  # p - abar
    rho_p = math.hypot(dx, dz)
    ell = dx * vz - dz * vx + kappa * w
    rx, rz, rvx, rvz = dx, dz, vx, vz
    e = x[2] - phi_target
    if virtual and k == 1:
        rho2 = rho_p * rho_p
        th = kappa * e / rho2
        thdot = kappa * w / rho2 - 2.0 * kappa * e * (dx * vx + dz * vz) / (rho2 * rho2)
        c, s = math.cos(th), math.sin(th)
        rx, rz = c * dx - s * dz, s * dx + c * dz
        rvx = c * vx - s * vz - rz * thdot
        rvz = s * vx + c * vz + rx * thdot
    elif virtual:
        spread = 0.0
        for j in range(k):
            spread += (toes[j, 0] - ax) ** 2 + (toes[j, 1] - az) ** 2
        den = dx * dx + dz * dz + spread / k
        omega = kappa / den
        c, s = math.cos(omega * e), math.sin(omega * e)
        rx, rz = c * dx - s * dz, s * dx + c * dz
        gx, gz = -2.0 * e * kappa * dx / (den * den), -2.0 * e * kappa * dz / (den * den)
        # rdot = (R + (J r) grad_theta^T) pdot + omega (J r) phidot
        along = gx * vx + gz * vz
        rvx = (c * vx - s * vz) - rz * along - omega * rz * w
        rvz = (s * vx + c * vz) + rx * along + omega * rx * w
    rho = math.hypot(rx, rz)
    alpha = rx * rvz - rz * rvx
    return (
        rx, rz, rvx, rvz, rho, (rx * rvx + rz * rvz) / rho, math.atan2(rz, rx), alpha, ell,
        rho_p, (dx * vx + dz * vz) / rho_p, math.atan2(dz, dx),
    )  # fmt: skip
