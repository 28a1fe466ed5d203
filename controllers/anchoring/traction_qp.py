"""``traction_qp``: the traction-aware pointwise QP of Sec. III-B, (27)-(29).

Decision variable z = (u_phi, v~) in R^{1 + 2k}; with lambda = c_phi^dagger u_phi + v~ the
commanded force of the robot on the ground (14) and f = f_0 - lambda the predicted force of the
ground on the robot (``controllers.anchoring.pointwise``):

    minimize   Q_phi (u_phi - u_phi^des)^2 + Q_v |v^des + I_bar v~|^2 + eps Q_v |v~|^2   (27)
    subject to c_phi . v~ = 0                                                          (28)
               F(mu_c) f_j <= 0, F(mu_c) = [[1, -mu_c], [-1, -mu_c]]  (|f_x| <= mu_c f_z) (29)
               (A_theta^T lambda)_i = 0 on unactuated joints (Prop. 1's realizability)
               tau_lo_i <= (A_theta^T lambda)_i <= tau_hi_i on limited actuators       (5)

u_phi^des is (15) and v^des the template force F_T. Sign convention: (29) as printed holds
for the force *on the robot* (not App. D's lambda convention), so it is written in f, not
in lambda. mu_c = (1 - ``friction_margin``) mu plans inside the cone of the controller's
model's mu (:data:`~controllers.tolerances.FRICTION_MARGIN`: the toe force under a held
effort turns within a control period). For mu = 0 the rows only fix f_x = 0, so a
unilateral row -f_z <= 0 is added.

The effort rows are B tau = A_theta^T lambda (5) at this step's configuration, exact: the
efforts the QP returns are the ones applied. Their bounds are the controller's model's
actuator limits by default (``model.effort_limits``; with a finite torque-speed line the
available effort at this step's joint speeds, :func:`plants.effort_bounds`, as the plant
evaluates it at the control instant); ``torque_limits`` overrides the peaks,
``actuator_limits=False`` drops the rows. Actuators with an unlimited peak get no row. The
returned efforts are clipped to the bounds exactly (a solver meets a row to its primal
tolerance, ~1e-9, and the plant would count the excess as a saturation); the size of that
round-off correction is ``limit_roundoff`` in the extras. eps (``reg``) regularizes the
otherwise free internal squeezing force between two toes (the objective is only PSD
without it). Without (29) the minimizer is Prop. 1's anchoring exactly (u_phi =
u_phi^des, I_bar v~ = -v^des projected) up to O(eps).

If the solver fails, the fallback is zero commanded toe force (lambda = 0, always feasible);
the status and the fallback are recorded in the :class:`~controllers.interface.ControlResult`.
Every call reports ``active_friction_rows`` and ``active_limit_rows`` (rows within
:data:`~controllers.tolerances.ACTIVE_ROW_ATOL` of a bound) in its extras.

Problem size in the paper's counting (Sec. IV-B2.b): the objective's upper triangle plus the
orthogonality row, 7 + 4 = 11 for two legs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from controllers.anchoring import kernels
from controllers.anchoring.limits import StanceLimits, check_friction_margin
from controllers.anchoring.pointwise import (
    PointwiseBackend,
    PointwiseOptions,
    SingleLeg,
    StanceGeometry,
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
    BACKEND_TRACTION_QP,
    AnchoringTask,
    Capabilities,
    ControlResult,
    FusedPart,
    ProblemSize,
    Status,
    TemplateCommand,
    problem_columns,
)
from controllers.solvers import QPSolution, QPSolver, make_solver, solver_class
from controllers.solvers.daqp_ import DaqpSolver
from controllers.tolerances import ACTIVE_ROW_ATOL, FRICTION_MARGIN
from plants import FloatingTorsoModel, HybridState
from plants.kernels import compiled

__all__ = ["SOLVERS", "TractionQPBackend", "TractionQPOptions"]

#: Accepted values of the ``solver`` option (``controllers.solvers``).
SOLVERS = ("daqp", "osqp", "clarabel")
#: Largest ``max_iter`` accepted (far above any solver's need here; 0 keeps the default).
MAX_ITER_LIMIT = 1_000_000


@dataclass(frozen=True)
class TractionQPOptions(PointwiseOptions):
    """Options of ``traction_qp`` (and ``compliance_cancellation`` of every pointwise backend).

    Attributes
    ----------
    solver : {"daqp", "osqp", "clarabel"}
        QP solver (``controllers.solvers``); daqp is the fast default, OSQP the paper's.
    q_phi : float
        Weight Q_phi on the pitch input error of (27) [1/(N m)^2], > 0.
    q_v : float
        Weight Q_v on the template force error of (27) [1/N^2], > 0.
    reg : float
        eps of (27), relative regularization of v~ [-], >= 0.
    friction : bool
        Include the friction rows (29).
    friction_margin : float
        mu_c = (1 - friction_margin) mu of (29) [-] (:mod:`controllers.anchoring.limits`).
    actuator_limits : bool
        The effort rows (module docstring); False: none.
    torque_limits : tuple of float
        Peak efforts per actuator of the whole model overriding the model's [N or N m], each
        > 0; empty: the model's ``effort_limits``. Needs ``actuator_limits``.
    max_iter : int
        Iteration limit of the solver, 0 to 1000000; 0 keeps the solver's default.
    """

    solver: str = "daqp"
    q_phi: float = 100.0
    q_v: float = 1.0
    reg: float = 1e-6
    friction: bool = True
    friction_margin: float = FRICTION_MARGIN
    actuator_limits: bool = True
    torque_limits: tuple[float, ...] = ()
    max_iter: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_option_choice("solver", self.solver, SOLVERS, UnknownSolver)
        check_option_range("q_phi", self.q_phi, low=0.0, unit="1/(N m)^2")
        check_option_range("q_v", self.q_v, low=0.0, unit="1/N^2")
        check_option_range("reg", self.reg, low=0.0, low_inclusive=True)
        check_option_bool("friction", self.friction)
        check_friction_margin(self.friction_margin)
        check_option_bool("actuator_limits", self.actuator_limits)
        limits = check_option_floats(
            "torque_limits", self.torque_limits, low=0.0, low_inclusive=False, unit="N or N m"
        )
        object.__setattr__(self, "torque_limits", limits)
        if limits and not self.actuator_limits:
            raise ControllerError(
                f"torque_limits = {limits} with actuator_limits = false; allowed: "
                "torque_limits only with actuator_limits = true"
            )
        check_option_int("max_iter", self.max_iter, 0, MAX_ITER_LIMIT)


class TractionQPBackend(PointwiseBackend):
    """Sec. III-B QP with a persistent solver updated in place every step."""

    name = "traction_qp"
    capabilities = Capabilities(
        templates=frozenset({"UA", "CFA", "FA"}),
        max_contacts=4,
        needs_prop1=True,
        template_coordinates="virtual",
    )
    Options = TractionQPOptions
    solvers = SOLVERS
    study_solvers = SOLVERS
    options: TractionQPOptions

    def __init__(self, options: TractionQPOptions | None = None) -> None:
        super().__init__(options)
        opts = self.options
        solver_class(opts.solver)  # availability check now, not mid-trial
        self._solver_settings = {"max_iter": opts.max_iter} if opts.max_iter else {}
        self.torque_limits = np.array(opts.torque_limits) if opts.torque_limits else None
        # plain attributes of the options the 1 kHz path reads
        self.q_phi, self.q_v, self.use_friction = opts.q_phi, opts.q_v, opts.friction

    # ------------------------------------------------------------------ problem layout
    def reset(self, model: FloatingTorsoModel, task: AnchoringTask) -> None:
        super().reset(model, task)
        k = len(self.legs)
        self.mu = (1.0 - self.options.friction_margin) * self.model.friction  # mu_c of (29)
        self._stance_limits(model)
        # the scalar path has no passive joints (Prop. 1 rows)
        self.fast = self.fast and self.fully_actuated
        self._layout(k)
        self.H, self.i_bar = self._hessian(k)
        self.pattern = self._pattern(k)
        self._constant_rows(k)
        self.f = np.zeros(self.nv)
        self.solver: QPSolver | None = None  # set up on the first compute (needs real data)
        # the one-leg problem data in one kernel call (controllers.anchoring.kernels)
        self.compiled_build = self.fast and compiled() and self.model.kernel_legs is not None
        weights = (2 * self.q_phi, 2 * self.q_v)
        rows = (float(self.use_friction), self.mu, float(self.fric_row), float(self.tau_row))
        self._build_params = np.array((self.kp, self.kd, *weights, *rows))
        self._limit_joints = self.limit_joints.astype(np.int64)
        nnz_h = int(np.count_nonzero(np.triu(self.H)))
        self.size = ProblemSize(
            variables=self.nv,
            constraints=self.n_rows,
            nnz_objective=nnz_h,
            nnz_constraints=int(self.pattern.sum()),
            nnz_paper=nnz_h + 2 * k,
        )

    def fused_anchoring(self) -> FusedPart | None:
        """The one-leg problem build and result as the fused step's backend part
        (:func:`~controllers.anchoring.kernels.traction_fused_build` and
        ``traction_fused_finish`` around this stance's solver), when the build kernel is on,
        the effort bounds are constant (no torque-speed line) and the solver is set up."""
        legs = self.model.kernel_legs
        if not self.compiled_build or self.speed_limited or self.solver is None or legs is None:
            return None
        params = kernels.traction_fused_parameters(
            self._build_params, self.limited.astype(float), self.tau_lo, self.tau_hi
        )
        block = kernels.fused_parameters(params, legs, self.actuator_indices())
        constants = problem_columns(self.size)
        return FusedPart(
            BACKEND_TRACTION_QP,
            block,
            kernels.TRACTION_FUSED_KEYS,
            constants,
            qp=(self._fused_update(), self.solver.solve, self.f, self.A),
        )

    def _fused_update(self) -> Callable[[], None]:
        """The fused step's write of f and A into the solver (``QPSolver.update(f=, A=)``);
        for daqp, whose adapter keeps the arrays it was set up with (so ``update`` only
        forwards them), the persistent ``daqp.Model``'s own update, without the adapter's
        per-call bookkeeping (~0.8 us)."""
        solver = self.solver
        if isinstance(solver, DaqpSolver) and solver.f is self.f and solver.A is self.A:
            return partial(solver.model.update, f=self.f, A=self.A)
        return partial(solver.update, f=self.f, A=self.A)  # type: ignore[union-attr]

    def _stance_limits(self, model: FloatingTorsoModel) -> None:
        """The limited actuators of the stance legs (:class:`StanceLimits`), their joints
        and whether the bounds follow the joint speeds (a finite torque-speed line)."""
        peaks = model.effort_limits
        if self.torque_limits is not None:
            if self.torque_limits.shape != (model.m,):
                raise ControllerError(
                    f"torque_limits has {self.torque_limits.size} entries; expected {model.m}"
                )
            peaks = self.torque_limits
        no_load = model.no_load_speeds[self.actuators]
        self.limits = StanceLimits.of(peaks[self.actuators], no_load, self.options.actuator_limits)
        self.limited = self.limits.limited
        self.limit_joints = self.actuated[self.limited]
        self.speed_limited = self.limits.speed_limited

    def _layout(self, k: int) -> None:
        """Row blocks: (28), Prop. 1 realizability per passive joint, (29) (plus -f_z <= 0
        per leg when mu = 0), effort limits."""
        rows = 1 + len(self.passive)
        self.fric_row = rows
        if self.use_friction:
            rows += 2 * k + (k if self.mu == 0 else 0)
        self.tau_row = rows
        rows += len(self.limited)
        self.n_rows, self.nv = rows, 1 + 2 * k

    def _hessian(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Constant Hessian of (27), H = 2 blockdiag(Q_phi, Q_v (I_bar^T I_bar + eps I)),
        and I_bar."""
        h = np.zeros((self.nv, self.nv))
        h[0, 0] = 2 * self.q_phi
        i_bar = np.tile(np.eye(2), (1, k))
        h[1:, 1:] = 2 * self.q_v * (i_bar.T @ i_bar + self.options.reg * np.eye(2 * k))
        return h, i_bar

    def _pattern(self, k: int) -> np.ndarray:
        """Entries of A that may ever be nonzero: (28) touches v~; every other row one leg's
        (u_phi, v~_j)."""
        pattern = np.zeros((self.n_rows, self.nv), dtype=bool)
        pattern[0, 1:] = True

        def leg_row(row: int, j: int) -> None:
            pattern[row, [0, 1 + 2 * j, 2 + 2 * j]] = True

        for i, q in enumerate(self.passive):
            leg_row(1 + i, q // 2)
        if self.use_friction:
            for j in range(k):
                leg_row(self.fric_row + 2 * j, j)
                leg_row(self.fric_row + 2 * j + 1, j)
            if self.mu == 0:
                for j in range(k):
                    leg_row(self.fric_row + 2 * k + j, j)
        for i, q in enumerate(self.limit_joints):
            leg_row(self.tau_row + i, q // 2)
        return pattern

    def _constant_rows(self, k: int) -> None:
        """A and the bounds, with the entries that never move filled in: equalities, effort
        bounds at zero joint speed and the v~ columns of (29) (bounds f_0 = 0 without
        springs)."""
        rows = self.n_rows
        self.A = np.zeros((rows, self.nv))
        self.lower = np.full(rows, -np.inf)
        self.upper = np.full(rows, np.inf)
        self.lower[: 1 + len(self.passive)] = 0.0
        self.upper[: 1 + len(self.passive)] = 0.0
        self.tau_lo = self.lower[self.tau_row :]  # views: the effort bounds of this step
        self.tau_hi = self.upper[self.tau_row :]
        self.tau_lo[:], self.tau_hi[:] = self.limits.bounds()
        if self.use_friction:  # the entries of (29) that do not move (k = 1 fast path)
            r = self.fric_row
            for j in range(k):
                self.A[r + 2 * j, 1 + 2 * j : 3 + 2 * j] = (-1.0, self.mu)
                self.A[r + 2 * j + 1, 1 + 2 * j : 3 + 2 * j] = (1.0, self.mu)
                self.upper[r + 2 * j : r + 2 * j + 2] = 0.0  # f_0 = 0 without springs
                if self.mu == 0:
                    self.A[r + 2 * k + j, 1 + 2 * j : 3 + 2 * j] = (0.0, 1.0)
                    self.upper[r + 2 * k + j] = 0.0

    def _effort_bounds(self, state: HybridState) -> None:
        """The effort bounds at this step's joint speeds (torque-speed line, (2) with the toes
        fixed), written into the bound vectors."""
        speeds = self.model.joint_velocities(state.x, state.xdot, state.toes[self._leg_slice])
        self.tau_lo[:], self.tau_hi[:] = self.limits.bounds(speeds[self.limit_joints])

    def _assemble(self, geo: StanceGeometry, u_des: float, v_des: np.ndarray) -> None:
        """Fill f, A, bounds for this step (H is constant)."""
        k = len(self.legs)
        c, c_sq, f0 = geo.c, geo.c_sq, geo.passive
        self.f[0] = -2 * self.q_phi * u_des
        self.f[1:] = 2 * self.q_v * (self.i_bar.T @ v_des)
        a = self.A
        a[0, 1:] = c
        for i, q in enumerate(self.passive):  # (A_j^T lambda_j)[q] = 0
            j, col = q // 2, q % 2
            aj = geo.jacobians[j][:, col]  # column of A_j = row of A_j^T
            a[1 + i, 0] = float(aj @ c[2 * j : 2 * j + 2]) / c_sq
            a[1 + i, 1 + 2 * j : 3 + 2 * j] = aj
        if self.use_friction:
            mu = self.mu
            r = self.fric_row
            for j in range(k):
                cx, cz = c[2 * j] / c_sq, c[2 * j + 1] / c_sq
                f0x, f0z = f0[j]
                # f = f0 - (c/|c|^2) u - v~_j; rows F(mu) f <= 0 written in z
                a[r + 2 * j, 0], a[r + 2 * j, 1 + 2 * j], a[r + 2 * j, 2 + 2 * j] = (
                    -(cx - mu * cz),
                    -1.0,
                    mu,
                )
                self.upper[r + 2 * j] = -(f0x - mu * f0z)
                a[r + 2 * j + 1, 0], a[r + 2 * j + 1, 1 + 2 * j], a[r + 2 * j + 1, 2 + 2 * j] = (
                    cx + mu * cz,
                    1.0,
                    mu,
                )
                self.upper[r + 2 * j + 1] = f0x + mu * f0z
                if mu == 0:  # -f_z <= 0
                    row = r + 2 * k + j
                    a[row, 0], a[row, 1 + 2 * j], a[row, 2 + 2 * j] = cz, 0.0, 1.0
                    self.upper[row] = f0z
        for i, q in enumerate(self.limit_joints):  # tau_i = (A_j^T lambda_j)[q]
            j, col = q // 2, q % 2
            aj = geo.jacobians[j][:, col]
            row = self.tau_row + i
            a[row, 0] = float(aj @ c[2 * j : 2 * j + 2]) / c_sq
            a[row, 1 + 2 * j : 3 + 2 * j] = aj

    def compute(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        """:meth:`PointwiseBackend.compute`, with the effort bounds of this step's joint
        speeds first where a torque-speed line is finite."""
        if self.speed_limited:
            self._effort_bounds(state)
        return super().compute(t, state, command)

    def _limited_efforts(self, tau: list[float]) -> tuple[np.ndarray, float, float]:
        """``tau`` (the stance efforts, as floats) with the limited ones clipped to this
        step's bounds exactly, the largest change [N or N m] (the solver's primal tolerance,
        module docstring) and how many effort rows are within ACTIVE_ROW_ATOL of a bound."""
        change = active = 0.0
        tol = ACTIVE_ROW_ATOL
        for i, lo, hi in zip(self.limited.tolist(), self.tau_lo.tolist(), self.tau_hi.tolist()):
            got = tau[i]
            tau[i] = lo if got < lo else hi if got > hi else got
            change = max(change, abs(tau[i] - got))
            active += got >= hi - tol or got <= lo + tol
        return np.array(tau), change, active

    def _friction_active(self, x: np.ndarray) -> float:
        """How many friction rows are within ACTIVE_ROW_ATOL of their bound at ``x``."""
        r, n = self.fric_row, self.tau_row - self.fric_row
        slack = self.upper[r : r + n] - self.A[r : r + n] @ x
        return float(np.count_nonzero(slack <= ACTIVE_ROW_ATOL))

    def _compute_general(
        self, start: float, command: TemplateCommand, geo: StanceGeometry, u_des: float
    ) -> ControlResult:
        v_des = self.template_force(command)
        self._assemble(geo, u_des, v_des)
        build, sol = self._solve(start, bounds=True)
        fallback = "inaccurate solution used" if sol.status is Status.INACCURATE else ""
        if sol.status in (Status.OK, Status.INACCURATE):
            u_phi, v = float(sol.x[0]), sol.x[1:]
            lam = geo.c * (u_phi / geo.c_sq) + v
            fric = self._friction_active(sol.x)
        else:
            u_phi, v = 0.0, np.zeros(2 * len(self.legs))
            lam = np.zeros(2 * len(self.legs))
            fallback = "zero toe force"
            fric = math.nan
        gen = self.joint_forces(geo, lam)
        tau, roundoff, limits = self._limited_efforts(gen[self.actuated].tolist())
        return self.result(
            start,
            geo,
            lam,
            tau,
            u_phi,
            v,
            status=sol.status,
            build_time_s=build,
            solve_time_s=sol.solve_time_s,
            problem=self.size,
            iterations=sol.iterations,
            fallback=fallback,
            extras=self._extras(u_des, fric, limits, fallback, roundoff),
        )

    @staticmethod
    def _extras(
        u_des: float, fric: float, limits: float, fallback: str, roundoff: float
    ) -> dict[str, float]:
        """The call's extras (module docstring); no active rows after a zero-force fallback."""
        return {
            "u_phi_des": u_des,
            "active_friction_rows": fric,
            "active_limit_rows": math.nan if fallback == "zero toe force" else limits,
            "limit_roundoff": roundoff,
        }

    def _solve(self, start: float, bounds: bool) -> tuple[float, QPSolution]:
        """Set up the solver (first call of a stance) or write f, A and (``bounds`` or a
        torque-speed line) the bounds; solve. Returns the build time since ``start`` [s]
        and the solution."""
        solver = self.solver
        if solver is None:
            solver = self.solver = make_solver(self.options.solver, **self._solver_settings)
            solver.setup(self.H, self.f, self.A, self.lower, self.upper, self.pattern)
        elif bounds or self.speed_limited:
            solver.update(f=self.f, A=self.A, lower=self.lower, upper=self.upper)
        else:
            solver.update(f=self.f, A=self.A)
        build = time.perf_counter() - start
        return build, solver.solve()

    def _build_single(
        self, state: HybridState, command: TemplateCommand
    ) -> tuple[SingleLeg, float]:
        """The one-leg geometry and u_phi^des, with f and the c_phi / friction / effort rows
        of A written in place as scalars (same problem as :meth:`_assemble`; the reference of
        :func:`~controllers.anchoring.kernels.traction_build_kernel`)."""
        leg = self.single_leg(state)
        u_des = self.single_pitch_input(command, leg)
        fx, fz = self.template_force(command).tolist()
        q = 2 * self.q_v
        f = self.f
        f[0] = -2 * self.q_phi * u_des
        f[1] = q * fx
        f[2] = q * fz
        cx, cz = -leg.rz, leg.rx  # c = J (a - p)
        a = self.A
        a[0, 1] = cx
        a[0, 2] = cz
        ux, uz = cx / leg.c_sq, cz / leg.c_sq
        if self.use_friction:
            mu, r = self.mu, self.fric_row
            a[r, 0] = mu * uz - ux  # the rest of the rows and their bounds: reset()
            a[r + 1, 0] = ux + mu * uz
            if mu == 0:
                a[r + 2, 0] = uz
        columns = ((leg.a00, leg.a10), (leg.a01, leg.a11))  # world Jacobian columns
        for i, q_joint in enumerate(self.limit_joints.tolist()):
            a0, a1 = columns[q_joint]
            row = self.tau_row + i
            a[row, 0] = a0 * ux + a1 * uz
            a[row, 1] = a0
            a[row, 2] = a1
        return leg, u_des

    def _build_compiled(
        self, state: HybridState, command: TemplateCommand
    ) -> tuple[SingleLeg, float] | None:
        """:meth:`_build_single` in one kernel call; None when the reference must run."""
        force, toes = command.force, state.toes[self._leg_slice]
        if not (
            type(force) is np.ndarray
            and force.dtype == np.float64
            and force.shape == (2,)
            and state.x.shape == (3,)
            and state.xdot.shape == (3,)
            and toes.shape == (1, 2)
        ):
            return None
        out = np.empty(9)
        kernel: Callable[..., None] = kernels.traction_build_kernel
        kernel(
            self.model.kernel_legs, state.x, state.xdot, toes, force, command.phi_target,
            self._build_params, self._limit_joints, self.f, self.A, out,
        )  # fmt: skip
        status, rx, rz, c_sq, a00, a01, a10, a11, u_des = out.tolist()
        if status:
            return None
        phi, phidot = float(state.x[2]), float(state.xdot[2])
        return SingleLeg(rx, rz, c_sq, a00, a01, a10, a11, phi, phidot), u_des

    def _compute_single(
        self, start: float, state: HybridState, command: TemplateCommand
    ) -> ControlResult:
        """One fully actuated leg without springs: only f and the c_phi / friction / effort
        rows of A change, written in place as scalars (same problem as :meth:`_assemble`)."""
        built = self._build_compiled(state, command) if self.compiled_build else None
        leg, u_des = built if built is not None else self._build_single(state, command)
        build, sol = self._solve(start, bounds=False)
        fallback = "inaccurate solution used" if sol.status is Status.INACCURATE else ""
        fric = math.nan
        if sol.status is Status.OK or sol.status is Status.INACCURATE:
            u_phi, vx, vz = sol.x.tolist()
        else:
            u_phi = vx = vz = 0.0
            fallback = "zero toe force"
        k = u_phi / leg.c_sq
        lx, lz = -leg.rz * k + vx, leg.rx * k + vz  # c = J (a - p)
        if self.use_friction and fallback != "zero toe force":  # rows F(mu) f <= 0, f = -lambda
            mu, tol = self.mu, -ACTIVE_ROW_ATOL
            fric = float(mu * lz - lx >= tol) + float(lx + mu * lz >= tol)
            fric += float(lz >= tol) if mu == 0 else 0.0
        tau, roundoff, limits = self._limited_efforts(
            [leg.a00 * lx + leg.a10 * lz, leg.a01 * lx + leg.a11 * lz]
        )
        return self.single_result(
            start,
            tau,
            u_phi,
            (vx, vz),
            (lx, lz),
            status=sol.status,
            build_time_s=build,
            solve_time_s=sol.solve_time_s,
            problem=self.size,
            iterations=sol.iterations,
            fallback=fallback,
            extras=self._extras(u_des, fric, limits, fallback, roundoff),
        )
