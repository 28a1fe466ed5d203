"""What the MuJoCo plant adds to the robot: every departure from Assumption 1 as a parameter.

The exact plant (:mod:`plants.simulator`) has massless legs and rigid, pinned contacts. The
MuJoCo plant gives each leg a mass, makes the contact a stiff but soft spring-damper with
Coulomb friction, bounds the joints, integrates with a fixed time step, and has to *move* a
leg in flight (a joint servo) instead of placing it. :class:`MujocoOptions` holds those
choices, each in physical units with the reason for its default.

Contact softness in MuJoCo's terms
----------------------------------
MuJoCo's contact is a soft constraint: the penetration r obeys the reference dynamics
r'' + b r' + k r = 0 with b = 2 / (d tau) and k = 1 / (d^2 tau^2 zeta^2) (``solref`` =
(tau, zeta), d the impedance of ``solimp``), i.e. a damped oscillator of natural frequency
1 / (tau zeta) [rad/s] and damping ratio zeta, scaled by the toe's own effective mass m_eff.
Under a steady load F the toe sinks by r = (1 - d) d tau^2 zeta^2 F / m_eff: with the defaults
(tau = 2 ms, zeta = 1, d = 0.99) and the monoped's weight (29 N) on a 75 g toe that is
16 um, an effective stiffness of 1.9e6 N/m. The rigid contact of the exact plant is tau -> 0.
The impedance is held at d = 0.99 everywhere (:data:`SOLIMP`), so one number, tau, says how
soft the ground is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from common.errors import ParameterError, check_range

__all__ = ["IMPRATIO", "SOLIMP", "MujocoOptions"]

#: MuJoCo ``solimp`` of every contact and joint limit: (d_min, d_max, width [m], midpoint,
#: power). A constant impedance d = 0.99: the contact resists 99 % of what a hard
#: constraint would in one step and follows the spring-damper of ``solref`` (module
#: docstring). MuJoCo's default (0.9, 0.95, 0.001) ramps d with the penetration and sinks a
#: toe 5-10x deeper for the same ``solref``.
SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)

#: MuJoCo ``impratio`` (friction-to-normal impedance ratio of the elliptic cone): 10 makes the
#: sticking toe creep ~2x less than 1 does (measured: 0.7 mm/s against 1.5 mm/s under a 5 N
#: tangential load at the defaults), far below :attr:`MujocoOptions.slip_speed`.
IMPRATIO = 10.0


def _check_pair(
    name: str, value: Sequence[float], unit: str, low: float | None = None
) -> tuple[float, float]:
    """``value`` as a (min, max) pair of finite numbers, min < max (and min > ``low``)."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {value!r}; allowed: a pair (min, max) [{unit}]") from None
    bound = "" if low is None else f" and min > {low:g} {unit}"
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi) or (low is not None and lo <= low):
        raise ParameterError(
            f"{name} = ({lo:g}, {hi:g}) {unit} is out of range; allowed: finite min < max{bound}"
        )
    return lo, hi


@dataclass(frozen=True)
class MujocoOptions:
    """Parameters of the MuJoCo plant that the Assumption-1 model leaves out (SI units).

    Attributes
    ----------
    leg_mass : float
        Mass of each leg [kg], > 0 (MuJoCo cannot move a massless body). Default 0.15 kg: a
        light shank with a foot and the motors in the torso, as Assumption 1's robots are
        built; 5 % of the 3 kg monoped, 2.5 % of the 6 kg biped. The exact plant is the limit
        leg_mass -> 0.
    toe_mass_fraction : float
        Share of ``leg_mass`` in the foot [-], in [0, 1]: a solid sphere of ``toe_radius`` at
        the toe. The rest is the shank, a uniform solid cylinder of radius ``toe_radius`` and
        length rho_0 (the leg's rest length) ending at the toe. Both slide with the shank and
        swing with the hip (the RP leg's motors sit in the torso). Default 0.5. The foot's
        momentum is what the ground absorbs at touchdown; the shank adds swing inertia.
    toe_radius : float
        Radius of the spherical foot [m], in (0, 0.05]. Default 2 mm: a near-point toe, as in
        the exact plant. A real rubber foot is 1-2 cm; it rolls, moving the contact point by
        ``toe_radius`` per radian of leg rotation.
    contact_time_constant : float
        tau of MuJoCo's ``solref`` [s], >= 2 ``timestep`` (MuJoCo's stability rule; it would
        silently raise a smaller one). Default 2 ms: stiff (module docstring) yet 20 steps of
        the default ``timestep``. MuJoCo's own default, 20 ms, sinks a toe 100x deeper.
    contact_damping_ratio : float
        zeta of ``solref`` [-], > 0. Default 1: critically damped, the toe lands without a
        bounce (a rubber foot is highly damped).
    timestep : float
        MuJoCo integration step [s], in (0, 1e-3]; must divide the control period (checked by
        :func:`~plants.mujoco.simulate_mujoco`). Default 0.1 ms: 10 steps per 1 kHz period;
        events are located to one step.
    shank_range : (float, float) or None
        Shank length limits (min, max) [m], 0 < min < max; None: (0.25, 2.0) rho_0 per leg,
        stops the paper's scenarios never reach (the biped extends to 1.7 rho_0). Hard stops
        as stiff as the ground (``solreflimit`` = ``solref``).
    hip_range : (float, float)
        Leg angle limits (min, max) [rad] relative to the body. Default +-3 pi / 4: the leg
        swings 135 deg either way from the body's -z axis before it would hit the torso.
    servo_bandwidth : float
        omega_s of the flight-leg servo [rad/s], > 0. In flight each actuated joint tracks
        the commanded ``flight_joints`` pose with a PD, tau = k_p (q* - q) - k_d qdot,
        k_p = I omega_s^2, k_d = 2 zeta_s I omega_s, where I is the joint's own inertia (the
        leg mass for the shank, the leg's inertia about the hip at rho_0 for the hip); the
        effort is clipped to the actuator limits of the control instant. Default 60 rad/s:
        settles in ~4 / omega_s = 70 ms, within a leap's flight; a massive leg cannot be
        placed faster than its actuator allows. Passive joints follow their spring.
    servo_damping_ratio : float
        zeta_s of the flight servo [-], >= 0. Default 1 (no overshoot).
    release_lift : float
        How far the flight servo shortens an actuated shank when a leg is released by command
        [m], >= 0, from its pose at the release, so that the toe leaves the ground (a massless
        leg of the exact plant leaves at once). The controller's next flight pose replaces it.
        Default 2 cm.
    slip_speed : float
        Sliding speed of the contact point above which a loaded stance toe whose sliding
        speed is still growing has slipped [m/s], > 0. Default 2 cm/s: 10-30x the creep of a
        sticking toe under MuJoCo's soft friction at the defaults; a touchdown skid that
        friction is stopping (speed falling) is not a slip.
    """

    leg_mass: float = 0.15
    toe_mass_fraction: float = 0.5
    toe_radius: float = 0.002
    contact_time_constant: float = 0.002
    contact_damping_ratio: float = 1.0
    timestep: float = 1e-4
    shank_range: tuple[float, float] | None = None
    hip_range: tuple[float, float] = (-3 * math.pi / 4, 3 * math.pi / 4)
    servo_bandwidth: float = 60.0
    servo_damping_ratio: float = 1.0
    release_lift: float = 0.02
    slip_speed: float = 0.01
    liftoff_dwell: float = 5e-4

    def __post_init__(self) -> None:
        check_range("leg_mass", self.leg_mass, low=0.0, unit="kg")
        check_range(
            "toe_mass_fraction", self.toe_mass_fraction, low=0.0, low_inclusive=True, high=1.0
        )
        check_range("toe_radius", self.toe_radius, low=0.0, high=0.05, unit="m")
        check_range("timestep", self.timestep, low=0.0, high=1e-3, unit="s")
        check_range(
            "contact_time_constant",
            self.contact_time_constant,
            low=2 * self.timestep,
            low_inclusive=True,
            unit="s",
        )
        check_range("contact_damping_ratio", self.contact_damping_ratio, low=0.0)
        if self.shank_range is not None:
            shank = _check_pair("shank_range", self.shank_range, "m", low=0.0)
            object.__setattr__(self, "shank_range", shank)
        object.__setattr__(self, "hip_range", _check_pair("hip_range", self.hip_range, "rad"))
        check_range("servo_bandwidth", self.servo_bandwidth, low=0.0, unit="rad/s")
        check_range("servo_damping_ratio", self.servo_damping_ratio, low=0.0, low_inclusive=True)
        check_range("release_lift", self.release_lift, low=0.0, low_inclusive=True, unit="m")
        check_range("slip_speed", self.slip_speed, low=0.0, unit="m/s")
        check_range("liftoff_dwell", self.liftoff_dwell, low=0.0, low_inclusive=True, unit="s")

    def shank_limits(self, rest_length: float) -> tuple[float, float]:
        """Shank (min, max) length of a leg of rest length ``rest_length`` [m]."""
        if self.shank_range is not None:
            return self.shank_range
        return 0.25 * rest_length, 2.0 * rest_length
