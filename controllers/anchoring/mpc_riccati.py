"""The MPC fast path (``solver="riccati"``): App. D's problem on its stage structure.

Instead of condensing the horizon into a dense QP (:mod:`controllers.anchoring.mpc`), the
re-plan keeps the states and solves the same problem stage by stage
(:mod:`controllers.solvers.riccati`: a Riccati recursion, O(N); exact under the friction
and effort rows by the primal active-set method of
:mod:`controllers.solvers.riccati_active_set`, warm-started from the previous re-plan's
active rows shifted with the horizon). The stage data, in the toe forces u_k = Upsilon_k [N]
(the fast form's inputs, u_3 = 1 substituted as the drift c = B_d's third column):

* dynamics y_{k+1} = A y_k + B_U u_k + c, (A, [B_U c]) = ZOH of the linearization (App. D);
* cost (43) halved (same minimizer): Q at k = 1..N - 1, P = Q at N, q_k = -Q y*_k,
  R on (f_x, f_z), r_k = -R u*_k (u*_k the reference force, 0 for App. D's constant target);
* rows per stage: friction -T Upsilon <= 0 with T = [[-1, -mu_c], [1, -mu_c]] (App. D's A_mu
  in the lambda convention; mu_c = 0 adds f_z <= 0, as the fast form's rows do), then the
  effort rows W_k^T Upsilon_k <= upper_k and -W_k^T Upsilon_k <= -lower_k
  (:class:`~controllers.solvers.daqp_.BlockRows` of the backend);
* the feasible anchor of the active set: zero force, which meets every row (0 is in the
  cone, and the effort bounds have lower <= 0 <= upper: :func:`plants.effort_bounds`).

The solver needs numba (the ``fast`` extra); the kernels are compiled once and cached on
disk. :class:`StageBuilder` fills the stage data of a re-plan in one compiled call
(:func:`stage_kernel`, from flat arrays; the stance's constants and the friction rows are set
once at reset), the readable reference being the backend's Python assembly
(:func:`~controllers.anchoring.mpc_model.linearize`,
:func:`~controllers.anchoring.mpc_model.discretize`, the effort rows of the backend's
``_stage_data`` and :func:`stage_problem`), which the tests hold it equal to to round-off;
the Python assembly runs instead with the compiled paths off (:func:`plants.kernels.compiled`)
or a leg kinematics without a kernel. The plan's predicted states (the next re-plan's
geometry) are the solver's states, and the active-row counts are compiled
(:func:`active_counts`): nothing of a re-plan but the reference rollout and the bookkeeping of
the result is left in Python.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from controllers.anchoring.limits import StanceLimits
from controllers.anchoring.mpc_model import LinearModel
from controllers.interface import ProblemSize, Status
from controllers.plugins import Entry
from controllers.solvers.daqp_ import BlockRows
from controllers.tolerances import ACTIVE_ROW_ATOL
from plants.kernels import REGULAR_TOL, available, leg_jacobian, njit, toe_joints

if TYPE_CHECKING:
    from controllers.solvers.riccati import StageQP
    from controllers.solvers.riccati_active_set import StageQPSolution

__all__ = [
    "RICCATI",
    "STAGE_NOT_NILPOTENT",
    "RiccatiPlan",
    "RiccatiPlanner",
    "StageBuilder",
    "active_counts",
    "friction_block",
    "problem_size",
    "stage_kernel",
    "stage_problem",
]

#: The optional dependency of ``solver="riccati"``.
RICCATI = Entry(
    "riccati",
    "controllers.anchoring.mpc_riccati:RiccatiPlanner",
    ("numba",),
    "fast",
    "Riccati recursion + primal active set on App. D's stage structure (compiled)",
)


class RiccatiPlan(NamedTuple):
    """One fast-path re-plan: the active set's outcome (forces ``solution.u`` (N, 2) [N],
    NaN on failure), the solve time [s] and the problem size."""

    solution: StageQPSolution
    solve_time_s: float
    size: ProblemSize


def stage_problem(
    lin: LinearModel,
    y0: np.ndarray,
    reference: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    mu: float | None,
    rows: BlockRows | None,
    u_ref: np.ndarray | None,
    toes: int = 1,
) -> StageQP:
    """App. D's re-plan as a :class:`~controllers.solvers.riccati.StageQP` (module docstring);
    the arguments as :func:`~controllers.anchoring.mpc_reference.solve_reference`'s (``mu``:
    mu_c of the friction rows, None: none), with ``toes`` stance toes (2 inputs each, the
    friction rows per toe)."""
    from controllers.solvers.riccati import StageQP

    n = len(reference) - 1
    a, b = lin
    nf = 2 * toes
    r_u = R[:nf, :nf]
    stage_rows = []
    bounds = []
    if mu is not None:
        cone = friction_block(mu, toes)
        stage_rows.append(np.broadcast_to(cone, (n, *cone.shape)))
        bounds.append(np.zeros((n, cone.shape[0])))
    if rows is not None:
        r = rows.blocks.shape[1]
        stage_rows += [rows.blocks, -rows.blocks]
        bounds += [rows.upper.reshape(n, r), -rows.lower.reshape(n, r)]
    g = np.concatenate(stage_rows, axis=1) if stage_rows else np.zeros((n, 0, nf))
    h = np.concatenate(bounds, axis=1) if bounds else np.zeros((n, 0))
    lin_u = np.zeros((n, nf)) if u_ref is None else -np.asarray(u_ref, float) @ r_u.T
    data = (a, b[:, :nf], b[:, nf], Q, Q, r_u, -reference @ Q, lin_u, y0, g, h)
    # one memory layout and dtype always: the compiled kernels are specialized on them
    return StageQP(*(np.ascontiguousarray(x, dtype=float) for x in data))


def friction_block(mu: float, toes: int) -> np.ndarray:
    """The friction rows -T Upsilon <= 0 of one stage, block-diagonal over the toes,
    (2 or 3 per toe, 2k): T = [[-1, -mu_c], [1, -mu_c]] (module docstring), and f_z <= 0
    when mu_c = 0."""
    per = np.array([[1.0, mu], [-1.0, mu]] + ([[0.0, 1.0]] if mu == 0 else []))
    return np.kron(np.eye(toes), per)


def problem_size(qp: StageQP) -> ProblemSize:
    """Size of the un-condensed problem: inputs and states as variables, the dynamics and
    the stage rows as constraints; ``nnz_paper`` is the un-condensed Hessian's upper
    triangle (the paper's 70000 is the condensed H's, which this path never forms)."""
    nh, nc, m = qp.G.shape
    n = len(qp.y0)
    upper = int(np.count_nonzero(np.triu(qp.Q))) * nh + int(np.count_nonzero(np.triu(qp.R))) * nh
    dyn = nh * (np.count_nonzero(qp.A) + np.count_nonzero(qp.B) + n) + n
    return ProblemSize(
        variables=nh * m + (nh + 1) * n,
        constraints=(nh + 1) * n + nh * nc,
        nnz_objective=upper,
        nnz_constraints=int(dyn + np.count_nonzero(qp.G)),
        nnz_paper=upper,
    )


#: Code of :func:`stage_kernel` when A_c has no nilpotent series (the closed form of
#: :func:`~controllers.anchoring.mpc_model.discretize` does not apply; its expm path does).
STAGE_NOT_NILPOTENT = -1


@njit
def _linear_model(y0, ups0, toes, body, qp):
    """(A_d, B_U, c) of App. D at (y0, Upsilon0) into qp.A, qp.B, qp.c: the closed-form
    linearization and the finite ZOH series of :func:`~controllers.anchoring.mpc_model.linearize`
    and :func:`~controllers.anchoring.mpc_model.discretize`, same operations. Returns False
    if A_c is not nilpotent (then the caller's Python path takes expm)."""
    mass, inertia, gravity, dt = body[0], body[1], body[2], body[3]
    k = toes.shape[0]
    nb = 2 * k + 1
    a_c = np.zeros((6, 6))
    b_c = np.zeros((6, nb))
    for i in range(3):
        a_c[i, 3 + i] = 1.0
    tx = tz = moment = 0.0
    for j in range(k):
        cx, cz = y0[1] - toes[j, 1], toes[j, 0] - y0[0]  # c_j = J (a_j - p)
        tx += ups0[2 * j]
        tz += ups0[2 * j + 1]
        moment += cx * ups0[2 * j]
        moment += cz * ups0[2 * j + 1]
        b_c[3, 2 * j] = b_c[4, 2 * j + 1] = -1.0 / mass
        b_c[5, 2 * j], b_c[5, 2 * j + 1] = -cx / inertia, -cz / inertia
    a_c[5, 0], a_c[5, 1] = tz / inertia, -tx / inertia
    f = (y0[3], y0[4], y0[5], -tx / mass - 0.0, -tz / mass - gravity, -moment / inertia)
    for i in range(6):  # affine column: f - A_c y0 - B_U Upsilon0
        t = f[i]
        for j in range(6):
            t -= a_c[i, j] * y0[j]
        for j in range(nb - 1):
            t -= b_c[i, j] * ups0[j]
        b_c[i, nb - 1] = t
    a_d, s_d = np.zeros((6, 6)), np.zeros((6, 6))
    term, nxt = np.zeros((6, 6)), np.empty((6, 6))
    for i in range(6):  # (element loops: array expressions compile helper kernels)
        a_d[i, i], s_d[i, i], term[i, i] = 1.0, dt, 1.0
    nilpotent, fact = False, 1.0
    for p in range(1, 7):
        nonzero = False
        for i in range(6):  # term <- term A_c
            for j in range(6):
                t = 0.0
                for o in range(6):
                    t += term[i, o] * a_c[o, j]
                nxt[i, j] = t
                nonzero = nonzero or t != 0.0
        term, nxt = nxt, term
        if not nonzero:
            nilpotent = True
            break
        fact *= p
        wa, ws = dt**p / fact, dt ** (p + 1) / (fact * (p + 1))
        for i in range(6):
            for j in range(6):
                a_d[i, j] += term[i, j] * wa
                s_d[i, j] += term[i, j] * ws
    if not nilpotent:
        return False
    for i in range(6):  # B_d = (sum A^i dt^(i+1) / (i+1)!) B_c
        for j in range(6):
            qp.A[i, j] = a_d[i, j]
        for j in range(nb):
            t = 0.0
            for o in range(6):
                t += s_d[i, o] * b_c[o, j]
            if j < nb - 1:
                qp.B[i, j] = t
            else:
                qp.c[i] = t
    return True


@njit
def _reference_force(ref, s, toes, body, out, scratch):
    """u*_s of the rollout reference into ``out`` (2k): the backend's
    ``_reference_forces`` at stage s (the total -m_b (a*_s + g e_z), on two toes its
    minimum-norm pitch-neutral split, Prop. 2), by the 3 x 3 Cholesky of the split's Gram
    matrix (``scratch`` (3, 3, 4), zeros at first)."""
    mass, gravity, dt = body[0], body[2], body[3]
    tx = -mass * ((ref[s + 1, 3] - ref[s, 3]) / dt + 0.0)
    tz = -mass * ((ref[s + 1, 4] - ref[s, 4]) / dt + gravity)
    if toes.shape[0] == 1:
        out[0], out[1] = tx, tz
        return
    rows, gram = scratch[0], scratch[1, :, :3]  # sum_j Upsilon_j = F, sum_j c_j Upsilon_j = 0
    for j in range(2):
        rows[0, 2 * j] = rows[1, 2 * j + 1] = 1.0
        rows[2, 2 * j] = -(toes[j, 1] - ref[s, 1])
        rows[2, 2 * j + 1] = toes[j, 0] - ref[s, 0]
    for i in range(3):
        for j in range(3):
            gram[i, j] = 0.0
            for o in range(4):
                gram[i, j] += rows[i, o] * rows[j, o]
    z = scratch[2, 0, :3]  # the Gram system's right-hand side, then its solution
    z[0], z[1], z[2] = tx, tz, 0.0
    for i in range(3):  # gram z = (F, 0) by Cholesky (gram > 0: the rows are independent)
        for j in range(i):
            gram[i, i] -= gram[i, j] * gram[i, j]
        gram[i, i] = math.sqrt(gram[i, i])
        for o in range(i + 1, 3):
            for j in range(i):
                gram[o, i] -= gram[o, j] * gram[i, j]
            gram[o, i] /= gram[i, i]
    for i in range(3):
        for j in range(i):
            z[i] -= gram[i, j] * z[j]
        z[i] /= gram[i, i]
    for i in range(2, -1, -1):
        for j in range(i + 1, 3):
            z[i] -= gram[j, i] * z[j]
        z[i] /= gram[i, i]
    for i in range(4):
        out[i] = rows[0, i] * z[0] + rows[1, i] * z[1] + rows[2, i] * z[2]


@njit
def _geometry(y0, pred, shift, stage, dt, ys):
    """The state of the effort rows at ``stage`` into ys: the backend's
    ``_geometry_states`` (the previous prediction shifted by ``shift`` >= 0 stages and
    offset to y0; y0 when shift < 0, no prediction)."""
    nh = pred.shape[0] - 1
    if shift < 0:
        for i in range(6):
            ys[i] = y0[i]
        return
    at = stage + shift
    beyond = max(at - nh, 0) * dt
    row, first = min(at, nh), min(shift, nh)
    for i in range(6):
        ys[i] = pred[row, i]
    for i in range(3):
        ys[i] += beyond * pred[nh, 3 + i]
    for i in range(6):
        ys[i] += y0[i] - pred[first, i]


@njit
def _effort_knots(y0, toes, body, legs, limits, limited, knots, pred, shift, jac, bnd):
    """World leg Jacobians W_j (the backend's ``_jacobians``) and effort bounds (its
    ``_bounds``: the torque-speed line at the joint speeds of (2), or the peaks) at the
    knots into jac (K, k, 2, 2) and bnd (K, 2, r). Returns 0, or 1 + j when leg j is at a
    kinematic singularity (the Python path then raises the exact error)."""
    ys = np.empty(6)
    speeds = np.empty(2 * toes.shape[0])
    speed_limited = False
    for o in range(limited.shape[0]):
        speed_limited = speed_limited or math.isfinite(limits[1, o])
    for i in range(knots.shape[0]):
        _geometry(y0, pred, shift, knots[i], body[3], ys)
        c, s = math.cos(ys[2]), math.sin(ys[2])
        for j in range(toes.shape[0]):
            p = legs[j]
            rx, rz = toes[j, 0] - ys[0], toes[j, 1] - ys[1]
            _, _, t0, t1, margin = toe_joints(p, c, s, rx, rz)
            if not margin > REGULAR_TOL:
                return 1 + j
            d00, d01, d10, d11 = leg_jacobian(p, t0, t1)
            w00, w01 = c * d00 - s * d10, c * d01 - s * d11
            w10, w11 = s * d00 + c * d10, s * d01 + c * d11
            jac[i, j, 0, 0], jac[i, j, 0, 1] = w00, w01
            jac[i, j, 1, 0], jac[i, j, 1, 1] = w10, w11
            # W theta_dot = -(pdot + phidot J (a - p))
            vx, vz = ys[3] + ys[5] * -rz, ys[4] + ys[5] * rx
            det = w00 * w11 - w01 * w10
            speeds[2 * j] = -(w11 * vx - w01 * vz) / det
            speeds[2 * j + 1] = -(w00 * vz - w10 * vx) / det
        for o in range(limited.shape[0]):
            if speed_limited:
                lo, hi = available(limits[0, o], speeds[limited[o]], limits[1, o])
            else:
                lo, hi = -limits[0, o], limits[0, o]
            bnd[i, 0, o], bnd[i, 1, o] = lo, hi
    return 0


@njit
def stage_kernel(qp, nfric, y0, ups0, toes, ref, weights, use_uref, body, legs, limits, knots,
                 pred, shift, jac, bnd):  # fmt: skip
    """Fill the stage problem ``qp`` (a :class:`~controllers.solvers.riccati.StageQP` of the
    stance's shape, friction rows already in its first ``nfric`` rows) for one re-plan, as
    :func:`stage_problem` of the backend's Python assembly; returns 0,
    :data:`STAGE_NOT_NILPOTENT` or 1 + j (leg j singular at a knot).

    y0 (6,) the measured state, ups0 (2k,) the linearization force, toes (k, 2) [m], ref
    (N + 1, 6) the target, weights (6 + 2k,) the diagonals of Q and R's (f_x, f_z) per toe,
    use_uref whether the input cost is about the reference's forces (else 0), body
    (m_b [kg], i_b [kg m^2], g [m/s^2], dt [s]), legs the leg table
    (:func:`plants.kernels.leg_table`), limits (3, r) the limited joints' peaks, no-load
    speeds and stance-joint indices (leg j's joint i is 2 j + i), knots (K,) the stages
    where the leg geometry is exact (linear between), pred (N + 1, 6) the previous plan's
    prediction and shift the stages since it (< 0: none), jac and bnd scratch (K, k, 2, 2)
    and (K, 2, r). The effort rows of the r = (nc - nfric) / 2 limited joints follow the
    friction rows, upper then lower, in ``limits``'s order."""
    g, h, lin_q, lin_r = qp.G, qp.h, qp.q, qp.r  # locals: no reference counting in loops
    nh, nc, nf = g.shape
    if not _linear_model(y0, ups0, toes, body, qp):
        return STAGE_NOT_NILPOTENT
    for i in range(6):
        qp.y0[i] = y0[i]
        for j in range(6):
            qp.Q[i, j] = qp.P[i, j] = weights[i] if i == j else 0.0
    for i in range(nf):
        for j in range(nf):
            qp.R[i, j] = weights[6 + i] if i == j else 0.0
    for s in range(nh + 1):  # q_k = -Q y*_k
        for i in range(6):
            lin_q[s, i] = -ref[s, i] * weights[i]
    u_ref = np.zeros(nf)
    scratch = np.zeros((3, 3, 4))
    for s in range(nh):  # r_k = -R u*_k
        if use_uref:
            _reference_force(ref, s, toes, body, u_ref, scratch)
        for i in range(nf):
            lin_r[s, i] = -u_ref[i] * weights[6 + i]
    nr = (nc - nfric) // 2
    if nr == 0:
        return 0
    limited = np.empty(nr, dtype=np.int64)
    for o in range(nr):
        limited[o] = int(limits[2, o])
    code = _effort_knots(y0, toes, body, legs, limits, limited, knots, pred, shift, jac, bnd)
    if code:
        return code
    last = knots.shape[0] - 1
    for s in range(nh):  # W and the bounds linear between the knots (backend's interp)
        seg = 0
        while seg < last - 1 and knots[seg + 1] <= s:
            seg += 1
        hi_w = 0.0 if last == 0 else (s - knots[seg]) / (knots[seg + 1] - knots[seg])
        lo_w, nxt = 1.0 - hi_w, min(seg + 1, last)
        for o in range(nr):
            j, jj = limited[o] // 2, limited[o] % 2
            for a in range(2):  # the row W_j[:, jj]^T on toe j's forces
                w = lo_w * jac[seg, j, a, jj] + hi_w * jac[nxt, j, a, jj]
                g[s, nfric + o, 2 * j + a] = w
                g[s, nfric + nr + o, 2 * j + a] = -w
            h[s, nfric + o] = lo_w * bnd[seg, 1, o] + hi_w * bnd[nxt, 1, o]
            h[s, nfric + nr + o] = -(lo_w * bnd[seg, 0, o] + hi_w * bnd[nxt, 0, o])
    return 0


@njit
def active_counts(g, h, u, cone, nfric, atol):
    """(friction rows, effort rows) of the plan u within ``atol`` of a bound, as the
    backend's ``_active_rows``: the friction rows flagged in ``cone`` (nc,) (the slanted
    rows of T), and each limited joint-stage once when its upper or lower row is."""
    nh, nc = h.shape
    nr = (nc - nfric) // 2
    fric = lim = 0
    for s in range(nh):
        for i in range(nfric + nr):
            near = _row_value(g, h, u, s, i) >= -atol
            if i < nfric:
                fric += cone[i] if near else 0
            elif near or _row_value(g, h, u, s, i + nr) >= -atol:  # upper or lower
                lim += 1
    return fric, lim


@njit
def _row_value(g, h, u, s, i):
    """G_s[i] u_s - h_s[i] (<= 0: the row is met)."""
    t = -h[s, i]
    for j in range(g.shape[2]):
        t += g[s, i, j] * u[s, j]
    return t


class StageBuilder:
    """The compiled stage assembly of one stance: its constants, the stage problem it
    fills in place at every re-plan (:func:`stage_kernel`) and the scratch of the knots.

    Parameters
    ----------
    horizon : int
        N.
    body : tuple of float
        (m_b [kg], i_b [kg m^2], g [m/s^2], dt [s]).
    mu : float or None
        mu_c of the friction rows (None: none).
    legs : ndarray, shape (k, 12)
        The stance legs (:func:`plants.kernels.leg_table`).
    limits : StanceLimits
        The limited joints (their rows, in this order, after the friction rows).
    knots : ndarray of int
        Stages of exact leg geometry (first 0, last N - 1).
    """

    def __init__(self, horizon, body, mu, legs, limits: StanceLimits, knots) -> None:
        from controllers.solvers.riccati import StageQP, check_shapes

        k = len(legs)
        nf, nr = 2 * k, len(limits.limited)
        fric = friction_block(mu, k) if mu is not None else np.zeros((0, nf))
        self.nfric = len(fric)
        #: friction rows counted as active rows: the slanted ones (not f_z <= 0 at mu = 0)
        self.cone = np.any(fric[:, 0::2] != 0, axis=1).astype(np.int64)  # an f_x entry
        nc = self.nfric + 2 * nr
        g = np.zeros((horizon, nc, nf))
        g[:, : self.nfric] = fric
        z = np.zeros
        self.qp = StageQP(
            z((6, 6)), z((6, nf)), z(6), z((6, 6)), z((6, 6)), z((nf, nf)),
            z((horizon + 1, 6)), z((horizon, nf)), z(6), g, z((horizon, nc)),
        )  # fmt: skip
        self.body = np.array(body, dtype=float)
        self.legs = np.ascontiguousarray(legs, dtype=float)
        self.limits = np.array([limits.peaks, limits.no_load, limits.limited], dtype=float)
        self.knots = np.asarray(knots, dtype=np.int64)
        self.jac = np.empty((len(knots), k, 2, 2))
        self.bnd = np.empty((len(knots), 2, nr))
        self.no_prediction = np.zeros((horizon + 1, 6))
        check_shapes(self.qp)  # once: the kernels fill it in place

    def build(
        self,
        y0: np.ndarray,
        ups0: np.ndarray,
        toes: np.ndarray,
        reference: np.ndarray,
        weights: np.ndarray,
        use_uref: bool,
        predicted: np.ndarray | None,
        shift: int,
    ) -> int:
        """Fill :attr:`qp` for a re-plan (:func:`stage_kernel`'s arguments; ``predicted``
        None: no previous prediction); returns its code (0: done)."""
        pred = self.no_prediction if predicted is None else predicted
        return int(
            stage_kernel(
                self.qp, self.nfric, y0, ups0, toes, reference, weights, use_uref, self.body,
                self.legs, self.limits, self.knots, pred, shift if predicted is not None else -1,
                self.jac, self.bnd,
            )
        )  # fmt: skip

    @classmethod
    def warm_up(cls) -> None:
        """Run the kernels once on a two-stage, one-toe problem (an RP leg below the body,
        one speed-limited joint) with the dtypes every stance has, so that numba compiles or
        loads them before any timed re-plan."""
        legs = np.zeros((1, 12))
        limits = StanceLimits(np.array([1]), np.array([10.0]), np.array([5.0]))
        builder = cls(2, (10.0, 1.0, 9.81, 1e-3), 0.5, legs, limits, np.array([0, 1]))
        y0 = np.array([0.0, 1.0, 0.0, 0.1, 0.0, 0.0])
        ref = np.tile(y0, (3, 1))
        builder.build(y0, np.zeros(2), np.zeros((1, 2)), ref, np.ones(8), True, ref, 1)
        builder.counts(np.zeros((2, 2)))

    def counts(self, u: np.ndarray) -> tuple[float, float]:
        """(friction rows, effort rows) of the plan u near a bound (:func:`active_counts`)."""
        fric, lim = active_counts(self.qp.G, self.qp.h, u, self.cone, self.nfric, ACTIVE_ROW_ATOL)
        return float(fric), float(lim)


class RiccatiPlanner:
    """The fast path of one MPC backend: keeps the active-set solver (its warm start) and
    the time of its last solve.

    Parameters
    ----------
    max_iter : int
        Active-set iteration limit; 0: the solver's default (3 N m).
    """

    def __init__(self, max_iter: int = 0) -> None:
        from controllers.solvers.riccati_active_set import RiccatiActiveSet

        self.solver = RiccatiActiveSet(max_iter)
        self.t_last = -math.inf
        self.sizes: dict[tuple[int, ...], ProblemSize] = {}  # by the problem's shape
        self.anchor = np.zeros((0, 0))

    @staticmethod
    def prepare() -> float:
        """Compile the kernels (solver and stage assembly), or load them from numba's disk
        cache, now (once per process, outside any control loop); returns the time it took
        [s]."""
        from controllers.solvers.riccati_active_set import prepare_kernels

        begin = time.perf_counter()
        prepare_kernels()
        StageBuilder.warm_up()
        return time.perf_counter() - begin

    def plan(self, t: float, dt: float, qp: StageQP, check: bool = True) -> RiccatiPlan:
        """Solve the re-plan at time t [s] (horizon step dt [s]) warm-started from the last
        one (shifted by the stages between them); ``check`` as
        :meth:`~controllers.solvers.riccati_active_set.RiccatiActiveSet.solve`'s."""
        shift = round((t - self.t_last) / dt) if math.isfinite(self.t_last) else -1
        if self.anchor.shape != qp.r.shape:
            self.anchor = np.zeros(qp.r.shape)  # zero force meets every row
        start = time.perf_counter()
        sol = self.solver.solve(qp, self.anchor, shift, check)
        elapsed = time.perf_counter() - start
        if sol.status is Status.OK:
            self.t_last = t
        key = (*qp.G.shape, len(qp.y0))
        size = self.sizes.get(key)
        if size is None:  # counted once per shape (the pattern does not change)
            size = self.sizes[key] = problem_size(qp)
        return RiccatiPlan(sol, elapsed, size)
