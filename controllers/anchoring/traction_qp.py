"""``traction_qp``: the traction-aware pointwise QP of Sec. III-B, (27)-(29).

Decision variable z = (u_phi, v~) in R^{1 + 2k}; with lambda = c_phi^dagger u_phi + v~ the
commanded force of the robot on the ground (14) and f = f_0 - lambda the predicted force of the
ground on the robot (``controllers.anchoring.pointwise``):

    minimize   Q_phi (u_phi - u_phi^des)^2 + Q_v |v^des + I_bar v~|^2 + eps Q_v |v~|^2   (27)
    subject to c_phi . v~ = 0                                                          (28)
               F(mu) f_j <= 0, F(mu) = [[1, -mu], [-1, -mu]]  (|f_x| <= mu f_z)      (29)
               (A_theta^T lambda)_i = 0 on unactuated joints (Prop. 1's realizability)
               |tau_i| <= tau_max_i (optional torque limits)

u_phi^des is (15) and v^des the template force F_T. Sign convention: (29) as printed holds
for the force *on the robot* (DESIGN.md 4.2), so it is written in f, not in lambda. For
mu = 0 the rows only fix f_x = 0, so a unilateral row -f_z <= 0 is added. eps (``reg``)
regularizes the otherwise free internal squeezing force between two toes (the objective is
only PSD without it). Without (29) the minimizer is Prop. 1's anchoring exactly (u_phi =
u_phi^des, I_bar v~ = -v^des projected) up to O(eps).

If the solver fails, the fallback is zero commanded toe force (lambda = 0, always feasible);
the status and the fallback are recorded in the :class:`~controllers.interface.ControlResult`.

Problem size in the paper's counting (Sec. IV-B2.b): the objective's upper triangle plus the
orthogonality row, 7 + 4 = 11 for two legs.
"""

from __future__ import annotations

import math
import time

import numpy as np

from common.errors import check_range
from controllers.anchoring.pointwise import PointwiseBackend, StanceGeometry
from controllers.errors import ControllerError
from controllers.interface import (
    Capabilities,
    ControlResult,
    ProblemSize,
    Status,
    Support,
    TemplateCommand,
)
from controllers.solvers.qp import SOLVERS, QPSolver, make_solver
from plants import FloatingTorsoModel, HybridState

__all__ = ["TractionQPBackend"]


class TractionQPBackend(PointwiseBackend):
    """Sec. III-B QP with a persistent solver updated in place every step.

    Parameters
    ----------
    solver : {"daqp", "osqp", "clarabel"}
        QP solver (``controllers.solvers.qp``); daqp is the fast default, OSQP the paper's.
    kp, kd : float
        Pitch gains of (15) for u_phi^des.
    q_phi : float
        Weight Q_phi on the pitch input error [1/(N m)^2], > 0.
    q_v : float
        Weight Q_v on the template force error [1/N^2], > 0.
    reg : float
        eps, relative regularization of v~, >= 0.
    friction : bool
        Include the friction rows (29).
    mu : float, optional
        Friction coefficient of the rows; the controller's model's by default.
    torque_limits : sequence of float, optional
        |tau_i| bounds per actuator of the whole model [N or N m].
    solver_options : dict, optional
        Passed to the solver's constructor (e.g. ``eps_abs`` for OSQP).
    """

    name = "traction_qp"
    capabilities = Capabilities(
        templates=frozenset({"UA", "CFA", "FA"}),
        max_contacts=4,
        needs_prop1=True,
        needs_prop3=False,
        template_coordinates="virtual",
    )

    def __init__(
        self,
        solver: str = "daqp",
        kp: float = 20.0,
        kd: float = 1.6,
        q_phi: float = 100.0,
        q_v: float = 1.0,
        reg: float = 1e-6,
        friction: bool = True,
        mu: float | None = None,
        torque_limits=None,
        compliance_cancellation: bool = True,
        solver_options: dict | None = None,
    ) -> None:
        super().__init__(kp, kd, compliance_cancellation)
        if solver not in SOLVERS:
            make_solver(solver)  # raises UnknownBackend with a suggestion
        self.solver_name = solver
        self.solver_options = dict(solver_options or {})
        make_solver(solver, **self.solver_options)  # availability check now, not mid-trial
        self.q_phi = check_range("q_phi", q_phi, low=0.0, unit="1/(N m)^2")
        self.q_v = check_range("q_v", q_v, low=0.0, unit="1/N^2")
        self.reg = check_range("reg", reg, low=0.0, low_inclusive=True)
        self.use_friction = bool(friction)
        self.mu_option = None if mu is None else check_range("mu", mu, low=0.0, low_inclusive=True)
        self.torque_limits = None if torque_limits is None else np.asarray(torque_limits, float)
        if self.torque_limits is not None and np.any(~(self.torque_limits > 0)):
            raise ControllerError(
                f"torque_limits = {self.torque_limits.tolist()}; allowed: positive values"
            )

    def supports(self, model: FloatingTorsoModel, legs: tuple[int, ...], template: str) -> Support:
        from controllers.anchoring.decoupled import structural_prop1

        base = super().supports(model, legs, template)
        return base if not base else structural_prop1(model, legs)

    # ------------------------------------------------------------------ problem layout
    def reset(self, model: FloatingTorsoModel, legs: tuple[int, ...]) -> None:
        super().reset(model, legs)
        k = len(legs)
        nv = 1 + 2 * k
        self.mu = self.model.friction if self.mu_option is None else self.mu_option
        limits = None
        if self.torque_limits is not None:
            if self.torque_limits.shape != (model.m,):
                raise ControllerError(
                    f"torque_limits has {self.torque_limits.size} entries; expected {model.m}"
                )
            limits = self.torque_limits[self.actuators]
        self.limits = limits
        rows = 1 + len(self.passive)
        self.fric_row = rows
        if self.use_friction:
            rows += 2 * k + (k if self.mu == 0 else 0)
        self.tau_row = rows
        if limits is not None:
            rows += len(limits)
        self.n_rows, self.nv = rows, nv
        # constant Hessian of (27): H = 2 blockdiag(Q_phi, Q_v (I_bar^T I_bar + eps I))
        h = np.zeros((nv, nv))
        h[0, 0] = 2 * self.q_phi
        i_bar = np.tile(np.eye(2), (1, k))
        h[1:, 1:] = 2 * self.q_v * (i_bar.T @ i_bar + self.reg * np.eye(2 * k))
        self.H = h
        self.i_bar = i_bar
        pattern = np.zeros((rows, nv), dtype=bool)
        pattern[0, 1:] = True
        for i, q in enumerate(self.passive):
            j = q // 2
            pattern[1 + i, [0, 1 + 2 * j, 2 + 2 * j]] = True
        if self.use_friction:
            for j in range(k):
                pattern[
                    self.fric_row + 2 * j : self.fric_row + 2 * j + 2, [0, 1 + 2 * j, 2 + 2 * j]
                ] = True
            if self.mu == 0:
                for j in range(k):
                    pattern[self.fric_row + 2 * k + j, [0, 1 + 2 * j, 2 + 2 * j]] = True
        for i, q in enumerate(self.actuated[: 0 if limits is None else len(limits)]):
            j = q // 2
            pattern[self.tau_row + i, [0, 1 + 2 * j, 2 + 2 * j]] = True
        self.pattern = pattern
        self.A = np.zeros((rows, nv))
        self.lower = np.full(rows, -np.inf)
        self.upper = np.full(rows, np.inf)
        self.lower[: 1 + len(self.passive)] = 0.0
        self.upper[: 1 + len(self.passive)] = 0.0
        if limits is not None:
            self.lower[self.tau_row :] = -limits
            self.upper[self.tau_row :] = limits
        if self.use_friction:  # the entries of (29) that do not move (k = 1 fast path)
            r = self.fric_row
            for j in range(k):
                self.A[r + 2 * j, 1 + 2 * j : 3 + 2 * j] = (-1.0, self.mu)
                self.A[r + 2 * j + 1, 1 + 2 * j : 3 + 2 * j] = (1.0, self.mu)
                self.upper[r + 2 * j : r + 2 * j + 2] = 0.0  # f_0 = 0 without springs
                if self.mu == 0:
                    self.A[r + 2 * k + j, 1 + 2 * j : 3 + 2 * j] = (0.0, 1.0)
                    self.upper[r + 2 * k + j] = 0.0
        self.f = np.zeros(nv)
        self.solver: QPSolver | None = None  # set up on the first compute (needs real data)
        self.size = ProblemSize(
            variables=nv,
            constraints=rows,
            nnz_objective=int(np.count_nonzero(np.triu(h))),
            nnz_constraints=int(pattern.sum()),
            nnz_paper=int(np.count_nonzero(np.triu(h))) + 2 * k,
        )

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
        if self.limits is not None:
            for i, q in enumerate(self.actuated):
                j, col = q // 2, q % 2
                aj = geo.jacobians[j][:, col]
                row = self.tau_row + i
                a[row, 0] = float(aj @ c[2 * j : 2 * j + 2]) / c_sq
                a[row, 1 + 2 * j : 3 + 2 * j] = aj

    def compute(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        start = time.perf_counter()
        self._check_ready()
        if self.fast and self.fully_actuated and self.limits is None:
            return self._compute_single(start, state, command)
        geo = self.geometry(state)
        u_des = self.pitch_input(state, command, geo)
        v_des = self.template_force(command)
        self._assemble(geo, u_des, v_des)
        if self.solver is not None:
            self.solver.update(upper=self.upper)
        build, sol = self._solve(start)
        fallback = "inaccurate solution used" if sol.status is Status.INACCURATE else ""
        if sol.status in (Status.OK, Status.INACCURATE):
            u_phi, v = float(sol.x[0]), sol.x[1:]
            lam = geo.c * (u_phi / geo.c_sq) + v
        else:
            u_phi, v = 0.0, np.zeros(2 * len(self.legs))
            lam = np.zeros(2 * len(self.legs))
            fallback = "zero toe force"
        gen = self.joint_forces(geo, lam)
        tau = gen[self.actuated]
        active = math.nan
        if not fallback or sol.status is Status.INACCURATE:
            rows = self.A[self.fric_row :] @ sol.x
            active = float(np.sum(rows >= self.upper[self.fric_row :] - 1e-7))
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
            extras={"u_phi_des": u_des, "active_constraints": active},
        )

    def _solve(self, start: float) -> tuple:
        solver = self.solver
        if solver is None:
            solver = self.solver = make_solver(self.solver_name, **self.solver_options)
            solver.setup(self.H, self.f, self.A, self.lower, self.upper, self.pattern)
        else:
            solver.update(f=self.f, A=self.A)
        build = time.perf_counter() - start
        return build, solver.solve()

    def _compute_single(
        self, start: float, state: HybridState, command: TemplateCommand
    ) -> ControlResult:
        """One fully actuated leg without springs: only f and the c_phi / friction rows of A
        change, written in place as scalars (same problem as :meth:`_assemble`)."""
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
        if self.use_friction:
            mu, r = self.mu, self.fric_row
            ux, uz = cx / leg.c_sq, cz / leg.c_sq
            a[r, 0] = mu * uz - ux  # the rest of the rows and their bounds: reset()
            a[r + 1, 0] = ux + mu * uz
            if mu == 0:
                a[r + 2, 0] = uz
        build, sol = self._solve(start)
        fallback = "inaccurate solution used" if sol.status is Status.INACCURATE else ""
        if sol.status is Status.OK or sol.status is Status.INACCURATE:
            u_phi, vx, vz = sol.x.tolist()
        else:
            u_phi = vx = vz = 0.0
            fallback = "zero toe force"
        k = u_phi / leg.c_sq
        lx, lz = cx * k + vx, cz * k + vz
        tau = np.array([leg.a00 * lx + leg.a10 * lz, leg.a01 * lx + leg.a11 * lz])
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
            extras={"u_phi_des": u_des},
        )
