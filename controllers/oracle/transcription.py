"""Multiple-shooting transcription of the oracle's stance problem, built once per shape.

Decision vector w = (T, u_0 .. u_{N-1}, X_0 .. X_N): the stance duration T [s] (only in the
free-time problem), one held effort per control period in units of each actuator's effort
scale (tau = s * u) and the body state at every period boundary (X_0 fixed to the start by
its bounds). Parameters p = (toes, h, v*, phi*, weights, mu_ctrl). The objective is the
task's (:class:`~controllers.oracle.task.OracleTask`) at X_N. Per period k the constraints
are

* the shooting defect X_{k+1} - Phi(X_k, tau_k) = 0, with Phi the simulator's RK4
  (:func:`~controllers.oracle.dynamics.interval_function`; step h, or T / (N substeps) in the
  free-time problem);
* contact at the period's start and after every RK4 step under the held tau_k (the states at
  which the simulator evaluates its witnesses): f_z >= 0 and |f_x| <= mu_ctrl f_z for every
  stance toe, scaled by m_b g;
* geometry at X_{k+1}: |a_j - p| <= max_reach and min <= |g_j| <= max shank length;
* the torque-speed line where an actuator has a finite peak and no-load speed:
  +-tau / tau_max + qdot / qdot_0 <= 1 - TORQUE_SPEED_MARGIN, from the joint speeds at X_k (the
  plant saturates from the speeds at the control instant). It is the plant's line extended
  past the no-load speed, so beyond qdot_0 it is stricter than the plant's max(0, .) (which
  allows braking only); the margin keeps IPOPT's constraint tolerance off the plant's clip;
* the peak efforts as bounds |u_i| <= tau_max / s_i = 1.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from controllers.oracle.dynamics import interval_function, stance_function
from plants import FloatingTorsoModel

__all__ = [
    "IPOPT_OPTIONS",
    "TORQUE_SPEED_MARGIN",
    "Transcription",
    "effort_scales",
    "transcription",
]

#: Relative margin [-] of the planned torque-speed line inside the plant's (see module docs).
TORQUE_SPEED_MARGIN = 1e-6

#: IPOPT settings: a tight dynamics tolerance (1e-10 per shooting defect) so a replay of the
#: plan matches its prediction to ~1e-8 (module ``controllers.oracle.solve``), and an
#: "acceptable" exit that still demands that feasibility.
IPOPT_OPTIONS = {
    "tol": 1e-9,
    "constr_viol_tol": 1e-10,
    "acceptable_tol": 1e-6,
    "acceptable_constr_viol_tol": 1e-9,
    "acceptable_iter": 10,
    "max_iter": 400,
    "print_level": 0,
    "sb": "yes",
}


def effort_scales(model: FloatingTorsoModel) -> np.ndarray:
    """Scale s_i of each actuator's effort [N or N m]: its peak, or m_b g (times rho0 for a
    torque) where it is unlimited."""
    weight = model.mass * model.gravity
    out = []
    for peak, joint in zip(model.effort_limits, model.actuator_joints):
        leg = model.legs[int(joint) // 2]
        unit = leg.kinematics.effort_units[int(joint) % 2]
        default = weight if unit == "N" else weight * leg.rest_length
        out.append(peak if math.isfinite(peak) else default)
    return np.array(out, dtype=float)


@dataclass(frozen=True, eq=False)
class Transcription:
    """A built NLP of one shape (model, N, substeps, free or fixed time) and its layout.

    Attributes
    ----------
    solver : casadi.Function
        The IPOPT ``nlpsol``: inputs x0 (w), p, lbx, ubx, lbg, ubg.
    evaluate : casadi.Function
        (w, p) -> (g, forces, transitions): the constraint rows (one column per period), the
        toe forces at every checked state (2k rows per sample, substeps + 1 samples per
        period) and each period's transition matrix dX_{k+1}/dX_k (6 x 6 blocks side by side).
    n, m, k : int
        Periods N, actuators, stance legs.
    substeps : int
        RK4 steps per period.
    free_time : bool
        Whether w starts with T.
    rows_per_period : int
        Constraint rows per period: 6 defects, 3k (substeps + 1) contact rows, 2k geometry
        rows (reach, shank), then the torque-speed rows.
    geometry_offset : int
        Index of the first geometry row within a period.
    """

    solver: ca.Function
    evaluate: ca.Function
    n: int
    m: int
    k: int
    substeps: int
    free_time: bool
    rows_per_period: int
    geometry_offset: int

    @property
    def n_w(self) -> int:
        """Length of the decision vector."""
        return int(self.free_time) + self.m * self.n + 6 * (self.n + 1)

    def split(self, w: np.ndarray) -> tuple[float | None, np.ndarray, np.ndarray]:
        """(T or None, u (N, m), X (N + 1, 6)) from a decision vector."""
        w = np.asarray(w, dtype=float).ravel()
        t = float(w[0]) if self.free_time else None
        i = int(self.free_time)
        u = w[i : i + self.m * self.n].reshape(self.n, self.m)
        x = w[i + self.m * self.n :].reshape(self.n + 1, 6)
        return t, u, x

    def join(self, t: float | None, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The decision vector of (T, u, X) (inverse of :meth:`split`)."""
        head = [np.array([t], dtype=float)] if self.free_time else []
        return np.concatenate([*head, np.ravel(u), np.ravel(x)])

    def bounds(
        self,
        reach: float | None,
        shank: tuple[float | None, float | None],
    ) -> tuple[np.ndarray, np.ndarray]:
        """(lbg, ubg): defects 0, contact >= 0, geometry within the task's limits."""
        per = self.rows_per_period
        lbg = np.zeros((self.n, per))
        ubg = np.zeros((self.n, per))
        ubg[:, 6 : self.geometry_offset] = np.inf
        g0, k = self.geometry_offset, self.k
        lbg[:, g0 : g0 + k] = -np.inf
        ubg[:, g0 : g0 + k] = np.inf if reach is None else reach
        lbg[:, g0 + k : g0 + 2 * k] = -np.inf if shank[0] is None else shank[0]
        ubg[:, g0 + k : g0 + 2 * k] = np.inf if shank[1] is None else shank[1]
        lbg[:, g0 + 2 * k :] = -np.inf
        ubg[:, g0 + 2 * k :] = 0.0
        return lbg.ravel(), ubg.ravel()


#: Layout of the parameter vector after the toes (2k).
_P_NAMES = ("h", "vx", "vz", "phi", "w_v", "w_phi", "w_rate", "w_effort", "mu")


#: Built transcriptions by (model parameters, N, substeps, free time), least recent first.
_CACHE: OrderedDict[tuple[str, int, int, bool], Transcription] = OrderedDict()
_CACHE_SIZE = 16


def transcription(
    model: FloatingTorsoModel, n: int, substeps: int, free_time: bool
) -> Transcription:
    """The transcription of the stance problem of ``model`` with ``n`` periods, built once
    per shape (building costs more than a warm solve)."""
    key = (repr(model.describe()), n, substeps, free_time)
    built = _CACHE.pop(key, None)
    if built is None:
        built = _build(model, n, substeps, free_time)
    _CACHE[key] = built
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return built


def _build(model: FloatingTorsoModel, n: int, substeps: int, free_time: bool) -> Transcription:
    k, m = model.k, model.m
    stance = stance_function(model)
    scale = effort_scales(model)
    peaks, speeds = model.effort_limits, model.no_load_speeds
    lined = [i for i in range(m) if math.isfinite(peaks[i]) and math.isfinite(speeds[i])]
    joints = model.actuator_joints
    weight = model.mass * model.gravity

    # ---- one period, in SX: defects, contact, geometry, torque-speed rows
    xk, xk1 = ca.SX.sym("xk", 6), ca.SX.sym("xk1", 6)
    uk = ca.SX.sym("uk", m)
    toes = ca.SX.sym("toes", 2 * k)
    h, mu = ca.SX.sym("h"), ca.SX.sym("mu")
    tau = uk * ca.DM(scale)

    y, samples = interval_function(stance, substeps)(xk, h, toes, tau)
    forces = [stance(samples[:, i], toes, tau)[1] for i in range(substeps + 1)]
    contact = []
    for f in forces:
        for j in range(k):
            fx, fz = f[2 * j], f[2 * j + 1]
            contact += [fz / weight, (mu * fz - fx) / weight, (mu * fz + fx) / weight]
    _, _, _, shank, reach = stance(xk1, toes, tau)
    qdot = stance(xk, toes, tau)[2]
    line = []
    for i in lined:
        ratio = tau[i] / peaks[i] + qdot[int(joints[i])] / speeds[i]
        line += [ratio - (1 - TORQUE_SPEED_MARGIN), -ratio - (1 - TORQUE_SPEED_MARGIN)]
    period = ca.Function(
        "period",
        [xk, xk1, uk, toes, h, mu],
        [ca.vertcat(xk1 - y, *contact, reach, shank, *line), ca.vertcat(*forces)],
    )
    transition = ca.Function("transition", [xk, uk, toes, h], [ca.jacobian(y, xk)])
    geometry_offset = 6 + len(contact)
    rows = geometry_offset + 2 * k + len(line)

    # ---- the NLP over N periods (MX graph around the mapped period function)
    n_w = int(free_time) + m * n + 6 * (n + 1)
    w = ca.MX.sym("w", n_w)
    p = ca.MX.sym("p", 2 * k + len(_P_NAMES))
    par = {name: p[2 * k + i] for i, name in enumerate(_P_NAMES)}
    i0 = int(free_time)
    u = ca.reshape(w[i0 : i0 + m * n], m, n)
    x = ca.reshape(w[i0 + m * n :], 6, n + 1)
    step = w[0] / (n * substeps) if free_time else par["h"]
    mapped = period.map(n)
    g, sampled = mapped(x[:, :-1], x[:, 1:], u, p[: 2 * k], step, par["mu"])
    end = x[:, n]
    objective = (
        par["w_v"] * ((end[3] - par["vx"]) ** 2 + (end[4] - par["vz"]) ** 2)
        + par["w_phi"] * (end[2] - par["phi"]) ** 2
        + par["w_rate"] * end[5] ** 2
        + par["w_effort"] * ca.sumsqr(u) * step * substeps
    )
    nlp: dict[str, Any] = {"x": w, "p": p, "f": objective, "g": ca.vec(g)}
    options: dict[str, Any] = {"ipopt": IPOPT_OPTIONS, "print_time": False}
    solver = ca.nlpsol("oracle", "ipopt", nlp, options)
    jacobians = transition.map(n)(x[:, :-1], u, p[: 2 * k], step)
    evaluate = ca.Function("evaluate", [w, p], [g, sampled, jacobians])
    return Transcription(solver, evaluate, n, m, k, substeps, free_time, rows, geometry_offset)
