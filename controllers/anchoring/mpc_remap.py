"""The MPC's per-step re-map (:meth:`~controllers.anchoring.mpc.MPCBackend._realizable`, the
readable reference) compiled, for stances without passive forces.

At every control step the planned toe forces of the step go through the current geometry:
the world leg Jacobians W_j = R(phi) D g(theta_j) (the A_theta blocks of (3)) and the effort
bounds at the joint speeds of (2) (the fast path's knot kernel
:func:`~controllers.anchoring.mpc_riccati._effort_knots` at the one state); a toe force whose
efforts W_j^T v_j leave the bounds, or which leaves the mu_c cone (App. D's A_mu), by more
than REMAP_ATOL is projected onto the violated half-plane when that projection is
realizable, and the efforts are clipped to the bounds. The other case of the reference's
projection (a vertex of the realizable polygon nearest, a two-variable QP) is handed back
(:data:`REMAP_VERTEX`), as is a leg at a kinematic singularity (the reference raises the
exact error): the Python path then runs that step.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.anchoring.limits import StanceLimits
from controllers.anchoring.mpc_riccati import _effort_knots
from controllers.tolerances import DAQP_PRIMAL_TOL, REMAP_ATOL
from plants.kernels import njit

__all__ = ["REMAP_VERTEX", "Remapper", "remap_kernel"]

#: :func:`remap_kernel`'s code for a step whose nearest realizable force is a vertex.
REMAP_VERTEX = -1


@njit
def _half_plane(nx, nz, b, fx, fz, rows, n, out) -> bool:
    """The projection p of (fx, fz) onto n . U = b into ``out`` (2,); whether it satisfies
    every row of ``rows[:n]`` (n_x, n_z, b) to DAQP_PRIMAL_TOL."""
    excess = nx * fx + nz * fz - b
    step = excess / (nx * nx + nz * nz)
    px, pz = fx - step * nx, fz - step * nz
    out[0], out[1] = px, pz
    for i in range(n):
        if not rows[i, 0] * px + rows[i, 1] * pz - rows[i, 2] <= DAQP_PRIMAL_TOL:
            return False
    return True


@njit
def _project(w, j, fx, fz, lo, hi, limited, mu, friction, rows, out) -> bool:
    """The reference's ``_project`` on toe j without drift, its half-plane case: the rows
    n . U <= b of the limited joints of leg j (upper, then lower) and the cone (friction
    on), the violated ones tried in decreasing excess (ties in row order, as a stable
    sort); the first realizable projection into ``out``. False: a vertex is nearest.
    ``rows`` (6, 5) is scratch: (n_x, n_z, b, excess, tried) per row."""
    n = 0
    for o in range(limited.shape[0]):
        if limited[o] // 2 != j:
            continue
        i = limited[o] % 2
        cx, cz = w[j, 0, i], w[j, 1, i]
        rows[n, 0], rows[n, 1], rows[n, 2] = cx, cz, hi[o]
        rows[n + 1, 0], rows[n + 1, 1], rows[n + 1, 2] = -cx, -cz, -lo[o]
        n += 2
    if friction:  # -T U <= 0 (no drift)
        rows[n, 0], rows[n, 1], rows[n, 2] = 1.0, mu, 0.0
        rows[n + 1, 0], rows[n + 1, 1], rows[n + 1, 2] = -1.0, mu, 0.0
        n += 2
    for i in range(n):
        rows[i, 3] = rows[i, 0] * fx + rows[i, 1] * fz - rows[i, 2]  # the excess
        rows[i, 4] = 0.0  # not tried
    for _ in range(n):
        best = -1
        for i in range(n):
            if rows[i, 4] == 0.0 and (best < 0 or rows[i, 3] > rows[best, 3]):
                best = i
        if rows[best, 3] <= 0:
            return False
        rows[best, 4] = 1.0  # tried
        if _half_plane(rows[best, 0], rows[best, 1], rows[best, 2], fx, fz, rows, n, out):
            return True
    return False


@njit
def remap_kernel(y, toes, plan, legs, limits, limited, mu, friction, scratch, forces, tau):
    """The reference's ``_realizable`` with no passive forces (module docstring): the
    applied forces v (2k,) [N] into ``forces`` and the stance joints' efforts into ``tau``
    (2k,) [N or N m] for the planned forces ``plan`` (2k,) at body state y (6,) with the
    toes at ``toes`` (k, 2) [m]. ``legs``, ``limits`` (3, r) and ``limited`` (r,) as for
    :func:`~controllers.anchoring.mpc_riccati.stage_kernel`; ``scratch`` =
    (jac (1, k, 2, 2), bnd (1, 2, r), knots (1,), pred (1, 6), body (4,), rows (6, 5), out
    (2,)). Returns (code, |change| [N]): code 0, :data:`REMAP_VERTEX`, or 1 + j (leg j
    singular)."""
    jac, bnd, knots, pred, body, rows, out = scratch
    code = _effort_knots(y, toes, body, legs, limits, limited, knots, pred, -1, jac, bnd)
    if code:
        return code, 0.0
    w, lo, hi = jac[0], bnd[0, 0], bnd[0, 1]
    change = 0.0
    for j in range(toes.shape[0]):
        fx, fz = plan[2 * j], plan[2 * j + 1]
        a00, a01, a10, a11 = w[j, 0, 0], w[j, 0, 1], w[j, 1, 0], w[j, 1, 1]
        t0, t1 = a00 * fx + a10 * fz, a01 * fx + a11 * fz  # W^T v
        excess = -math.inf
        if friction:  # cone rows T v = (-ux - mu uz, ux - mu uz) >= 0
            excess = max(max(excess, fx + mu * fz), mu * fz - fx)
        for o in range(limited.shape[0]):
            if limited[o] // 2 == j:
                t = t0 if limited[o] % 2 == 0 else t1
                excess = max(max(excess, t - hi[o]), lo[o] - t)
        if excess > REMAP_ATOL:
            if not _project(w, j, fx, fz, lo, hi, limited, mu, friction, rows, out):
                return REMAP_VERTEX, 0.0
            change = max(change, math.hypot(out[0] - fx, out[1] - fz))
            fx, fz = out[0], out[1]
            t0, t1 = a00 * fx + a10 * fz, a01 * fx + a11 * fz
        for o in range(limited.shape[0]):
            if limited[o] // 2 == j:
                if limited[o] % 2 == 0:
                    t0 = lo[o] if t0 < lo[o] else hi[o] if t0 > hi[o] else t0
                else:
                    t1 = lo[o] if t1 < lo[o] else hi[o] if t1 > hi[o] else t1
        forces[2 * j], forces[2 * j + 1] = fx, fz
        tau[2 * j], tau[2 * j + 1] = t0, t1
    return code, change


class Remapper:
    """The compiled re-map of one stance: its constants and scratch (:func:`remap_kernel`).

    Parameters
    ----------
    legs : ndarray, shape (k, 12)
        The stance legs (:func:`plants.kernels.leg_table`).
    limits : StanceLimits
        The limited joints.
    mu : float or None
        mu_c of the cone (None: no friction rows).
    """

    def __init__(self, legs: np.ndarray, limits: StanceLimits, mu: float | None) -> None:
        k, r = len(legs), len(limits.limited)
        self.legs = np.ascontiguousarray(legs, dtype=float)
        self.limits = np.array([limits.peaks, limits.no_load, limits.limited], dtype=float)
        self.limited = np.asarray(limits.limited, dtype=np.int64)
        self.mu, self.friction = (0.0 if mu is None else float(mu)), mu is not None
        self.scratch = (
            np.empty((1, k, 2, 2)), np.empty((1, 2, r)), np.zeros(1, dtype=np.int64),
            np.zeros((1, 6)), np.zeros(4), np.empty((6, 5)), np.empty(2),
        )  # fmt: skip
        self.forces, self.tau = np.empty(2 * k), np.empty(2 * k)

    def remap(self, y: np.ndarray, toes: np.ndarray, plan: np.ndarray) -> tuple[int, float]:
        """(code, |change| [N]) of :func:`remap_kernel`; the applied forces in
        :attr:`forces`, the stance joints' efforts in :attr:`tau` (when code is 0)."""
        code, change = remap_kernel(
            y, toes, plan, self.legs, self.limits, self.limited, self.mu, self.friction,
            self.scratch, self.forces, self.tau,
        )  # fmt: skip
        return int(code), float(change)

    @classmethod
    def warm_up(cls) -> None:
        """Run the kernel once (an RP leg below the body, one speed-limited joint, the
        cone) so that numba compiles or loads it before any timed step."""
        legs = np.zeros((1, 12))
        remapper = cls(legs, StanceLimits(np.array([1]), np.array([10.0]), np.array([5.0])), 0.5)
        y = np.array([0.0, 1.0, 0.0, 0.1, 0.0, 0.0])
        remapper.remap(y, np.zeros((1, 2)), np.array([50.0, -10.0]))
