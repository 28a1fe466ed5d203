"""What the MuJoCo plant adds to the robot: every departure from Assumption 1 as a parameter.

The exact plant (:mod:`plants.simulator`) has massless legs and rigid, pinned contacts. The
MuJoCo plant gives each leg a mass, makes the contact a stiff but soft spring-damper with
Coulomb friction, bounds the joints, integrates with a fixed time step, and has to *move* a
leg in flight (a joint servo) instead of placing it. :class:`MujocoOptions` holds those
choices, each in physical units with the reason for its default.

Contact softness in MuJoCo's terms
----------------------------------
MuJoCo's contact is a soft constraint: the penetration r follows the reference dynamics
r'' + b r' + k r = 0, b = 2 / (d tau), k = 1 / (d^2 tau^2 zeta^2) (``solref`` = (tau, zeta),
d the impedance of ``solimp``): a damped oscillator of natural frequency 1 / (tau zeta)
[rad/s] and damping ratio zeta, acting on the toe's own effective mass m_eff. Under a steady
load F the toe sinks by about (1 - d) d tau^2 zeta^2 F / m_eff, so the contact's stiffness in
N/m grows with the leg's mass. Measured at the defaults (tau = 2 ms, zeta = 1): the hopper's
112 N stance peak sinks a 1 %-of-m_b leg by 0.6 mm (K_c ~ 2e5 N/m) and a 10 % leg by 0.04 mm.
The rigid contact of the exact plant is tau -> 0.

Two limits of MuJoCo's contact set the defaults. It constrains the contact point's
acceleration J qdd and neglects Jdot qd, so a toe whose leg pivots fast drifts out of the
ground by about omega^2 L tau^2: with a hard impedance (d = 0.99) a loaded toe of the
monoped leap lost contact for single steps while the body pitched at ~10 rad/s, hence
MuJoCo's own, softer impedance (:data:`SOLIMP`) and ``liftoff_dwell``. And a stiffer
contact (tau <= 1 ms) makes a heavy foot that lands skidding bounce off the ground (the
monoped leap with 5 % legs), hence tau = 2 ms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from common.errors import ParameterError, check_range

__all__ = ["IMPRATIO", "SOLIMP", "MujocoOptions"]

#: MuJoCo ``solimp`` of every contact and joint limit: (d_min, d_max, width [m], midpoint,
#: power), MuJoCo's default: the impedance d rises from 0.9 at the surface to 0.95 at 1 mm of
#: penetration (the contact resists that share of what a hard constraint would in a step).
#: Softer near the surface than a constant 0.99, it keeps a loaded, pivoting toe in contact
#: (module docstring) at the price of a deeper sink.
SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)

#: MuJoCo ``impratio`` (friction-to-normal impedance ratio of the elliptic cone): 10 makes the
#: sticking toe creep ~2x less than 1 does (measured with d = 0.99: 0.7 mm/s against 1.5 mm/s
#: under a 5 N tangential load), far below :attr:`MujocoOptions.slip_speed`.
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
        the default ``timestep``; MuJoCo's own default, 20 ms, sinks a toe ~100x deeper.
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
        Sliding speed of the contact point [m/s], > 0, above which a loaded stance toe whose
        force is on the friction cone (MuJoCo's ``CONE`` state) and whose sliding speed is
        still growing has slipped. Default 0.1 m/s: twice what a toe whose force rides the
        cone's boundary all stance reaches (4-6 cm/s in the MPC's monoped leap, light to
        heavy legs, which then leaves within 2 cm/s of the exact plant's velocity); a force
        the cone cannot hold accelerates the toe past it within a few ms (the decoupled
        backend's leap: 5 ms after the exact plant's slip). A touchdown skid that friction
        is stopping (speed falling) is not a slip.
    liftoff_dwell : float
        How long a stance toe must carry no load before it has lifted off [s], >= 0; the
        event is dated at the first unloaded step. Default 0.5 ms (5 steps): a loaded toe
        that MuJoCo's contact drops for a step or two (module docstring) is not a flight
        phase; a real liftoff stays unloaded.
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
    slip_speed: float = 0.1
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
