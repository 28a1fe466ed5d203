"""Compiled kernel of the pointwise laws ``decoupled`` (Prop. 1, (14)-(15)) and
``feedback_linearizing`` (Prop. 3, (42)) for one or two stance legs.

One call does what :meth:`PointwiseBackend.geometry`, :meth:`~PointwiseBackend.pitch_input`,
:meth:`~PointwiseBackend.template_input`, the backend's ``_compute_general`` and
:func:`~controllers.anchoring.pointwise.saturate` do in Python (the readable reference,
``tests/test_compiled.py`` checks the two equal to 1e-12), on flat arrays: the stance legs'
:func:`plants.kernels.leg_table`, y = (x, xdot), the toes, the template force. The switch
is :func:`plants.kernels.compiled`.

The template input v~ (least-squares F_T in F /\\ c_phi^perp, Prop. 2) in closed form for the
structures the kernel takes (:func:`kernel_structure`):

* fully actuated, one leg: v~ = -(F_T . e) e along e = (p - a)/|p - a| (22);
* fully actuated, two legs: the minimum-norm v~ with I_bar v~ = -F_T and c_phi . v~ = 0,
  v~ = A^T (A A^T)^{-1} b, A = [I_bar; c_phi^T] (3 x 4), b = (-F_T, 0) (by elimination);
* one leg with one actuator (UA): F /\\ c_phi^perp is spanned by the unit vector b of
  (I - c_hat c_hat^T) R Dg^{-T} e_i (i the actuated joint), v~ = -(b . F_T) b, or 0 when
  that vector is below BASIS_RANK_RTOL.

Anything else (a singular leg, |c_phi| ~ 0, a law that needs an unactuated joint, Prop. 3
failing, non-finite inputs, a singular A A^T) returns a nonzero status: the backend then
runs the reference path, which raises the exact error or handles the case.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.tolerances import (
    ACTIVE_ROW_ATOL,
    BASIS_RANK_RTOL,
    PASSIVE_EFFORT_RTOL,
    PROP3_MIN_RTOL,
    SATURATION_BACKOFF,
)
from plants.kernels import (
    REGULAR_TOL,
    available,
    leg_jacobian,
    njit,
    stance_kernel,
    toe_joints,
)
from plants.model import C_PHI_MIN_SQ

__all__ = [
    "DECOUPLED",
    "FEEDBACK_LINEARIZING",
    "OUT_HEAD",
    "POINTWISE_FUSED_KEYS",
    "TRACTION_FUSED_KEYS",
    "TRACTION_SCRATCH",
    "available",
    "fused_parameters",
    "kernel_parameters",
    "kernel_structure",
    "pointwise_fused_step",
    "pointwise_kernel",
    "traction_build_kernel",
    "traction_fused_build",
    "traction_fused_finish",
    "traction_fused_parameters",
]

#: ``law`` codes of :func:`pointwise_kernel`.
DECOUPLED, FEEDBACK_LINEARIZING = 0, 1
#: Leading entries of the output: status, applied u_phi, s, r, exceeded actuators,
#: unsaturated u_phi (then tau (m), u_T (2k), toe forces (2k)).
OUT_HEAD = 6


def kernel_structure(k: int, n_actuated: int) -> bool:
    """Whether :func:`pointwise_kernel` takes ``k`` stance legs with ``n_actuated`` actuators
    (module docstring)."""
    return (k in (1, 2) and n_actuated == 2 * k) or (k == 1 and n_actuated == 1)


@njit
def _largest_scale(base, part, lower, upper) -> float:
    """:func:`controllers.anchoring.pointwise._largest_scale`."""
    r = 1.0
    for i in range(base.shape[0]):
        b, p = base[i], part[i]
        if p > 0.0 and b + p > upper[i]:
            r = min(r, (upper[i] - b) / p)
        elif p < 0.0 and b + p < lower[i]:
            r = min(r, (lower[i] - b) / p)
    return max(r, 0.0)


@njit
def _saturate(template, pitch, lower, upper, tau) -> tuple[float, float, int]:
    """:func:`controllers.anchoring.pointwise.saturate` into ``tau``; returns (s, r, exceeded)."""
    m = template.shape[0]
    exceeded = 0
    for i in range(m):
        v = template[i] + pitch[i]
        tau[i] = v
        if not lower[i] <= v <= upper[i]:
            exceeded += 1
    if exceeded == 0:
        return 1.0, 1.0, 0
    inside = True
    for i in range(m):
        if not lower[i] <= template[i] <= upper[i]:
            inside = False
    if inside:
        s, r = 1.0, _largest_scale(template, pitch, lower, upper)
    else:
        s, r = _largest_scale(np.zeros(m), template, lower, upper), 0.0
    for i in range(m):
        tau[i] = min(max(s * template[i] + r * pitch[i], lower[i]), upper[i])
    return s, r, exceeded


@njit
def _efforts(gen, actuated, passive, out) -> bool:
    """Actuator efforts ``gen[actuated]`` into ``out``; False when an unactuated joint would
    carry more than PASSIVE_EFFORT_RTOL (``PointwiseBackend.efforts``)."""
    if passive.shape[0]:
        big = bad = 0.0
        for i in range(gen.shape[0]):
            big = max(big, abs(gen[i]))
        for q in range(passive.shape[0]):
            bad = max(bad, abs(gen[passive[q]]))
        if bad > PASSIVE_EFFORT_RTOL * (1.0 + big):
            return False
    for i in range(actuated.shape[0]):
        out[i] = gen[actuated[i]]
    return True


@njit
def _template_input(k, ua, fx, fz, c, c_sq, jac, actuated, v) -> bool:
    """v~ of the module docstring into ``v`` (2k); False if A A^T is singular."""
    if k == 1 and not ua:
        ex, ez = -c[1], c[0]  # p - a = -(a - p), c = J (a - p)
        norm = math.hypot(ex, ez)
        ex, ez = ex / norm, ez / norm
        fr = fx * ex + fz * ez
        v[0], v[1] = -fr * ex, -fr * ez
        return True
    if k == 1:  # UA: column of R Dg^{-T} of the actuated joint, projected off c_hat
        a00, a01, a10, a11 = jac[0], jac[1], jac[2], jac[3]
        det = a00 * a11 - a01 * a10
        q = actuated[0]  # (R Dg)^{-T} = [[a11, -a10], [-a01, a00]] / det
        bx, bz = (a11 / det, -a01 / det) if q == 0 else (-a10 / det, a00 / det)
        rc = math.sqrt(c_sq)
        chx, chz = c[0] / rc, c[1] / rc
        d = chx * bx + chz * bz
        bx, bz = bx - chx * d, bz - chz * d
        norm = math.hypot(bx, bz)
        if not norm > BASIS_RANK_RTOL * max(1.0, norm):
            v[0] = v[1] = 0.0
            return True
        bx, bz = bx / norm, bz / norm
        z = -(bx * fx + bz * fz)
        v[0], v[1] = bx * z, bz * z
        return True
    # two legs, fully actuated: v = A^T w with (A A^T) w = b, A = [I_bar; c^T]:
    # [[2 I, s], [s^T, |c|^2]] w = (-F_T, 0), s = I_bar c; eliminating (w0, w1) leaves
    # (2 |c|^2 - |s|^2) w2 = |c_1 - c_2|^2 w2 = s . F_T, zero only when the toes coincide
    sx, sz = c[0] + c[2], c[1] + c[3]
    den = 2.0 * c_sq - (sx * sx + sz * sz)
    if not den > 1e-9 * c_sq:
        return False
    w2 = (sx * fx + sz * fz) / den
    w0, w1 = (-fx - sx * w2) / 2.0, (-fz - sz * w2) / 2.0
    for j in range(2):
        v[2 * j] = w0 + c[2 * j] * w2
        v[2 * j + 1] = w1 + c[2 * j + 1] * w2
    return True


def kernel_parameters(
    law: int,
    body: tuple[float, float, float],
    gains: tuple[float, float, bool],
    actuated: np.ndarray,
    passive: np.ndarray,
    peaks: np.ndarray,
    no_load: np.ndarray,
) -> np.ndarray:
    """The constant arguments of :func:`pointwise_kernel` for one stance, as one array:
    law, (mass [kg], inertia [kg m^2], gravity [m/s^2]), (k_p [N m/rad], k_d [N m s/rad],
    compliance cancellation) of (15), the actuated and the unactuated joints (indices into
    the stance legs' theta), the actuators' peak efforts and no-load speeds
    (:mod:`plants.actuators`)."""
    head = [float(law), *body, gains[0], gains[1], float(gains[2])]
    sizes = [float(actuated.size), float(passive.size)]
    return np.array([*head, *sizes, *actuated, *passive, *peaks, *no_load], dtype=float)


@njit
def pointwise_kernel(
    params: np.ndarray,
    legs: np.ndarray,
    x: np.ndarray,
    xdot: np.ndarray,
    toes: np.ndarray,
    force: np.ndarray,
    phi_target: float,
    out: np.ndarray,
) -> None:
    """One control step of a pointwise law (:data:`DECOUPLED` or
    :data:`FEEDBACK_LINEARIZING`) into ``out``.

    Parameters
    ----------
    params : ndarray
        :func:`kernel_parameters` of the stance.
    legs : ndarray, shape (k, 12)
        The stance legs (:func:`plants.kernels.leg_table` of the backend's stance model).
    x, xdot : ndarray, shape (3,)
        Measured body configuration and velocity.
    toes : ndarray, shape (k, 2)
        Stance toes [m].
    force : ndarray, shape (2,)
        Template force F_T [N].
    phi_target : float
        Pitch target of (15) [rad].
    out : ndarray, shape (OUT_HEAD + m + 4k,)
        :data:`OUT_HEAD`, then tau [N or N m], u_T = s v~ [N] and the predicted toe forces of
        the ground f = f_0 - lambda_cmd [N]. ``out[0]`` is the status: 0, or nonzero when the
        reference path must run (module docstring).
    """
    law, body, gains = int(params[0]), params[1:4], params[4:7]
    m, n_passive = int(params[7]), int(params[8])
    k = legs.shape[0]
    n = 2 * k
    # one allocation for the indices and one for the float scratch (numba allocations cost
    # ~0.1 us each, views nothing); explicit loops, no slice assignment or astype (those
    # compile slowly in numba)
    idx = np.empty(m + n_passive, np.int64)
    actuated, passive = idx[:m], idx[m:]
    work = np.empty(6 + 3 + 10 * k + m + 6 * n + 4 * m)
    y, geo = work[:6], work[6 : 9 + 10 * k]
    o = 9 + 10 * k
    zero_tau, o = work[o : o + m], o + m
    c, lam_phi, gen, a_dag_c, v, o = (
        work[o : o + n],
        work[o + n : o + 2 * n],
        work[o + 2 * n : o + 3 * n],
        work[o + 3 * n : o + 4 * n],
        work[o + 4 * n : o + 5 * n],
        o + 5 * n,
    )
    tau_phi, tau_t = work[o : o + m], work[o + m : o + 2 * m]
    lower, upper = work[o + 2 * m : o + 3 * m], work[o + 3 * m : o + 4 * m]
    for i in range(m):
        actuated[i] = int(params[9 + i])
    for i in range(n_passive):
        passive[i] = int(params[9 + m + i])
    peaks = params[9 + m + n_passive : 9 + 2 * m + n_passive]
    no_load = params[9 + 2 * m + n_passive : 9 + 3 * m + n_passive]
    for i in range(3):
        y[i], y[3 + i] = x[i], xdot[i]
    ok = math.isfinite(force[0] + force[1] + phi_target)
    for i in range(6):
        ok = ok and math.isfinite(y[i])
    for j in range(k):
        ok = ok and math.isfinite(toes[j, 0] + toes[j, 1])
    if not ok:
        out[0] = 1.0
        return
    for q in range(m):
        zero_tau[q] = 0.0
    if stance_kernel(legs, body, y, toes, zero_tau, geo):
        out[0] = 2.0
        return
    theta_dot, passive_f, jac = geo[3 + n : 3 + 2 * n], geo[3 + 2 * n : 3 + 3 * n], geo[3 + 3 * n :]
    spring = False
    for j in range(k):
        spring = spring or legs[j, 8] != 0.0 or legs[j, 10] != 0.0 or legs[j, 11] != 0.0
    if not spring:
        for i in range(n):
            passive_f[i] = 0.0  # the reference's zero force without springs or dampers
    for j in range(k):
        c[2 * j], c[2 * j + 1] = -(toes[j, 1] - y[1]), toes[j, 0] - y[0]  # J (a_j - p)
    c_sq = 0.0
    for i in range(n):
        c_sq += c[i] * c[i]
    if c_sq < C_PHI_MIN_SQ:
        out[0] = 3.0
        return
    # u_phi of (15) with grad zeta := e
    u_phi = gains[0] * (y[2] - phi_target) + gains[1] * y[5]
    if gains[2] != 0.0:
        for i in range(n):
            u_phi += c[i] * passive_f[i]
    if law == DECOUPLED:
        for i in range(n):
            lam_phi[i] = c[i] * (u_phi / c_sq)  # c_phi^dagger u_phi (14)
        for j in range(k):  # B tau = A_theta^T lambda, leg by leg
            a, lx, lz = jac[4 * j : 4 * j + 4], lam_phi[2 * j], lam_phi[2 * j + 1]
            gen[2 * j], gen[2 * j + 1] = a[0] * lx + a[2] * lz, a[1] * lx + a[3] * lz
        if not _efforts(gen, actuated, passive, tau_phi):
            out[0] = 4.0
            return
    else:  # (42): tau_phi = B^T A^dagger c u / |B^T A^dagger c|^2
        for j in range(k):
            a = jac[4 * j : 4 * j + 4]
            det = a[0] * a[3] - a[1] * a[2]
            cx, cz = c[2 * j], c[2 * j + 1]
            a_dag_c[2 * j] = (a[3] * cx - a[1] * cz) / det
            a_dag_c[2 * j + 1] = (a[0] * cz - a[2] * cx) / det
        norm2 = 0.0
        for q in range(m):
            norm2 += a_dag_c[actuated[q]] * a_dag_c[actuated[q]]
        if norm2 < PROP3_MIN_RTOL * max(1.0, c_sq):
            out[0] = 5.0
            return
        for i in range(n):
            gen[i] = 0.0
        for q in range(m):
            tau_phi[q] = a_dag_c[actuated[q]] * (u_phi / norm2)
            gen[actuated[q]] = tau_phi[q]
        for j in range(k):  # lambda_phi = A^{-T} B tau_phi, leg by leg
            a = jac[4 * j : 4 * j + 4]
            det = a[0] * a[3] - a[1] * a[2]
            g0, g1 = gen[2 * j], gen[2 * j + 1]
            lam_phi[2 * j] = (a[3] * g0 - a[2] * g1) / det
            lam_phi[2 * j + 1] = (a[0] * g1 - a[1] * g0) / det
    if not _template_input(k, m < n, force[0], force[1], c, c_sq, jac, actuated, v):
        out[0] = 6.0
        return
    for j in range(k):
        a, vx, vz = jac[4 * j : 4 * j + 4], v[2 * j], v[2 * j + 1]
        gen[2 * j], gen[2 * j + 1] = a[0] * vx + a[2] * vz, a[1] * vx + a[3] * vz
    if not _efforts(gen, actuated, passive, tau_t):
        out[0] = 7.0
        return
    # the own model's available efforts at the joint speeds of (2), backed off
    scale = 1.0 - SATURATION_BACKOFF
    for q in range(m):
        lo, hi = available(peaks[q], theta_dot[actuated[q]], no_load[q])
        lower[q], upper[q] = scale * lo, scale * hi
    tau = out[OUT_HEAD : OUT_HEAD + m]
    s, r, exceeded = _saturate(tau_t, tau_phi, lower, upper, tau)
    out[0], out[1], out[2], out[3], out[4], out[5] = 0.0, r * u_phi, s, r, exceeded, u_phi
    o = OUT_HEAD + m
    for i in range(n):
        out[o + i] = s * v[i]
        out[o + n + i] = passive_f[i] - (s * v[i] + r * lam_phi[i])


@njit
def traction_build_kernel(
    legs, x, xdot, toes, force, phi_target: float, params, limit_joints, f, a, out
) -> None:
    """The one-leg traction QP's per-step problem data (``TractionQPBackend._compute_single``,
    the reference): the leg's geometry (``PointwiseBackend.single_leg``), u_phi^des of (15)
    and the entries of f and A that move, written in place.

    The inputs are those of :func:`pointwise_kernel` (one leg); ``params`` = (k_p, k_d,
    2 Q_phi, 2 Q_v, friction rows 0/1, mu_c, first friction row, first effort row);
    ``f`` and ``a`` the QP's linear term and constraint matrix; ``limit_joints`` the joints
    (0 or 1) of the limited actuators. ``out`` receives (status, rx, rz, |c_phi|^2, a00,
    a01, a10, a11, u_phi^des): status 0, or nonzero when the reference path must run
    (non-finite input, a singular leg, |c_phi| ~ 0).
    """
    p = legs[0]
    px, pz, phi, w = x[0], x[1], x[2], xdot[2]
    ax, az = toes[0, 0], toes[0, 1]
    fx, fz, phi_t = force[0], force[1], phi_target
    if not math.isfinite(px + pz + phi + xdot[0] + xdot[1] + w + ax + az + fx + fz + phi_t):
        out[0] = 1.0
        return
    rx, rz = ax - px, az - pz  # a - p
    c, s = math.cos(phi), math.sin(phi)
    _, _, t0, t1, margin = toe_joints(p, c, s, rx, rz)
    c_sq = rx * rx + rz * rz
    if not margin > REGULAR_TOL or c_sq < C_PHI_MIN_SQ:
        out[0] = 2.0
        return
    d00, d01, d10, d11 = leg_jacobian(p, t0, t1)
    a00, a01 = c * d00 - s * d10, c * d01 - s * d11
    a10, a11 = s * d00 + c * d10, s * d01 + c * d11
    u_des = params[0] * (phi - phi_t) + params[1] * w
    f[0] = -params[2] * u_des
    f[1] = params[3] * fx
    f[2] = params[3] * fz
    cx, cz = -rz, rx  # c = J (a - p)
    a[0, 1] = cx
    a[0, 2] = cz
    ux, uz = cx / c_sq, cz / c_sq
    if params[4] != 0.0:
        mu, r = params[5], int(params[6])
        a[r, 0] = mu * uz - ux
        a[r + 1, 0] = ux + mu * uz
        if mu == 0:
            a[r + 2, 0] = uz
    row = int(params[7])
    for i in range(limit_joints.shape[0]):
        col0, col1 = (a00, a10) if limit_joints[i] == 0 else (a01, a11)  # world Jacobian columns
        a[row + i, 0] = col0 * ux + col1 * uz
        a[row + i, 1] = col0
        a[row + i, 2] = col1
    out[0], out[1], out[2], out[3] = 0.0, rx, rz, c_sq
    out[4], out[5], out[6], out[7], out[8] = a00, a01, a10, a11, u_des


#: The diagnostics :func:`pointwise_fused_step` writes every step, in its order.
POINTWISE_FUSED_KEYS = ("u_phi", "status", "saturated", "template_scale", "pitch_scale")
#: ``status`` diagnostics of a step within the limits and of a saturated one (the index of
#: OK and INFEASIBLE in :class:`~controllers.interface.Status`).
_STATUS_OK, _STATUS_INFEASIBLE = 0.0, 2.0


def fused_parameters(params: np.ndarray, legs: np.ndarray, actuators: np.ndarray) -> np.ndarray:
    """A pointwise or traction backend's block of the fused step: the length of
    ``params`` (:func:`kernel_parameters` or the traction build's), ``params``, the stance
    legs' table (k, 12) and the indices of the stance actuators in the whole model."""
    return np.concatenate(((params.size,), params, legs.ravel(), actuators))


@njit
def _fused_blocks(p, k: int):
    """(params, legs (k, 12), offset of the actuator map) of a :func:`fused_parameters`
    block."""
    n = int(p[0])
    legs = p[1 + n : 1 + n + 12 * k].reshape(k, 12)
    return p[1 : 1 + n], legs, 1 + n + 12 * k


@njit
def _full_tau(p, o: int, stance, tau) -> None:
    """The stance actuators' efforts into the whole model's ``tau`` (zeros on the legs in
    flight), through the actuator map of a :func:`fused_parameters` block at ``o``."""
    for i in range(tau.shape[0]):
        tau[i] = 0.0
    for q in range(stance.shape[0]):
        tau[int(p[o + q])] = stance[q]


@njit
def pointwise_fused_step(p, x, xdot, toes, force, phi_target, diag, tau) -> int:
    """:func:`pointwise_kernel` inside the fused control step (:mod:`controllers.fused`):
    ``p`` is the :func:`fused_parameters` block, ``diag`` receives
    :data:`POINTWISE_FUSED_KEYS`, ``tau`` the whole model's efforts. Returns the kernel's
    status (0, or nonzero when the reference path must run)."""
    params, legs, o = _fused_blocks(p, toes.shape[0])
    m = int(params[7])
    work = np.empty(OUT_HEAD + m + 4 * toes.shape[0])
    pointwise_kernel(params, legs, x, xdot, toes, force, phi_target, work)
    if work[0] != 0.0:
        return int(work[0])
    exceeded = work[4]
    diag[0], diag[1] = work[1], _STATUS_INFEASIBLE if exceeded else _STATUS_OK
    diag[2], diag[3], diag[4] = exceeded, work[2], work[3]
    _full_tau(p, o, work[OUT_HEAD : OUT_HEAD + m], tau)
    return 0


#: Entries of the scratch :func:`traction_fused_build` leaves for
#: :func:`traction_fused_finish` (the build kernel's ``out``).
TRACTION_SCRATCH = 9
#: The diagnostics :func:`traction_fused_finish` writes every step, in its order (the
#: solver's status, iterations and times are the caller's).
TRACTION_FUSED_KEYS = (
    "u_phi", "u_phi_des", "active_friction_rows", "active_limit_rows", "limit_roundoff"
)  # fmt: skip


def traction_fused_parameters(
    build: np.ndarray, limited: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """The one-leg traction QP's ``params`` of :func:`fused_parameters`: the build
    kernel's 8 parameters (:func:`traction_build_kernel`), then the limited actuators (their
    count, stance indices, joints = the same for one fully actuated leg, lower and upper
    efforts)."""
    return np.concatenate((build, (limited.size,), limited, lower, upper))


@njit
def traction_fused_build(p, x, xdot, toes, force, phi_target, f, a, scratch) -> int:
    """:func:`traction_build_kernel` inside the fused control step: f and A of the QP in
    place, the leg's scalars into ``scratch`` (:data:`TRACTION_SCRATCH`). Returns the
    status (0, or nonzero when the reference path must run)."""
    params, legs, _ = _fused_blocks(p, 1)
    n = int(params[8])
    traction_build_kernel(
        legs, x, xdot, toes, force, phi_target, params[:8], params[9 : 9 + n], f, a, scratch
    )
    return int(scratch[0])


@njit
def traction_fused_finish(p, solution, solved: bool, scratch, diag, tau) -> None:
    """The one-leg traction QP's result (``TractionQPBackend._compute_single``, the
    reference) from the solver's ``solution`` (u_phi, v~) when ``solved`` (else the
    zero-toe-force fallback): the commanded lambda, the active friction rows, the efforts
    clipped to their bounds exactly; ``diag`` receives :data:`TRACTION_FUSED_KEYS`,
    ``tau`` the whole model's efforts."""
    params, _, o = _fused_blocks(p, 1)
    rx, rz, c_sq = scratch[1], scratch[2], scratch[3]
    a00, a01, a10, a11, u_des = scratch[4], scratch[5], scratch[6], scratch[7], scratch[8]
    u_phi = vx = vz = 0.0
    if solved:
        u_phi, vx, vz = solution[0], solution[1], solution[2]
    k = u_phi / c_sq
    lx, lz = -rz * k + vx, rx * k + vz  # c = J (a - p)
    fric = math.nan
    if params[4] != 0.0 and solved:  # rows F(mu) f <= 0, f = -lambda
        mu, tol = params[5], -ACTIVE_ROW_ATOL
        fric = (1.0 if mu * lz - lx >= tol else 0.0) + (1.0 if lx + mu * lz >= tol else 0.0)
        if mu == 0:
            fric += 1.0 if lz >= tol else 0.0
    stance = np.empty(2)
    stance[0], stance[1] = a00 * lx + a10 * lz, a01 * lx + a11 * lz
    n = int(params[8])
    change = active = 0.0
    for q in range(n):
        i = int(params[9 + q])
        lo, hi, got = params[9 + n + q], params[9 + 2 * n + q], stance[i]
        stance[i] = lo if got < lo else hi if got > hi else got
        change = max(change, abs(stance[i] - got))
        if got >= hi - ACTIVE_ROW_ATOL or got <= lo + ACTIVE_ROW_ATOL:
            active += 1.0
    diag[0], diag[1], diag[2] = u_phi, u_des, fric
    diag[3], diag[4] = active if solved else math.nan, change
    _full_tau(p, o, stance, tau)
