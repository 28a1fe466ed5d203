"""Compiled kernels of the stance dynamics (5)/(11) and the RK4 step, and the compiled switch.

The readable reference is :meth:`plants.model.FloatingTorsoModel.solve_stance` and
:meth:`plants.modes.Mode.rk4`; the kernels here repeat the same formulas, in the same
order, on flat float arrays so that numba (``@njit(cache=True)``, PyPI wheels, no compiler
needed; compiled code is cached on disk in :func:`cache_folder`) can run them without Python
objects. ``tests/test_compiled.py`` checks both paths equal to 1e-12.

The switch
----------
:func:`compiled` says whether the compiled paths are used: by default when numba imports,
unless the environment variable ``ANCHORING_COMPILED`` is ``0``; :func:`use_compiled`
changes it for the process (components read it when they are built: a simulator when a trial
starts, a backend at :meth:`reset`). :data:`NOTE` says why the Python path is used when it
is. Without numba the kernels are plain Python functions (correct, slow) and the switch is
off.

Leg parameters (one row of :func:`leg_table` per stance leg, :data:`LEG_FIELDS` order):
kinematics kind (0 RP leg (20), 1 two-link leg), thigh l1 and shin l2 [m] and knee sign
(two-link only), hip offset d_j [m], the actuator index of each joint (-1: passive), radial
spring stiffness [N/m] and rest length [m] (24), joint damping [N s/m, N m s/rad].

A kernel returns a status: 0, or 1 + j when leg j is at its kinematic singularity or out of
reach; the caller then reruns the reference path, which raises the exact error.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from plants.compile_lock import locked
from plants.kinematics import RPLeg, TwoLinkLeg

__all__ = [
    "LEG_FIELDS",
    "NOTE",
    "available",
    "cache_folder",
    "compiled",
    "kernel_sources_key",
    "leg_forward",
    "leg_jacobian",
    "leg_joints",
    "leg_table",
    "njit",
    "njit_with",
    "rk4_kernel",
    "stance_kernel",
    "toe_joints",
    "use_compiled",
]

F = TypeVar("F", bound=Callable[..., Any])

#: The packages whose modules hold kernels (files mentioning ``njit``), relative to the
#: project root: what :func:`kernel_sources_key` hashes.
KERNEL_PACKAGES = ("plants", "controllers")


def kernel_sources_key(root: Path) -> str:
    """A 16-hex-digit hash of every kernel module's path and text under ``root``'s
    :data:`KERNEL_PACKAGES`.

    numba's disk cache keys a kernel on its own file only (its modification time and
    size): a kernel that calls a kernel of another file would be loaded stale after that
    file changed. The cache folder is therefore named after this key (:func:`cache_folder`),
    so any change of any kernel module starts a fresh cache.
    """
    digest = hashlib.sha256()
    for package in KERNEL_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            text = path.read_bytes()
            if b"njit" in text:
                digest.update(path.relative_to(root).as_posix().encode() + b"\0" + text)
    return digest.hexdigest()[:16]


def cache_folder() -> Path:
    """Where numba caches the kernels unless ``NUMBA_CACHE_DIR`` says otherwise:
    ``$XDG_CACHE_HOME`` (default ``~/.cache``) ``/anchoring-study/numba/<key>`` with the key
    of :func:`kernel_sources_key`."""
    home = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    root = Path(__file__).resolve().parents[1]
    return Path(home) / "anchoring-study" / "numba" / kernel_sources_key(root)


try:  # numba is the optional 'fast' extra
    import numba
    from numba import njit as _numba_njit

    HAVE_NUMBA = True
    NOTE = ""
    if not os.environ.get("NUMBA_CACHE_DIR"):  # read when each kernel is decorated
        try:
            _folder = cache_folder()
            _folder.mkdir(parents=True, exist_ok=True)
            numba.config.CACHE_DIR = str(_folder)  # type: ignore[attr-defined]
        except OSError:  # no writable home: numba's own __pycache__ cache
            pass
except ImportError:  # pragma: no cover - depends on the environment
    HAVE_NUMBA = False
    NOTE = "numba is not installed (pip install .[fast]): the pure-Python reference paths run"

_enabled = HAVE_NUMBA and os.environ.get("ANCHORING_COMPILED", "1") != "0"
if HAVE_NUMBA and not _enabled:
    NOTE = "ANCHORING_COMPILED=0: the pure-Python reference paths run"


def njit_with(**options: Any) -> Callable[[F], F]:
    """The decorator ``numba.njit(cache=True, **options)`` when numba imports, compiled by
    one process of the machine at a time (:func:`plants.compile_lock.locked`) and cached in
    :func:`cache_folder`; without numba it returns the function itself."""

    def decorate(func: F) -> F:
        if not HAVE_NUMBA:
            return func
        dispatcher = _numba_njit(cache=True, **options)(func)
        return locked(dispatcher, f"{func.__module__}.{func.__qualname__}")  # type: ignore[no-any-return]

    return decorate


def njit(func: F) -> F:
    """:func:`njit_with` without options: the decorator of every kernel."""
    return njit_with()(func)


def compiled() -> bool:
    """Whether the compiled paths are selected (module docstring)."""
    return _enabled


def use_compiled(flag: bool) -> bool:
    """Select the compiled (True) or the Python (False) paths; returns the previous setting.

    Asking for the compiled paths without numba keeps the Python ones (see :data:`NOTE`).
    """
    global _enabled
    previous = _enabled
    _enabled = bool(flag) and HAVE_NUMBA
    return previous


#: Columns of :func:`leg_table`.
LEG_FIELDS = (
    "kind",
    "thigh",
    "shin",
    "knee",
    "hip_x",
    "hip_z",
    "actuator0",
    "actuator1",
    "stiffness",
    "rest_length",
    "damping0",
    "damping1",
)
_KIND_RP, _KIND_TWO_LINK = 0.0, 1.0
#: The kinematic singularity tolerance of :meth:`plants.kinematics.LegKinematics.check_regular`.
REGULAR_TOL = 1e-6


def leg_table(legs: Sequence[Any], actuators: Sequence[Sequence[int]]) -> np.ndarray | None:
    """The legs' parameters as a (k, 12) float array (module docstring); None if a leg's
    kinematics has no kernel (then the reference path runs)."""
    rows = []
    for leg, (a0, a1) in zip(legs, actuators):
        kin = leg.kinematics
        if type(kin) is RPLeg:
            head = [_KIND_RP, 0.0, 0.0, 0.0]
        elif type(kin) is TwoLinkLeg:
            head = [_KIND_TWO_LINK, kin.thigh, kin.shin, float(kin.knee)]
        else:
            return None
        hip_x, hip_z = leg.hip_offset
        spring = [leg.stiffness, leg.rest_length, *leg.damping]
        rows.append([*head, hip_x, hip_z, float(a0), float(a1), *spring])
    return np.array(rows, dtype=float).reshape(len(rows), len(LEG_FIELDS))


@njit
def available(peak: float, speed: float, no_load: float) -> tuple[float, float]:
    """:func:`plants.actuators._available` (the torque-speed line), compiled."""
    if math.isinf(no_load) or math.isinf(peak):
        return -peak, peak
    derated = peak * max(0.0, 1.0 - abs(speed) / no_load)
    if speed > 0:
        return -peak, derated
    if speed < 0:
        return -derated, peak
    return -peak, peak


@njit
def leg_joints(p: np.ndarray, gx: float, gz: float) -> tuple[float, float, float]:
    """(t0, t1, margin) of one leg (a :func:`leg_table` row) at the body-frame hip-to-toe
    vector (gx, gz) [m]: inverse kinematics and the singularity margin (plants.kinematics);
    margin -1 when a two-link leg cannot reach."""
    if p[0] == _KIND_RP:
        t0 = math.hypot(gx, gz)
        return t0, math.atan2(-gx, -gz), t0
    l1, l2 = p[1], p[2]
    c2 = (gx * gx + gz * gz - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        return 0.0, 0.0, -1.0
    t2 = p[3] * math.acos(c2)
    t1 = math.atan2(-gx, -gz) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
    return t1, t2, abs(math.sin(t2)) * min(l1, l2)


@njit
def toe_joints(
    p: np.ndarray, c: float, s: float, rx: float, rz: float
) -> tuple[float, float, float, float, float]:
    """(gx, gz, t0, t1, margin) of one leg (a :func:`leg_table` row) whose toe is at
    (rx, rz) = a_j - p [m] from the CoM, the body at pitch (c, s) = (cos, sin) phi: the
    body-frame hip-to-toe vector g_j = R^T (a_j - p) - d_j of (1) and :func:`leg_joints`."""
    gx = c * rx + s * rz - p[4]
    gz = -s * rx + c * rz - p[5]
    t0, t1, margin = leg_joints(p, gx, gz)
    return gx, gz, t0, t1, margin


@njit
def leg_forward(p: np.ndarray, t0: float, t1: float) -> tuple[float, float]:
    """g(theta) [m] of one leg (a :func:`leg_table` row): ``LegKinematics.forward_xy``."""
    if p[0] == _KIND_RP:
        return -t0 * math.sin(t1), -t0 * math.cos(t1)
    l1, l2, t01 = p[1], p[2], t0 + t1
    return -(l1 * math.sin(t0) + l2 * math.sin(t01)), -(l1 * math.cos(t0) + l2 * math.cos(t01))


@njit
def leg_jacobian(p: np.ndarray, t0: float, t1: float) -> tuple[float, float, float, float]:
    """Entries (d00, d01, d10, d11) of D g(theta) (plants.kinematics)."""
    if p[0] == _KIND_RP:
        s, c = math.sin(t1), math.cos(t1)
        return -s, -t0 * c, -c, t0 * s
    l1, l2, t01 = p[1], p[2], t0 + t1
    c01, s01 = l2 * math.cos(t01), l2 * math.sin(t01)
    return -(l1 * math.cos(t0) + c01), -c01, l1 * math.sin(t0) + s01, s01


@njit
def stance_kernel(
    legs: np.ndarray, body: np.ndarray, y: np.ndarray, toes: np.ndarray, tau: np.ndarray, out
) -> int:
    """(5)/(11) at y = (x, xdot) with every toe pinned, as in ``solve_stance``; ``body`` is
    (mass [kg], inertia [kg m^2], gravity [m/s^2]).

    ``out`` (length 3 + 10 k, n = 2 k) receives the fields of
    :class:`~plants.model.StanceSolution`: xddot (3), theta (n), theta_dot (n), the toe forces
    of the ground on the robot (n, leg after leg) and the world Jacobians R D g_j (4 k,
    row-major, leg after leg).
    Returns the status (module docstring).
    """
    px, pz, phi, vx, vz, w = y[0], y[1], y[2], y[3], y[4], y[5]
    c, s = math.cos(phi), math.sin(phi)
    fx_sum = fz_sum = moment = 0.0
    n = 2 * legs.shape[0]
    for j in range(legs.shape[0]):
        p = legs[j]
        rx, rz = toes[j, 0] - px, toes[j, 1] - pz
        gx, gz, t0, t1, margin = toe_joints(p, c, s, rx, rz)
        if not margin > REGULAR_TOL:
            return 1 + j
        d00, d01, d10, d11 = leg_jacobian(p, t0, t1)
        det = d00 * d11 - d01 * d10
        # toe velocity zero (2): R Dg theta_dot = -(pdot + phidot J (a - p))
        ux, uz = w * rz - vx, -(vz + w * rx)
        bx, bz = c * ux + s * uz, -s * ux + c * uz
        td0, td1 = (d11 * bx - d01 * bz) / det, (d00 * bz - d10 * bx) / det
        # top row of (5): A_theta^T lambda = B tau - G_theta - C theta_dot
        a0, a1 = int(p[6]), int(p[7])
        e0 = (tau[a0] if a0 >= 0 else 0.0) - p[10] * td0
        e1 = (tau[a1] if a1 >= 0 else 0.0) - p[11] * td1
        if p[8] != 0.0:
            glen = math.hypot(gx, gz)
            spring = p[8] * (glen - p[9]) / glen
            e0 -= spring * (d00 * gx + d10 * gz)
            e1 -= spring * (d01 * gx + d11 * gz)
        # lambda_j = R Dg^{-T} e (8); the ground pushes the robot with f_j = -lambda_j
        yx, yz = (d11 * e0 - d10 * e1) / det, (d00 * e1 - d01 * e0) / det
        fx, fz = s * yz - c * yx, -(s * yx + c * yz)
        o = 3 + 2 * j
        out[o], out[o + 1] = t0, t1
        out[o + n], out[o + n + 1] = td0, td1
        out[o + 2 * n], out[o + 2 * n + 1] = fx, fz
        o = 3 + 3 * n + 4 * j
        out[o], out[o + 1] = c * d00 - s * d10, c * d01 - s * d11
        out[o + 2], out[o + 3] = s * d00 + c * d10, s * d01 + c * d11
        fx_sum += fx
        fz_sum += fz
        moment += rx * fz - rz * fx  # c_j . f_j, the pitch moment about the CoM (11)
    out[0] = fx_sum / body[0]
    out[1] = fz_sum / body[0] - body[2]
    out[2] = moment / body[1]
    return 0


@njit
def _rhs(legs, body, y, toes, tau, k, work) -> int:
    """k = (xdot, xddot) at y; ``work`` is scratch of length 3 + 10 k_legs."""
    for i in range(3):
        k[i] = y[3 + i]
    if legs.shape[0] == 0:
        k[3], k[4], k[5] = 0.0, -body[2], 0.0
        return 0
    status = stance_kernel(legs, body, y, toes, tau, work)
    for i in range(3):
        k[3 + i] = work[i]
    return status


@njit
def rk4_kernel(legs, body, y, toes, tau, h: float, y1: np.ndarray, out: np.ndarray) -> int:
    """One classical RK4 step of length h [s] from y under the held ``tau`` into ``y1``
    (as ``Mode.rk4``; no legs: flight), then :func:`stance_kernel` at ``y1`` into ``out``.
    Returns the status (module docstring)."""
    work = np.empty(30)  # one allocation (numba allocations cost ~0.1 us each)
    k1, k2, k3, k4, z = work[:6], work[6:12], work[12:18], work[18:24], work[24:]
    status = _rhs(legs, body, y, toes, tau, k1, out)
    for i in range(6):
        z[i] = y[i] + 0.5 * h * k1[i]
    status += _rhs(legs, body, z, toes, tau, k2, out)
    for i in range(6):
        z[i] = y[i] + 0.5 * h * k2[i]
    status += _rhs(legs, body, z, toes, tau, k3, out)
    for i in range(6):
        z[i] = y[i] + h * k3[i]
    status += _rhs(legs, body, z, toes, tau, k4, out)
    for i in range(6):
        y1[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if status:
        return status
    if legs.shape[0] == 0:
        return 0
    return stance_kernel(legs, body, y1, toes, tau, out)
