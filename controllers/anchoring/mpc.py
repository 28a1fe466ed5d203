"""``mpc``: the batch (condensed) MPC whole-body controller of App. D, (43)-(44).

Every ``recompute_period`` (10 ms as in the paper) the backend relinearizes the model of
:mod:`controllers.anchoring.mpc_model` (one toe force per stance toe: App. D's single toe, or
the biped's two in double stance) at the measured state (Upsilon0 = 0 by default), in closed
form, discretizes it (ZOH, dt = 1 ms), condenses the horizon (N = 100) and solves the QP for
the toe force plan; every control step it applies the planned toe forces of the current step
through the controller's own model (B tau = A_theta^T Upsilon, Sec. II), re-mapped onto what
the actuators and the friction cone allow at that step (below).

Passive legs (the hopper's radial spring (24), joint damping): the toe force of a leg is
Upsilon = W^{-T} (tau - G_theta - C theta_dot) (top row of (5)), the passive part
d = -W^{-T} (G_theta + C theta_dot) a known drift of the state. The decision is the
actuated part v = Upsilon - d: the drift joins the dynamics (an affine input per stage,
evaluated on the same predicted states as the effort rows below), the friction rows bound
v + d, the effort rows bound W^T v, and an unactuated joint gets the effort row
W_i^T v = 0 (its effort bounds are [0, 0]: only the spring or damper acts on it).

Two QP forms with the same optimum:
* ``form="paper"``: the (2k + 1) N inputs u_k = (Upsilon_k, 1) with the equality A_g u_k = 1
  and the friction rows A_mu u_k <= 0 of every toe for *every* input k = 0..N-1 (App. D
  writes 1..N-1). Kept for validation and the paper's problem size (one toe: nnz(H) = 70000
  at N = 100, Upsilon0 = 0).
* ``form="fast"``: the constant input substituted (2k N inputs), and with ``cone=True`` cone
  coordinates w_k = T v_k >= -T d_k per toe, T = [[-1, -mu_c], [1, -mu_c]] (w >= 0 is
  |f_x| <= -mu_c f_z with the lambda convention of App. D's A_mu), so the friction rows are
  bounds.

Friction and actuator limits (issue 10):
* The friction rows use mu_c = (1 - ``friction_margin``) mu of the controller's model
  (:data:`~controllers.tolerances.FRICTION_MARGIN`: under the held efforts the toe force turns
  within a control period).
* The actuator limits are rows of every form (``actuator_limits``, on by default): the stance
  leg's joint efforts are linear in the toe force at a fixed configuration,
  tau_k = W_k^T Upsilon_k with W_k = R(phi_k) D g(theta_k) the world leg Jacobian (the
  A_theta block of (3)), bounded by the controller's model's ``effort_limits`` (the
  torque-speed line, where finite, at the stage's predicted joint speeds). W_k is evaluated
  on the *previous plan's predicted states*, shifted to the re-plan time and offset to start
  at the measured state (stage 0 exact): the re-plan state's geometry held over 100 ms would
  be wrong by the body's whole motion (~0.2 m and ~0.5 rad at the end of the horizon, tens of
  N m of hip torque at 100 N), the prediction only by how far the body left the previous plan
  in one re-plan period. The first plan of a stance has no prediction and uses the re-plan
  state's geometry. W is evaluated exactly every :data:`GEOMETRY_STRIDE` stages and
  interpolated linearly between (an O(stride^2) error, ~1e-3 relative). What this leaves:
  the stages applied before the next re-plan see the geometry of where the body was
  predicted to be, off by its deviation from that prediction (mm and mrad in 10 ms), which
  the re-map below absorbs and reports (corrections of at most ~0.3 N on the monoped leap).
  In cone coordinates the bound-constrained QP becomes a QP with 2N block-diagonal rows;
  with daqp it keeps the fast path (:class:`~controllers.solvers.daqp_.DaqpBoxSolver`: one
  Cholesky factorization; if the unconstrained minimizer meets the bounds and the rows it is
  the optimum, else daqp's least-distance problem with the rows as C L^{-T}, ordered by
  absolute stage so that daqp's warm start, its last working set, stays aligned with the
  receding horizon). The cost: 2N more rows in that problem, and more re-plans need it when
  the limits bind.
* Re-map between re-plans: at every control step the planned force of the step goes through
  the *current* geometry; if its efforts leave the limits at the current joint speeds or
  the force leaves the mu_c cone (beyond :data:`~controllers.tolerances.REMAP_ATOL`), it is
  replaced by the nearest realizable force (a two-variable QP: the cone rows and the two
  effort rows) and the step reports ``remap_clipped = 1`` and the change ``remap_correction``
  [N]. The efforts are then clipped to the bounds exactly (solver round-off), so the plant
  never saturates a command of the MPC. With the compiled paths on
  (:func:`plants.kernels.compiled`) and no passive forces the re-map runs compiled
  (:mod:`controllers.anchoring.mpc_remap`; ``_realizable`` is its reference, and takes the
  steps whose nearest realizable force is a vertex).

Mode weights Q = P and R for ``wait`` and ``push``: the named set ``weights`` (``"leap"``, this
study's default, :data:`LEAP_WEIGHTS`; ``"paper"``, App. D's :data:`PAPER_WEIGHTS`), each
entry replaceable by ``q_wait``, ``r_wait``, ``q_push``, ``r_push``; the FA servo's mode
``servo`` (:data:`SERVO_WEIGHTS`) and the UA template's ``passive`` (:data:`SLIP_WEIGHTS`)
have one set each, in every named set (App. D has an MPC for the CFA leap only). R's
(f_x, f_z) entries weigh every toe's force. The target y* comes from the template
controller's command: the template's own rollout over the horizon
(``reference="rollout"``, the default: a reference it can follow when the template plans
within the limits) or a constant per-mode target (``"constant"``, App. D's reading). The
input cost |u_k - u*_k|_R^2 is taken about the force the reference itself needs,
u*_k = -m_b (a*_k + g e_z) from the reference's accelerations (split over two toes by the
minimum-norm pitch-neutral split of Prop. 2, less the passive drift), with the rollout, and about
App. D's u* = 0 with a constant target: about zero force, R pulls every plan below a
reference that needs 60-140 N (R (m_b g)^2 alone is worth a 0.13 m/s velocity error per stage
at App. D's R = 0.01), so the MPC lags a rollout it could follow (measured on the monoped
leap tracking the oracle's plan: 0.22 m/s at liftoff about zero, 0.004 m/s about u*). On a
solver failure (a failed status, or an exception from the solver or LAPACK, reported as
status ERROR with its message) the previous plan, shifted, is used (``fallback="previous
plan"``) or zero force if none; a solver that raised is set up afresh at the next re-plan.

The control period comes with every stance's :class:`~controllers.interface.AnchoringTask`;
the re-plan period must be a multiple of it. The pitch gains of the task are not used (the
weights steer the pitch).

Extras per call: ``replanned``, ``plan_index``, ``remap_clipped``, ``remap_correction``; on a
re-plan also ``qp_path`` and the plan's ``active_friction_rows`` and ``active_limit_rows``
(rows within :data:`~controllers.tolerances.ACTIVE_ROW_ATOL` of a bound, over the horizon),
and with ``solver="riccati"`` its Riccati passes ``riccati_passes`` and floating-point
operations ``riccati_flops`` (:mod:`controllers.anchoring.mpc_riccati`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg

from controllers.anchoring.limits import StanceLimits, check_friction_margin
from controllers.anchoring.mpc_model import (
    CondensedCost,
    LinearModel,
    condensed_cost,
    discretize,
    linearize,
    predict,
)
from controllers.anchoring.mpc_reference import CVXPY, solve_reference
from controllers.anchoring.mpc_remap import Remapper
from controllers.anchoring.mpc_riccati import (
    RICCATI,
    RiccatiPlanner,
    StageBuilder,
    problem_size,
    stage_problem,
)
from controllers.errors import (
    ControllerError,
    UnknownSolver,
    check_option_bool,
    check_option_choice,
    check_option_floats,
    check_option_int,
    check_option_range,
)
from controllers.interface import (
    AnchoringBackend,
    AnchoringTask,
    Capabilities,
    ControlResult,
    PredictedHorizon,
    ProblemSize,
    Status,
    TemplateCommand,
)
from controllers.solvers import QPSolver, make_solver, solver_class
from controllers.solvers.daqp_ import BlockRows, DaqpBoxSolver, DaqpSolver
from controllers.tolerances import (
    ACTIVE_ROW_ATOL,
    DAQP_PRIMAL_TOL,
    FRICTION_MARGIN,
    PERIOD_MULTIPLE_RTOL,
    REMAP_ATOL,
    REPLAN_DUE_RTOL,
)
from plants import FloatingTorsoModel, HybridState
from plants.kernels import HAVE_NUMBA, compiled

__all__ = [
    "GEOMETRY_STRIDE",
    "LEAP_WEIGHTS",
    "MAX_HORIZON",
    "PAPER_WEIGHTS",
    "SERVO_WEIGHTS",
    "SLIP_WEIGHTS",
    "SOLVERS",
    "WEIGHT_SETS",
    "MPCBackend",
    "MPCOptions",
]

#: App. D's diagonal weights (Q = P) on y = (p_x, p_z, phi, pdot_x, pdot_z, phidot) and R on
#: u = (f_x, f_z, 1), for the wait and push modes of Fig. 4.
PAPER_WEIGHTS = {
    "wait": ((0.0, 5000.0, 2000.0, 0.0, 50.0, 2.0), (0.01, 0.01, 0.0)),
    "push": ((0.0, 0.0, 10.0, 500.0, 500.0, 10.0), (0.01, 0.01, 0.0)),
}

#: This study's weights for the leap under the actuator limits (``weights="leap"``): App. D's,
#: with the push mode's pitch weight raised from 10 to the wait mode's 2000 1/rad^2. Why:
#: under the limits the pitch and the push compete for the same hip torque, and with 10 the
#: push trades the pitch away (a 0.1 rad error costs 0.1 per stage against 5 for 0.1 m/s of
#: velocity error at 500 s^2/m^2; the issue measured 0.3-0.7 rad lost on short stances).
#: 2000 prices the two task tolerances alike, 2000 x 0.05^2 = 500 x 0.1^2 (0.05 rad and
#: 0.1 m/s at liftoff), so neither is dropped for the other.
LEAP_WEIGHTS = {
    "wait": ((0.0, 5000.0, 2000.0, 0.0, 50.0, 2.0), (0.01, 0.01, 0.0)),
    "push": ((0.0, 0.0, 2000.0, 500.0, 500.0, 10.0), (0.01, 0.01, 0.0)),
}

#: The FA template's velocity servo in double stance (mode ``servo``, the biped's takeoff
#: push): the task is the takeoff velocity within 0.1 m/s and a level pitch within 0.05 rad,
#: so the push set's velocity (500 s^2/m^2) and pitch (2000 1/rad^2) weights price the two
#: tolerances alike (500 x 0.1^2 = 2000 x 0.05^2 = 5 per stage), with the wait set's pitch
#: damping 2 s^2/rad^2. The reference is the servo's own rollout, so its positions are
#: consistent with its velocities and a small weight (50 1/m^2: 0.3 m off costs what
#: 0.1 m/s does) keeps the plan on the path the legs' stroke was sized for, without letting
#: a position error compete with the takeoff velocity.
SERVO_WEIGHTS = {"servo": ((50.0, 50.0, 2000.0, 500.0, 500.0, 2.0), (0.01, 0.01, 0.0))}

#: The UA template (mode ``passive``): the hopper's only decision is the hip torque, which
#: moves the pitch and, through the tangential toe force it implies, the CoM off the SLIP
#: (26) the passive spring makes. Prop. 2.1's task is the pitch: 2000 1/rad^2 as in the
#: leap (0.05 rad costs 5 per stage), with App. D's pitch-rate weight 2 s^2/rad^2: the
#: ratio lets the pitch error close on a time scale sqrt(2 / 2000) s = 32 ms, a quarter of
#: the ~0.13 s stance (20 s^2/rad^2, 0.1 s, left ~0.2 rad of the 0.5 rad landing error at
#: liftoff on the hopper_slip scenario). The SLIP rollout is what the CoM should follow; its
#: weights 500 1/m^2 and 5 s^2/m^2 (0.1 m or 1 m/s off cost 5) let the hip correct the pitch
#: at the price of the few cm and dm/s of CoM deviation the correction needs, instead of
#: trading the pitch away. The friction cone on a toe loaded only by the spring, and the
#: hip's 12 N m, bound the correction more than these weights do.
SLIP_WEIGHTS = {"passive": ((500.0, 500.0, 2000.0, 5.0, 5.0, 2.0), (0.01, 0.01, 0.0))}

#: The named weight sets of the ``weights`` option (the CFA leap's modes; the FA and UA
#: templates' sets join each).
WEIGHT_SETS = {
    name: {**cfa, **SERVO_WEIGHTS, **SLIP_WEIGHTS}
    for name, cfa in (("leap", LEAP_WEIGHTS), ("paper", PAPER_WEIGHTS))
}

#: Accepted values of the ``solver`` option: the QP solvers of the condensed QP, the
#: stage-structured fast path (:mod:`controllers.anchoring.mpc_riccati`) and the cvxpy
#: reference.
SOLVERS = ("daqp", "osqp", "clarabel", RICCATI.name, CVXPY.name)

#: Plans a trial keeps for :meth:`MPCBackend.predicted_horizons` (a 1 s stance re-planned
#: every control period at 1 kHz; each plan holds its (N, 2k) forces).
MAX_KEPT_PLANS = 1000
#: Largest horizon N: the condensed H is (3N)^2 doubles in the paper form (72 MB at
#: N = 1000), the double-integrator condensing keeps an (N^2, 8) coefficient table (64 MB)
#: and a dense Cholesky of H costs (2N)^3 / 3 flops (~3 Gflop, seconds per re-plan): 10x the
#: paper's N = 100 fits a 2-core laptop, more does not run at any useful rate.
MAX_HORIZON = 1000
#: Largest ``max_iter`` accepted (0 keeps the solver's default).
MAX_ITER_LIMIT = 1_000_000

#: The leg Jacobian of the effort rows is evaluated exactly every this many stages (and at
#: the last) and interpolated linearly between: 11 evaluations at N = 100 (~35 us) instead
#: of 100 (~330 us). Over 10 stages (10 ms) the leg turns by <= ~0.1 rad and stretches by
#: <= ~2 cm, so the interpolation error (second order) is ~1e-3 of the efforts.
GEOMETRY_STRIDE = 10

#: Codes of ``qp_path`` in the diagnostics: which way the QP was solved.
_QP_PATHS = {
    "unconstrained": 0.0,
    "ldp": 2.0,
    "daqp": 3.0,
    "osqp": 4.0,
    "clarabel": 5.0,
    "cvxpy": 6.0,
    "riccati": 7.0,
}


@dataclass(frozen=True)
class MPCOptions:
    """Options of ``mpc`` (App. D).

    Attributes
    ----------
    horizon : int
        N, 1 to 1000 (:data:`MAX_HORIZON`; paper: 100).
    dt : float
        MPC time step [s], > 0 (paper: 1 ms).
    recompute_period : float
        Re-solve every this long [s], > 0; a multiple of the control period (paper: 10 ms).
    friction : bool
        Include the friction rows (paper: on).
    friction_margin : float
        The rows' mu_c = (1 - friction_margin) mu [-] (:mod:`controllers.anchoring.limits`).
    actuator_limits : bool
        Effort rows and the per-step re-map (module docstring); False: App. D's problem.
    form : {"fast", "paper"}
        QP form (module docstring).
    cone : bool
        Fast form in cone coordinates (bound-constrained up to the effort rows); needs
        mu_c > 0.
    solver : {"daqp", "osqp", "clarabel", "riccati", "cvxpy"}
        QP solver; ``riccati`` solves the fast form on its stage structure (a compiled
        Riccati recursion and active set, :mod:`controllers.anchoring.mpc_riccati`; needs
        numba, the ``fast`` extra); ``cvxpy`` solves the non-condensed problem (states as
        variables) - slow, the reference in tests (:mod:`controllers.anchoring.mpc_reference`).
    reference : {"rollout", "constant"}
        Reading of y* (module docstring).
    weights : {"leap", "paper"}
        Named weight set (:data:`WEIGHT_SETS`).
    q_wait, q_push : tuple of 6 float
        Diagonal of Q = P in the wait / push mode on (p_x [1/m^2], p_z [1/m^2], phi
        [1/rad^2], pdot_x, pdot_z [s^2/m^2], phidot [s^2/rad^2]), each >= 0; empty: the
        weight set's.
    r_wait, r_push : tuple of 3 float
        Diagonal of R on (f_x, f_z [1/N^2], u_3 [-]), each >= 0; empty: the weight set's.
    relinearize_upsilon : bool
        Linearize about the previous plan's first force instead of Upsilon0 = 0.
    recompute_on_mode_change : bool
        Also re-solve when the template mode changes (new weights at once).
    max_iter : int
        Iteration limit of the solver, 0 to 1000000; 0 keeps the solver's default.
    """

    horizon: int = 100
    dt: float = 1e-3
    recompute_period: float = 0.01
    friction: bool = True
    friction_margin: float = FRICTION_MARGIN
    actuator_limits: bool = True
    form: str = "fast"
    cone: bool = True
    solver: str = "daqp"
    reference: str = "rollout"
    weights: str = "leap"
    q_wait: tuple[float, ...] = ()
    r_wait: tuple[float, ...] = ()
    q_push: tuple[float, ...] = ()
    r_push: tuple[float, ...] = ()
    relinearize_upsilon: bool = False
    recompute_on_mode_change: bool = True
    max_iter: int = 0

    def __post_init__(self) -> None:
        check_option_int("horizon", self.horizon, 1, MAX_HORIZON)
        check_option_range("dt", self.dt, low=0.0, unit="s")
        check_option_range("recompute_period", self.recompute_period, low=0.0, unit="s")
        for name in (
            "friction",
            "actuator_limits",
            "cone",
            "relinearize_upsilon",
            "recompute_on_mode_change",
        ):
            check_option_bool(name, getattr(self, name))
        check_friction_margin(self.friction_margin)
        check_option_choice("form", self.form, ("fast", "paper"))
        check_option_choice("solver", self.solver, SOLVERS, UnknownSolver)
        if self.solver == RICCATI.name and self.form != "fast":
            raise ControllerError(
                f"solver = 'riccati' with form = {self.form!r}; allowed: form = 'fast' (the "
                "fast path keeps the stage structure; u_3 = 1 is its drift)"
            )
        check_option_choice("reference", self.reference, ("rollout", "constant"))
        check_option_choice("weights", self.weights, tuple(WEIGHT_SETS))
        for name, size in (("q_wait", 6), ("r_wait", 3), ("q_push", 6), ("r_push", 3)):
            value = getattr(self, name)
            if not (isinstance(value, tuple | list) and len(value) == 0):  # empty: the set's
                object.__setattr__(self, name, check_option_floats(name, value, size=size))
        check_option_int("max_iter", self.max_iter, 0, MAX_ITER_LIMIT)

    def mode_weights(self, mode: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(diag Q, diag R) of ``mode`` (a key of the set): the set's, or the override
        (``wait`` and ``push`` only)."""
        q, r = WEIGHT_SETS[self.weights][mode]
        if mode not in ("wait", "push"):
            return q, r
        return getattr(self, f"q_{mode}") or q, getattr(self, f"r_{mode}") or r


class _Plan(NamedTuple):
    """One re-plan's outcome: forces (N, 2) [N], status, iterations, build and solve times
    [s], problem size, the QP path taken, a solver error message ('' if none), the
    path's own diagnostics (the fast path's operation counts) and the states the plan
    predicts (N + 1, 6) when the solver has them (the fast path's), else None."""

    forces: np.ndarray
    status: Status
    iterations: int
    build_time_s: float
    solve_time_s: float
    size: ProblemSize
    path: str
    error: str = ""
    extras: dict[str, float] | None = None
    states: np.ndarray | None = None


class _Stages(NamedTuple):
    """Per-stage data of one re-plan besides the (constant) linear model: the effort rows
    on v_k (None: none) and the passive legs' toe forces d_k (N, 2k) [N] (zero without
    springs or damping). The dynamics of stage k are y_{k+1} = A y_k + B_U (v_k + d_k) + c,
    the friction rows T_j (v_jk + d_jk) >= 0 per toe."""

    rows: BlockRows | None
    drift: np.ndarray


class _QP(NamedTuple):
    """The QP of one re-plan in the decision variables of the form:
    min 1/2 x^T H x + f^T x s.t. ``lower_x <= x`` (the cone bounds; None: none),
    ``a_lower <= a x <= a_upper`` (dense rows, pattern ``a_pattern``) and the block-diagonal
    effort ``rows`` (None: none)."""

    h: np.ndarray
    f: np.ndarray
    lower_x: np.ndarray | None
    a: np.ndarray
    a_lower: np.ndarray
    a_upper: np.ndarray
    a_pattern: np.ndarray
    rows: BlockRows | None


def _interpolation(knots: np.ndarray, n: int) -> np.ndarray:
    """(n, K) matrix of the piecewise-linear interpolation of values at ``knots`` (sorted,
    first 0, last n - 1) onto the stages 0..n-1."""
    if len(knots) == 1:
        return np.ones((n, 1))
    stages = np.arange(n)
    j = np.clip(np.searchsorted(knots, stages, side="right") - 1, 0, len(knots) - 2)
    a = (stages - knots[j]) / (knots[j + 1] - knots[j])
    out = np.zeros((n, len(knots)))
    out[stages, j] = 1.0 - a
    out[stages, j + 1] = a
    return out


class MPCBackend(AnchoringBackend):
    """App. D batch MPC. See the module docstring and :class:`MPCOptions`."""

    name = "mpc"
    capabilities = Capabilities(
        templates=frozenset({"UA", "CFA", "FA"}),
        max_contacts=2,
        horizon=True,
        template_coordinates="physical",
    )
    Options = MPCOptions
    solvers = SOLVERS
    #: The study's MPC solver: the fast path where numba is installed (its plans equal the
    #: dense daqp plans to 1e-8, tests/test_mpc_riccati.py, at a fraction of the time,
    #: ``python -m study bench``), else the dense daqp path.
    study_solvers = (RICCATI.name,) if RICCATI.available else ("daqp",)
    options: MPCOptions

    def __init__(self, options: MPCOptions | None = None) -> None:
        super().__init__(options)
        opts = self.options
        if opts.solver == CVXPY.name:
            CVXPY.load("solver")  # availability now, not mid-trial
        elif opts.solver == RICCATI.name:
            RICCATI.load("solver").prepare()  # and the compiled kernels
        else:
            solver_class(opts.solver)
        if HAVE_NUMBA:  # the per-step re-map's kernel, before any timed step
            Remapper.warm_up()
        self._solver_settings = {"max_iter": opts.max_iter} if opts.max_iter else {}
        # the condensed QP's solver (the fast path hands the re-plans it cannot take, those
        # with a passive joint's equality row, to daqp)
        self.qp_solver = "daqp" if opts.solver == RICCATI.name else opts.solver
        self.N, self.dt, self.period = opts.horizon, opts.dt, opts.recompute_period
        self.on_mode_change = opts.recompute_on_mode_change
        self.friction, self.form, self.cone = opts.friction, opts.form, opts.cone
        self.mode_weights = {mode: opts.mode_weights(mode) for mode in WEIGHT_SETS[opts.weights]}
        self.model: FloatingTorsoModel | None = None
        # every stored plan of the trial: (t, model, y0, toe forces v, drift d), for
        # predicted_horizons (predicted on request, outside the timed re-plan)
        self._plans: list[tuple[float, LinearModel, np.ndarray, np.ndarray, np.ndarray]] = []

    # ------------------------------------------------------------------ lifecycle
    def reset(self, model: FloatingTorsoModel, task: AnchoringTask) -> None:
        legs = task.legs
        if not 1 <= len(legs) <= self.capabilities.max_contacts:
            raise ControllerError(
                f"mpc plans one force per stance toe for 1 or 2 toes; stance legs: {list(legs)}"
            )
        ratio = self.period / task.control_period
        if abs(ratio - round(ratio)) > PERIOD_MULTIPLE_RTOL * max(1.0, ratio) or round(ratio) < 1:
            raise ControllerError(
                f"recompute_period = {self.period:g} s is not a positive multiple of the "
                f"control period {task.control_period:g} s"
            )
        self.task = task
        self.full_model = model
        self.model = model.restrict(legs)
        self.legs = list(legs)
        self.k = k = len(legs)
        self.nf = 2 * k  # toe-force inputs per stage
        self.actuators = model.actuator_slice(legs)
        self.actuated_joints = self.model.actuator_joints  # stance joint of each actuator
        self.mu = (1.0 - self.options.friction_margin) * self.model.friction  # mu_c
        if self.form == "fast" and self.cone and self.friction and self.mu <= 0:
            raise ControllerError("cone coordinates need mu > 0; use cone=False for mu = 0")
        self.params = (self.model.mass, self.model.inertia, self.model.gravity)
        self.weights = {}
        for mode, (q, r) in self.mode_weights.items():  # R's (f_x, f_z) for every toe
            self.weights[mode] = (np.diag(q), np.diag(np.r_[np.tile(r[:2], k), r[2]]))
        self.passive = self.model.has_passive_forces  # a drift d_k (module docstring)
        self.zero_tau = np.zeros(self.model.m)
        # per stance joint: the actuator's limits, or [0, 0] on an unactuated joint
        peaks, no_load = np.zeros(self.nf), np.full(self.nf, np.inf)
        if self.options.actuator_limits:
            peaks[self.actuated_joints] = self.model.effort_limits
        else:
            peaks[self.actuated_joints] = np.inf
        no_load[self.actuated_joints] = self.model.no_load_speeds
        self.limits = StanceLimits.of(peaks, no_load, True)
        self.limited, self.speed_limited = self.limits.limited, self.limits.speed_limited
        self.peak_bounds = np.array(self.limits.bounds())
        # the fast path takes inequality rows only and starts its active set from zero
        # force, feasible only without a drift: a stance with a passive joint (its equality
        # row, peak 0) or passive forces (the hopper's spring leg) re-plans with the
        # condensed QP and daqp instead
        self.fast_path = (
            self.options.solver == RICCATI.name
            and not self.passive
            and not np.any(self.limits.peaks == 0.0)
        )
        self.peak_lists = self.peak_bounds.tolist()  # the per-step re-map's bounds, as floats
        self.row_lower, self.row_upper = (np.tile(b, self.N) for b in self.peak_bounds)
        self.knots = np.unique(np.r_[np.arange(0, self.N, GEOMETRY_STRIDE), self.N - 1])
        self.interp = _interpolation(self.knots, self.N)
        # per leg: its slice of the limited joints and their joint index in the leg (0, 1)
        ends = np.cumsum([np.count_nonzero(self.limited // 2 == j) for j in range(k)]).tolist()
        self.leg_rows = [
            (lo, hi, (self.limited[lo:hi] % 2).tolist()) for lo, hi in zip([0, *ends], ends)
        ]
        self.no_drift = np.zeros(self.nf)
        self.cone_rows = np.kron(np.eye(k), [[-1.0, -self.mu], [1.0, -self.mu]])  # T
        self.plan: np.ndarray | None = None  # (N, 2k) toe forces v (less the drift)
        self.drift = np.zeros((self.N, self.nf))  # the stored plan's d_k
        # the stage data of a compiled fast-path plan: d_k = 0 (never written)
        self.no_stages = _Stages(None, self.drift)
        self.predicted: np.ndarray | None = None  # (N + 1, 6) states the plan predicts
        self.t_plan = -math.inf
        self.t_start: float | None = None  # the stance's first re-plan [s]
        self._rotation = 0
        self.mode: str | None = None
        self.solver: QPSolver | None = None
        self.box: DaqpBoxSolver | None = None
        self.projectors: dict[int, DaqpSolver] = {}  # per leg
        self.riccati: RiccatiPlanner | None = None  # the fast path's warm start
        # the fast path's compiled stage assembly (the Python one is its reference, and runs
        # with the compiled paths off or a leg kinematics without a kernel)
        self.builder: StageBuilder | None = None
        legs_table = self.model.kernel_legs
        # the per-step re-map compiled (mpc_remap; _realizable is its reference, and runs
        # with the compiled paths off, passive forces or a leg kinematics without a kernel)
        self.remapper: Remapper | None = None
        if compiled() and legs_table is not None and not self.passive:
            self.remapper = Remapper(legs_table, self.limits, self.mu if self.friction else None)
        if self.fast_path and compiled() and legs_table is not None:
            mu = self.mu if self.friction else None
            body = (*self.params, self.dt)
            self.builder = StageBuilder(self.N, body, mu, legs_table, self.limits, self.knots)
            self.stage_weights = {
                mode: np.concatenate((np.diag(q), np.diag(r)[: self.nf]))
                for mode, (q, r) in self.weights.items()
            }
        self.size: ProblemSize | None = None
        self.sizes: dict[str, ProblemSize] = {}

    # ------------------------------------------------------------------ geometry and limits
    def _jacobians(self, x: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """World leg Jacobians W_j = R(phi) D g(theta_j) (the A_theta blocks of (3)) at body
        configuration x = (p [m], phi [rad]) with the toes at ``toes`` (k, 2) [m]; (k, 2, 2),
        columns per joint."""
        assert self.model is not None
        return self.model.leg_jacobians(x, toes)

    def _bounds(self, y: np.ndarray, toes: np.ndarray, jac: np.ndarray) -> np.ndarray:
        """(2, r) effort bounds (lower, upper) [N or N m] of the limited joints at body
        state y = (p, phi, pdot, phidot) [m, rad, m/s, rad/s]: the peaks, or the torque-speed
        line at the joint speeds of (2) with the toes fixed, W_j theta_dot_j =
        -(pdot + phidot J (a_j - p))."""
        if not self.speed_limited:
            return self.peak_bounds
        rel = toes - y[:2]
        toe_velocity = y[3:5] + y[5] * np.column_stack((-rel[:, 1], rel[:, 0]))
        speeds = -np.linalg.solve(jac, toe_velocity[:, :, None])[:, :, 0].ravel()
        return np.array(self.limits.bounds(speeds[self.limited]))

    def _passive_forces(self, y: np.ndarray, toes: np.ndarray) -> np.ndarray:
        """d = -W^{-T} (G_theta + C theta_dot) per toe (2k,) [N] at body state y: the toe
        forces (robot on the ground) of the legs' springs and dampers alone (top row of
        (5) with tau = 0). A toe whose passive force would pull on the ground (f_z > 0, a
        spring stretched past its rest length: the SLIP's liftoff, past which the predicted
        states of a horizon run) gets none: a unilateral contact cannot hold it, and the
        toe pinned with it would make every later stage's friction rows infeasible."""
        assert self.model is not None
        sol = self.model.solve_stance(y[:3], y[3:], toes, self.zero_tau)
        forces = -sol.toe_forces
        forces[forces[:, 1] > 0.0] = 0.0
        return forces.ravel()

    def _geometry_states(self, t: float, y0: np.ndarray, stages: np.ndarray) -> np.ndarray:
        """(len(stages), 6) states y [m, rad, m/s, rad/s] for the effort rows at ``stages``
        (indices of the horizon, re-plan at t [s], measured y0): the previous plan's
        prediction shifted to t (beyond its horizon extrapolated at its last velocity) and
        offset to start at y0; y0 throughout without a previous plan (module docstring)."""
        n = self.N
        prev = self.predicted
        if prev is None:
            return np.tile(y0, (len(stages), 1))
        shift = max(0, round((t - self.t_plan) / self.dt))
        at = stages + shift
        states = prev[np.minimum(at, n)].copy()
        beyond = np.maximum(at - n, 0) * self.dt
        states[:, :3] += beyond[:, None] * prev[n, 3:]
        states += y0 - prev[min(shift, n)]
        return states

    def _stage_data(self, t: float, y0: np.ndarray, toes: np.ndarray) -> _Stages:
        """The effort rows tau_k = W_k^T v_k [N or N m] of the limited joints over the
        horizon with their bounds (None without limits), W exactly at the knots and linear
        between (``interp``, module docstring), and the passive drift d_k on the same states
        (zero without springs or dampers)."""
        n, knots, nf = self.N, self.knots, self.nf
        drift = np.zeros((n, nf))
        if not self.limited.size and not self.passive:
            return _Stages(None, drift)
        states = self._geometry_states(t, y0, knots)
        if self.passive:
            d = np.array([self._passive_forces(y, toes) for y in states])  # (K, 2k)
            drift = self.interp @ d
        if not self.limited.size:
            return _Stages(None, drift)
        jac = np.array([self._jacobians(y[:3], toes) for y in states])  # (K, k, 2, 2)
        w = (self.interp @ jac.reshape(len(knots), -1)).reshape(n, self.k, 2, 2)
        wt = np.zeros((n, nf, nf))  # block-diagonal W^T per stage
        for j in range(self.k):
            wt[:, 2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = w[:, j].transpose(0, 2, 1)
        blocks = np.ascontiguousarray(wt[:, self.limited, :])
        if not self.speed_limited:
            return _Stages(BlockRows(blocks, self.row_lower, self.row_upper), drift)
        bounds = np.array([self._bounds(y, toes, j) for y, j in zip(states, jac)])  # (K, 2, r)
        b = (self.interp @ bounds.reshape(len(knots), -1)).reshape(n, 2, -1)
        return _Stages(BlockRows(blocks, b[:, 0].ravel(), b[:, 1].ravel()), drift)

    # ------------------------------------------------------------------ QP assembly
    def _reference(self, command: TemplateCommand, y0: np.ndarray) -> np.ndarray:
        ref = command.reference
        if ref is None:
            raise ControllerError("mpc needs TemplateCommand.reference (a horizon target)")
        if self.options.reference == "rollout" and ref.rollout_fn is not None:
            return np.asarray(ref.rollout_fn(y0, self.N, self.dt), float)
        return np.tile(np.asarray(ref.target, float), (self.N + 1, 1))

    def _transform(self) -> np.ndarray:
        """T^{-1} of the cone coordinates (v = T^{-1} w), block-diagonal over the toes,
        T = [[-1, -mu], [1, -mu]] per toe."""
        mu = self.mu
        return np.kron(np.eye(self.k), [[-0.5, 0.5], [-0.5 / mu, -0.5 / mu]])

    def _friction_rows(self) -> np.ndarray:
        """Per stage, the friction rows n . Upsilon_j <= 0 of every toe, (r, 2k): App. D's
        A_mu (|f_x| <= -mu f_z, f_z <= 0) in the paper form, its two slanted rows otherwise
        (f_z <= 0 follows from them for mu > 0)."""
        rows = [[-1.0, self.mu], [1.0, self.mu]]
        if self.form == "paper" or self.mu == 0:
            rows.append([0.0, 1.0])
        return np.kron(np.eye(self.k), rows)

    def _qp(self, cost: CondensedCost, stages: _Stages) -> _QP:
        """The QP in the decision variables of the form (:class:`_QP`); the effort rows of
        ``stages`` are in v coordinates, the friction rows and bounds shifted by the
        drift."""
        n, nf, rows = self.N, self.nf, stages.rows
        h, f = cost.H, cost.f
        if self.form == "paper":
            nu = nf + 1
            dense: list[np.ndarray] = [np.zeros((n, nu * n))]
            lower, upper = [np.ones(n)], [np.ones(n)]
            dense[0][np.arange(n), nu * np.arange(n) + nf] = 1.0  # A_g u_k = 1 for every k
            if self.friction:
                a_mu = self._friction_rows()
                dense.append(np.kron(np.eye(n), np.column_stack((a_mu, np.zeros(len(a_mu))))))
                lower.append(np.full(n * len(a_mu), -np.inf))
                upper.append(-(stages.drift @ a_mu.T).ravel())
            a = np.vstack(dense)
            paper_rows = None
            if rows is not None:  # (Upsilon, 1): the effort rows do not touch u_3
                blocks = np.concatenate((rows.blocks, np.zeros((n, len(self.limited), 1))), 2)
                paper_rows = BlockRows(blocks, rows.lower, rows.upper)
            return _QP(
                h, f, None, a, np.concatenate(lower), np.concatenate(upper), a != 0, paper_rows
            )
        empty = np.zeros((0, nf * n))
        if self.friction and self.cone:  # condensed directly in w (see replan)
            cone_rows = None
            if rows is not None:
                cone_rows = BlockRows(rows.blocks @ self._transform(), rows.lower, rows.upper)
            lower_x = -(stages.drift @ self.cone_rows.T).ravel()  # T (v + d) >= 0
            return _QP(h, f, lower_x, empty, np.zeros(0), np.zeros(0), empty != 0, cone_rows)
        if not self.friction:
            return _QP(h, f, None, empty, np.zeros(0), np.zeros(0), empty != 0, rows)
        per_step = self._friction_rows()
        a = np.kron(np.eye(n), per_step)
        upper_a = -(stages.drift @ per_step.T).ravel()
        return _QP(h, f, None, a, np.full(a.shape[0], -np.inf), upper_a, a != 0, rows)

    def _solve_dense(self, qp: _QP):
        """Solve the QP; returns (x, status, iterations, update time, solve time, path).

        Problems without dense rows (cone coordinates, or no friction) with daqp go through
        :class:`~controllers.solvers.daqp_.DaqpBoxSolver` (effort rows included); other
        solvers get A = [I (the bounds); dense rows; effort rows]. The solver update (new H,
        f, A, bounds) is timed apart from the solve.
        """
        nv = qp.h.shape[0]
        if qp.lower_x is None and qp.a.shape[0] == 0 and qp.rows is None:
            start = time.perf_counter()  # unconstrained: one Cholesky solve
            x = scipy.linalg.cho_solve(scipy.linalg.cho_factor(qp.h), -qp.f)
            status = Status.OK if np.all(np.isfinite(x)) else Status.ERROR
            return x, status, 0, 0.0, time.perf_counter() - start, "unconstrained"
        if qp.a.shape[0] == 0 and self.qp_solver == "daqp":
            if self.box is None:
                self.box = DaqpBoxSolver(**self._solver_settings)
            bounds = qp.lower_x if qp.lower_x is not None else np.full(nv, -np.inf)
            sol, path = self.box.solve(qp.h, qp.f, bounds, qp.rows, self.N, self._rotation)
            return sol.x, sol.status, sol.iterations, 0.0, sol.solve_time_s, path
        mats, lower, upper, pattern = [qp.a], [qp.a_lower], [qp.a_upper], [qp.a_pattern]
        if qp.lower_x is not None:
            mats.insert(0, np.eye(nv))
            lower.insert(0, qp.lower_x)
            upper.insert(0, np.full(nv, np.inf))
            pattern.insert(0, np.eye(nv, dtype=bool))
        if qp.rows is not None:
            mats.append(qp.rows.dense())
            lower.append(qp.rows.lower)
            upper.append(qp.rows.upper)
            pattern.append(qp.rows.pattern())
        a_all, lo, up = np.vstack(mats), np.concatenate(lower), np.concatenate(upper)
        start = time.perf_counter()
        if self.solver is None:
            self.solver = make_solver(self.qp_solver, **self._solver_settings)
            self.solver.setup(qp.h, qp.f, a_all, lo, up, pattern=np.vstack(pattern))
        else:
            self.solver.update(H=qp.h, f=qp.f, A=a_all, lower=lo, upper=up)
        update = time.perf_counter() - start
        sol = self.solver.solve()
        return sol.x, sol.status, sol.iterations, update, sol.solve_time_s, self.qp_solver

    def _reference_forces(self, ref: np.ndarray, toes: np.ndarray, drift: np.ndarray):
        """u*_k of the input cost for the rollout (None, App. D's u* = 0, for a constant
        target): the toe forces the reference itself needs, sum_j Upsilon*_jk =
        -m_b ((pdot*_{k+1} - pdot*_k) / dt + g e_z) (from M_x xddot + G = -sum A_j^T
        Upsilon_j), on two toes the minimum-norm split with no pitch moment about p*_k
        (Prop. 2: sum_j Upsilon_j = F, sum_j c_j . Upsilon_j = 0, c_j = J (a_j - p*_k)),
        less the passive drift d_k (the decision is the actuated part)."""
        if self.options.reference != "rollout":
            return None
        mass, _, gravity = self.params
        acc = np.diff(ref[:, 3:5], axis=0) / self.dt
        total = -mass * (acc + np.array([0.0, gravity]))  # (N, 2)
        if self.k == 1:
            return total - drift
        rel = toes[None, :, :] - ref[:-1, None, :2]  # (N, k, 2): a_j - p*_k
        rows = np.zeros((self.N, 3, self.nf))
        rows[:, 0, 0::2] = rows[:, 1, 1::2] = 1.0
        rows[:, 2, 0::2], rows[:, 2, 1::2] = -rel[:, :, 1], rel[:, :, 0]  # c_j
        rhs = np.concatenate((total, np.zeros((self.N, 1))), axis=1)[:, :, None]
        gram = rows @ rows.transpose(0, 2, 1)
        split = rows.transpose(0, 2, 1) @ np.linalg.solve(gram, rhs)
        return split[:, :, 0] - drift

    def _condense(
        self, lin: LinearModel, y0, ref, q, r, u_ref: np.ndarray | None, drift: np.ndarray
    ) -> CondensedCost:
        """The condensed cost of the form: the paper's 2k + 1 inputs, or the constant input
        substituted (an affine column), in cone coordinates w_k = T v_k condensed with
        B T^-1, R' = T^-T R T^-1 and w*_k = T v*_k directly; the drift joins the affine
        input, B_U d_k per stage."""
        nf = self.nf
        b_u = lin.B[:, :nf]
        affine = lin.B[:, nf] + drift @ b_u.T if self.passive else lin.B[:, nf]
        if self.form == "paper":
            u3 = None if u_ref is None else np.column_stack((u_ref, np.ones(self.N)))
            extra = drift @ b_u.T if self.passive else None
            return condensed_cost(lin, self.N, y0, ref, q, q, r, u_ref=u3, affine=extra)
        r_u = r[:nf, :nf]
        if self.friction and self.cone:
            tinv = self._transform()
            b_u, r_u = b_u @ tinv, tinv.T @ r_u @ tinv
            u_ref = None if u_ref is None else u_ref @ self.cone_rows.T
        return condensed_cost(
            LinearModel(lin.A, b_u), self.N, y0, ref, q, q, r_u, u_ref=u_ref, affine=affine
        )

    def _forces(self, x: np.ndarray) -> np.ndarray:
        """The planned toe forces v (N, 2k) [N] from the QP's decision vector."""
        if self.form == "paper":
            return x.reshape(self.N, self.nf + 1)[:, : self.nf]
        if self.friction and self.cone:
            return x.reshape(self.N, self.nf) @ self._transform().T  # v = T^-1 w
        return x.reshape(self.N, self.nf)

    def _structural_size(self, mode: str, cost: CondensedCost, qp: _QP) -> ProblemSize:
        """Problem size, counted once per mode and stance (the pattern does not change)."""
        cached = self.sizes.get(mode)
        if cached is not None:
            return cached
        bounds = qp.h.shape[0] if qp.lower_x is not None else 0
        n_rows = 0 if qp.rows is None else qp.rows.lower.size
        nnz_rows = 0 if qp.rows is None else int(qp.rows.pattern().sum())
        size = self.sizes[mode] = self._size(
            qp.h.shape[0],
            qp.a.shape[0] + bounds + n_rows,
            int(np.count_nonzero(np.triu(cost.H))),
            int(np.count_nonzero(qp.a_pattern)) + bounds + nnz_rows,
            int(np.count_nonzero(cost.H)),
        )
        return size

    def _plan_condensed(
        self, start: float, lin, y0, ref, q, r, u_ref, mode: str, stages: _Stages
    ) -> _Plan:
        """Condense, assemble and solve the QP of the form."""
        cost = self._condense(lin, y0, ref, q, r, u_ref, stages.drift)
        qp = self._qp(cost, stages)
        build = time.perf_counter() - start
        size = self._structural_size(mode, cost, qp)
        try:
            x, status, iters, update, solve_time, path = self._solve_dense(qp)
        except Exception as err:  # a solver or LAPACK failure: fall back (see _store)
            self.solver = self.box = None  # set up afresh at the next re-plan
            nan = np.full((self.N, self.nf), np.nan)
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            return _Plan(nan, Status.ERROR, 0, build, 0.0, size, self.qp_solver, reason)
        return _Plan(self._forces(x), status, iters, build + update, solve_time, size, path)

    def _plan_reference(self, start: float, lin, y0, ref, q, r, u_ref, stages: _Stages) -> _Plan:
        """The non-condensed cvxpy reference (:mod:`controllers.anchoring.mpc_reference`)."""
        build = time.perf_counter() - start
        mu = self.mu if self.friction else None
        rows, drift = stages
        sol = solve_reference(
            lin, y0, ref, q, r, mu, self.options.max_iter, rows, u_ref, drift=drift
        )
        n, nf = self.N, self.nf
        n_rows = 0 if rows is None else rows.lower.size
        states = 6 * (n + 1)
        size = self._size(states + nf * n, states + 3 * self.k * n + n_rows, (6 + nf) * n, 0, 0)
        return _Plan(
            sol.forces,
            sol.status,
            sol.iterations,
            build,
            sol.solve_time_s,
            size,
            "cvxpy",
            sol.error,
        )

    def _plan_riccati(
        self, start: float, t: float, lin, y0, ref, q, r, u_ref, stages: _Stages
    ) -> _Plan:
        """The stage-structured fast path (:mod:`controllers.anchoring.mpc_riccati`) of a
        stance it takes (``fast_path``: no drift, no equality row), its stage problem
        assembled in Python (the compiled :meth:`_plan_built`'s reference)."""
        mu = self.mu if self.friction else None
        qp = stage_problem(lin, y0, ref, q, r, mu, stages.rows, u_ref, self.k)
        return self._solve_stages(start, t, qp, check=True)

    def _plan_built(
        self, start: float, t: float, y0: np.ndarray, ups0: np.ndarray, toes, ref, mode: str
    ) -> _Plan | None:
        """The fast path with its stage problem assembled by the compiled
        :class:`~controllers.anchoring.mpc_riccati.StageBuilder`; None when the builder
        declines (a singular leg at a knot, a non-nilpotent model): the Python assembly
        then runs (and raises the exact error)."""
        assert self.builder is not None
        pred = self.predicted
        shift = max(0, round((t - self.t_plan) / self.dt)) if pred is not None else -1
        rollout = self.options.reference == "rollout"
        weights = self.stage_weights[mode]
        if self.builder.build(y0, ups0, toes, ref, weights, rollout, pred, shift):
            return None
        return self._solve_stages(start, t, self.builder.qp, check=False)

    def _solve_stages(self, start: float, t: float, qp, check: bool) -> _Plan:
        """Solve a stage problem with the warm-started planner; a failure (or an exception,
        as in :meth:`_plan_condensed`) falls back and starts cold next time."""
        if self.riccati is None:
            self.riccati = RiccatiPlanner(self.options.max_iter)
        try:
            res = self.riccati.plan(t, self.dt, qp, check)
        except Exception as err:  # as _plan_condensed: fall back, start cold next time
            self.riccati = None
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            nan = np.full((self.N, self.nf), np.nan)
            build = time.perf_counter() - start
            return _Plan(nan, Status.ERROR, 0, build, 0.0, problem_size(qp), "riccati", reason)
        sol = res.solution
        build = time.perf_counter() - start - res.solve_time_s
        extras = {"riccati_passes": float(sol.eqp_solves), "riccati_flops": float(sol.flops)}
        return _Plan(
            sol.u, sol.status, sol.iterations, build, res.solve_time_s, res.size, "riccati",
            sol.error, extras, sol.y,
        )  # fmt: skip

    def _store(
        self, t: float, plan: _Plan, lin: LinearModel, y0: np.ndarray, drift: np.ndarray
    ) -> str:
        """Keep a successful plan and its predicted states; otherwise keep the previous one
        (or zero force) and return the fallback taken."""
        ok = plan.status in (Status.OK, Status.INACCURATE) and np.isfinite(plan.forces).all()
        if ok:
            self.plan, self.drift = plan.forces, drift
            if len(self._plans) < MAX_KEPT_PLANS:  # predicted on request, not here
                self._plans.append((t, lin, y0, plan.forces, drift))
            if self.limited.size or self.passive:  # the next re-plan's stage geometry
                states = plan.states
                self.predicted = predict(lin, y0, plan.forces + drift) if states is None else states
            self.t_plan = t
            return ""
        fallback = "previous plan" if self.plan is not None else "zero toe force"
        if plan.error:
            fallback += f" ({plan.error})"
        if self.plan is None:
            self.plan = np.zeros((self.N, self.nf))
            self.t_plan = t
        return fallback

    def predicted_horizons(self) -> list[PredictedHorizon]:
        """The states each stored plan predicted (:func:`mpc_model.predict`), at the MPC's
        own step ``dt`` from the re-plan time; the first :data:`MAX_KEPT_PLANS` plans."""
        steps = self.dt * np.arange(self.N + 1)
        return [
            PredictedHorizon(t, t + steps, predict(lin, y0, forces + drift))
            for t, lin, y0, forces, drift in self._plans
        ]

    def _active_rows(self, forces: np.ndarray, stages: _Stages) -> tuple[float, float]:
        """(friction rows, effort rows) of a plan (forces v (N, 2k) [N]) within
        ACTIVE_ROW_ATOL of a bound, over the horizon."""
        fric = 0.0
        rows = stages.rows
        if self.friction:
            slack = (forces + stages.drift) @ self.cone_rows.T
            fric = float(np.count_nonzero(slack <= ACTIVE_ROW_ATOL))
        if rows is None:
            return fric, 0.0
        tau = rows.apply(forces.ravel())
        near = (tau >= rows.upper - ACTIVE_ROW_ATOL) | (tau <= rows.lower + ACTIVE_ROW_ATOL)
        return fric, float(np.count_nonzero(near))

    def replan(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        """Relinearize, condense, solve; store the plan. Returns the timing/status record."""
        start = time.perf_counter()
        t = float(t)
        y0 = np.concatenate((state.x, state.xdot))
        toes = state.toes[self.legs]
        previous = self.plan if self.options.relinearize_upsilon else None
        ups0 = previous[0] + self.drift[0] if previous is not None else self.no_drift
        mode = command.mode if command.mode in self.weights else "push"
        q, r = self.weights[mode]
        if self.t_start is None:
            self.t_start = t
        self._rotation = round((t - self.t_start) / self.dt) % self.N  # absolute stage order
        ref = self._reference(command, y0)
        built = None
        if self.builder is not None:
            built = self._plan_built(start, t, y0, ups0, toes, ref, mode)
        if built is not None:
            plan, stages = built, self.no_stages
            qp = self.builder.qp  # type: ignore[union-attr]
            ab = np.concatenate((qp.A, qp.B, qp.c[:, None]), axis=1)  # a copy: qp is reused
            lin = LinearModel(ab[:, :6], ab[:, 6:])
        else:
            lin = discretize(linearize(y0, ups0, toes, self.params), self.dt)
            stages = self._stage_data(t, y0, toes)
            u_ref = self._reference_forces(ref, toes, stages.drift)
            if self.options.solver == CVXPY.name:
                plan = self._plan_reference(start, lin, y0, ref, q, r, u_ref, stages)
            elif self.fast_path:
                plan = self._plan_riccati(start, t, lin, y0, ref, q, r, u_ref, stages)
            else:
                plan = self._plan_condensed(start, lin, y0, ref, q, r, u_ref, mode, stages)
        fallback = self._store(t, plan, lin, y0, stages.drift)
        self.size = plan.size
        fric, lim = (math.nan, math.nan)
        if not fallback and built is not None:
            fric, lim = self.builder.counts(plan.forces)  # type: ignore[union-attr]
        elif not fallback:
            fric, lim = self._active_rows(plan.forces, stages)
        return ControlResult(
            tau=np.zeros(0),
            status=plan.status,
            build_time_s=plan.build_time_s,
            solve_time_s=plan.solve_time_s,
            problem=plan.size,
            iterations=plan.iterations,
            fallback=fallback,
            extras={
                "qp_path": _QP_PATHS.get(plan.path, -1.0),
                "active_friction_rows": fric,
                "active_limit_rows": lim,
                **(plan.extras or {}),
            },
        )

    @staticmethod
    def _size(nv, nc, nnz_upper, nnz_a, nnz_full) -> ProblemSize:
        """Problem size; ``nnz_paper`` is nnz of the full H, the paper's count (~70000)."""
        return ProblemSize(
            variables=int(nv),
            constraints=int(nc),
            nnz_objective=int(nnz_upper),
            nnz_constraints=int(nnz_a),
            nnz_paper=int(nnz_full),
        )

    # ------------------------------------------------------------------ per step
    def _realizable(
        self, plan: np.ndarray, state: HybridState, toes: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(v, d, efforts of the stance joints, |change| [N]) of the planned forces ``plan``
        (2k,) at this step: through the current geometry, each toe's v_j replaced by the
        nearest force with v_j + d_j inside the mu_c cone and W_j^T v_j inside the current
        effort bounds (an unactuated joint: 0) when it leaves them by more than
        REMAP_ATOL, the efforts then clipped to the bounds exactly (module docstring). With
        passive legs the cone holds for d_j now and for d_j at the end of the control period
        h, at the configuration x + h xdot (the efforts are held while a spring unloads: near
        the SLIP's liftoff its normal force falls by ~k |rhodot| h, 2 N per ms on the
        hopper, faster than the cone's margin). The legs are independent here (a toe's force
        loads its own leg only). Scalar code: it runs every control step."""
        y = np.concatenate((state.x, state.xdot))
        jacs = self._jacobians(state.x, toes)
        drift = ahead = self.no_drift
        if self.passive:
            drift = self._passive_forces(y, toes)
            step = np.concatenate((state.xdot * self.task.control_period, np.zeros(3)))
            ahead = self._passive_forces(y + step, toes) - drift
        if self.speed_limited:
            lo_all, hi_all = self._bounds(y, toes, jacs).tolist()
        else:
            lo_all, hi_all = self.peak_lists
        forces, tau, change = plan.copy(), np.zeros(self.nf), 0.0
        for j, (start, end, rows) in enumerate(self.leg_rows):
            lo, hi = lo_all[start:end], hi_all[start:end]
            (a00, a01), (a10, a11) = jacs[j].tolist()
            fx, fz = plan[2 * j : 2 * j + 2].tolist()
            dx, dz = drift[2 * j : 2 * j + 2].tolist()
            ex, ez = ahead[2 * j : 2 * j + 2].tolist()
            drifts = ((dx, dz), (dx + ex, dz + ez)) if self.passive else ((dx, dz),)
            t_j = [a00 * fx + a10 * fz, a01 * fx + a11 * fz]  # W^T v
            excess = -math.inf
            for gx, gz in drifts if self.friction else ():
                # cone rows T (v + d) = (-ux - mu uz, ux - mu uz) >= 0
                ux, uz = fx + gx, fz + gz
                excess = max(excess, ux + self.mu * uz, self.mu * uz - ux)
            for i, low, high in zip(rows, lo, hi):
                excess = max(excess, t_j[i] - high, low - t_j[i])
            if excess > REMAP_ATOL:
                lam = plan[2 * j : 2 * j + 2]
                applied = self._project(j, lam, jacs[j][:, rows], lo, hi, drifts)
                change = max(change, float(np.linalg.norm(applied - lam)))
                forces[2 * j : 2 * j + 2] = applied
                fx, fz = applied.tolist()
                t_j = [a00 * fx + a10 * fz, a01 * fx + a11 * fz]
            for i, low, high in zip(rows, lo, hi):
                t_j[i] = low if t_j[i] < low else high if t_j[i] > high else t_j[i]
            tau[2 * j : 2 * j + 2] = t_j
        return forces, drift, tau, change

    def _applied(self, row: np.ndarray, state: HybridState) -> tuple[np.ndarray, np.ndarray, float]:
        """(Upsilon = v + d of every toe [N], efforts of the stance joints, |change| [N]) of
        the planned forces ``row`` (2k,) at this step (:meth:`_realizable`): compiled
        (:mod:`controllers.anchoring.mpc_remap`) where the stance has its kernel, the
        reference for the steps the kernel hands back."""
        toes = state.toes[self.legs]
        remapper = self.remapper
        if remapper is not None:
            y = np.concatenate((state.x, state.xdot))
            code, change = remapper.remap(y, toes, np.ascontiguousarray(row))
            if not code:  # no drift: Upsilon = v
                return remapper.forces.copy(), remapper.tau.copy(), change
        v, drift, tau, change = self._realizable(row, state, toes)
        return v + drift, tau, change

    def _project(
        self,
        leg: int,
        lam: np.ndarray,
        columns: np.ndarray,
        lo: list[float],
        hi: list[float],
        drifts: tuple[tuple[float, float], ...] = ((0.0, 0.0),),
    ) -> np.ndarray:
        """The force nearest to ``lam`` with T (U + d) >= 0 for every d of ``drifts``
        (friction on) and
        lo <= columns^T U <= hi (``columns``: the leg's world Jacobian columns of its
        limited joints): min |U - lam|^2 over a convex polygon {n_i . U <= b_i}.

        If the projection of ``lam`` onto the boundary line of one violated half-plane lies
        in the polygon it is the answer (the polygon lies in that half-plane, so nothing in
        it is closer): the usual case, one row violated by the geometry's drift. Otherwise
        (a vertex is nearest) a two-variable QP (daqp); zero force, always realizable, if it
        fails."""
        rows = []  # (n_x, n_z, b) of n . U <= b
        for (cx, cz), low, high in zip(columns.T.tolist(), lo, hi):
            rows += [(cx, cz, high), (-cx, -cz, -low)]
        for dx, dz in drifts if self.friction else ():  # -T (U + d) <= 0
            rows += [(1.0, self.mu, -dx - self.mu * dz), (-1.0, self.mu, dx - self.mu * dz)]
        fx, fz = lam.tolist()
        excess = [nx * fx + nz * fz - b for nx, nz, b in rows]
        for i in sorted(range(len(rows)), key=excess.__getitem__, reverse=True):
            if excess[i] <= 0:
                break
            nx, nz, _ = rows[i]
            step = excess[i] / (nx * nx + nz * nz)
            px, pz = fx - step * nx, fz - step * nz
            if all(mx * px + mz * pz - mb <= DAQP_PRIMAL_TOL for mx, mz, mb in rows):
                return np.array([px, pz])
        normals = np.array([r[:2] for r in rows])
        offsets = np.array([r[2] for r in rows])
        f = -2.0 * lam
        no_lower = np.full(len(offsets), -np.inf)
        projector = self.projectors.get(leg)
        if projector is None:
            projector = self.projectors[leg] = DaqpSolver(**self._solver_settings)
            projector.setup(2.0 * np.eye(2), f, normals, no_lower, offsets)
        else:
            projector.update(f=f, A=normals, lower=no_lower, upper=offsets)
        sol = projector.solve()
        if sol.status is not Status.OK:
            return np.zeros(2)
        return np.array(sol.x, dtype=float)

    def compute(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        start = time.perf_counter()
        t = float(t)  # a numpy scalar rounds ~10x slower (round() below, every step)
        if self.model is None:
            raise ControllerError("mpc: compute() called before reset()")
        if not math.isfinite(command.phi_target):
            raise ControllerError(
                f"phi_target = {command.phi_target} is not finite; allowed: a finite angle"
            )
        due = t - self.t_plan >= self.period - REPLAN_DUE_RTOL * self.period
        changed = self.on_mode_change and command.mode != self.mode
        record = None
        if self.plan is None or due or changed:
            record = self.replan(t, state, command)
            self.mode = command.mode
        plan = self.plan
        assert plan is not None  # replan() always leaves a plan (the fallback is zero force)
        k = min(round((t - self.t_plan) / self.dt), self.N - 1)
        lam, tau_joints, change = self._applied(plan[k], state)  # Upsilon on the ground
        tau = np.zeros(self.full_model.m)
        tau[self.actuators] = tau_joints[self.actuated_joints]  # B tau = A_theta^T v (Sec. II)
        total = time.perf_counter() - start
        extras = {
            "replanned": float(record is not None),
            "plan_index": float(k),
            "remap_clipped": float(change > REMAP_ATOL),
            "remap_correction": change,
        }
        if record is not None:
            extras.update(record.extras)
        if record is None:
            return ControlResult(
                tau=tau,
                total_time_s=total,
                u_T=lam,
                toe_forces=-lam.reshape(self.k, 2),
                problem=self.size,
                extras=extras,
            )
        return record._replace(
            tau=tau, total_time_s=total, u_T=lam, toe_forces=-lam.reshape(self.k, 2), extras=extras
        )
