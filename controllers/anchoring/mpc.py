"""``mpc``: the batch (condensed) MPC whole-body controller of App. D, (43)-(44).

Every ``recompute_period`` (10 ms as in the paper) the backend relinearizes the single-toe
model of :mod:`controllers.anchoring.mpc_model` at the measured state (Upsilon0 = 0 by default),
discretizes it (ZOH, dt = 1 ms), condenses the horizon (N = 100) and solves the QP for the toe
force plan; every control step it applies the planned toe force of the current step through
the controller's own model (B tau = A_theta^T Upsilon, Sec. II), re-mapped onto what the
actuators and the friction cone allow at that step (below).

Two QP forms with the same optimum:
* ``form="paper"``: the 3N inputs u_k = (Upsilon_k, 1) with the equality A_g u_k = 1 and the
  friction rows A_mu u_k <= 0 for *every* input k = 0..N-1 (App. D writes 1..N-1). Kept for
  validation and the paper's problem size (nnz(H) = 70000 at N = 100, Upsilon0 = 0).
* ``form="fast"``: u_3 = 1 substituted (2N inputs), and with ``cone=True`` cone coordinates
  w_k = T Upsilon_k >= 0, T = [[-1, -mu_c], [1, -mu_c]] (w >= 0 is |f_x| <= -mu_c f_z with
  the lambda convention of App. D's A_mu), so the friction rows are bounds.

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
  never saturates a command of the MPC.

Mode weights Q = P and R for ``wait`` and ``push``: the named set ``weights`` (``"leap"``, this
study's default, :data:`LEAP_WEIGHTS`; ``"paper"``, App. D's :data:`PAPER_WEIGHTS`), each
entry replaceable by ``q_wait``, ``r_wait``, ``q_push``, ``r_push``. The target y* comes from
the template controller's command: the template's own rollout over the horizon
(``reference="rollout"``, the default: a reference it can follow when the template plans
within the limits) or a constant per-mode target (``"constant"``, App. D's reading). The
input cost |u_k - u*_k|_R^2 is taken about the force the reference itself needs,
u*_k = -m_b (a*_k + g e_z) from the reference's accelerations, with the rollout, and about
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
    prepare,
)
from controllers.anchoring.mpc_reference import CVXPY, solve_reference
from controllers.anchoring.mpc_riccati import (
    RICCATI,
    RiccatiPlanner,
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

__all__ = [
    "GEOMETRY_STRIDE",
    "LEAP_WEIGHTS",
    "MAX_HORIZON",
    "PAPER_WEIGHTS",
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

#: The named weight sets of the ``weights`` option.
WEIGHT_SETS = {"leap": LEAP_WEIGHTS, "paper": PAPER_WEIGHTS}

#: Accepted values of the ``solver`` option: the QP solvers of the condensed QP, the
#: stage-structured fast path (:mod:`controllers.anchoring.mpc_riccati`) and the cvxpy
#: reference.
SOLVERS = ("daqp", "osqp", "clarabel", RICCATI.name, CVXPY.name)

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
        """(diag Q, diag R) of ``mode`` ("wait" or "push"): the set's, or the override."""
        q, r = WEIGHT_SETS[self.weights][mode]
        return getattr(self, f"q_{mode}") or q, getattr(self, f"r_{mode}") or r


class _Plan(NamedTuple):
    """One re-plan's outcome: forces (N, 2) [N], status, iterations, build and solve times
    [s], problem size, the QP path taken, a solver error message ('' if none) and the
    path's own diagnostics (the fast path's operation counts)."""

    forces: np.ndarray
    status: Status
    iterations: int
    build_time_s: float
    solve_time_s: float
    size: ProblemSize
    path: str
    error: str = ""
    extras: dict[str, float] | None = None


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
        templates=frozenset({"CFA"}),
        max_contacts=1,
        needs_full_actuation=True,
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
        self._solver_settings = {"max_iter": opts.max_iter} if opts.max_iter else {}
        self.N, self.dt, self.period = opts.horizon, opts.dt, opts.recompute_period
        self.on_mode_change = opts.recompute_on_mode_change
        self.friction, self.form, self.cone = opts.friction, opts.form, opts.cone
        self.weights = {}
        for mode in ("wait", "push"):
            q, r = opts.mode_weights(mode)
            self.weights[mode] = (np.diag(q), np.diag(r))
        self.model: FloatingTorsoModel | None = None
        prepare()  # build the CasADi model once, outside the control loop

    # ------------------------------------------------------------------ lifecycle
    def reset(self, model: FloatingTorsoModel, task: AnchoringTask) -> None:
        legs = task.legs
        if len(legs) != 1:
            raise ControllerError(f"mpc is a single-toe MPC (App. D); stance legs: {list(legs)}")
        ratio = self.period / task.control_period
        if abs(ratio - round(ratio)) > PERIOD_MULTIPLE_RTOL * max(1.0, ratio) or round(ratio) < 1:
            raise ControllerError(
                f"recompute_period = {self.period:g} s is not a positive multiple of the "
                f"control period {task.control_period:g} s"
            )
        self.task = task
        self.full_model = model
        self.model = model.restrict(legs)
        self.legs = legs
        self.actuators = model.actuator_slice(legs)
        self.mu = (1.0 - self.options.friction_margin) * self.model.friction  # mu_c
        if self.form == "fast" and self.cone and self.friction and self.mu <= 0:
            raise ControllerError("cone coordinates need mu > 0; use cone=False for mu = 0")
        self.params = (self.model.mass, self.model.inertia, self.model.gravity)
        self.limits = StanceLimits.of(
            self.model.effort_limits, self.model.no_load_speeds, self.options.actuator_limits
        )
        self.limited, self.speed_limited = self.limits.limited, self.limits.speed_limited
        self.peak_bounds = np.array(self.limits.bounds())
        self.peak_lists = self.peak_bounds.tolist()  # the per-step re-map's bounds, as floats
        self.limited_list = self.limited.tolist()
        self.row_lower, self.row_upper = (np.tile(b, self.N) for b in self.peak_bounds)
        self.knots = np.unique(np.r_[np.arange(0, self.N, GEOMETRY_STRIDE), self.N - 1])
        self.interp = _interpolation(self.knots, self.N)
        self.cone_rows = np.array([[-1.0, -self.mu], [1.0, -self.mu]])  # T: T Upsilon >= 0
        self.plan: np.ndarray | None = None  # (N, 2) toe forces Upsilon
        self.predicted: np.ndarray | None = None  # (N + 1, 6) states the plan predicts
        self.t_plan = -math.inf
        self.t_start: float | None = None  # the stance's first re-plan [s]
        self._rotation = 0
        self.mode: str | None = None
        self.solver: QPSolver | None = None
        self.box: DaqpBoxSolver | None = None
        self.projector: DaqpSolver | None = None
        self.riccati: RiccatiPlanner | None = None  # the fast path's warm start
        self.size: ProblemSize | None = None
        self.sizes: dict[str, ProblemSize] = {}

    # ------------------------------------------------------------------ geometry and limits
    def _jacobian(self, x: np.ndarray, toe: np.ndarray) -> np.ndarray:
        """World leg Jacobian W = R(phi) D g(theta) (the A_theta block of (3)) at body
        configuration x = (p [m], phi [rad]) with the toe at ``toe`` [m]; columns per joint."""
        assert self.model is not None
        return self.model.leg_jacobians(x, toe[None, :])[0]

    def _bounds(self, y: np.ndarray, toe: np.ndarray, jac: np.ndarray) -> np.ndarray:
        """(2, r) effort bounds (lower, upper) [N or N m] of the limited actuators at body
        state y = (p, phi, pdot, phidot) [m, rad, m/s, rad/s]: the peaks, or the torque-speed
        line at the joint speeds of (2) with the toe fixed, W theta_dot = -(pdot + phidot
        J (a - p))."""
        if not self.speed_limited:
            return self.peak_bounds
        rx, rz = toe[0] - y[0], toe[1] - y[1]
        toe_velocity = np.array([y[3] - y[5] * rz, y[4] + y[5] * rx])
        speeds = -np.linalg.solve(jac, toe_velocity)
        return np.array(self.limits.bounds(speeds[self.limited]))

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

    def _limit_rows(self, t: float, y0: np.ndarray, toe: np.ndarray) -> BlockRows | None:
        """The effort rows tau_k = W_k^T Upsilon_k [N or N m] of the limited actuators over
        the horizon, in Upsilon coordinates, with their bounds (None without limits): W
        exactly at the knots, linear between (``interp``, module docstring)."""
        if not self.limited.size:
            return None
        n, knots = self.N, self.knots
        states = self._geometry_states(t, y0, knots)
        jac = np.array([self._jacobian(y[:3], toe) for y in states])  # (K, 2, 2)
        w = (self.interp @ jac.reshape(len(knots), 4)).reshape(n, 2, 2)
        blocks = np.ascontiguousarray(w.transpose(0, 2, 1)[:, self.limited, :])  # W^T rows
        if not self.speed_limited:
            return BlockRows(blocks, self.row_lower, self.row_upper)
        bounds = np.array([self._bounds(y, toe, j) for y, j in zip(states, jac)])  # (K, 2, r)
        b = (self.interp @ bounds.reshape(len(knots), -1)).reshape(n, 2, -1)
        return BlockRows(blocks, b[:, 0].ravel(), b[:, 1].ravel())

    # ------------------------------------------------------------------ QP assembly
    def _reference(self, command: TemplateCommand, y0: np.ndarray) -> np.ndarray:
        ref = command.reference
        if ref is None:
            raise ControllerError("mpc needs TemplateCommand.reference (a horizon target)")
        if self.options.reference == "rollout" and ref.rollout_fn is not None:
            return np.asarray(ref.rollout_fn(y0, self.N, self.dt), float)
        return np.tile(np.asarray(ref.target, float), (self.N + 1, 1))

    def _transform(self) -> np.ndarray:
        """T^{-1} of the cone coordinates (Upsilon = T^{-1} w), T = [[-1, -mu], [1, -mu]]."""
        mu = self.mu
        return np.array([[-0.5, 0.5], [-0.5 / mu, -0.5 / mu]])

    def _qp(self, cost: CondensedCost, rows: BlockRows | None) -> _QP:
        """The QP in the decision variables of the form (:class:`_QP`); ``rows`` are the
        effort rows in Upsilon coordinates."""
        n = self.N
        h, f = cost.H, cost.f
        if self.form == "paper":
            dense: list[np.ndarray] = [np.zeros((n, 3 * n))]
            lower, upper = [np.ones(n)], [np.ones(n)]
            dense[0][np.arange(n), 3 * np.arange(n) + 2] = 1.0  # A_g u_k = 1 for every k
            if self.friction:
                a_mu = np.array([[-1.0, self.mu, 0.0], [1.0, self.mu, 0.0], [0.0, 1.0, 0.0]])
                dense.append(np.kron(np.eye(n), a_mu))
                lower.append(np.full(3 * n, -np.inf))
                upper.append(np.zeros(3 * n))
            a = np.vstack(dense)
            paper_rows = None
            if rows is not None:  # (f_x, f_z, 1): the effort rows do not touch u_3
                blocks = np.concatenate((rows.blocks, np.zeros((n, len(self.limited), 1))), 2)
                paper_rows = BlockRows(blocks, rows.lower, rows.upper)
            return _QP(
                h, f, None, a, np.concatenate(lower), np.concatenate(upper), a != 0, paper_rows
            )
        if self.friction and self.cone:  # condensed directly in w (see replan)
            cone_rows = None
            if rows is not None:
                cone_rows = BlockRows(rows.blocks @ self._transform(), rows.lower, rows.upper)
            empty = np.zeros((0, 2 * n))
            return _QP(
                h, f, np.zeros(2 * n), empty, np.zeros(0), np.zeros(0), empty != 0, cone_rows
            )
        if not self.friction:
            empty = np.zeros((0, 2 * n))
            return _QP(h, f, None, empty, np.zeros(0), np.zeros(0), empty != 0, rows)
        per_step = np.array(
            [[-1.0, self.mu], [1.0, self.mu]] + ([[0.0, 1.0]] if self.mu == 0 else [])
        )
        a = np.kron(np.eye(n), per_step)
        return _QP(h, f, None, a, np.full(a.shape[0], -np.inf), np.zeros(a.shape[0]), a != 0, rows)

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
        if qp.a.shape[0] == 0 and self.options.solver == "daqp":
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
            self.solver = make_solver(self.options.solver, **self._solver_settings)
            self.solver.setup(qp.h, qp.f, a_all, lo, up, pattern=np.vstack(pattern))
        else:
            self.solver.update(H=qp.h, f=qp.f, A=a_all, lower=lo, upper=up)
        update = time.perf_counter() - start
        sol = self.solver.solve()
        return sol.x, sol.status, sol.iterations, update, sol.solve_time_s, self.options.solver

    def _reference_forces(self, ref: np.ndarray) -> np.ndarray | None:
        """u*_k of the input cost: the toe force the reference itself needs,
        Upsilon*_k = -m_b ((pdot*_{k+1} - pdot*_k) / dt + g e_z) (from M_x xddot + G =
        -A_x^T Upsilon), for the rollout; None (App. D's u* = 0) for a constant target."""
        if self.options.reference != "rollout":
            return None
        mass, _, gravity = self.params
        acc = np.diff(ref[:, 3:5], axis=0) / self.dt
        return -mass * (acc + np.array([0.0, gravity]))

    def _condense(self, lin: LinearModel, y0, ref, q, r, u_ref: np.ndarray | None) -> CondensedCost:
        """The condensed cost of the form: the paper's 3 inputs, or u_3 = 1 substituted (an
        affine column), in cone coordinates w_k = T Upsilon_k condensed with B T^-1,
        R' = T^-T R T^-1 and w*_k = T Upsilon*_k directly."""
        if self.form == "paper":
            u3 = None if u_ref is None else np.column_stack((u_ref, np.ones(self.N)))
            return condensed_cost(lin, self.N, y0, ref, q, q, r, u_ref=u3)
        b_u, r_u = lin.B[:, :2], r[:2, :2]
        if self.friction and self.cone:
            tinv = self._transform()
            b_u, r_u = b_u @ tinv, tinv.T @ r_u @ tinv
            u_ref = None if u_ref is None else u_ref @ self.cone_rows.T
        return condensed_cost(
            LinearModel(lin.A, b_u), self.N, y0, ref, q, q, r_u, u_ref=u_ref, affine=lin.B[:, 2]
        )

    def _forces(self, x: np.ndarray) -> np.ndarray:
        """The planned toe forces Upsilon (N, 2) [N] from the QP's decision vector."""
        if self.form == "paper":
            return x.reshape(self.N, 3)[:, :2]
        if self.friction and self.cone:
            return x.reshape(self.N, 2) @ self._transform().T  # Upsilon = T^-1 w
        return x.reshape(self.N, 2)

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
        self, start: float, lin, y0, ref, q, r, u_ref, mode: str, rows: BlockRows | None
    ) -> _Plan:
        """Condense, assemble and solve the QP of the form."""
        cost = self._condense(lin, y0, ref, q, r, u_ref)
        qp = self._qp(cost, rows)
        build = time.perf_counter() - start
        size = self._structural_size(mode, cost, qp)
        try:
            x, status, iters, update, solve_time, path = self._solve_dense(qp)
        except Exception as err:  # a solver or LAPACK failure: fall back (see _store)
            self.solver = self.box = None  # set up afresh at the next re-plan
            nan = np.full((self.N, 2), np.nan)
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            return _Plan(nan, Status.ERROR, 0, build, 0.0, size, self.options.solver, reason)
        return _Plan(self._forces(x), status, iters, build + update, solve_time, size, path)

    def _plan_reference(
        self, start: float, lin, y0, ref, q, r, u_ref, rows: BlockRows | None
    ) -> _Plan:
        """The non-condensed cvxpy reference (:mod:`controllers.anchoring.mpc_reference`)."""
        build = time.perf_counter() - start
        mu = self.mu if self.friction else None
        sol = solve_reference(lin, y0, ref, q, r, mu, self.options.max_iter, rows, u_ref)
        n = self.N
        n_rows = 0 if rows is None else rows.lower.size
        size = self._size(8 * n + 6, 9 * n + 6 + n_rows, 8 * n, 0, 0)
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
        self, start: float, t: float, lin, y0, ref, q, r, u_ref, rows: BlockRows | None
    ) -> _Plan:
        """The stage-structured fast path (:mod:`controllers.anchoring.mpc_riccati`)."""
        if self.riccati is None:
            self.riccati = RiccatiPlanner(self.options.max_iter)
        qp = stage_problem(lin, y0, ref, q, r, self.mu if self.friction else None, rows, u_ref)
        try:
            res = self.riccati.plan(t, self.dt, qp)
        except Exception as err:  # as _plan_condensed: fall back, start cold next time
            self.riccati = None
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            nan = np.full((self.N, 2), np.nan)
            build = time.perf_counter() - start
            return _Plan(nan, Status.ERROR, 0, build, 0.0, problem_size(qp), "riccati", reason)
        sol = res.solution
        build = time.perf_counter() - start - res.solve_time_s
        extras = {"riccati_passes": float(sol.eqp_solves), "riccati_flops": float(sol.flops)}
        return _Plan(
            sol.u, sol.status, sol.iterations, build, res.solve_time_s, res.size, "riccati",
            sol.error, extras,
        )  # fmt: skip

    def _store(self, t: float, plan: _Plan, lin: LinearModel, y0: np.ndarray) -> str:
        """Keep a successful plan and its predicted states; otherwise keep the previous one
        (or zero force) and return the fallback taken."""
        ok = plan.status in (Status.OK, Status.INACCURATE) and np.all(np.isfinite(plan.forces))
        if ok:
            self.plan = plan.forces
            if self.limited.size:  # the next re-plan's effort-row geometry
                self.predicted = predict(lin, y0, plan.forces)
            self.t_plan = t
            return ""
        fallback = "previous plan" if self.plan is not None else "zero toe force"
        if plan.error:
            fallback += f" ({plan.error})"
        if self.plan is None:
            self.plan = np.zeros((self.N, 2))
            self.t_plan = t
        return fallback

    def _active_rows(self, forces: np.ndarray, rows: BlockRows | None) -> tuple[float, float]:
        """(friction rows, effort rows) of a plan (forces (N, 2) [N]) within ACTIVE_ROW_ATOL
        of a bound, over the horizon."""
        fric = 0.0
        if self.friction:
            fric = float(np.count_nonzero(forces @ self.cone_rows.T <= ACTIVE_ROW_ATOL))
        if rows is None:
            return fric, 0.0
        tau = rows.apply(forces.ravel())
        near = (tau >= rows.upper - ACTIVE_ROW_ATOL) | (tau <= rows.lower + ACTIVE_ROW_ATOL)
        return fric, float(np.count_nonzero(near))

    def replan(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        """Relinearize, condense, solve; store the plan. Returns the timing/status record."""
        start = time.perf_counter()
        y0 = np.concatenate((state.x, state.xdot))
        toe = state.toes[self.legs[0]]
        previous = self.plan if self.options.relinearize_upsilon else None
        ups0 = previous[0] if previous is not None else np.zeros(2)
        lin = discretize(linearize(y0, ups0, toe, self.params), self.dt)
        mode = command.mode if command.mode in self.weights else "push"
        q, r = self.weights[mode]
        if self.t_start is None:
            self.t_start = t
        self._rotation = round((t - self.t_start) / self.dt) % self.N  # absolute stage order
        ref = self._reference(command, y0)
        u_ref = self._reference_forces(ref)
        rows = self._limit_rows(t, y0, toe)
        if self.options.solver == CVXPY.name:
            plan = self._plan_reference(start, lin, y0, ref, q, r, u_ref, rows)
        elif self.options.solver == RICCATI.name:
            plan = self._plan_riccati(start, t, lin, y0, ref, q, r, u_ref, rows)
        else:
            plan = self._plan_condensed(start, lin, y0, ref, q, r, u_ref, mode, rows)
        fallback = self._store(t, plan, lin, y0)
        self.size = plan.size
        fric, lim = self._active_rows(plan.forces, rows) if not fallback else (math.nan, math.nan)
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
        self, lam: np.ndarray, state: HybridState, toe: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """(Upsilon, efforts of the leg, |change| [N]) of the planned force ``lam`` at this
        step: through the current geometry, replaced by the nearest force inside the mu_c
        cone and the current effort bounds when it leaves them by more than REMAP_ATOL, the
        efforts then clipped to the bounds exactly (module docstring). Scalar code: it runs
        every control step."""
        jac = self._jacobian(state.x, toe)
        (a00, a01), (a10, a11) = jac.tolist()
        fx, fz = lam.tolist()
        tau = [a00 * fx + a10 * fz, a01 * fx + a11 * fz]  # W^T Upsilon
        # cone rows T Upsilon = (-fx - mu fz, fx - mu fz) >= 0
        excess = max(fx + self.mu * fz, self.mu * fz - fx) if self.friction else -math.inf
        if self.speed_limited:
            lo, hi = self._bounds(np.concatenate((state.x, state.xdot)), toe, jac).tolist()
        else:
            lo, hi = self.peak_lists
        limited = self.limited_list
        for i, low, high in zip(limited, lo, hi):
            excess = max(excess, tau[i] - high, low - tau[i])
        change = 0.0
        if excess > REMAP_ATOL:
            applied = self._project(lam, jac[:, self.limited], np.array(lo), np.array(hi))
            change = float(np.linalg.norm(applied - lam))
            lam = applied
            fx, fz = lam.tolist()
            tau = [a00 * fx + a10 * fz, a01 * fx + a11 * fz]
        for i, low, high in zip(limited, lo, hi):
            tau[i] = low if tau[i] < low else high if tau[i] > high else tau[i]
        return lam, np.array(tau), change

    def _project(
        self, lam: np.ndarray, columns: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> np.ndarray:
        """The force nearest to ``lam`` with T Upsilon >= 0 (friction on) and
        lo <= columns^T Upsilon <= hi (``columns``: the world Jacobian's columns of the
        limited actuators): min |U - lam|^2 over a convex polygon {n_i . U <= b_i}.

        If the projection of ``lam`` onto the boundary line of one violated half-plane lies
        in the polygon it is the answer (the polygon lies in that half-plane, so nothing in
        it is closer): the usual case, one row violated by the geometry's drift. Otherwise
        (a vertex is nearest) a two-variable QP (daqp); zero force, always realizable, if it
        fails."""
        rows = []  # (n_x, n_z, b) of n . U <= b
        for (cx, cz), low, high in zip(columns.T.tolist(), lo.tolist(), hi.tolist()):
            rows += [(cx, cz, high), (-cx, -cz, -low)]
        if self.friction:  # -T U <= 0
            rows += [(1.0, self.mu, 0.0), (-1.0, self.mu, 0.0)]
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
        if self.projector is None:
            self.projector = DaqpSolver(**self._solver_settings)
            self.projector.setup(2.0 * np.eye(2), f, normals, no_lower, offsets)
        else:
            self.projector.update(f=f, A=normals, lower=no_lower, upper=offsets)
        sol = self.projector.solve()
        if sol.status is not Status.OK:
            return np.zeros(2)
        return np.array(sol.x, dtype=float)

    def compute(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        start = time.perf_counter()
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
        toe = state.toes[self.legs[0]]
        lam, tau_leg, change = self._realizable(plan[k], state, toe)  # Upsilon on the ground
        tau = np.zeros(self.full_model.m)
        tau[self.actuators] = tau_leg  # B tau = A_theta^T Upsilon (Sec. II)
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
                u_T=lam.copy(),
                toe_forces=-lam[None, :],
                problem=self.size,
                extras=extras,
            )
        return record._replace(
            tau=tau, total_time_s=total, u_T=lam.copy(), toe_forces=-lam[None, :], extras=extras
        )
