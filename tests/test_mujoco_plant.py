"""Cross-checks of the MuJoCo plant (``plants.mujoco``) against the exact hybrid simulator.

With light legs (m_l = 1 % of m_b) and the default stiff contact the two plants model the
same robot, so they must agree to what the MuJoCo plant adds, each term bounded where it is
used:

* leg mass: an O(m_l / m_b) share of the motion (the leg's momentum, or the inertia
  I_l of the shank about the toe against the torso's i_b);
* contact compliance: the toe sinks by s (measured from the logged toes, s = F / K_c with
  K_c the contact's effective stiffness), which shifts the body by s and slows a spring
  stance of stiffness k by k / (2 K_c) of its frequency;
* integration: MuJoCo's semi-implicit Euler at dt = 0.1 ms (ballistic drift g t dt / 2,
  oscillator phase error O(omega dt));
* events are located to one MuJoCo step.

Every test skips itself when ``mujoco`` is not installed (``pytest.importorskip``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import plants
from plants import Actuation, ParameterError, SimulationOptions
from plants.mujoco import MujocoOptions, build_mjcf, leg_inertia, simulate_mujoco

G = 9.81
DT = MujocoOptions().timestep  # [s]
UNILATERAL = SimulationOptions(contact_model="unilateral")


def mujoco_module():
    return pytest.importorskip("mujoco")


def light(model, **kw) -> MujocoOptions:
    """Legs of 1 % of the body mass, default (stiff) contact."""
    return MujocoOptions(leg_mass=0.01 * model.mass, **kw)


def const(tau):
    tau = np.asarray(tau, dtype=float)
    return lambda state: Actuation(tau=tau)


def opts(t_final, **kw) -> SimulationOptions:
    return SimulationOptions(t_final=t_final, contact_model="unilateral", **kw)


def sink(traj) -> float:
    """Deepest a stance toe went into the ground [m] (the contact's compliance)."""
    return float(max(0.0, -traj.toes[traj.contact][:, 1].min()))


# ---------------------------------------------------------------------- (a) flight
def test_flight_without_spin_is_ballistic_to_the_euler_drift():
    """Hopper in flight, no spin, legs held at rest: everything translates together, so the
    torso's x and phi are exact and z follows semi-implicit Euler's ballistic,
    z_n = z_0 + v t - g t^2 / 2 - g t dt / 2 (velocity updated first), to round-off."""
    mujoco_module()
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.1, 2.0, 0.05], [0.7, 1.5, 0.0])
    exact = plants.simulate(model, state, plants.hold_pose(model), opts(0.3))
    mj = simulate_mujoco(model, state, plants.hold_pose(model), opts(0.3), light(model))
    assert mj.events == [] and mj.termination == "t_final"
    t = mj.t
    np.testing.assert_allclose(mj.x[:, 0], exact.x[:, 0], atol=1e-12)
    np.testing.assert_allclose(mj.x[:, 2], exact.x[:, 2], atol=1e-12)
    np.testing.assert_allclose(mj.x[:, 1], exact.x[:, 1] - 0.5 * G * t * DT, atol=1e-10)
    np.testing.assert_allclose(mj.xdot, exact.xdot, atol=1e-10)


def test_spinning_flight_keeps_the_robot_com_ballistic():
    """Spinning at 3 rad/s with a point foot (toe_mass_fraction 1, so the leg's CoM is the
    logged toe a): the robot's CoM c = (m_b p + m_l a) / (m_b + m_l) moves on the parabola
    of its initial velocity (internal forces cancel; the Euler drift g t dt / 2 as above),
    while the torso differs from the exact (massless-leg) plant by at most
    2 m_l / (m_b + m_l) |a - p| (the foot's offset from the torso turns with the body)."""
    mujoco_module()
    model = plants.raibert_hopper()
    x0, v0 = np.array([0.0, 2.0, 0.0]), np.array([0.5, 1.0, 3.0])
    state = plants.initial_state(model, x0, v0)
    o = light(model, toe_mass_fraction=1.0)
    exact = plants.simulate(model, state, plants.hold_pose(model), opts(0.3))
    mj = simulate_mujoco(model, state, plants.hold_pose(model), opts(0.3), o)
    mb, ml = model.mass, o.leg_mass
    arm = mj.toes[0, 0] - x0[:2]
    v_toe = v0[:2] + v0[2] * np.array([-arm[1], arm[0]])  # pdot + phidot J (a - p)
    c0 = (mb * x0[:2] + ml * mj.toes[0, 0]) / (mb + ml)
    vc = (mb * v0[:2] + ml * v_toe) / (mb + ml)
    t = mj.t[:, None]
    parabola = c0 + vc * t - 0.5 * np.array([0.0, G]) * t * (t + DT)
    com = (mb * mj.x[:, :2] + ml * mj.toes[:, 0]) / (mb + ml)
    np.testing.assert_allclose(com, parabola, atol=1e-6)
    bound = 2 * ml / (mb + ml) * np.hypot(*arm)
    drift = 0.5 * G * t * DT * np.array([0.0, 1.0])
    err = np.abs(mj.x[:, :2] - (exact.x[:, :2] - drift))
    assert err.max() <= bound, (err.max(), bound)


# ---------------------------------------------------------------------- (b) stance replays
def test_hopper_bounce_agrees_within_the_contact_lag():
    """Passive hopper in stance at its rest length moving down at 1 m/s (the exact plant's
    ``test_vertical_bounce_liftoff_time_and_velocity``), unloaded legs of 1 %. The foot
    rests on the ground all stance and the vertical leg only slides, so its mass moves
    nothing; what differs is the soft contact, which sinks the toe by s and lags the rigid
    contact's force by its time constant tau = 2 ms. So, over the stance:
    |dz| <= s + v_max tau, |dvz| <= (F_max / m_b) tau, and the liftoff velocity within
    2 k / K_c + omega dt of v0 (K_c = F_max / s the contact's secant stiffness: the series
    compliance detunes the spring by k / (2 K_c); Euler's energy error is O(omega dt)).
    Measured: |dz| 1.1 mm, |dvz| 1.6 cm/s, liftoff velocity 3 mm/s low."""
    mujoco_module()
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.3, 0.0], [0.0, -1.0, 0.0], toes=[[0.0, 0.0]])
    exact = plants.simulate(model, state, plants.hold_pose(model), opts(0.3))
    o = light(model)
    mj = simulate_mujoco(model, state, plants.hold_pose(model), opts(0.3), o)
    assert [e.name for e in mj.events] == ["liftoff"]
    n = min(len(exact), len(mj))
    both = exact.contact[:n, 0] & mj.contact[:n, 0]
    s, tau = sink(mj), o.contact_time_constant
    f_max = mj.toe_forces[:, 0, 1].max()
    v_max = np.abs(exact.xdot[:, 1]).max()
    assert np.abs(mj.x[:n, 1] - exact.x[:n, 1])[both].max() <= s + v_max * tau
    assert np.abs(mj.xdot[:n, 1] - exact.xdot[:n, 1])[both].max() <= f_max / model.mass * tau
    k = model.legs[0].stiffness
    omega = math.sqrt(k / model.mass)
    v_lo = mj.events[0].xdot[1]
    assert abs(v_lo - exact.events[0].xdot[1]) <= (2 * k * s / f_max + omega * DT) * 1.0


def _pushed_monoped():
    """Offset-hip monoped standing on its toe with efforts making the ground push (5, 40) N:
    it rises and pitches up (0.096 rad in 0.1 s), no event."""
    model = plants.offset_hip_monoped()
    x0, toes = np.array([0.02, 0.28, 0.1]), np.array([[0.0, 0.0]])
    tau = model.actuator_efforts(x0, toes, [[5.0, 40.0]])
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    return model, state, const(tau)


def test_monoped_push_agrees_to_the_leg_inertia_and_the_toe_drift():
    """Constant efforts, 0.1 s of stance, legs of 1 % (foot and shank halves). Bounds on the
    final state: the leg's turning inertia about its toe, I_l, and its mass m_l take
    (I_l / i_b + m_l / m_b) of the motion; the soft contact moves the toe by delta (the
    logged toe drift: creep, rolling and sink), which changes the force's moment by
    |F| delta: phi by |F| delta T^2 / (2 i_b), the CoM by delta. Measured: 6e-5 rad,
    1.4e-5 m; the bounds are 4.6e-3 rad, 5.3e-4 m."""
    mujoco_module()
    model, state, ctrl = _pushed_monoped()
    o = light(model)
    exact = plants.simulate(model, state, ctrl, opts(0.1))
    mj = simulate_mujoco(model, state, ctrl, opts(0.1), o)
    assert exact.events == [] and mj.events == []
    inertia = leg_inertia(o, model.legs[0].rest_length)
    i_l = inertia.transverse + inertia.mass * inertia.com**2
    share = i_l / model.inertia + o.leg_mass / model.mass
    moved = np.abs(exact.final_state.x - state.x)
    delta = np.abs(mj.toes[:, 0] - state.toes[0]).max()
    force = np.hypot(*mj.toe_forces[:, 0].T).max()
    err = np.abs(mj.final_state.x - exact.final_state.x)
    assert err[2] <= share * moved[2] + force * delta * 0.1**2 / (2 * model.inertia)
    assert np.all(err[:2] <= share * moved[:2] + delta)
    # the ground's force after the contact has settled (its first steps carry ~d = 90 % of
    # the load: MuJoCo's impedance): within |F| (share + 1 %)
    settled = mj.t >= 10 * o.contact_time_constant
    gap = np.abs(mj.toe_forces[settled, 0] - exact.toe_forces[settled, 0])
    assert gap.max() <= force * (share + 0.01), gap.max()


# ---------------------------------------------------------------------- (c) events
def test_touchdown_and_liftoff_times_agree_within_a_few_steps():
    """Hopper dropped from 0.4 m onto stiff contact (tau = 0.5 ms). Touchdown is the first
    MuJoCo step whose contact carries load, so it is in [t*, t* + 2 dt] of the exact
    touchdown t*; the soft contact's force lags the rigid one by O(tau), so liftoff is
    within tau + 2 dt (measured: 0.2 and 2.3 steps)."""
    mujoco_module()
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.4, 0.0], [0.0, 0.0, 0.0])
    o = light(model, contact_time_constant=5e-4)
    exact = plants.simulate(model, state, plants.hold_pose(model), opts(0.4))
    mj = simulate_mujoco(model, state, plants.hold_pose(model), opts(0.4), o)
    assert (
        [e.name for e in mj.events]
        == [e.name for e in exact.events]
        == [
            "touchdown",
            "liftoff",
        ]
    )
    (td, lo), (td_x, lo_x) = mj.events, exact.events
    assert 0.0 <= td.t - td_x.t <= 2 * DT
    assert abs(lo.t - lo_x.t) <= o.contact_time_constant + 2 * DT
    assert td.cause == "toe contact force appeared" and lo.cause == "toe contact force vanished"


# ---------------------------------------------------------------------- (d) heavier legs
def _flight_com_velocity(model, o, traj, t_event):
    """Vertical velocity at ``t_event`` of the robot's CoM over the flight after it (point
    foot: the leg's CoM is the logged toe), from a fit of z + g t^2 / 2 = a + b t."""
    after = (traj.t > t_event) & ~traj.contact[:, 0]
    mb, ml = model.mass, o.leg_mass
    z = (mb * traj.x[after, 1] + ml * traj.toes[after, 0, 1]) / (mb + ml)
    t = traj.t[after] - t_event
    slope, _ = np.polyfit(t, z + 0.5 * G * t * t, 1)
    return slope


def test_heavier_feet_cost_the_bounce_their_momentum():
    """Hopper dropped onto its spring with a point foot of 1, 10 and 20 % of m_b.
    Prediction: (i) at touchdown the foot stops but the torso does not notice (the spring is
    at its rest length, nothing couples them), so the torso lands at the exact velocity;
    (ii) the foot leaves the ground at rest, so after liftoff the robot's CoM rises at
    m_b / (m_b + m_l) of the exact liftoff velocity: the deficit m_l / (m_b + m_l) = 1 %,
    9.1 %, 16.7 % grows with the leg mass. Asserted to the next order, (m_l / m_b)^2 + 0.2 %
    (a heavy foot bounces at touchdown and swings on the spring in stance, trading energy
    with the torso; measured: 0.01 %, 0.5 %, 1.2 % beyond the prediction)."""
    mujoco_module()
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.4, 0.0], [0.0, 0.0, 0.0])
    exact = plants.simulate(model, state, plants.hold_pose(model), opts(0.35))
    td_x, lo_x = exact.events[:2]
    deficits = []
    for share in (0.01, 0.1, 0.2):
        o = MujocoOptions(leg_mass=share * model.mass, toe_mass_fraction=1.0)
        mj = simulate_mujoco(model, state, plants.hold_pose(model), opts(0.35), o)
        td, lo = mj.events_named("touchdown")[0], mj.events_named("liftoff")[-1]
        assert td.xdot[1] == pytest.approx(td_x.xdot[1], abs=G * 2 * DT)
        v = _flight_com_velocity(model, o, mj, lo.t)
        predicted = model.mass / (model.mass + o.leg_mass)
        assert v / lo_x.xdot[1] == pytest.approx(predicted, abs=share**2 + 0.002)
        deficits.append(1 - v / lo_x.xdot[1])
    assert deficits[0] < deficits[1] < deficits[2]


def test_a_heavier_shank_slows_the_pitch_up():
    """The pushed monoped of the stance replay with the leg's mass half in the shank, at 10,
    20 and 30 % of m_b. Prediction: the exact plant's massless leg turns for free; a massive
    shank turning about its toe needs a hip torque that the torso feels as the opposite
    moment, so the torso pitches up less than on the exact plant, the deficit growing in
    proportion to the shank's inertia (the increments between 10, 20 and 30 % agree within
    20 %); the point-foot contact's own error (3e-4 rad) does not scale with mass."""
    mujoco_module()
    model, state, ctrl = _pushed_monoped()
    exact = plants.simulate(model, state, ctrl, opts(0.1))
    diffs = []
    for share in (0.1, 0.2, 0.3):
        o = MujocoOptions(leg_mass=share * model.mass)
        mj = simulate_mujoco(model, state, ctrl, opts(0.1), o)
        diffs.append(mj.final_state.x[2] - exact.final_state.x[2])
    assert diffs[0] < 0 and diffs[1] < diffs[0] and diffs[2] < diffs[1]
    steps = np.diff(diffs)
    assert steps[1] == pytest.approx(steps[0], rel=0.2)


# ---------------------------------------------------------------------- (e) the MJCF
def _attrs(root, path, name):
    return next(e.attrib for e in root.iter(path) if e.get("name") == name)


def _floats(text):
    return [float(v) for v in text.split()]


def test_mjcf_reflects_the_model_parameters():
    """The monoped's MJCF as text: torso mass and inertia, the planar root joints, the RP
    leg (hinge about +y at the hip, slide with ref = rho_0), the leg's mass properties, the
    friction, the joint limits and the motors' ranges from the effort limits."""
    model = plants.offset_hip_monoped(friction=0.7)
    o = MujocoOptions(leg_mass=0.2, toe_mass_fraction=0.25, toe_radius=0.004)
    root = ET.fromstring(build_mjcf(model, o))
    torso = next(b for b in root.iter("body") if b.get("name") == "torso")
    inertial = torso.find("inertial").attrib
    assert float(inertial["mass"]) == model.mass
    assert _floats(inertial["diaginertia"]) == [model.inertia] * 3
    root_joints = [(j.get("name"), j.get("type"), j.get("axis")) for j in torso.findall("joint")]
    assert root_joints == [
        ("root_x", "slide", "1 0 0"),
        ("root_z", "slide", "0 0 1"),
        ("root_pitch", "hinge", "0 -1 0"),
    ]
    hip = _attrs(root, "joint", "leg0_hip")
    shank = _attrs(root, "joint", "leg0_shank")
    assert (hip["type"], hip["axis"], _floats(hip["pos"])) == ("hinge", "0 1 0", [0, 0, 0.3])
    assert _floats(hip["range"]) == list(o.hip_range)
    assert (shank["type"], float(shank["ref"])) == ("slide", 0.3)
    assert _floats(shank["range"]) == [0.25 * 0.3, 2.0 * 0.3]
    leg = next(b for b in root.iter("body") if b.get("name") == "leg0")
    assert _floats(leg.get("pos")) == [0.1, 0.0, -0.3]  # hip offset d, toe at rho_0 below
    li = leg_inertia(o, 0.3)
    assert float(leg.find("inertial").get("mass")) == 0.2
    m_shank = 0.75 * 0.2
    assert li.com == pytest.approx(m_shank * 0.15 / 0.2)
    rod = m_shank * (3 * 0.004**2 + 0.09) / 12 + m_shank * (0.15 - li.com) ** 2
    assert li.transverse == pytest.approx(0.05 * (0.4 * 0.004**2 + li.com**2) + rod)
    default_geom = root.find("default/geom").attrib
    assert _floats(default_geom["friction"])[0] == 0.7 and default_geom["condim"] == "3"
    assert root.find("option").get("cone") == "elliptic"
    motors = {m.get("name"): _floats(m.get("ctrlrange")) for m in root.iter("motor")}
    assert motors == {"leg0_shank": [-150.0, 150.0], "leg0_hip": [-12.0, 12.0]}


def test_mjcf_compiles_to_the_same_robot():
    """MuJoCo compiles the biped's MJCF: masses, inertias, friction, limits, time step and
    springs as given, one motor per actuated joint, and the toe spheres sit where the plant's
    forward kinematics (1) puts the toes for any joint coordinates."""
    mujoco = mujoco_module()
    model = plants.sagittal_biped()
    o = MujocoOptions(leg_mass=0.12)
    m = mujoco.MjModel.from_xml_string(build_mjcf(model, o))
    d = mujoco.MjData(m)
    torso = m.body("torso").id
    assert m.body_mass[torso] == model.mass
    np.testing.assert_allclose(m.body_inertia[torso], [model.inertia] * 3)
    assert m.body_mass[m.body("leg1").id] == pytest.approx(0.12)
    assert m.opt.timestep == o.timestep and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.geom_friction[m.geom("toe0").id][0] == model.friction
    assert m.nu == model.m == 4
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], model.effort_limits)
    np.testing.assert_allclose(m.jnt_range[m.joint("leg1_shank").id], [0.05, 0.4])
    hopper = mujoco.MjModel.from_xml_string(build_mjcf(plants.raibert_hopper(), o))
    assert hopper.nu == 1 and hopper.actuator(0).name == "leg0_hip"
    assert hopper.jnt_stiffness[hopper.joint("leg0_shank").id] == 2000.0
    assert hopper.qpos_spring[hopper.jnt_qposadr[hopper.joint("leg0_shank").id]] == 0.3
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.uniform([-1, 0.2, -1], [1, 1, 1])
        theta = rng.uniform([0.1, -1.0, 0.1, -1.0], [0.35, 1.0, 0.35, 1.0])
        d.qpos[:3] = x
        for j in range(2):
            d.qpos[m.jnt_qposadr[m.joint(f"leg{j}_shank").id]] = theta[2 * j]
            d.qpos[m.jnt_qposadr[m.joint(f"leg{j}_hip").id]] = theta[2 * j + 1]
        mujoco.mj_kinematics(m, d)
        toes = model.toe_positions(x, theta)
        for j in range(2):
            np.testing.assert_allclose(
                d.geom_xpos[m.geom(f"toe{j}").id][[0, 2]], toes[j], atol=1e-12
            )


def test_only_rp_legs_are_built():
    model = plants.offset_hip_monoped(kinematics=plants.TwoLinkLeg(0.15, 0.15))
    with pytest.raises(
        ParameterError, match=r"leg 0 has kinematics TwoLinkLeg.*allowed: plants\.RPLeg"
    ):
        build_mjcf(model, MujocoOptions())


# ---------------------------------------------------------------------- (f) bad options
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"leg_mass": 0.0}, r"leg_mass = 0 kg is out of range; allowed: > 0 kg"),
        (
            {"toe_mass_fraction": 1.5},
            r"toe_mass_fraction = 1\.5 is out of range; allowed: >= 0 and <= 1",
        ),
        (
            {"toe_radius": 0.1},
            r"toe_radius = 0\.1 m is out of range; allowed: > 0 m and <= 0\.05 m",
        ),
        (
            {"timestep": 2e-3},
            r"timestep = 0\.002 s is out of range; allowed: > 0 s and <= 0\.001 s",
        ),
        (
            {"contact_time_constant": 1e-4},
            r"contact_time_constant = 0\.0001 s .*allowed: >= 0\.0002 s",
        ),
        (
            {"contact_damping_ratio": 0.0},
            r"contact_damping_ratio = 0 is out of range; allowed: > 0",
        ),
        (
            {"shank_range": (0.3, 0.1)},
            r"shank_range = \(0\.3, 0\.1\) m .*allowed: finite min < max",
        ),
        ({"shank_range": (0.0, 0.5)}, r"shank_range = \(0, 0\.5\) m .*and min > 0 m"),
        ({"hip_range": (1.0, math.nan)}, r"hip_range = \(1, nan\) rad is out of range"),
        ({"hip_range": 3.0}, r"hip_range = 3\.0; allowed: a pair \(min, max\) \[rad\]"),
        ({"servo_bandwidth": -1.0}, r"servo_bandwidth = -1 rad/s is out of range; allowed: > 0"),
        (
            {"servo_damping_ratio": -0.5},
            r"servo_damping_ratio = -0\.5 is out of range; allowed: >= 0",
        ),
        ({"release_lift": -0.01}, r"release_lift = -0\.01 m is out of range; allowed: >= 0 m"),
        ({"slip_speed": 0.0}, r"slip_speed = 0 m/s is out of range; allowed: > 0 m/s"),
        ({"liftoff_dwell": -1.0}, r"liftoff_dwell = -1 s is out of range; allowed: >= 0 s"),
    ],
)
def test_bad_options_are_refused_naming_field_value_and_range(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        MujocoOptions(**kwargs)


def test_bad_simulations_are_refused():
    """Pinned contact, a time step that does not divide the control period, a stance toe
    below the ground and a start outside the joint limits are refused before simulating."""
    model = plants.offset_hip_monoped()
    state = plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    ctrl = plants.hold_pose(model)
    with pytest.raises(ParameterError, match=r"contact_model = 'pinned' is not available"):
        simulate_mujoco(model, state, ctrl, SimulationOptions(), MujocoOptions())
    with pytest.raises(ParameterError, match=r"timestep = 0\.0003 s does not divide the control"):
        simulate_mujoco(model, state, ctrl, UNILATERAL, MujocoOptions(timestep=3e-4))
    mujoco_module()
    low = plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, -0.01]])
    with pytest.raises(ParameterError, match=r"toes\[0\] z = -0\.01 m is below the ground"):
        simulate_mujoco(model, low, ctrl, UNILATERAL)
    with pytest.raises(ParameterError, match=r"leg 0 shank = 0\.3.* outside the joint range"):
        simulate_mujoco(model, state, ctrl, UNILATERAL, MujocoOptions(shank_range=(0.1, 0.2)))


# ---------------------------------------------------------------------- the loop
def _balanced_monoped():
    """The exact plant's balanced monoped: CoM above the toe, ground force (0, m_b g)."""
    model = plants.offset_hip_monoped()
    x0, toes = np.array([0.0, 0.3, 0.0]), np.array([[0.0, 0.0]])
    tau0 = model.actuator_efforts(x0, toes, [[0.0, model.mass * model.gravity]])
    return model, plants.initial_state(model, x0, np.zeros(3), toes=toes), tau0


def test_a_stance_start_stands_on_its_toe_and_logs_like_the_exact_plant():
    """The balanced monoped holds still: the toe stays where it was put (to the contact's
    sink), the ground carries the weight, and the trajectory has the exact plant's columns,
    one row per control step, with the controller's diagnostics and timing."""
    mujoco_module()
    model, state, tau0 = _balanced_monoped()

    def ctrl(s):
        return Actuation(tau=tau0, diagnostics={"probe": s.t})

    mj = simulate_mujoco(model, state, ctrl, opts(0.05), light(model))
    assert mj.termination == "t_final" and mj.events == [] and len(mj) == 50
    assert mj.final_state.t == pytest.approx(0.05)
    np.testing.assert_allclose(mj.toes[:, 0], [[0.0, 0.0]] * 50, atol=1e-3)
    weight = model.mass * model.gravity
    assert np.abs(mj.toe_forces[10:, 0, 1] - weight).max() <= 0.02 * weight
    assert mj.contact.all() and set(mj.mode) == {"stance"}
    np.testing.assert_allclose(mj.diagnostics["probe"], mj.t)
    assert np.all(mj.diagnostics["controller_time_s"] >= 0)
    columns = "t mode px pz phi vx vz phidot".split()
    assert mj.to_dataframe().columns[:8].tolist() == columns
    assert mj.contact_extremes.min_normal_force[0] > 0.5 * weight


def test_commanded_release_lifts_the_leg_with_the_servo():
    """release at 5 ms with the body moving up: a ``commanded`` liftoff at that instant, the
    servo then shortens the shank by ``release_lift`` and the toe leaves the ground (the
    next touchdown is disarmed until it has); in flight the logged efforts are the servo's."""
    mujoco_module()
    model, state, tau0 = _balanced_monoped()
    state = state._replace(xdot=np.array([0.0, 0.5, 0.0]))
    state = plants.initial_state(model, state.x, state.xdot, toes=state.toes)

    def ctrl(s):
        return Actuation(tau=tau0, release=(s.t > 4.5e-3,))

    o = light(model)
    mj = simulate_mujoco(model, state, ctrl, opts(0.04), o)
    lo = mj.events_named("liftoff")
    assert len(lo) == 1 and lo[0].cause == "commanded" and lo[0].t == pytest.approx(5e-3)
    assert "touchdown" not in [e.name for e in mj.events]
    assert not mj.contact[5:].any()
    assert mj.toes[-1, 0, 1] > 0.01  # lifted
    shank_target = mj.final_state.flight_joints[0, 0]
    assert shank_target == pytest.approx(mj.theta[4, 0] - o.release_lift, abs=0.01)
    assert np.all(mj.tau[6:, 1] != tau0[1])  # the hip servo, not the held command


def test_stop_on_liftoff_ends_in_the_state_of_the_event():
    mujoco_module()
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.3, 0.0], [0.0, -1.0, 0.0], toes=[[0.0, 0.0]])
    mj = simulate_mujoco(
        model, state, plants.hold_pose(model), opts(0.3, stop_on=("liftoff",)), light(model)
    )
    (lo,) = mj.events
    assert mj.termination == "liftoff" and mj.final_state.t == lo.t
    np.testing.assert_array_equal(mj.final_state.xdot, lo.xdot)
    assert mj.final_state.contact == (False,)


def test_a_torque_beyond_friction_slips():
    """The exact plant's friction test: mu = 0.2 and, from 5 ms, a 5 N m hip torque asking
    ~16 N of tangential force against mu f_z ~ 6 N. MuJoCo's toe slides on the friction cone,
    speeding up: a terminal ``slip`` a few ms after the exact plant's (at 5 ms)."""
    mujoco_module()
    model = plants.offset_hip_monoped(friction=0.2)
    x0, toes = np.array([0.0, 0.3, 0.0]), np.array([[0.0, 0.0]])
    tau0 = model.actuator_efforts(x0, toes, [[0.0, model.mass * model.gravity]])
    twist = tau0 + np.array([0.0, 5.0])
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)

    def ctrl(s):
        return Actuation(tau=twist if s.t > 4.5e-3 else tau0)

    mj = simulate_mujoco(model, state, ctrl, opts(0.05), light(model))
    assert mj.termination == "slip"
    (slip,) = mj.events
    assert slip.terminal and 5e-3 <= slip.t <= 10e-3


def test_uneven_footing_gets_a_foothold():
    """The biped's uneven case: the front toe starts 5 cm up; it stands on a box and the
    double stance holds (zero-effort free fall of the exact plant's biped test aside)."""
    mujoco_module()
    model = plants.sagittal_biped()
    x0 = np.array([0.0, 0.17, 0.0])
    toes = np.array([[0.2, 0.05], [-0.2, 0.0]])
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    forces = [[0.0, 0.5 * model.mass * model.gravity]] * 2
    tau = model.actuator_efforts(x0, toes, forces)
    mj = simulate_mujoco(model, state, const(tau), opts(0.02), light(model))
    assert mj.events == [] and mj.contact.all()
    np.testing.assert_allclose(mj.toes[-1], toes, atol=1e-3)
    np.testing.assert_allclose(mj.toe_forces[-1, :, 1], 0.5 * model.mass * G, rtol=0.05)


def test_a_failing_controller_ends_the_trial_as_on_the_exact_plant():
    mujoco_module()
    model, state, _ = _balanced_monoped()
    mj = simulate_mujoco(model, state, const([math.nan, 0.0]), opts(0.01), light(model))
    assert mj.termination == "invalid_input" and len(mj) == 0
    assert "controller: tau" in mj.events[0].cause


def test_without_mujoco_the_plant_names_the_extra(monkeypatch):
    import sys

    from plants.errors import PlantUnavailable
    from plants.mujoco import import_mujoco

    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(PlantUnavailable, match=r"pip install 'anchoring-study\[mujoco\]'"):
        import_mujoco()


# ---------------------------------------------------------------------- a closed-loop leap
def test_the_mpc_leap_lifts_off_within_a_few_cm_per_s_of_the_exact_plant(monkeypatch):
    """The paper's monoped leap (``study.scenarios``, unilateral contact) with the MPC
    backend, on the exact plant and on MuJoCo with 1 % legs: same controller, same loop,
    the plant swapped. Its forces ride the friction cone's boundary most of the stance, so the
    MuJoCo toe slides ~5 mm, but the leap is the same: liftoff (commanded, at a control
    instant) within one control period of the contact's lag 2 tau, and its velocity within
    5 cm/s: 1 % legs change the 2.5 m/s stance impulse by ~2.5 cm/s, plus the contact lag
    (measured with the limit-aware leap: 3.5 and 3.1 cm/s)."""
    mujoco_module()
    pytest.importorskip("osqp")
    from study.scenarios import MonopedLeapConfig, get_scenario

    spec = get_scenario("monoped_leap")
    cfg = MonopedLeapConfig(contact_model="unilateral")
    exact = spec.run(cfg, "mpc").liftoff
    model = plants.offset_hip_monoped()

    def on_mujoco(plant, state, controller, options, observe=None):
        return simulate_mujoco(plant, state, controller, options, light(model), observe=observe)

    monkeypatch.setattr(plants, "simulate", on_mujoco)
    mj = spec.run(cfg, "mpc").liftoff
    assert exact is not None and mj is not None
    assert abs(mj.t - exact.t) <= 2 * MujocoOptions().contact_time_constant + 1e-3
    np.testing.assert_allclose(mj.xdot[:2], exact.xdot[:2], atol=0.05)
