"""The fused control step: a stance step's template law and anchoring in one compiled call.

The capability (described here, once)
-------------------------------------
A template controller may offer its per-step stance work, and an anchoring backend its
per-step anchoring, as *parts* of one compiled kernel: after a stance's first step (the
touchdown: :meth:`~controllers.interface.AnchoringBackend.reset`, the plan, one ordinary
step) :class:`~controllers.stack.ControlStack` asks
:meth:`~controllers.interface.TemplateController.fused_stance` and
:meth:`~controllers.interface.AnchoringBackend.fused_anchoring` for a
:class:`~controllers.interface.FusedPart` each (both default to None). When both answer,
the remaining steps of the stance are one :class:`FusedStep` call: one numba call
(:func:`fused_step`; a solver-based backend: :func:`fused_qp_build`, its solver, and
:func:`fused_qp_finish`) on flat arrays packed at touchdown, and a lean Python shell that
builds the :class:`plants.Actuation` with the same diagnostics as the composed path (fixed
keys; ``backend_time_s`` is the fused call's time, template included, and a solver-based
step's ``build_time_s`` the first kernel's). Backends and templates stay what they are
(:class:`~controllers.interface.AnchoringBackend`, ``TemplateController``): the composed
path (``stance`` then ``compute``) is the readable reference, it runs whenever either part
is missing, the compiled switch (:func:`plants.kernels.compiled`) is off, or the kernel
defers (a non-finite input, a singular leg, a law the state does not admit: the composed
path then runs the step and the rest of the stance, and raises the exact error). A
template's per-stance memory (the leap's push flags, the paper leap's filter) lives in the
packed parameters during the fused steps and is written back onto the controller
(``FusedPart.sync``) when the composed path takes over and when the stance ends.
``tests/test_compiled.py`` checks both paths equal to 1e-12, diagnostics included.

Parts (``FusedPart.code``): templates :data:`~controllers.interface.TEMPLATE_IMPROVED_LEAP`
(:func:`~controllers.templates.leap_kernel.leap_fused_step`),
:data:`~controllers.interface.TEMPLATE_PAPER_LEAP` (``paper_fused_step``, one toe, physical
or exact virtual CoM) and :data:`~controllers.interface.TEMPLATE_FA_SERVO`
(:func:`~controllers.templates.servo_kernel.servo_fused_step`, double stance); backends
:data:`~controllers.interface.BACKEND_POINTWISE` (``decoupled``, ``feedback_linearizing``:
:func:`~controllers.anchoring.kernels.pointwise_fused_step`) and
:data:`~controllers.interface.BACKEND_TRACTION_QP` (the one-leg QP's build and result around
its solver).

Packed arrays: ``params`` = :data:`HEAD` entries (template code, backend code, offset of the
backend block, number of template and backend diagnostics, k stance legs) and the stance
legs' indices, then the template's block, then the backend's. ``out`` = status (0, or
nonzero: the composed path must run), release (0/1), the template force F_T (2) [N], the
template's then the backend's diagnostics, the whole model's efforts (m) [N or N m], then the
QP's scratch.
"""

from __future__ import annotations

import math
import time

import numpy as np

from controllers.anchoring.kernels import (
    TRACTION_SCRATCH,
    pointwise_fused_step,
    traction_fused_build,
    traction_fused_finish,
)
from controllers.interface import (
    BACKEND_POINTWISE,
    BACKEND_TRACTION_QP,
    TEMPLATE_FA_SERVO,
    TEMPLATE_IMPROVED_LEAP,
    TEMPLATE_PAPER_LEAP,
    FusedPart,
    Status,
)
from controllers.templates.leap_kernel import leap_fused_step, paper_fused_step
from controllers.templates.servo_kernel import servo_fused_step
from plants import Actuation, HybridState
from plants.kernels import njit

__all__ = ["HEAD", "FusedStep", "fused_qp_build", "fused_qp_finish", "fused_step"]

#: Entries of ``params`` before the stance legs' indices (module docstring).
HEAD = 6
#: Entries of ``out`` before the diagnostics: status, release, F_T.
_OUT_DIAG = 4
_STATUS_CODES = {s: float(i) for i, s in enumerate(Status)}
_new = tuple.__new__


@njit
def _prologue(params, x, xdot, toes_all, t, out):
    """Finite inputs of the right sizes, the stance toes, the template part (``out``'s
    release, F_T and template diagnostics); returns (stance toes (k, 2), pitch target of
    (15) [rad]) or sets the status."""
    k = int(params[5])
    o = HEAD + k
    toes = np.empty((k, 2))
    ok = x.shape[0] == 3 and xdot.shape[0] == 3 and toes_all.shape[1] == 2 and math.isfinite(t)
    for i in range(3):
        ok = ok and math.isfinite(x[i]) and math.isfinite(xdot[i])
    for j in range(k):
        leg = int(params[HEAD + j])
        ok = ok and leg < toes_all.shape[0]
        if ok:
            toes[j, 0], toes[j, 1] = toes_all[leg, 0], toes_all[leg, 1]
            ok = math.isfinite(toes[j, 0] + toes[j, 1])
    if not ok:
        out[0] = 1.0
        return toes, math.nan
    block = params[o : int(params[2])]
    force, diag = out[2:4], out[_OUT_DIAG : _OUT_DIAG + int(params[3])]
    code = params[0]
    if code == TEMPLATE_IMPROVED_LEAP:
        release, phi_ref = leap_fused_step(block, x, xdot, toes, t, force, diag)
    elif code == TEMPLATE_PAPER_LEAP:
        release, phi_ref = paper_fused_step(block, x, xdot, toes, t, force, diag)
    elif code == TEMPLATE_FA_SERVO:
        release, phi_ref = servo_fused_step(block, x, xdot, toes, t, force, diag)
    else:
        release, phi_ref = False, math.nan
    out[0] = 0.0 if math.isfinite(phi_ref) else 2.0
    out[1] = 1.0 if release else 0.0
    return toes, phi_ref


@njit
def fused_step(params, x, xdot, toes_all, t: float, out) -> None:
    """One fused control step of a pointwise backend (module docstring) into ``out``."""
    toes, phi_ref = _prologue(params, x, xdot, toes_all, t, out)
    if out[0] != 0.0:
        return
    nt, nb, b = int(params[3]), int(params[4]), int(params[2])
    d = _OUT_DIAG + nt
    status = 3.0
    if params[1] == BACKEND_POINTWISE:
        m = out.shape[0] - d - nb
        status = 10.0 + pointwise_fused_step(
            params[b:], x, xdot, toes, out[2:4], phi_ref, out[d : d + nb], out[d + nb : d + nb + m]
        )
    if status != 10.0:
        out[0] = status


@njit
def fused_qp_build(params, x, xdot, toes_all, t: float, out, f, a) -> None:
    """The first kernel of a solver-based fused step: the template part and the QP's f
    and A in place (module docstring)."""
    toes, phi_ref = _prologue(params, x, xdot, toes_all, t, out)
    if out[0] != 0.0:
        return
    scratch = out[out.shape[0] - TRACTION_SCRATCH :]
    status = 3.0
    if params[1] == BACKEND_TRACTION_QP:
        b = int(params[2])
        status = 10.0 + traction_fused_build(
            params[b:], x, xdot, toes, out[2:4], phi_ref, f, a, scratch
        )
    if status != 10.0:
        out[0] = status


@njit
def fused_qp_finish(params, solution, solved: bool, out) -> None:
    """The second kernel: the backend's result from the solver's ``solution``."""
    nt, nb, b = int(params[3]), int(params[4]), int(params[2])
    d = _OUT_DIAG + nt
    end = out.shape[0] - TRACTION_SCRATCH
    scratch = out[end:]
    traction_fused_finish(params[b:], solution, solved, scratch, out[d : d + nb], out[d + nb : end])


class FusedStep:
    """The stack's fused stance step (module docstring): the packed arrays of one stance and
    the shell that calls the kernel(s) and builds the :class:`~plants.Actuation`.

    Parameters
    ----------
    template, backend : FusedPart
        The two parts.
    contact : tuple of bool
        The contact of the stance (a step with another contact is not this stance's).
    legs : tuple of int
        The stance legs.
    m : int
        Actuators of the whole model.

    Attributes
    ----------
    params : ndarray
        The packed parameters of the stance (module docstring).
    size : int
        Entries of the step's ``out``.
    diag_slice, tau_slice : slice
        Where ``out`` holds the step's diagnostics (:attr:`keys`) and the efforts.
    """

    def __init__(
        self,
        template: FusedPart,
        backend: FusedPart,
        contact: tuple[bool, ...],
        legs: tuple[int, ...],
        m: int,
    ) -> None:
        k = len(legs)
        t_end = HEAD + k + template.params.size
        head = (template.code, backend.code, t_end, len(template.keys), len(backend.keys), k)
        self.params = np.concatenate((head, legs, template.params, backend.params))
        self.keys = template.keys + backend.keys
        self.base = {**template.constants, **backend.constants}
        self.contact, self.release = contact, tuple(contact)
        self._template_slice = slice(HEAD + k, t_end)
        self._sync = template.sync
        self.diag_slice = slice(_OUT_DIAG, _OUT_DIAG + len(self.keys))
        self.tau_slice = slice(self.diag_slice.stop, self.diag_slice.stop + m)
        self._qp = backend.qp
        self.size = self.tau_slice.stop + (TRACTION_SCRATCH if backend.qp else 0)

    def __call__(self, state: HybridState) -> Actuation | None:
        """The step's actuation; None when the composed path must run it (the template's
        memory is then synced back onto the controller)."""
        act = self._step(state.t, state.x, state.xdot, state.toes)
        if act is None:
            self.sync()
        return act

    def sync(self) -> None:
        """Write the template's memory (it lives in :attr:`params` during the fused steps)
        back onto the template controller: before its Python path takes over, and when the
        stance ends."""
        if self._sync is not None:
            self._sync(self.params[self._template_slice])

    def _step(
        self, t: float, x: np.ndarray, xdot: np.ndarray, toes: np.ndarray
    ) -> Actuation | None:
        out = np.empty(self.size)
        clock = time.perf_counter
        start = clock()
        qp, params, i = self._qp, self.params, self._template_slice.start
        memory = params[i], params[i + 1]  # the template's memory before the step
        try:
            if qp is None:
                fused_step(params, x, xdot, toes, t, out)
            else:
                fused_qp_build(params, x, xdot, toes, t, out, qp[2], qp[3])
        except Exception:  # inputs numba cannot take, or a kernel that raised
            out[0] = 1.0
        if out[0]:  # deferred: the composed path runs the step from the memory before it
            params[i], params[i + 1] = memory
            return None
        if qp is None:
            values = out.tolist()
            diag = self.base.copy()
            diag["backend_time_s"] = clock() - start
        else:
            build = clock() - start
            qp[0]()  # the solver's update of f and A
            sol = qp[1]()
            status = sol.status
            solved = status is Status.OK or status is Status.INACCURATE
            fused_qp_finish(self.params, sol.x, solved, out)
            values = out.tolist()
            diag = self.base.copy()
            diag["backend_time_s"] = clock() - start
            diag["build_time_s"], diag["solve_time_s"] = build, sol.solve_time_s
            diag["status"], diag["iterations"] = _STATUS_CODES[status], float(sol.iterations)
        diag.update(zip(self.keys, values[self.diag_slice]))
        release = self.release if values[1] else None
        # tuple.__new__: the NamedTuple's own __new__ is a Python function (~0.3 us)
        return _new(Actuation, (out[self.tau_slice], None, release, diag))
