"""Robot catalog: the three models of the paper with documented defaults (SI units).

The paper gives almost none of these numbers (docs/errata.md E9). Our choices:

* Torso: a uniform bar of length L has i_b = m_b L^2 / 12. The monoped and hopper use
  m_b = 3 kg, L ~ 0.35 m (i_b = 0.03 kg m^2, kappa = 0.01 m^2); the biped is Minitaur-like
  (Sec. V: 6 kg; body ~ 0.4 m long, i_b = 0.08 kg m^2, hips at +-0.2 m).
* Legs: RP kinematics (20), nominal length 0.3 m (monoped, hopper) and 0.2 m (biped).
* Hopper spring k = 2000 N/m: sqrt(k / m_b) = 26 rad/s, a 0.12 s SLIP stance half period.
* Friction mu = 1.0 (rubber toe on a dry floor), gravity 9.81 m/s^2.
* Monoped hip offset d = (0.1, 0) m: far enough from the CoM that Prop. 1 needs the shank.
* Actuator limits (:mod:`plants.actuators`), the class of actuator a robot of this size
  carries: a Mini-Cheetah-class proprioceptive actuator (about 17 N m peak, 40 rad/s no
  load). Hip torque 12 N m (monoped, hopper) and 10 N m (biped, lighter Minitaur-like hips):
  about 70 % of that peak, kept for repeated leaps. Shank force 150 N: that knee torque through
  the ~0.11 m moment arm of a two-link leg near mid-extension (5 body weights on the monoped,
  2.5 per leg on the biped). A trajectory optimization on the Assumption-1 model finds the
  paper's monoped leap feasible with about 90 N and 9 N m, so these limits bind a controller
  that wastes effort, not the task. The torque-speed line is off (``no_load_speed = inf``);
  pass finite values to study it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from common.errors import ParameterError, check_array
from plants.kinematics import LegKinematics, RPLeg
from plants.model import FloatingTorsoModel, Leg

__all__ = ["STANDARD_GRAVITY", "offset_hip_monoped", "raibert_hopper", "sagittal_biped"]

#: g of every catalog robot [m/s^2].
STANDARD_GRAVITY = 9.81


def _legs(
    hip_offsets: Sequence[Sequence[float]],
    actuated: tuple[bool, bool],
    leg_stiffness: float,
    leg_rest_length: float,
    joint_damping: Sequence[float],
    kinematics: LegKinematics | None,
    expected: int | None,
    effort_limit: Sequence[float],
    no_load_speed: Sequence[float],
) -> tuple[Leg, ...]:
    offsets = check_array("hip_offsets", hip_offsets, (-1, 2))
    if expected is not None and len(offsets) != expected:
        raise ParameterError(
            f"hip_offsets has {len(offsets)} entries; allowed: exactly {expected} (one per leg)"
        )
    kin = kinematics if kinematics is not None else RPLeg()
    return tuple(
        Leg(
            kinematics=kin,
            hip_offset=(float(d[0]), float(d[1])),
            actuated=actuated,
            stiffness=leg_stiffness,
            rest_length=leg_rest_length,
            damping=tuple(joint_damping),  # type: ignore[arg-type]
            effort_limit=tuple(effort_limit),  # type: ignore[arg-type]
            no_load_speed=tuple(no_load_speed),  # type: ignore[arg-type]
        )
        for d in offsets
    )


def raibert_hopper(
    *,
    mass: float = 3.0,
    inertia: float = 0.03,
    hip_offsets: Sequence[Sequence[float]] = ((0.0, 0.0),),
    leg_stiffness: float = 2000.0,
    leg_rest_length: float = 0.3,
    gravity: float = STANDARD_GRAVITY,
    friction: float = 1.0,
    joint_damping: Sequence[float] = (0.0, 0.0),
    kinematics: LegKinematics | None = None,
    effort_limit: Sequence[float] = (math.inf, 12.0),
    no_load_speed: Sequence[float] = (math.inf, math.inf),
) -> FloatingTorsoModel:
    """Raibert's planar hopper (Sec. IV-A, Remark 4): one RP leg at the CoM, hip-only actuation.

    The shank is a passive radial spring (24); the single actuator is the hip torque [N m].

    Parameters
    ----------
    mass : float
        Torso mass m_b [kg].
    inertia : float
        Torso inertia i_b [kg m^2].
    hip_offsets : sequence of (x, z)
        Body-frame hip positions d_j [m]; one entry (the paper's hopper has d = 0).
    leg_stiffness : float
        Radial spring stiffness k [N/m] of (24).
    leg_rest_length : float
        Spring rest length rho_0 [m] of (24).
    gravity : float
        g [m/s^2].
    friction : float
        Coulomb coefficient mu [-].
    joint_damping : (float, float)
        Viscous damping of the shank [N s/m] and hip [N m s/rad].
    kinematics : LegKinematics, optional
        Leg kinematics; the RP leg (20) by default.
    effort_limit : (float, float)
        Peak shank force [N] and hip torque [N m] of each leg (module docstring).
    no_load_speed : (float, float)
        No-load speeds of the shank [m/s] and hip [rad/s] torque-speed lines (inf: flat).
        The hopper's shank is passive, so only the hip limit acts.
    """
    legs = _legs(
        hip_offsets,
        (False, True),
        leg_stiffness,
        leg_rest_length,
        joint_damping,
        kinematics,
        1,
        effort_limit,
        no_load_speed,
    )
    return FloatingTorsoModel(mass, inertia, legs, gravity, friction, name="raibert_hopper")


def offset_hip_monoped(
    *,
    mass: float = 3.0,
    inertia: float = 0.03,
    hip_offsets: Sequence[Sequence[float]] = ((0.1, 0.0),),
    leg_stiffness: float = 0.0,
    leg_rest_length: float = 0.3,
    gravity: float = STANDARD_GRAVITY,
    friction: float = 1.0,
    joint_damping: Sequence[float] = (0.0, 0.0),
    kinematics: LegKinematics | None = None,
    actuated: tuple[bool, bool] = (True, True),
    effort_limit: Sequence[float] = (150.0, 12.0),
    no_load_speed: Sequence[float] = (math.inf, math.inf),
) -> FloatingTorsoModel:
    """Offset-hip monoped (Sec. IV-B): one RP leg at hip offset d != 0, shank and hip actuated.

    Parameters are those of :func:`raibert_hopper` (``leg_stiffness`` defaults to 0: a rigid,
    force-controlled shank; ``leg_rest_length`` is the nominal extension), plus
    ``actuated`` = (shank, hip) flags; ``(False, True)`` gives the hip-only variant for which
    Prop. 1 fails, and the actuator limits ``effort_limit`` / ``no_load_speed`` (see
    :func:`raibert_hopper`; defaults 150 N and 12 N m, module docstring).
    """
    legs = _legs(
        hip_offsets,
        actuated,
        leg_stiffness,
        leg_rest_length,
        joint_damping,
        kinematics,
        1,
        effort_limit,
        no_load_speed,
    )
    return FloatingTorsoModel(mass, inertia, legs, gravity, friction, name="offset_hip_monoped")


def sagittal_biped(
    *,
    mass: float = 6.0,
    inertia: float = 0.08,
    hip_offsets: Sequence[Sequence[float]] = ((0.2, 0.0), (-0.2, 0.0)),
    leg_stiffness: float = 0.0,
    leg_rest_length: float = 0.2,
    gravity: float = STANDARD_GRAVITY,
    friction: float = 1.0,
    joint_damping: Sequence[float] = (0.0, 0.0),
    kinematics: LegKinematics | None = None,
    effort_limit: Sequence[float] = (150.0, 10.0),
    no_load_speed: Sequence[float] = (math.inf, math.inf),
) -> FloatingTorsoModel:
    """Minitaur-like sagittal biped (Sec. V-B): front and back RP legs, four actuators (B = I).

    Parameters are those of :func:`raibert_hopper`; ``hip_offsets`` has two entries
    (front, back) [m]; the actuator limits (defaults 150 N and 10 N m per leg) apply to
    both legs.
    """
    legs = _legs(
        hip_offsets,
        (True, True),
        leg_stiffness,
        leg_rest_length,
        joint_damping,
        kinematics,
        2,
        effort_limit,
        no_load_speed,
    )
    return FloatingTorsoModel(mass, inertia, legs, gravity, friction, name="sagittal_biped")
