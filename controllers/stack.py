"""The control stack: template controller + anchoring backend as one ``plants.Controller``.

Each control step: in flight the template controller places the legs; in stance the stack
(re)starts the backend with an :class:`~controllers.interface.AnchoringTask` and the template
controller (``touchdown``) on a change of contact set, computes the template state from the
controller's own model (virtual CoM for input-decoupled backends, physical CoM otherwise, as
the backend declares), asks the template controller for a :class:`TemplateCommand` (with the
horizon reference exactly when the backend declares ``horizon``) and the backend for the
efforts. Diagnostics logged every step (NaN where they do not apply):

``template_mode`` (see :data:`MODE_CODES`), ``u_phi`` [N m], ``u_c`` [N], ``chi`` [-],
``force_x, force_z`` (the template force F_T) [N],
``status`` (index in :class:`~controllers.interface.Status`), ``build_time_s``,
``solve_time_s``, ``backend_time_s`` [s], ``iterations``, the problem size of solver-based
backends (:data:`~controllers.interface.PROBLEM_COLUMNS`), plus the template controller's and
the backend's own diagnostics. Template coordinates (virtual CoM, alpha, ...) are not logged
here: they follow from the logged state and the controller's model
(:func:`controllers.templates.state.template_state`), and the 1 kHz loop does not pay for them.
"""

from __future__ import annotations

import numpy as np

from common.errors import check_array, check_range
from common.suggest import unknown_choice
from controllers.errors import ControllerError
from controllers.fused import FusedStep
from controllers.interface import (
    AnchoringBackend,
    AnchoringTask,
    Status,
    TemplateController,
    problem_columns,
)
from controllers.templates.state import template_state
from controllers.templates.virtual_com import METHODS, Method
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
        The anchoring layer; :meth:`~AnchoringBackend.reset` on every change of contact set.
    control_period : float
        Period of the control loop [s], > 0 (the scenario's 1 / control_rate).
    pitch_gains : (float, float)
        (k_p, k_d) of the pitch loop (15) [N m/rad, N m s/rad], handed to the backend with
        each stance's :class:`~controllers.interface.AnchoringTask`.
    virtual_method : {"exact", "series", "flow"}
        How the virtual CoM is computed (:func:`controllers.templates.virtual_com.virtual_com`).
    series_order : int
        Lemma 2 order K >= 0 with ``virtual_method="series"`` (K = 1 is (19)).

    Attributes
    ----------
    task : AnchoringTask or None
        The task of the current (or last) stance.

    The steps of a stance after its first run as one fused compiled call when the template
    and the backend both provide their part (:mod:`controllers.fused`); otherwise, and as
    the readable reference, the composed path above.
    """

    def __init__(
        self,
        model: FloatingTorsoModel,
        template: TemplateController,
        backend: AnchoringBackend,
        *,
        control_period: float,
        pitch_gains: tuple[float, float],
        virtual_method: Method = "exact",
        series_order: int = 2,
    ) -> None:
        self.model, self.template, self.backend = model, template, backend
        self.control_period = check_range("control_period", control_period, low=0.0, unit="s")
        gains = check_array("pitch_gains", pitch_gains, (2,))
        self.pitch_gains = (float(gains[0]), float(gains[1]))
        if virtual_method not in METHODS:
            raise ControllerError(unknown_choice("virtual_method", virtual_method, METHODS))
        if not isinstance(series_order, int) or series_order < 0:
            raise ControllerError(f"series_order = {series_order!r}; allowed: an integer >= 0")
        self.virtual_method, self.series_order = virtual_method, series_order
        # the CoM the template state describes: the backend's, unless the template reads
        # only physical coordinates (then the virtual-CoM map is skipped every step)
        self.coordinates = (
            backend.capabilities.template_coordinates
            if template.uses_template_coordinates
            else "physical"
        )
        self._horizon = backend.capabilities.horizon
        self._legs: tuple[int, ...] = ()
        self._zero = np.zeros(model.m)
        self.task: AnchoringTask | None = None
        self._fused: FusedStep | None = None

    @property
    def fused_step(self) -> FusedStep | None:
        """The fused step of the current stance (:mod:`controllers.fused`), None when the
        composed path runs it."""
        return self._fused

    def __call__(self, state: HybridState) -> Actuation:
        fused = self._fused
        if fused is not None:  # the stance's fused step (controllers.fused)
            if state.contact == fused.contact:
                act = fused(state)
                if act is not None:
                    return act
            else:
                fused.sync()  # the stance ended: the template's memory back onto it
            self._fused = None  # another stance, or the composed path takes over
        legs = state.stance_legs
        if not legs:
            self._legs = ()
            cmd = self.template.flight(self.model, state)
            diag = {"template_mode": float(MODE_CODES["flight"]), **cmd.diagnostics}
            return Actuation(tau=self._zero, flight_joints=cmd.flight_joints, diagnostics=diag)
        ts = template_state(
            self.model,
            state,
            self.template.phi_target,
            self.coordinates,
            self.virtual_method,
            self.series_order,
            legs,
        )
        touchdown = legs != self._legs
        if touchdown:
            self._legs = legs
            self.task = AnchoringTask(legs, self.control_period, self.pitch_gains)
            self.backend.reset(self.model, self.task)
            self.template.touchdown(self.model, state, ts)
        cmd = self.template.stance(self.model, state, ts, reference=self._horizon)
        res = self.backend.compute(state.t, state, cmd)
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
        if res.problem is not None:
            diag.update(problem_columns(res.problem))
        if cmd.diagnostics:
            diag.update(cmd.diagnostics)
        if res.extras:
            diag.update(res.extras)
        release = tuple(cmd.release and c for c in state.contact) if cmd.release else None
        if touchdown and not self._horizon:
            self._fused = self._fuse(state, legs)
        return Actuation(tau=res.tau, release=release, diagnostics=diag)

    def _fuse(self, state: HybridState, legs: tuple[int, ...]) -> FusedStep | None:
        """The fused step of the rest of this stance when the template and the backend both
        provide their part (:mod:`controllers.fused`), else None."""
        backend = self.backend.fused_anchoring()
        if backend is None:
            return None
        template = self.template.fused_stance(
            self.model, state, self.coordinates, self.virtual_method
        )
        if template is None:
            return None
        return FusedStep(template, backend, state.contact, legs, self.model.m)
