"""``feedback_linearizing``: the classical pitch-first anchoring of Prop. 3, (42) (App. C).

Construction: tau = tau_phi + tau_T with
* tau_phi = B^T A_theta^dagger c_phi u_phi / |B^T A_theta^dagger c_phi|^2 (42), the
  minimum-norm efforts that produce the pitch moment u_phi (15), so (17) holds exactly;
* tau_T the efforts of the pitch-neutral toe force v~ (c_phi . v~ = 0) whose net force on
  the CoM is the template force F_T. The template controller is fed the *physical* CoM
  (``template_coordinates = "physical"``): the template force is applied to p, not to r.
The CoM then also feels -I_bar A_theta^{dagger T} B tau_phi, the u_phi "defect" of App. C.
For a leg at the CoM (d = 0) (42) coincides with Prop. 1's c_phi^dagger u_phi (Remark 6).
Under the own model's actuator limits tau_T is kept and tau_phi scaled
(:func:`~controllers.anchoring.pointwise.saturate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.anchoring.kernels import FEEDBACK_LINEARIZING
from controllers.anchoring.pointwise import (
    PointwiseBackend,
    PointwiseOptions,
    StanceGeometry,
    saturate,
)
from controllers.errors import UnsupportedPairing
from controllers.interface import Capabilities, ControlResult, TemplateCommand
from controllers.tolerances import PROP3_MIN_RTOL
from plants import HybridState

__all__ = ["FeedbackLinearizingBackend", "FeedbackLinearizingOptions"]


@dataclass(frozen=True)
class FeedbackLinearizingOptions(PointwiseOptions):
    """Options of ``feedback_linearizing``: those of every pointwise backend
    (:class:`~controllers.anchoring.pointwise.PointwiseOptions`)."""


class FeedbackLinearizingBackend(PointwiseBackend):
    """Prop. 3 anchoring; the pitch gains of (15) come with the task."""

    name = "feedback_linearizing"
    capabilities = Capabilities(
        templates=frozenset({"UA", "CFA", "FA"}),
        max_contacts=4,
        needs_prop3=True,
        template_coordinates="physical",
    )
    Options = FeedbackLinearizingOptions
    kernel_law = FEEDBACK_LINEARIZING

    def _compute_general(
        self, start: float, command: TemplateCommand, geo: StanceGeometry, u_phi: float
    ) -> ControlResult:
        # A_theta^dagger c_phi, leg by leg (R Dg_j)^{-1} c_j, then B^T picks actuated joints
        a_dag_c = np.concatenate(
            [np.linalg.solve(a, geo.c[2 * j : 2 * j + 2]) for j, a in enumerate(geo.jacobians)]
        )
        b_t = a_dag_c[self.actuated]
        norm2 = float(b_t @ b_t)
        if norm2 < PROP3_MIN_RTOL * max(1.0, geo.c_sq):
            raise UnsupportedPairing(
                f"Prop. 3 fails here: |B^T A_theta^dagger c_phi|^2 = {norm2:.3g}; allowed: > 0"
            )
        tau_phi = b_t * (u_phi / norm2)
        gen_phi = np.zeros(2 * len(self.legs))
        gen_phi[self.actuated] = tau_phi
        lam_phi = np.concatenate(
            [np.linalg.solve(a.T, gen_phi[2 * j : 2 * j + 2]) for j, a in enumerate(geo.jacobians)]
        )
        v = self.template_input(command, geo)
        tau_t = self.efforts(self.joint_forces(geo, v), "the template force")
        sat = saturate(tau_t.tolist(), tau_phi.tolist(), *geo.bounds)
        return self.saturated_result(start, geo, sat, u_phi, v, lam_phi)

    def _compute_single(
        self, start: float, state: HybridState, command: TemplateCommand
    ) -> ControlResult:
        """(42) plus the pitch-neutral template force for one leg, in scalars."""
        leg = self.single_leg(state)
        u_phi = self.single_pitch_input(command, leg)
        det = leg.a00 * leg.a11 - leg.a01 * leg.a10
        cx, cz = -leg.rz, leg.rx
        b = [(leg.a11 * cx - leg.a01 * cz) / det, (leg.a00 * cz - leg.a10 * cx) / det]  # A^-1 c
        act = self.actuated.tolist()
        norm2 = sum(b[i] * b[i] for i in act)
        if norm2 < PROP3_MIN_RTOL * max(1.0, leg.c_sq):
            raise UnsupportedPairing(
                f"Prop. 3 fails here: |B^T A_theta^dagger c_phi|^2 = {norm2:.3g}; allowed: > 0"
            )
        g = [b[i] * u_phi / norm2 if i in act else 0.0 for i in range(2)]  # B tau_phi
        lpx = (leg.a11 * g[0] - leg.a10 * g[1]) / det  # lambda_phi = A^-T B tau_phi
        lpz = (leg.a00 * g[1] - leg.a01 * g[0]) / det
        vx, vz = self.single_template_input(command, leg)
        tau_t = self.single_efforts(
            leg.a00 * vx + leg.a10 * vz, leg.a01 * vx + leg.a11 * vz, "the template force"
        )
        sat = saturate(tau_t.tolist(), [g[i] for i in act], *self.single_bounds(state, leg))
        return self.single_saturated_result(start, sat, u_phi, (vx, vz), (lpx, lpz))
