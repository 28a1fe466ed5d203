"""``decoupled``: input-decoupled anchoring of Prop. 1, (14)-(15).

B tau = A_theta^T (c_phi^dagger u_phi + v~) with c_phi . v~ = 0 (14) and u_phi from (15):
the pitch obeys (17) and the virtual CoM r (12) feels -I_bar v~ = F_T and not u_phi (13).
Needs Prop. 1's condition A_theta^T c_phi in Im B at every step; when it fails the call
raises :class:`~controllers.errors.UnsupportedPairing` naming the condition. Under the own
model's actuator limits the efforts of v~ are kept and the pitch input is scaled
(:func:`~controllers.anchoring.pointwise.saturate`).
"""

from __future__ import annotations

from dataclasses import dataclass

from controllers.anchoring.kernels import DECOUPLED
from controllers.anchoring.pointwise import (
    PointwiseBackend,
    PointwiseOptions,
    StanceGeometry,
    saturate,
)
from controllers.errors import UnsupportedPairing
from controllers.interface import Capabilities, ControlResult, TemplateCommand
from plants import HybridState

__all__ = ["DecoupledBackend", "DecoupledOptions"]


@dataclass(frozen=True)
class DecoupledOptions(PointwiseOptions):
    """Options of ``decoupled``: those of every pointwise backend
    (:class:`~controllers.anchoring.pointwise.PointwiseOptions`)."""


class DecoupledBackend(PointwiseBackend):
    """Prop. 1 anchoring; the pitch gains of (15) come with the task."""

    name = "decoupled"
    capabilities = Capabilities(
        templates=frozenset({"UA", "CFA", "FA"}),
        max_contacts=4,
        needs_prop1=True,
        template_coordinates="virtual",
    )
    Options = DecoupledOptions
    kernel_law = DECOUPLED

    def _compute_general(
        self, start: float, command: TemplateCommand, geo: StanceGeometry, u_phi: float
    ) -> ControlResult:
        v = self.template_input(command, geo)
        lam_phi = geo.c * (u_phi / geo.c_sq)  # c_phi^dagger u_phi (14)
        try:
            tau_phi = self.efforts(
                self.joint_forces(geo, lam_phi), "the pitch input c_phi^dagger u_phi"
            )
        except UnsupportedPairing as err:
            raise UnsupportedPairing(
                f"{err}: Prop. 1's condition A_theta^T c_phi in Im B fails here"
            ) from None
        tau_t = self.efforts(self.joint_forces(geo, v), "the template input v~")
        sat = saturate(tau_t.tolist(), tau_phi.tolist(), *geo.bounds)
        return self.saturated_result(start, geo, sat, u_phi, v, lam_phi)

    def _compute_single(
        self, start: float, state: HybridState, command: TemplateCommand
    ) -> ControlResult:
        """(14)-(15) for one leg in scalars (same formulas as the general path)."""
        leg = self.single_leg(state)
        u_phi = self.single_pitch_input(command, leg)
        vx, vz = self.single_template_input(command, leg)
        k = u_phi / leg.c_sq
        px, pz = -leg.rz * k, leg.rx * k  # c_phi^dagger u_phi, c = J (a - p)
        try:
            tau_phi = self.single_efforts(
                leg.a00 * px + leg.a10 * pz,
                leg.a01 * px + leg.a11 * pz,
                "the pitch input c_phi^dagger u_phi",
            )
        except UnsupportedPairing as err:
            raise UnsupportedPairing(
                f"{err}: Prop. 1's condition A_theta^T c_phi in Im B fails here"
            ) from None
        tau_t = self.single_efforts(
            leg.a00 * vx + leg.a10 * vz, leg.a01 * vx + leg.a11 * vz, "the template input v~"
        )
        sat = saturate(tau_t.tolist(), tau_phi.tolist(), *self.single_bounds(state, leg))
        return self.single_saturated_result(start, sat, u_phi, (vx, vz), (px, pz))
