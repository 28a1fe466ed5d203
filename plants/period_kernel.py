"""The simulator's control period, compiled: limits, guards, logging and the RK4 substeps.

:func:`period_kernel` repeats, on flat arrays, what :class:`plants.simulator._Loop` does in
Python between two controller calls (the readable reference, ``tests/test_period_kernel.py``
checks both equal on whole trials): the plant's actuator limits (:mod:`plants.actuators`),
the guard check at the control instant and the arming of new guards (``_Loop.settle``), the
log row (``_Loop.log``), then RK4 substeps of the held actuation with the witnesses of every
guard after each, and on a crossing the event located by the same Illinois regula falsi
(``plants.simulator._locate``). It returns at the period's end or at a located event; the
reset map, the events' records and everything else that is rare stay in Python. Whenever the
kernel meets something the reference handles (a leg at its kinematic singularity, a
non-finite state, an inverse-kinematics branch jump, a guard firing at the control instant),
it returns before changing anything, and the reference takes that step and raises the exact
error.

Arrays (``k`` legs, ``m`` actuators; the current contact mode has ``ks`` stance and ``kf``
flight legs and ``ng`` guards):

* ``legs`` (ks, 12), ``toes_s`` (ks, 2): the stance legs' :func:`plants.kernels.leg_table`
  rows and pinned toes; ``actuators`` (ms,): the model's actuator index of each stance-model
  actuator; ``stance`` (ks,), ``flight`` (kf,): leg indices; ``all_legs`` (k, 12): every leg
  (flight toes come from its forward kinematics).
* ``guards`` (ng, 3) int: per guard in the mode's order, the witness code (0 toe height,
  1 normal force, 2 friction margin, 3 CoM height, 4 pitch), the flight leg (code 0) or the
  stance index (codes 1, 2), and its slot in the guard state; ``sides`` (ng, 2): the
  direction sign (+1 falling, -1 rising: the event has happened when sign * w <= 0) and the
  arming band.
* guard state, one entry per slot: ``last_w`` (last witness value), ``known`` (whether it
  has one), ``disarmed``.
* ``flight_joints``, ``toes`` (k, 2): the loop's (flight toes are written into ``toes``);
  ``tau_cmd`` (m): the command; ``tau`` (m): the held efforts (written when ``start``);
  ``limits`` (2, m): peak effort and no-load speed per actuator; ``extremes`` (2, k): the
  smallest normal force and friction margin so far (:class:`plants.trial.TrialLog`);
  ``log`` (steps, width) and ``row``: the trial's rows in :func:`plants.trial.row_columns`
  order; ``y`` (6): the state, advanced in place; ``params``: :data:`PARAMS` order;
  ``work``: scratch of :func:`work_size` entries.
"""

from __future__ import annotations

import math

import numpy as np

from plants.contact import CONTACT_TOLERANCE
from plants.kernels import _KIND_RP, available, leg_forward, njit, rk4_kernel, stance_kernel

__all__ = [
    "DONE",
    "EVENT",
    "PARAMS",
    "START_DEFERRED",
    "STEP_DEFERRED",
    "illinois_bracket",
    "illinois_point",
    "period_kernel",
    "work_size",
]

#: Order of ``params``: mass [kg], inertia [kg m^2], gravity [m/s^2], RK4 step h [s],
#: event_tol [s], ground height [m], mu [-], m_b g [N], fall height [m], fall pitch [rad],
#: whether the effort limits depend on joint speed (1.0) or not (0.0).
PARAMS = (
    "mass",
    "inertia",
    "gravity",
    "h",
    "event_tol",
    "ground_height",
    "friction",
    "weight",
    "fall_height",
    "fall_pitch",
    "speed_dependent",
)
#: Statuses: the reference must start this period (nothing was changed); the period ended;
#: an event was located (its guard index is returned); the next substep needs the reference.
START_DEFERRED, DONE, EVENT, STEP_DEFERRED = -1, 0, 1, 2


def work_size(k: int, m: int) -> int:
    """Length of the ``work`` scratch for ``k`` legs and ``m`` actuators."""
    return 3 * (3 + 10 * k) + 12 + 3 * (2 * k + 2) + 2 * m


@njit
def _copy(src, dst):
    """dst[:] = src as a loop (numba's slice assignment costs seconds of compilation)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit
def _flight_toe(ctx, j, y):
    """World toe (x, z) [m] of flight leg j at its commanded pose: p + R(phi)(d_j + g_j)."""
    all_legs, flight_joints = ctx[1], ctx[2]
    p = all_legs[j]
    gx, gz = leg_forward(p, flight_joints[j, 0], flight_joints[j, 1])
    bx, bz = p[4] + gx, p[5] + gz
    c, s = math.cos(y[2]), math.sin(y[2])
    return y[0] + (c * bx - s * bz), y[1] + (s * bx + c * bz)


@njit
def _witness(g, ctx, y, sol, ks):
    """Witness value of guard g (``plants.contact``) at y with stance solution ``sol`` of
    ``ks`` legs; ``ctx`` = (guards, all_legs, flight_joints, params)."""
    guards, params = ctx[0], ctx[3]
    code, i = guards[g, 0], guards[g, 1]
    if code == 0:
        return _flight_toe(ctx, i, y)[1] - params[5]
    if code <= 2:
        o = 3 + 4 * ks + 2 * i  # the toe forces in the stance_kernel output
        fx, fz = sol[o], sol[o + 1]
        delta = CONTACT_TOLERANCE * params[7]
        if code == 1:
            return fz + delta
        return params[6] * (1.0 + CONTACT_TOLERANCE) * (fz + 2.0 * delta) - abs(fx)
    if code == 3:
        return y[1] - params[8]
    return abs(y[2]) - params[9]


@njit
def _witnesses(ctx, y, sol, ks, w):
    for g in range(w.shape[0]):
        w[g] = _witness(g, ctx, y, sol, ks)


@njit
def _remember(guards, sides, w, sol, stance, params, last_w, known, disarmed, extremes):
    """``_Loop.remember``: fold the stance forces into the extremes, store the witnesses,
    re-arm guards that left their band."""
    ks = stance.shape[0]
    for i in range(ks):
        j = stance[i]
        o = 3 + 4 * ks + 2 * i
        fx, fz = sol[o], sol[o + 1]
        if fz < extremes[0, j]:
            extremes[0, j] = fz
        margin = params[6] * fz - abs(fx)
        if margin < extremes[1, j]:
            extremes[1, j] = margin
    for g in range(guards.shape[0]):
        slot = guards[g, 2]
        last_w[slot] = w[g]
        known[slot] = True
        if disarmed[slot] and sides[g, 0] * w[g] > sides[g, 1]:
            disarmed[slot] = False


@njit
def _log_row(log, row, t, y, sol, stance, flight, ctx, toes, tau, tau_cmd):
    """``_Loop.log``: one row in :func:`plants.trial.row_columns` order; flight toes are
    written into ``toes`` too."""
    flight_joints = ctx[2]
    k, m, ks = toes.shape[0], tau.shape[0], stance.shape[0]
    n = 2 * k
    out = log[row]
    out[0] = t
    _copy(y, out[1:7])
    o_theta, o_rate, o_tau = 7, 7 + n, 7 + 2 * n
    o_force = o_tau + 2 * m
    o_toes, o_contact = o_force + n, o_force + 2 * n
    for j in range(k):
        for q in range(2):
            out[o_theta + 2 * j + q] = flight_joints[j, q]
            out[o_rate + 2 * j + q] = 0.0
            out[o_force + 2 * j + q] = 0.0
        out[o_contact + j] = 0.0
    for i in range(ks):
        j = stance[i]
        for q in range(2):
            out[o_theta + 2 * j + q] = sol[3 + 2 * i + q]
            out[o_rate + 2 * j + q] = sol[3 + 2 * ks + 2 * i + q]
            out[o_force + 2 * j + q] = sol[3 + 4 * ks + 2 * i + q]
        out[o_contact + j] = 1.0
    for f in range(flight.shape[0]):
        j = flight[f]
        toes[j, 0], toes[j, 1] = _flight_toe(ctx, j, y)
    for j in range(k):
        out[o_toes + 2 * j] = toes[j, 0]
        out[o_toes + 2 * j + 1] = toes[j, 1]
    for a in range(m):
        out[o_tau + a] = tau[a]
        out[o_tau + m + a] = tau_cmd[a]


@njit
def _branch_jump(legs, before, after):
    """Whether a stance leg's revolute coordinate jumped by more than pi/2 between two
    solutions (``Mode.check_branch``: the leg passed through its singularity)."""
    for i in range(legs.shape[0]):
        for q in range(2):
            if q == 0 and legs[i, 0] == _KIND_RP:
                continue  # the RP leg's shank length is prismatic
            jump = after[3 + 2 * i + q] - before[3 + 2 * i + q]
            jump = (jump + math.pi) % (2 * math.pi) - math.pi
            if abs(jump) > 0.5 * math.pi:
                return True
    return False


def illinois_point(lo: float, hi: float, f_lo: float, f_hi: float, tol: float) -> float:
    """The next trial point of Illinois regula falsi on [lo, hi] with witness values f_lo,
    f_hi at its ends: the secant's root, or the midpoint when the secant lands within
    tol / 10 of an end (``plants.simulator._locate``)."""
    s = hi - f_hi * (hi - lo) / (f_hi - f_lo) if f_hi != f_lo else 0.5 * (lo + hi)
    if not lo + 0.1 * tol < s < hi - 0.1 * tol:
        s = 0.5 * (lo + hi)
    return s


def illinois_bracket(
    lo: float, hi: float, f_lo: float, f_hi: float, side: int, s: float, fs: float, past: bool
) -> tuple[float, float, float, float, int]:
    """The bracket (lo, hi, f_lo, f_hi, side) after the trial point s with witness value fs,
    on the far side of the guard when ``past``: s replaces that end, and the other end's
    value is halved when the same end moved twice in a row (the Illinois modification)."""
    if past:
        return lo, s, f_lo * 0.5 if side == -1 else f_lo, fs, -1
    return s, hi, fs, f_hi * 0.5 if side == 1 else f_hi, 1


_point, _bracket = njit(illinois_point), njit(illinois_bracket)


@njit
def _past(sign, value):
    """Guard.past for a guard of direction ``sign``: the event has happened."""
    return sign * value <= 0.0


@njit
def _locate(g, f_lo, f_hi, hi, plant, ctx, sign, y0, yt, st):
    """``plants.simulator._locate`` on s -> witness_g(RK4(y0, s)) for a guard of direction
    ``sign``; ``plant`` = (legs, body, toes_s, sub_tau). -1.0 if a trial point needs the
    reference path."""
    legs, body, toes_s, sub_tau = plant
    tol = ctx[3][4]
    lo = 0.0
    side = np.int64(0)  # (a literal 0 would compile _bracket a second time)
    for _ in range(200):
        if hi - lo <= tol:
            break
        s = _point(lo, hi, f_lo, f_hi, tol)
        if rk4_kernel(legs, body, y0, toes_s, sub_tau, s, yt, st):
            return -1.0
        fs = _witness(g, ctx, yt, st, legs.shape[0])
        lo, hi, f_lo, f_hi, side = _bracket(lo, hi, f_lo, f_hi, side, s, fs, _past(sign, fs))
    return hi


@njit
def period_kernel(
    legs,
    toes_s,
    actuators,
    stance,
    flight,
    all_legs,
    guards,
    sides,
    flight_joints,
    toes,
    tau_cmd,
    tau,
    limits,
    last_w,
    known,
    disarmed,
    extremes,
    log,
    row,
    params,
    y,
    t,
    t_end,
    start,
    work,
):
    """One control period (module docstring) from (t, y) to ``t_end`` [s]; with ``start``
    the period begins here: limits, guard check at the instant, arming, log row ``row``.

    Returns (status, t, guard): a status of the module, the time reached [s] (y holds the
    state there) and, for ``EVENT``, the index of the located guard in the mode's order.
    """
    ks, ng, m, ms = legs.shape[0], guards.shape[0], tau.shape[0], actuators.shape[0]
    body = params[:3]
    size = 3 + 10 * ks
    sol, sol1, st = work[:size], work[size : 2 * size], work[2 * size : 3 * size]
    o = 3 * size
    y1, yt = work[o : o + 6], work[o + 6 : o + 12]
    o += 12
    w, w1, times = work[o : o + ng], work[o + ng : o + 2 * ng], work[o + 2 * ng : o + 3 * ng]
    o += 3 * ng
    speeds, sub_tau = work[o : o + m], work[o + m : o + m + ms]
    plant, ctx = (legs, body, toes_s, sub_tau), (guards, all_legs, flight_joints, params)
    if start:
        # the actuator limits at this instant (_Loop.limit): joint speeds from (2)
        speeds.fill(0.0)
        if params[10] != 0.0 and ks > 0:
            sub_tau.fill(0.0)
            if stance_kernel(legs, body, y, toes_s, sub_tau, sol):
                return START_DEFERRED, t, -1
            for i in range(ks):
                for q in range(2):
                    a = int(legs[i, 6 + q])
                    if a >= 0:
                        speeds[actuators[a]] = sol[3 + 2 * ks + 2 * i + q]
        for a in range(m):
            lower, upper = available(limits[0, a], speeds[a], limits[1, a])
            tau[a] = min(max(tau_cmd[a], lower), upper)
    for a in range(ms):
        sub_tau[a] = tau[actuators[a]]
    if ks > 0 and stance_kernel(legs, body, y, toes_s, sub_tau, sol):
        return START_DEFERRED if start else STEP_DEFERRED, t, -1
    _witnesses(ctx, y, sol, ks, w)
    if start:
        # _Loop.settle: a guard past zero at this instant is the reference's to fire
        for g in range(ng):
            slot, sign = guards[g, 2], sides[g, 0]
            if disarmed[slot]:
                continue
            if not known[slot]:
                if _past(sign, w[g]) and abs(w[g]) > sides[g, 1]:
                    return START_DEFERRED, t, -1
            elif _past(sign, w[g]) and not _past(sign, last_w[slot]):
                return START_DEFERRED, t, -1
        for g in range(ng):
            slot = guards[g, 2]
            if not known[slot] and abs(w[g]) <= sides[g, 1]:
                disarmed[slot] = True
        _remember(guards, sides, w, sol, stance, params, last_w, known, disarmed, extremes)
        _log_row(log, row, t, y, sol, stance, flight, ctx, toes, tau, tau_cmd)
    h, tol = params[3], params[4]
    while t_end - t > 1e-12:
        dt = min(h, t_end - t)
        if rk4_kernel(legs, body, y, toes_s, sub_tau, dt, y1, sol1):
            return STEP_DEFERRED, t, -1
        for i in range(6):
            if not math.isfinite(y1[i]):
                return STEP_DEFERRED, t, -1
        if _branch_jump(legs, sol, sol1):
            return STEP_DEFERRED, t, -1
        _witnesses(ctx, y1, sol1, ks, w1)
        first = math.inf
        for g in range(ng):
            sign = sides[g, 0]
            times[g] = math.inf
            if disarmed[guards[g, 2]] or not (_past(sign, w1[g]) and not _past(sign, w[g])):
                continue
            times[g] = _locate(g, w[g], w1[g], dt, plant, ctx, sign, y, yt, st)
            if times[g] < 0.0:
                return STEP_DEFERRED, t, -1
            first = min(first, times[g])
        if first == math.inf:
            _copy(y1, y)
            t = t + dt
            _copy(w1, w)
            _copy(sol1, sol)
            _remember(guards, sides, w, sol, stance, params, last_w, known, disarmed, extremes)
            continue
        # guards crossing together: the earliest in guard order wins (liftoff over slip)
        best = 0
        while not times[best] <= first + 2 * tol:
            best += 1
        if rk4_kernel(legs, body, y, toes_s, sub_tau, times[best], yt, st):
            return STEP_DEFERRED, t, -1
        _copy(yt, y)
        slot = guards[best, 2]
        last_w[slot] = w1[best]
        known[slot] = True
        return EVENT, t + times[best], best
    return DONE, t, -1
