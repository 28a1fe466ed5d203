"""The control stack: template controller + anchoring backend as one ``plants.Controller``.

Each control step: in flight the template controller places the legs; in stance the stack
(re)starts the backend on a change of contact set, computes the template state from the
controller's own model (virtual CoM for input-decoupled backends, physical CoM otherwise, as
the backend declares), asks the template controller for a :class:`TemplateCommand` and the
backend for the efforts. Diagnostics logged every step (NaN where they do not apply):

``template_mode`` (see :data:`MODE_CODES`), ``u_phi`` [N m], ``u_c`` [N], ``chi`` [-],
``force_x, force_z`` (the template force F_T) [N],
``status`` (index in :class:`~controllers.interface.Status`), ``build_time_s``,
``solve_time_s``, ``backend_time_s`` [s], ``iterations``, plus the template controller's and
the backend's own diagnostics. Template coordinates (virtual CoM, alpha, ...) are not logged
here: they follow from the logged state and the controller's model
(:func:`controllers.templates.state.template_state`), and the 1 kHz loop does not pay for them.
"""

from __future__ import annotations

import numpy as np

from controllers.interface import (
    AnchoringBackend,
    AnchoringTask,
    ProblemSize,
    Status,
    TemplateController,
)
from controllers.templates.state import template_state
from plants import Actuation, FloatingTorsoModel, HybridState

__all__ = ["MODE_CODES", "ControlStack"]

#: Numeric codes of template modes in trajectories.
MODE_CODES = {"flight": 0, "wait": 1, "push": 2, "servo": 3, "passive": 4}
_STATUS_CODES = {s: i for i, s in enumerate(Status)}


class ControlStack:
    """``plants.Controller`` made of a template controller and an anchoring backend.

    Parameters
    ----------
    model : FloatingTorsoModel
        The controller's *own* model (never the simulated plant's).
    template : TemplateController
        The template layer.
    backend : AnchoringBackend
        The anchoring layer.
    control_period : float
        The loop's control period [s] (1 / control_rate), told to the backend every stance.
    pitch_gains : tuple of float
        (k_p [N m/rad], k_d [N m s/rad]) of (15), told to the backend every stance.
    virtual_method : {"exact", "series"}
        How the virtual CoM is computed (``controllers.templates.virtual_com``).
    series_order : int
        Lemma 2 order K with ``virtual_method="series"``.
    """

    def __init__(
        self,
        model: FloatingTorsoModel,
        template: TemplateController,
        backend: AnchoringBackend,
        *,
        control_period: float,
        pitch_gains: tuple[float, float],
        virtual_method: str = "exact",
        series_order: int = 2,
    ) -> None:
        self.model, self.template, self.backend = model, template, backend
        self.virtual_method, self.series_order = virtual_method, series_order
        self.control_period, self.pitch_gains = control_period, pitch_gains
        self.coordinates = backend.capabilities.template_coordinates
        self._legs: tuple[int, ...] = ()
        self._zero = np.zeros(model.m)
        #: The last solver problem size a backend reported (None without a solver).
        self.last_problem: ProblemSize | None = None

    def __call__(self, state: HybridState) -> Actuation:
        legs = state.stance_legs
        if not legs:
            self._legs = ()
            cmd = self.template.flight(self.model, state)
            diag = {"template_mode": float(MODE_CODES["flight"]), **cmd.diagnostics}
            return Actuation(tau=self._zero, flight_joints=cmd.flight_joints, diagnostics=diag)
        coordinates = self.coordinates if self.template.uses_template_coordinates else "physical"
        ts = template_state(
            self.model,
            state,
            self.template.phi_target,
            coordinates,
            self.virtual_method,
            self.series_order,
            legs,
        )
        if legs != self._legs:
            self._legs = legs
            task = AnchoringTask(legs, self.control_period, self.pitch_gains)
            self.backend.reset(self.model, task)
            self.template.needs_reference = self.backend.capabilities.horizon
            self.template.touchdown(self.model, state, ts)
        cmd = self.template.stance(self.model, state, ts)
        res = self.backend.compute(state.t, state, cmd)
        if res.problem is not None:
            self.last_problem = res.problem
        diag = {
            "template_mode": MODE_CODES.get(cmd.mode, -1),
            "u_phi": res.u_phi,
            "u_c": cmd.u_c,
            "chi": cmd.chi,
            "force_x": float(cmd.force[0]),
            "force_z": float(cmd.force[1]),
            "status": _STATUS_CODES[res.status],
            "build_time_s": res.build_time_s,
            "solve_time_s": res.solve_time_s,
            "backend_time_s": res.total_time_s,
            "iterations": res.iterations,
        }
        if cmd.diagnostics:
            diag.update(cmd.diagnostics)
        if res.extras:
            diag.update(res.extras)
        release = tuple(cmd.release and c for c in state.contact) if cmd.release else None
        return Actuation(tau=res.tau, release=release, diagnostics=diag)
