"""What the oracle is asked to do: the liftoff target, its weights and the limits it plans under."""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.errors import ParameterError, check_range
from controllers.errors import ControllerError

__all__ = ["OracleTask"]


def _check(name: str, value: float, **bounds: float | bool | str | None) -> float:
    """:func:`common.errors.check_range` raising :class:`ControllerError`."""
    try:
        return check_range(name, value, **bounds)  # type: ignore[arg-type]
    except ParameterError as err:
        raise ControllerError(str(err)) from None


@dataclass(frozen=True)
class OracleTask:
    """A stance-to-liftoff task for :func:`~controllers.oracle.solve_oracle`.

    The objective at liftoff time T is

        J = velocity_weight |v(T) - v*|^2 + pitch_weight (phi(T) - phi*)^2
            + pitch_rate_weight phidot(T)^2
            + effort_weight * control_period * sum_k sum_i (tau_ki / s_i)^2,

    with v the CoM velocity, tau_k the effort held over period k (N = T / control_period
    of them) and s_i the effort scale of actuator i (its peak ``effort_limit``; m_b g [N] or
    m_b g rho0 [N m] where unlimited). The last term, the integral of the squared scaled
    effort over the stance, is a tiny regularization that makes the optimum unique where the
    target leaves the efforts and the duration free (a reachable target): it prefers the
    gentlest plan, and since a longer stance pays for carrying the weight longer it also
    picks a natural duration (about |v* - v_0| / g for a push against gravity) rather than
    the longest one allowed. Its default moves the liftoff errors by ~1e-7 (m/s or rad),
    far below any task tolerance.

    Attributes
    ----------
    target_velocity : (float, float) or None
        Target liftoff CoM velocity v* = (vx, vz) [m/s]; None: the velocity is not scored.
    phi_target : float
        Target liftoff pitch phi* [rad].
    velocity_weight : float
        Weight of |v(T) - v*|^2 [s^2/m^2], >= 0.
    pitch_weight : float
        Weight of (phi(T) - phi*)^2 [1/rad^2], >= 0.
    pitch_rate_weight : float
        Weight of phidot(T)^2 [s^2/rad^2], >= 0; 0 (the default): the pitch rate at liftoff
        is not scored (it is still reported).
    effort_weight : float
        Weight of the effort regularization [1/s], >= 0 (default 1e-6).
    control_period : float
        Period of the zero-order hold [s], > 0; the plan holds one effort per period, as the
        simulator at ``control_rate = 1 / control_period`` (default 1 ms, the paper's 1 kHz).
    substeps : int
        RK4 steps per control period, >= 1: the simulator's ``substeps`` (replay with the
        same value to reproduce the plan).
    duration : (float, float)
        Range [T_min, T_max] of the stance duration T [s], 0 < T_min <= T_max.
    max_reach : float or None
        Largest CoM-to-toe distance |a_j - p| of any stance leg [m] (where the scenario's
        templates release the leg, e.g. the leap's rho_LO); None: unconstrained.
    max_shank_length, min_shank_length : float or None
        Range of each stance leg's hip-to-toe distance |g_j| [m] (the RP shank length
        theta_1; e.g. the FA servo's ``max_leg_length``); None: unconstrained.
    friction_margin : float
        The plan keeps every toe force inside the cone of mu_ctrl = (1 - friction_margin) mu
        [-], in [0, 1). Default 0.01: a 1 % margin, far above the simulator's contact
        tolerance (1e-5) and the solver's tolerances, so a replay never slips from round-off.
    """

    target_velocity: tuple[float, float] | None
    phi_target: float
    velocity_weight: float = 1.0
    pitch_weight: float = 1.0
    pitch_rate_weight: float = 0.0
    effort_weight: float = 1e-6
    control_period: float = 1e-3
    substeps: int = 1
    duration: tuple[float, float] = (0.02, 0.5)
    max_reach: float | None = None
    max_shank_length: float | None = None
    min_shank_length: float | None = None
    friction_margin: float = 0.01

    def __post_init__(self) -> None:
        if self.target_velocity is not None:
            if len(self.target_velocity) != 2:
                raise ControllerError(
                    f"target_velocity = {self.target_velocity!r}; allowed: (vx, vz) [m/s] or None"
                )
            v = tuple(_check("target_velocity", c, unit="m/s") for c in self.target_velocity)
            object.__setattr__(self, "target_velocity", v)
        _check("phi_target", self.phi_target, unit="rad")
        for name in ("velocity_weight", "pitch_weight", "pitch_rate_weight", "effort_weight"):
            _check(name, getattr(self, name), low=0.0, low_inclusive=True)
        if self.velocity_weight == 0 and self.pitch_weight == 0 and self.pitch_rate_weight == 0:
            raise ControllerError("velocity_weight, pitch_weight and pitch_rate_weight are all 0")
        if self.target_velocity is None and self.pitch_weight == 0 and self.pitch_rate_weight == 0:
            raise ControllerError("target_velocity is None and nothing else is scored")
        _check("control_period", self.control_period, low=0.0, unit="s")
        if (
            not isinstance(self.substeps, int)
            or isinstance(self.substeps, bool)
            or self.substeps < 1
        ):
            raise ControllerError(f"substeps = {self.substeps!r}; allowed: an integer >= 1")
        if len(self.duration) != 2:
            raise ControllerError(f"duration = {self.duration!r}; allowed: (T_min, T_max) [s]")
        lo = _check("duration[0]", self.duration[0], low=0.0, unit="s")
        hi = _check("duration[1]", self.duration[1], low=lo, low_inclusive=True, unit="s")
        object.__setattr__(self, "duration", (lo, hi))
        n_lo, n_hi = self.steps_range
        if n_hi < n_lo:
            raise ControllerError(
                f"duration = ({lo:g}, {hi:g}) s holds no whole number of control periods of "
                f"{self.control_period:g} s"
            )
        for name in ("max_reach", "max_shank_length", "min_shank_length"):
            if getattr(self, name) is not None:
                _check(name, getattr(self, name), low=0.0, unit="m")
        if (
            self.max_shank_length is not None
            and self.min_shank_length is not None
            and self.min_shank_length >= self.max_shank_length
        ):
            raise ControllerError(
                f"min_shank_length = {self.min_shank_length:g} m is not below "
                f"max_shank_length = {self.max_shank_length:g} m"
            )
        _check("friction_margin", self.friction_margin, low=0.0, low_inclusive=True)
        if self.friction_margin >= 1.0:
            raise ControllerError(
                f"friction_margin = {self.friction_margin:g} is out of range; allowed: [0, 1)"
            )

    @property
    def steps_range(self) -> tuple[int, int]:
        """(N_min, N_max): the whole numbers of control periods inside ``duration``."""
        lo, hi = self.duration
        n_lo = max(1, math.ceil(lo / self.control_period - 1e-9))
        return n_lo, math.floor(hi / self.control_period + 1e-9)
