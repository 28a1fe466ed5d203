"""The MJCF of a :class:`~plants.model.FloatingTorsoModel` with the options of the MuJoCo plant.

Kinematic tree (names are those of the generated model)::

    world ── ground (plane), footholds (boxes)
    └── torso            joints root_x (slide x), root_z (slide z), root_pitch (hinge -y)
        └── leg{j}       joints leg{j}_hip (hinge +y at the hip), leg{j}_shank (slide along
                         the leg); geom toe{j} (sphere), the only geoms that touch anything

* The planar constraint is exact: the torso has exactly the three generalized coordinates
  (p_x, p_z, phi) = (root_x, root_z, root_pitch) and every joint axis is along y or in the
  x-z plane, so nothing can leave the plane (no drift to stabilize). ``root_pitch`` turns
  about -y, so phi is counter-clockwise in the (x, z) plane as in :mod:`plants.model`.
* RP leg (20), g = theta_1 (-sin theta_2, -cos theta_2): ``leg{j}_hip`` turns about +y
  (positive theta_2 swings the toe towards -x, as (20) does) at the hip offset d_j;
  ``leg{j}_shank`` slides along the leg with ``ref`` = rho_0, so its qpos *is* theta_1 (the
  hip-to-toe distance) and the toe sphere's centre is the toe of (1).
* Masses: the torso's (m_b, i_b about y; the out-of-plane inertias, irrelevant under the
  planar joints, equal i_b); each leg's from :func:`leg_inertia` (foot sphere + shank
  cylinder, :class:`~plants.mujoco.MujocoOptions`). Every geom other than the toes is
  visual only.
* Passive forces of the catalog legs: the radial spring k_j (|g| - rho_0)^2 / 2 of (24) is
  the shank joint's ``stiffness`` with ``springref`` = rho_0 (|g| = theta_1 for an RP leg);
  the viscous joint damping C_j is each joint's ``damping``.
* Actuators: one ``motor`` (gear 1) per actuated joint, in the order of the model's tau, with
  ``ctrlrange`` +-effort_limit when finite (the plant also applies the torque-speed line
  before it sets ``ctrl``, :mod:`plants.actuators`).
* Contact: Coulomb friction mu = ``model.friction`` on an *elliptic* cone (condim 3; in the
  plane its section is exactly |f_x| <= mu f_z whatever the contact frame's orientation;
  frictionless condim 1 for mu = 0), softness ``solref`` = (tau, zeta) with
  ``solimp`` = :data:`~plants.mujoco.options.SOLIMP`; joint limits use the same. The ground
  plane lies ``toe_radius`` below ``ground_height``, so a toe touches down when its centre
  reaches the ground height, as the exact plant's point toe does.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import NamedTuple

from common.errors import ParameterError
from plants.kinematics import RPLeg
from plants.model import FloatingTorsoModel, Leg
from plants.mujoco.options import IMPRATIO, SOLIMP, MujocoOptions

__all__ = ["FOOTHOLD_HALF_WIDTH", "LegInertia", "build_mjcf", "leg_inertia"]

#: Half-width along x of the box put under a stance toe that starts above the ground [m].
FOOTHOLD_HALF_WIDTH = 0.05


class LegInertia(NamedTuple):
    """Rigid-body data of one leg (foot sphere + shank cylinder, both sliding with the shank).

    Attributes
    ----------
    mass : float
        Leg mass [kg].
    com : float
        Distance of the leg's centre of mass from the toe towards the hip [m].
    transverse : float
        Inertia about an axis through the centre of mass normal to the leg [kg m^2].
    axial : float
        Inertia about the leg's axis [kg m^2] (irrelevant in the plane; MuJoCo needs it > 0).
    about_hip : float
        Inertia about the hip axis with the shank at rho_0 [kg m^2] (the hip servo's I).
    """

    mass: float
    com: float
    transverse: float
    axial: float
    about_hip: float


def leg_inertia(options: MujocoOptions, rest_length: float) -> LegInertia:
    """Mass properties of a leg of rest length rho_0 = ``rest_length`` [m].

    The foot is a solid sphere of mass f m_l and radius r at the toe; the shank a solid
    cylinder of mass (1 - f) m_l, radius r and length rho_0 from the toe towards the hip
    (f = ``toe_mass_fraction``, m_l = ``leg_mass``, r = ``toe_radius``).
    """
    m, f, r, length = options.leg_mass, options.toe_mass_fraction, options.toe_radius, rest_length
    m_foot, m_shank = f * m, (1.0 - f) * m
    com = m_shank * 0.5 * length / m
    transverse = m_foot * (0.4 * r * r + com * com) + m_shank * (
        (3.0 * r * r + length * length) / 12.0 + (0.5 * length - com) ** 2
    )
    axial = m_foot * 0.4 * r * r + m_shank * 0.5 * r * r
    return LegInertia(m, com, transverse, axial, transverse + m * (length - com) ** 2)


def _num(*values: float) -> str:
    """Numbers as MJCF text, exactly (repr round-trips a float)."""
    return " ".join(repr(float(v)) for v in values)


def _check_legs(model: FloatingTorsoModel) -> None:
    for j, leg in enumerate(model.legs):
        if not isinstance(leg.kinematics, RPLeg):
            raise ParameterError(
                f"leg {j} has kinematics {leg.kinematics!r}; the MuJoCo plant builds RP legs "
                "(20) only; allowed: plants.RPLeg()"
            )


def _contact_defaults(parent: ET.Element, model: FloatingTorsoModel, opt: MujocoOptions) -> None:
    solref = _num(opt.contact_time_constant, opt.contact_damping_ratio)
    default = ET.SubElement(parent, "default")
    ET.SubElement(
        default,
        "geom",
        condim="3" if model.friction > 0 else "1",
        friction=_num(model.friction, 0.0, 0.0),
        solref=solref,
        solimp=_num(*SOLIMP),
        contype="0",
        conaffinity="0",
        group="1",
    )
    ET.SubElement(default, "joint", solreflimit=solref, solimplimit=_num(*SOLIMP))


def _leg(torso: ET.Element, actuators: ET.Element, j: int, leg: Leg, opt: MujocoOptions) -> None:
    rho0 = leg.rest_length
    dx, dz = leg.hip_offset
    body = ET.SubElement(torso, "body", name=f"leg{j}", pos=_num(dx, 0.0, dz - rho0))
    ET.SubElement(
        body,
        "joint",
        name=f"leg{j}_hip",
        type="hinge",
        axis="0 1 0",
        pos=_num(0.0, 0.0, rho0),
        limited="true",
        range=_num(*opt.hip_range),
        damping=_num(leg.damping[1]),
    )
    ET.SubElement(
        body,
        "joint",
        name=f"leg{j}_shank",
        type="slide",
        axis="0 0 -1",
        ref=_num(rho0),
        limited="true",
        range=_num(*opt.shank_limits(rho0)),
        stiffness=_num(leg.stiffness),
        springref=_num(rho0),
        damping=_num(leg.damping[0]),
    )
    inertia = leg_inertia(opt, rho0)
    ET.SubElement(
        body,
        "inertial",
        pos=_num(0.0, 0.0, inertia.com),
        mass=_num(inertia.mass),
        diaginertia=_num(inertia.transverse, inertia.transverse, inertia.axial),
    )
    r = opt.toe_radius
    ET.SubElement(
        body, "geom", name=f"toe{j}", type="sphere", size=_num(r), contype="1", conaffinity="2"
    )
    ET.SubElement(
        body,
        "geom",
        name=f"shank{j}",
        type="capsule",
        fromto=_num(0, 0, 0, 0, 0, rho0),
        size=_num(r),
    )
    for q, name in enumerate(("shank", "hip")):
        if not leg.actuated[q]:
            continue
        limit = leg.effort_limit[q]
        bounded = math.isfinite(limit)
        motor = {"name": f"leg{j}_{name}", "joint": f"leg{j}_{name}", "gear": "1"}
        motor["ctrllimited"] = "true" if bounded else "false"
        if bounded:
            motor["ctrlrange"] = _num(-limit, limit)
        ET.SubElement(actuators, "motor", motor)


def build_mjcf(
    model: FloatingTorsoModel,
    options: MujocoOptions,
    *,
    ground_height: float = 0.0,
    footholds: Sequence[tuple[float, float]] = (),
) -> str:
    """The MJCF (XML text) of ``model`` on flat ground, per the module docstring.

    Parameters
    ----------
    model : FloatingTorsoModel
        The plant; RP legs only.
    options : MujocoOptions
        Leg mass, contact, limits and time step.
    ground_height : float
        Height of the ground [m] (where a toe centre touches down).
    footholds : sequence of (x, z)
        Raised toe supports [m]: a box of half-width :data:`FOOTHOLD_HALF_WIDTH` whose top is
        where a toe centred at (x, z) touches it (uneven footing), z >= ``ground_height``.

    Raises
    ------
    ParameterError
        For legs other than RP legs, or a foothold below the ground.
    """
    _check_legs(model)
    r = options.toe_radius
    root = ET.Element("mujoco", model=model.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(
        root,
        "option",
        timestep=_num(options.timestep),
        gravity=_num(0.0, 0.0, -model.gravity),
        integrator="implicitfast",
        cone="elliptic",
        impratio=_num(IMPRATIO),
    )
    _contact_defaults(root, model, options)
    world = ET.SubElement(root, "worldbody")
    terrain: dict[str, str] = {"contype": "2", "conaffinity": "1", "group": "0"}
    ET.SubElement(
        world,
        "geom",
        {"name": "ground", "type": "plane", "pos": _num(0.0, 0.0, ground_height - r)},
        size="0 0 1",
        **terrain,
    )
    for i, (x, z) in enumerate(footholds):
        if not z >= ground_height:
            raise ParameterError(
                f"foothold {i} at z = {z:g} m is below the ground; allowed: >= {ground_height:g} m"
            )
        half = 0.5 * (z - ground_height) + 1e-3  # 1 mm into the ground plane
        ET.SubElement(
            world,
            "geom",
            {"name": f"foothold{i}", "type": "box", "pos": _num(x, 0.0, z - r - half)},
            size=_num(FOOTHOLD_HALF_WIDTH, 0.5, half),
            **terrain,
        )
    torso = ET.SubElement(world, "body", name="torso", pos="0 0 0")
    for name, kind, axis in (
        ("root_x", "slide", "1 0 0"),
        ("root_z", "slide", "0 0 1"),
        ("root_pitch", "hinge", "0 -1 0"),
    ):
        ET.SubElement(torso, "joint", name=name, type=kind, axis=axis, limited="false")
    ib = model.inertia
    ET.SubElement(
        torso, "inertial", pos="0 0 0", mass=_num(model.mass), diaginertia=_num(ib, ib, ib)
    )
    half_length = math.sqrt(3.0 * model.kappa)  # a uniform bar with the torso's i_b / m_b
    ET.SubElement(torso, "geom", name="torso", type="box", size=_num(half_length, 0.02, 0.02))
    actuators = ET.Element("actuator")
    for j, leg in enumerate(model.legs):
        _leg(torso, actuators, j, leg, options)
    root.append(actuators)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
