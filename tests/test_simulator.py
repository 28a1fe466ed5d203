"""Tests of the hybrid simulator (``plants.simulator``): integration order, conserved
quantities, contact guards and events, terminal conditions, output and input checks.

Every expected value below is derived here from the physics of Sec. II of the paper
(eqs. (1)-(11): pinned toes, massless legs; (24)-(26): the passive radial spring of the
Raibert hopper) or from closed-form solutions, never copied from a simulator run. Every
tolerance is justified from the numerical method next to where it is used:

* classical RK4 with step h has local error O(h^5) and global error O(h^4); on the hopper's
  stance the natural frequency is omega = sqrt(k / m) = sqrt(2000 / 3) = 25.8 rad/s, so at the
  paper's 1 kHz h omega = 0.026;
* flight (and any force-free stance) is ballistic, x(t) quadratic in t, which RK4 integrates
  exactly: only floating-point roundoff (~1e-16 relative per operation) remains;
* an event is located by a bracketing root finder to ``event_tol`` (1e-9 s by default) and
  the reset is applied on the far side of the guard, so t_event - t_exact is in
  [0, event_tol] up to the integrator's error in the witness.

Conventions (``plants.model``): x = (p_x, p_z, phi), z up, RP leg joints (length, angle from
the body -z axis, counter-clockwise), so a leg's body-frame hip-to-toe vector is
g = l (-sin(alpha), -cos(alpha)) and its world toe is a = p + R(phi)(d + g).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.optimize import brentq

import plants
from plants import Actuation, SimulationOptions

G = 9.81
#: Floating-point slack for quantities that RK4 computes exactly (ballistic motion): a few
#: hundred steps of O(1e-16) relative roundoff on O(1) numbers.
ROUNDOFF = 1e-12


# ---------------------------------------------------------------------- helpers
def const(tau):
    """A controller holding a constant effort vector."""
    tau = np.asarray(tau, dtype=float)

    def controller(state):
        return Actuation(tau=tau)

    return controller


def energy_log(model, traj):
    """Total energy at every logged step (spring energy only for legs in contact)."""
    return np.array(
        [
            model.energy(traj.x[i], traj.xdot[i], traj.toes[i] if traj.contact[i].all() else None)
            for i in range(len(traj))
        ]
    )


def final_energy(model, traj):
    fs = traj.final_state
    return model.energy(fs.x, fs.xdot, fs.toes if all(fs.contact) else None)


def names(traj):
    return [e.name for e in traj.events]


def balanced_monoped():
    """Offset-hip monoped with the CoM right above its toe and the ground force (0, m g).

    The hip is at p + (0.1, 0); with the toe at the origin below the CoM the leg is slanted,
    and the efforts that make the ground push straight up through the CoM (no pitch moment)
    follow from the top row of (5) via ``actuator_efforts``.
    """
    model = plants.offset_hip_monoped()
    x0 = np.array([0.0, 0.3, 0.0])
    toes = np.array([[0.0, 0.0]])
    tau0 = model.actuator_efforts(x0, toes, [[0.0, model.mass * model.gravity]])
    return model, x0, toes, tau0


def collapse(seq):
    """Consecutive duplicates removed."""
    out = []
    for s in seq:
        if not out or out[-1] != s:
            out.append(s)
    return out


# ---------------------------------------------------------------------- 1. order of RK4
def test_rk4_global_error_is_fourth_order():
    """Passive hopper, pinned, off-vertical (leg 15 deg from vertical, tipping to ~24 deg) with
    nonzero velocity: the stance force k (rho0 - |p - a|) (p - a)/|p - a| of (26) is
    nonlinear in p; the leg stays compressed, so no event splits a step. With a 100 Hz control rate
    and substeps 1, 2, 4, 8 (h = 10 ms ... 1.25 ms, h omega = 0.26 ... 0.03), the final-state
    error against substeps = 256 must fall by 2^4 per halving. The reference's own error is
    (256 / 8)^-4 ~ 1e-6 of the finest level's, and the finest error (~1e-8) is far above
    roundoff (~1e-15), so the observed order log2(e_s / e_2s) must be 4 up to the
    higher-order terms: [3.5, 4.5]."""
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.07, 0.27, 0.1], [0.3, -0.15, 0.7], toes=[[0.0, 0.0]])

    def final(substeps):
        opts = SimulationOptions(t_final=0.1, control_rate=100, substeps=substeps)
        traj = plants.simulate(model, state, plants.hold_pose(model), opts)
        # an event would split the RK4 steps and pollute the measured order
        assert traj.events == [] and traj.termination == "t_final"
        assert traj.final_state.t == pytest.approx(0.1, abs=1e-15)
        return np.concatenate((traj.final_state.x, traj.final_state.xdot))

    ref = final(256)
    errors = [np.linalg.norm(final(s) - ref) for s in (1, 2, 4, 8)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(3)]
    assert all(3.5 <= p <= 4.5 for p in orders), (errors, orders)


# ---------------------------------------------------------------------- 2. energy
def test_energy_conserved_over_vertical_hops():
    """Passive hopper dropped from 0.4 m, unilateral contact: flight -> touchdown at rest
    length -> spring stance -> liftoff at rest length -> flight, several times in 1 s.
    Energy m|v|^2/2 + i w^2/2 + m g z + k (l - rho0)^2/2 is conserved (no damping, the leg
    is massless and at rest length at both events, so nothing is lost at the resets).

    Bound: flight is exact; in stance RK4 on the oscillator loses energy at a relative rate
    (1 - |R(i h omega)|^2 = (h omega)^6 / 72 = 4e-12 per step), ~1e-9 over the ~285 stance
    steps (measured: 3e-10);
    event location (1e-9 s) changes the spring energy by k (v dt)^2 / 2 ~ 1e-15 J. Asserting
    1e-7 relative leaves two orders of magnitude above the estimate."""
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.4, 0.0], [0.0, 0.0, 0.0])
    opts = SimulationOptions(t_final=1.0, contact_model="unilateral")
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)
    assert traj.termination == "t_final"
    assert names(traj)[:4] == ["touchdown", "liftoff", "touchdown", "liftoff"]
    assert collapse(traj.mode)[:4] == ["flight", "stance", "flight", "stance"]
    e = energy_log(model, traj)
    e0 = model.energy(state.x, state.xdot)
    assert np.max(np.abs(e - e0)) <= 1e-7 * e0
    assert abs(final_energy(model, traj) - e0) <= 1e-7 * e0


def _angled_hop(t_final=1.0, stop_on=()):
    """Hopper running at -0.8 m/s with the leg placed at 0.15 rad (toe ahead in the direction
    of motion) at rest length each flight: a nonlinear, angled stance."""
    model = plants.raibert_hopper()
    state = plants.initial_state(
        model, [0.0, 0.4, 0.0], [-0.8, 0.0, 0.0], flight_joints=[[0.3, 0.15]]
    )
    touchdown_pose = np.array([[0.3, 0.15]])

    def controller(s):
        # command the touchdown pose only while descending, so it never moves a just-lifted
        # toe into the ground
        return Actuation(tau=np.zeros(1), flight_joints=touchdown_pose if s.xdot[1] < 0 else None)

    opts = SimulationOptions(t_final=t_final, contact_model="unilateral", stop_on=stop_on)
    return model, state, plants.simulate(model, state, controller, opts)


def test_energy_conserved_through_angled_stance():
    """Flight -> touchdown -> angled stance until the stance ends: energy conserved with the
    same RK4 bound as above (1e-7 relative; measured 2e-10). The stance must end where the
    spring has just passed its rest length, at the unilateral guard's tolerant zero of the
    normal force: |p - a| = rho0 + eps m_b g / (k u_z) to the event location and RK4 error
    (~1e-9 s x 1.4 m/s, ~1e-9 m), asserted to 1e-9 m."""
    model, state, traj = _angled_hop(stop_on=("liftoff",))
    assert names(traj)[0] == "touchdown"
    assert "stance" in traj.mode
    e0 = model.energy(state.x, state.xdot)
    e = energy_log(model, traj)
    assert np.max(np.abs(e - e0)) <= 1e-7 * e0
    end = traj.events[1]  # liftoff (not slip: see test_angled_passive_liftoff_is_not_slip)
    toe = traj.toes[traj.contact[:, 0]][0, 0]
    length = math.hypot(end.x[0] - toe[0], end.x[1] - toe[1])
    # the unilateral guard fires at f_z = -eps m_b g (plants.contact.CONTACT_TOLERANCE), i.e.
    # with the spring stretched by eps m_b g / (k u_z), u the unit vector toe -> CoM
    u_z = (end.x[1] - toe[1]) / length
    weight = model.mass * model.gravity
    stretch = plants.CONTACT_TOLERANCE * weight / (model.legs[0].stiffness * u_z)
    assert length == pytest.approx(0.3 + stretch, abs=1e-9)
    assert abs(final_energy(model, traj) - e0) <= 1e-7 * e0


def test_angled_passive_liftoff_is_not_slip():
    model, state, traj = _angled_hop()
    assert "slip" not in names(traj)
    assert traj.termination == "t_final"
    assert names(traj)[:3] == ["touchdown", "liftoff", "touchdown"]
    e0 = model.energy(state.x, state.xdot)
    assert np.max(np.abs(energy_log(model, traj) - e0)) <= 1e-7 * e0


def test_energy_and_state_exact_in_pure_flight():
    """Ballistic flight (toe never reaches the ground): RK4 is exact for quadratic motion,
    so energy is conserved and the state equals the closed form to roundoff (1e-12)."""
    model = plants.raibert_hopper()
    x0, v0 = np.array([0.1, 10.0, 0.2]), np.array([0.7, 2.0, -1.5])
    state = plants.initial_state(model, x0, v0)
    traj = plants.simulate(model, state, plants.hold_pose(model), SimulationOptions(t_final=1.0))
    assert traj.events == [] and set(traj.mode) == {"flight"}
    e0 = model.energy(x0, v0)
    e = np.array([model.energy(x, v) for x, v in zip(traj.x, traj.xdot)])
    assert np.max(np.abs(e - e0)) <= 1e-12 * e0
    t = traj.t[:, None]
    gvec = np.array([0.0, G, 0.0])
    np.testing.assert_allclose(traj.x, x0 + v0 * t - 0.5 * gvec * t**2, rtol=0, atol=ROUNDOFF)
    np.testing.assert_allclose(traj.xdot, v0 - gvec * t, rtol=0, atol=ROUNDOFF)


# ---------------------------------------------------------------------- 3. pinned toes
def test_pinned_toe_reproduced_by_logged_joints():
    """Offset monoped pinned, constant nonzero efforts for 0.2 s: the forward kinematics (1)
    of the logged joint angles gives the pinned toe at every step. The toe is a parameter of
    the mode and theta comes from inverse kinematics, so only roundoff separates them
    (O(1e-16) on 0.3 m numbers): 1e-12."""
    model, x0, toes, tau0 = balanced_monoped()
    tau = tau0 + np.array([3.0, 0.2])
    state = plants.initial_state(model, x0, [0.2, -0.1, 0.5], toes=toes)
    traj = plants.simulate(model, state, const(tau), SimulationOptions(t_final=0.2))
    assert traj.termination == "t_final" and len(traj) == 200
    assert traj.contact.all()
    assert np.ptp(traj.x[:, 2]) > 0.05  # the body really moved
    for i in range(len(traj)):
        np.testing.assert_allclose(model.toe_positions(traj.x[i], traj.theta[i]), toes, atol=1e-12)
        np.testing.assert_array_equal(traj.toes[i], toes)
    np.testing.assert_allclose(traj.tau, np.tile(tau, (200, 1)), rtol=0, atol=0)


# ---------------------------------------------------------------------- 4. angular momentum
@pytest.mark.parametrize("robot", ["offset_hip_monoped", "raibert_hopper"])
def test_angular_momentum_rate_about_toe_pointwise(robot):
    """About a single pinned toe a the only external moments are the ground force's (zero:
    it acts at a) and gravity's, so for any state and any effort
    dL/dt = m (p - a) x pddot + i phiddot = -m g (p - a)_x. Terms are O(100); double
    roundoff leaves ~1e-13, the bound is 1e-9."""
    model = getattr(plants, robot)()
    rng = np.random.default_rng(1234)
    for _ in range(50):
        x = np.array([rng.uniform(-0.5, 0.5), rng.uniform(0.1, 0.5), rng.uniform(-0.6, 0.6)])
        theta = np.array([rng.uniform(0.15, 0.4), rng.uniform(-0.7, 0.7)])
        toes = model.toe_positions(x, theta)
        xdot = rng.normal(0.0, 1.0, 3)
        tau = rng.normal(0.0, [40.0, 3.0][-model.m :], model.m)
        acc = model.stance_acceleration(x, xdot, toes, tau)
        r = x[:2] - toes[0]
        dl = model.mass * (r[0] * acc[1] - r[1] * acc[0]) + model.inertia * acc[2]
        assert dl == pytest.approx(-model.mass * model.gravity * r[0], abs=1e-9)


def test_angular_momentum_balance_along_stance():
    """Offset monoped pinned with time-varying efforts tau(t) (ZOH at 2 kHz): L about the toe
    changes by exactly the integral of the gravity moment, L(T) - L(0) = int -m g (p - a)_x dt.

    The integral is Simpson's rule on the 2 kHz samples (tau jumps only at sample points, and
    Simpson is exact across a jump in f'' at a panel's midpoint, so its error stays O(H^4)).
    Tolerance from the methods, estimated a posteriori: Simpson's error ~ |S_H - S_2H| / 15,
    RK4's ~ |L_4 - L_2| * 16 / 15 (substeps 4 vs 2); 10x their sum plus a roundoff floor."""
    model, x0, toes, tau0 = balanced_monoped()
    state = plants.initial_state(model, x0, [0.1, 0.0, 0.2], toes=toes)

    def controller(s):
        t = s.t
        return Actuation(
            tau=tau0 + np.array([5.0 * math.sin(25 * t), 0.3 * math.sin(31 * t + 0.5)])
        )

    rate = 2000.0

    def run(substeps):
        opts = SimulationOptions(t_final=0.2, control_rate=rate, substeps=substeps)
        traj = plants.simulate(model, state, controller, opts)
        assert traj.termination == "t_final" and traj.events == []
        x = np.vstack((traj.x, traj.final_state.x))
        v = np.vstack((traj.xdot, traj.final_state.xdot))
        r = x[:, :2] - toes[0]
        ang = model.mass * (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]) + model.inertia * v[:, 2]
        return ang, -model.mass * model.gravity * r[:, 0]

    ang, moment = run(4)
    assert len(moment) == 401
    assert np.ptp(ang) > 1e-2  # L really changes (|dL| ~ 0.08 kg m^2/s)
    integral = simpson(moment, dx=1 / rate)
    quad_err = abs(integral - simpson(moment[::2], dx=2 / rate)) / 15
    ang2, _ = run(2)
    rk4_err = abs((ang[-1] - ang[0]) - (ang2[-1] - ang2[0])) * 16 / 15
    tol = 10 * (quad_err + rk4_err) + 1e-12
    assert tol < 1e-8  # the estimates themselves are small: the methods are converged
    assert ang[-1] - ang[0] == pytest.approx(integral, abs=tol)


# ---------------------------------------------------------------------- 5. event timing
def test_touchdown_time_and_state_match_ballistic_solution():
    """Hopper in flight, rising and spinning, leg held at (0.28 m, 0.2 rad). With d = 0 the
    toe is p + R(phi) g, g = l(-sin alpha, -cos alpha), so
        z_toe(t) = z0 + vz0 t - g t^2 / 2 - l cos(phi0 + w t - alpha),
        x_toe(t) = x0 + vx0 t + l sin(phi0 + w t - alpha).
    Flight is integrated exactly, so the event time lies in [t*, t* + event_tol] (roundoff
    1e-12), well inside the required 1e-6 s, and the event state is the closed form at the
    event time to roundoff. The toe is pinned at (x_toe, 0)."""
    model = plants.raibert_hopper()
    x0, v0 = np.array([0.1, 0.5, 0.1]), np.array([0.3, 0.2, 0.8])
    length, alpha = 0.28, 0.2
    state = plants.initial_state(model, x0, v0, flight_joints=[[length, alpha]])
    opts = SimulationOptions(t_final=0.5, stop_on=("touchdown",))
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)

    def ztoe(t):
        return x0[1] + v0[1] * t - 0.5 * G * t * t - length * math.cos(x0[2] + v0[2] * t - alpha)

    t_star = brentq(ztoe, 0.05, 0.5, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    assert names(traj) == ["touchdown"]
    ev = traj.events[0]
    assert ev.leg == 0 and not ev.terminal
    assert abs(ev.t - t_star) <= 1e-6
    assert -ROUNDOFF <= ev.t - t_star <= opts.event_tol + ROUNDOFF
    t = ev.t
    gvec = np.array([0.0, G, 0.0])
    np.testing.assert_allclose(ev.x, x0 + v0 * t - 0.5 * gvec * t**2, atol=ROUNDOFF)
    np.testing.assert_allclose(ev.xdot, v0 - gvec * t, atol=ROUNDOFF)
    fs = traj.final_state
    assert fs.t == t and fs.contact == (True,)
    x_toe = x0[0] + v0[0] * t + length * math.sin(x0[2] + v0[2] * t - alpha)
    np.testing.assert_allclose(fs.toes[0], [x_toe, 0.0], atol=ROUNDOFF)


def _grazing_touchdown():
    """A toe starting 0.1 um above the ground, descending at 1 mm/s (a grazing touchdown):
    z_toe(t) = 1e-7 - 1e-3 t - g t^2 / 2."""
    model = plants.raibert_hopper()
    z0, vz = 0.3 + 1e-7, -1e-3
    state = plants.initial_state(model, [0.0, z0, 0.0], [0.0, vz, 0.0])
    opts = SimulationOptions(t_final=0.002, stop_on=("touchdown",))
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)
    t_star = (vz + math.sqrt(vz * vz + 2 * G * (z0 - 0.3))) / G
    return traj.events_named("touchdown")[0].t, t_star


def _pitch_fall():
    """The pitch fall of ``test_fall_past_pitch_bound``: phi = (tau / i) t^2 / 2, exact."""
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=0.2, fall_pitch=0.5)
    traj = plants.simulate(model, state, const([2.5]), opts)
    return traj.events[-1].t, math.sqrt(2 * 0.5 * model.inertia / 2.5)


@pytest.mark.parametrize("case", [_grazing_touchdown, _pitch_fall], ids=["grazing", "pitch"])
def test_event_located_to_event_tol(case):
    """Both witnesses are integrated exactly (ballistic toe height; phi quadratic), so the
    located time must be in [t*, t* + event_tol] (event_tol = 1e-9 s) up to roundoff, as the
    simulator documents."""
    t_event, t_star = case()
    assert -ROUNDOFF <= t_event - t_star <= 1e-9 + ROUNDOFF, t_event - t_star


def test_vertical_bounce_liftoff_time_and_velocity():
    """Passive hopper in stance at rest length rho0, moving down at v0 (unilateral). The
    stance is m z'' = k (rho0 - z) - m g (26). With delta = m g / k and u = z - (rho0 - delta):
    u = A cos(w t + psi), A cos psi = delta, A sin psi = v0 / w. Liftoff (the unilateral guard:
    f_z = k (rho0 - z) = -eps m g, i.e. u = (1 + eps) delta with u' > 0) is at
    w t + psi = 2 pi - acos((1 + eps) delta / A):  z'(t_lo) = w sqrt(A^2 - (1 + eps)^2 delta^2),
    +v0 up to O(eps).
    Bounds: RK4's phase error is (h w)^5 / 120 = 1e-10 rad per step, 1.4e-8 rad over the 150
    stance steps, i.e. 6e-10 s; plus event_tol 1e-9 s, so |t_lo - t*| <= 1e-8 (measured
    6e-10; 100x below the required 1e-6). Velocity error ~ A w * 1.4e-8 + g event_tol
    ~ 3e-8 m/s (measured 4e-10), asserted to 1e-7."""
    model = plants.raibert_hopper()
    k, m, rho0, v0 = 2000.0, 3.0, 0.3, 1.0
    w = math.sqrt(k / m)
    delta = m * G / k
    psi = math.atan2(v0 / w, delta)
    amplitude = math.hypot(delta, v0 / w)
    # the guard fires at f_z = -eps m g (plants.contact.CONTACT_TOLERANCE): u = (1 + eps) delta
    u_lo = (1 + plants.CONTACT_TOLERANCE) * delta
    t_lo = (2 * math.pi - math.acos(u_lo / amplitude) - psi) / w
    v_lo = w * math.sqrt(amplitude**2 - u_lo**2)
    state = plants.initial_state(model, [0.0, rho0, 0.0], [0.0, -v0, 0.0], toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=0.3, contact_model="unilateral")
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)
    lo = traj.events_named("liftoff")
    assert len(lo) == 1 and lo[0].cause == "normal force crossed zero"
    assert abs(lo[0].t - t_lo) <= 1e-6
    assert abs(lo[0].t - t_lo) <= 1e-8
    assert lo[0].xdot[1] == pytest.approx(v_lo, abs=1e-7)
    # eps lowers it by eps (delta w / v0)^2 to first order (1.4e-6 relative here)
    shift = plants.CONTACT_TOLERANCE * (delta * w / v0) ** 2
    assert 1 - v_lo / v0 == pytest.approx(shift, rel=1e-3)
    assert lo[0].xdot[0] == 0.0 and lo[0].xdot[2] == 0.0
    # after liftoff: ballistic, leg kept at the liftoff pose (vertical, at the guard's length)
    after = traj.t > lo[0].t
    assert not traj.contact[after].any()
    length = rho0 + u_lo - delta
    np.testing.assert_allclose(traj.theta[after], [[length, 0.0]] * after.sum(), atol=1e-9)


# ---------------------------------------------------------------------- 6. unilateral/pinned
PULL_AT = 5  # control step at which the test controllers switch


def _switching(tau_before, tau_after):
    def controller(s):
        return Actuation(tau=tau_after if s.t > (PULL_AT - 0.5) / 1000 else tau_before)

    return controller


def test_shank_pull_pinned_records_unilateral_violation():
    """From t = 5 ms the shank pulls with -200 N, so the ground would have to pull the toe
    down (f_z < 0). Pinned: the toe holds, a non-terminal ``unilateral_violation`` is
    recorded at that control instant, the trial continues and f_z is logged negative."""
    model, x0, toes, tau0 = balanced_monoped()
    pull = np.array([-200.0, tau0[1]])
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    traj = plants.simulate(model, state, _switching(tau0, pull), SimulationOptions(t_final=0.02))
    assert traj.termination == "t_final" and len(traj) == 20
    viol = traj.events_named("unilateral_violation")
    assert len(viol) == 1 and not viol[0].terminal and viol[0].leg == 0
    assert viol[0].t == pytest.approx(PULL_AT / 1000, abs=1e-15)
    assert "liftoff" not in names(traj) and traj.contact.all()
    assert np.all(traj.toe_forces[:PULL_AT, 0, 1] > 0)
    assert np.all(traj.toe_forces[PULL_AT:, 0, 1] < 0)


def test_shank_pull_unilateral_lifts_off():
    """Same pull under unilateral contact: ``liftoff`` at the control instant where f_z
    jumps below zero, then flight."""
    model, x0, toes, tau0 = balanced_monoped()
    pull = np.array([-200.0, tau0[1]])
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    opts = SimulationOptions(t_final=0.02, contact_model="unilateral")
    traj = plants.simulate(model, state, _switching(tau0, pull), opts)
    lo = traj.events_named("liftoff")
    assert len(lo) == 1 and lo[0].cause == "normal force crossed zero"
    assert lo[0].t == pytest.approx(PULL_AT / 1000, abs=1e-15)
    assert "unilateral_violation" not in names(traj)
    assert traj.contact[:PULL_AT].all() and not traj.contact[PULL_AT:].any()
    assert set(traj.mode[PULL_AT:]) == {"flight"}


@pytest.mark.parametrize(
    ("contact_model", "expected"),
    [("pinned", "unilateral_violation"), ("unilateral", "liftoff")],
)
def test_shank_pull_from_first_instant(contact_model, expected):
    model, x0, toes, tau0 = balanced_monoped()
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    opts = SimulationOptions(t_final=0.01, contact_model=contact_model)
    traj = plants.simulate(model, state, const([-200.0, tau0[1]]), opts)
    assert expected in names(traj)
    if contact_model == "unilateral":
        assert not traj.final_state.contact[0]


def test_friction_cone_pinned_records_violation_unilateral_slips():
    """mu = 0.2, from t = 5 ms a 5 N m hip torque adds a tangential toe force ~ 5 / 0.32 m =
    16 N against mu f_z ~ 6 N. Pinned: non-terminal ``cone_violation``, run continues, the
    logged force is outside the cone. Unilateral: terminal ``slip``."""
    model = plants.offset_hip_monoped(friction=0.2)
    x0, toes = np.array([0.0, 0.3, 0.0]), np.array([[0.0, 0.0]])
    tau0 = model.actuator_efforts(x0, toes, [[0.0, model.mass * model.gravity]])
    twist = tau0 + np.array([0.0, 5.0])
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    ctrl = _switching(tau0, twist)

    pinned = plants.simulate(model, state, ctrl, SimulationOptions(t_final=0.02))
    assert pinned.termination == "t_final" and len(pinned) == 20
    cone = pinned.events_named("cone_violation")
    assert len(cone) == 1 and not cone[0].terminal
    assert cone[0].t == pytest.approx(PULL_AT / 1000, abs=1e-15)
    f = pinned.toe_forces[:, 0]
    assert np.all(np.abs(f[:PULL_AT, 0]) < 0.2 * f[:PULL_AT, 1])
    assert np.abs(f[PULL_AT, 0]) > 0.2 * f[PULL_AT, 1] > 0

    uni = plants.simulate(
        model, state, ctrl, SimulationOptions(t_final=0.02, contact_model="unilateral")
    )
    assert uni.termination == "slip"
    assert names(uni) == ["slip"] and uni.events[0].terminal
    assert uni.events[0].t == pytest.approx(PULL_AT / 1000, abs=1e-15)
    assert uni.final_state.t == uni.events[0].t


# ---------------------------------------------------------------------- 7. commanded release
def test_commanded_release_then_ballistic():
    """release=(True,) at step 5: ``liftoff`` with cause 'commanded' at t = 5 ms exactly,
    then ballistic flight: with exact integration the logged velocity changes by
    (0, -g / rate, 0) per control step to roundoff."""
    model, x0, toes, tau0 = balanced_monoped()
    state = plants.initial_state(model, x0, [0.2, 0.5, 0.3], toes=toes)

    def controller(s):
        return Actuation(tau=tau0, release=(s.t > 4.5e-3,))

    traj = plants.simulate(model, state, controller, SimulationOptions(t_final=0.03))
    assert traj.termination == "t_final" and len(traj) == 30
    lo = traj.events_named("liftoff")
    assert len(lo) == 1 and lo[0].cause == "commanded" and lo[0].leg == 0
    assert lo[0].t == pytest.approx(5e-3, abs=1e-15)
    assert names(traj) == ["liftoff"]
    assert traj.contact[:5].all() and not traj.contact[5:].any()
    dv = np.diff(np.vstack((traj.xdot[5:], traj.final_state.xdot)), axis=0)
    np.testing.assert_allclose(dv, [[0.0, -G / 1000, 0.0]] * 25, rtol=0, atol=ROUNDOFF)
    # and the position is the matching parabola from the release state
    t = (traj.t[5:] - traj.t[5])[:, None]
    gvec = np.array([0.0, G, 0.0])
    np.testing.assert_allclose(
        traj.x[5:], traj.x[5] + traj.xdot[5] * t - 0.5 * gvec * t**2, atol=ROUNDOFF
    )


def test_commanded_release_keeps_leg_pose():
    model = plants.offset_hip_monoped()
    x0, toes = np.array([0.0, 0.25, 0.0]), np.array([[0.1, 0.0]])
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    theta_stance = model.joint_angles(x0, toes)

    def controller(s):
        return Actuation(tau=np.zeros(2), release=(True,))

    traj = plants.simulate(model, state, controller, SimulationOptions(t_final=0.001))
    assert traj.mode[0] == "flight"
    # the massless leg keeps its pose at the release instant: toe still on the ground
    np.testing.assert_allclose(traj.theta[0], theta_stance, atol=1e-12)
    np.testing.assert_allclose(traj.toes[0], toes, atol=1e-12)


# ---------------------------------------------------------------------- 8. falls
def test_fall_below_height_zero_stiffness_hopper():
    """A hopper with no spring (k = 0, passive shank) carries no load: the toe force is zero
    and the body free-falls from 0.3 m. RK4 is exact, so the terminal ``fall`` happens at
    t* = sqrt(2 (0.3 - 0.05) / g) to within [0, event_tol]."""
    model = plants.raibert_hopper(leg_stiffness=0.0)
    state = plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    traj = plants.simulate(model, state, plants.hold_pose(model), SimulationOptions(t_final=1.0))
    assert traj.termination == "fall"
    assert names(traj) == ["fall"]
    ev = traj.events[0]
    assert ev.terminal and "height" in ev.cause
    t_star = math.sqrt(2 * (0.3 - 0.05) / G)
    assert -ROUNDOFF <= ev.t - t_star <= 1e-9 + ROUNDOFF
    assert traj.final_state.t == ev.t
    np.testing.assert_allclose(traj.toe_forces, 0.0, atol=1e-12)


def test_fall_past_pitch_bound():
    """A constant 2.5 N m hip torque on the pinned hopper (d = 0): the toe force's moment
    about the CoM is exactly the hip torque (the spring acts along the leg), so
    |phi| = (tau / i) t^2 / 2 and |phi| = fall_pitch = 0.5 at t* = sqrt(2 * 0.5 * i / tau)
    = 0.1095 s (not on the 1 ms grid). phi is quadratic in t, RK4 is exact for it, so the
    terminal ``fall`` must be at t* to the required event accuracy 1e-6 s, with |phi| past 0.5
    by at most |phidot| * 1e-6. (The documented event_tol accuracy is checked, and currently
    missed, in ``test_event_located_to_event_tol``.)"""
    model = plants.raibert_hopper()
    tau = 2.5
    state = plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=1.0, fall_pitch=0.5)
    traj = plants.simulate(model, state, const([tau]), opts)
    assert traj.termination == "fall"
    ev = traj.events[-1]
    assert ev.name == "fall" and ev.terminal and "pitch" in ev.cause
    t_star = math.sqrt(2 * 0.5 * model.inertia / tau)
    assert -ROUNDOFF <= ev.t - t_star <= 1e-6
    assert 0.5 <= abs(ev.x[2]) <= 0.5 + abs(ev.xdot[2]) * 1e-6
    assert np.all(np.abs(traj.x[:, 2]) < 0.5)
    assert traj.final_state.t == ev.t


def test_fall_pitch_reached_at_step_boundary():
    """Same as above with tau = 3 N m: phi = 50 t^2 reaches 0.5 rad exactly at the step
    boundary t = 0.1 s; the trial must still end with ``fall`` at t = 0.1 s."""
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=0.3, fall_pitch=0.5)
    traj = plants.simulate(model, state, const([3.0]), opts)
    assert traj.termination == "fall"
    assert "pitch" in traj.events[-1].cause
    assert traj.events[-1].t == pytest.approx(0.1, abs=1e-9)


# ---------------------------------------------------------------------- 9. stop_on
def test_stop_on_liftoff_stops_at_the_event():
    """stop_on={'liftoff'}: the run ends exactly at the liftoff event (same t, same state),
    in flight, long before t_final."""
    model = plants.raibert_hopper()
    state = plants.initial_state(model, [0.0, 0.3, 0.0], [0.0, -1.0, 0.0], toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=1.0, contact_model="unilateral", stop_on={"liftoff"})
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)
    assert traj.termination == "liftoff"
    assert names(traj) == ["liftoff"]
    ev, fs = traj.events[0], traj.final_state
    assert fs.t == ev.t and ev.t < 0.5
    assert tuple(fs.x) == ev.x and tuple(fs.xdot) == ev.xdot
    assert fs.contact == (False,)
    assert traj.t[-1] <= ev.t


# ---------------------------------------------------------------------- 10. singular / invalid
def test_singular_shank_length_ends_trial():
    """Zero-stiffness hopper free-falling onto its own toe (fall guard moved to -1 m): the
    shank length p_z reaches 0, where (11) is undefined. The start height g T^2 / 2 with
    T = 0.25 s puts a step boundary at the singular configuration (the case between samples
    is test_singular_shank_detected_between_samples). Terminal ``singular`` naming the leg,
    no exception."""
    model = plants.raibert_hopper(leg_stiffness=0.0)
    z0 = 0.5 * G * 0.25**2
    state = plants.initial_state(model, [0.0, z0, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=0.5, fall_height=-1.0)
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)
    assert traj.termination == "singular"
    ev = traj.events[-1]
    assert ev.name == "singular" and ev.terminal
    assert "leg 0" in ev.cause and "shank" in ev.cause
    assert 0.25 - 1e-3 - ROUNDOFF <= ev.t <= 0.25 + ROUNDOFF
    assert traj.final_state.t == ev.t


def test_singular_shank_detected_between_samples():
    model = plants.raibert_hopper(leg_stiffness=0.0)
    state = plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0]])
    opts = SimulationOptions(t_final=0.6, fall_height=-1.0)
    traj = plants.simulate(model, state, plants.hold_pose(model), opts)
    assert traj.termination == "singular"


def test_nan_torque_is_invalid_input():
    """A controller returning NaN from step 3 on: terminal ``invalid_input`` naming tau at
    t = 3 ms, no exception, the earlier steps logged."""
    model, x0, toes, tau0 = balanced_monoped()
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    bad = np.array([math.nan, 0.0])

    def controller(s):
        return Actuation(tau=bad if s.t > 2.5e-3 else tau0)

    traj = plants.simulate(model, state, controller, SimulationOptions(t_final=0.01))
    assert traj.termination == "invalid_input"
    ev = traj.events[-1]
    assert ev.name == "invalid_input" and ev.terminal and "tau" in ev.cause
    assert ev.t == pytest.approx(3e-3, abs=1e-15)
    assert len(traj) == 3 and np.isfinite(traj.tau).all()


# ---------------------------------------------------------------------- 11. biped
def test_biped_double_stance_zero_torque_free_falls():
    """Zero efforts on the rigid-shank biped: the massless legs transmit no force, so in
    double stance the torso free-falls (exact under RK4) until the fall guard at
    t* = sqrt(2 (0.2 - 0.05) / g); both toes stay pinned."""
    model = plants.sagittal_biped()
    toes = np.array([[0.2, 0.0], [-0.2, 0.0]])
    state = plants.initial_state(model, [0.0, 0.2, 0.0], np.zeros(3), toes=toes)
    traj = plants.simulate(model, state, plants.hold_pose(model), SimulationOptions(t_final=0.5))
    assert traj.termination == "fall" and set(traj.mode) == {"stance"}
    t_star = math.sqrt(2 * 0.15 / G)
    assert -ROUNDOFF <= traj.events[-1].t - t_star <= 1e-9 + ROUNDOFF
    for i in range(len(traj)):
        np.testing.assert_array_equal(traj.toes[i], toes)
    np.testing.assert_allclose(
        np.diff(traj.xdot, axis=0), [[0, -G / 1000, 0]] * (len(traj) - 1), atol=ROUNDOFF
    )


def test_biped_sequential_touchdown_modes():
    """Biped dropped from 0.3 m with legs of 0.2 m (front) and 0.15 m (back), zero effort:
    the front toe lands first at sqrt(2 * 0.1 / g), the back at sqrt(2 * 0.15 / g) (free
    fall: the landed zero-effort leg carries no load); modes flight -> stance[0] -> stance."""
    model = plants.sagittal_biped()
    state = plants.initial_state(
        model, [0.0, 0.3, 0.0], np.zeros(3), flight_joints=[[0.2, 0.0], [0.15, 0.0]]
    )
    traj = plants.simulate(model, state, plants.hold_pose(model), SimulationOptions(t_final=0.2))
    assert traj.termination == "t_final"
    td = traj.events_named("touchdown")
    assert [e.leg for e in td] == [0, 1]
    for e, drop in zip(td, (0.1, 0.15)):
        assert -ROUNDOFF <= e.t - math.sqrt(2 * drop / G) <= 1e-9 + ROUNDOFF
    assert collapse(traj.mode) == ["flight", "stance[0]", "stance"]
    np.testing.assert_allclose(traj.final_state.toes, [[0.2, 0.0], [-0.2, 0.0]], atol=ROUNDOFF)


# ---------------------------------------------------------------------- 12. dataframe
def test_to_dataframe_columns_and_rows():
    model = plants.sagittal_biped()
    toes = np.array([[0.2, 0.0], [-0.2, 0.0]])
    state = plants.initial_state(model, [0.0, 0.2, 0.0], np.zeros(3), toes=toes)
    tau = np.array([5.0, 0.1, 6.0, -0.1])

    def controller(s):
        step = round(s.t * 1000)
        return Actuation(tau=tau, diagnostics={"u_phi": float(step)} if step % 2 == 0 else {})

    traj = plants.simulate(model, state, controller, SimulationOptions(t_final=0.05))
    df = traj.to_dataframe()
    documented = ["t", "mode", "px", "pz", "phi", "vx", "vz", "phidot"]
    documented += ["theta0_shank", "theta0_hip", "theta1_shank", "theta1_hip"]
    documented += ["theta0_shank_dot", "theta0_hip_dot", "theta1_shank_dot", "theta1_hip_dot"]
    documented += [f"tau_{i}" for i in range(4)] + [f"tau_cmd_{i}" for i in range(4)]
    documented += [f"{c}{j}_{a}" for j in range(2) for c in ("f", "toe") for a in ("x", "z")]
    documented += ["contact_0", "contact_1"]
    assert set(df.columns) == {*documented, "u_phi", "controller_time_s"}
    assert list(df.columns[:12]) == documented[:12]  # state, then joints in theta order
    assert len(df) == len(traj) == 50
    np.testing.assert_array_equal(df["t"], np.arange(50) / 1000)
    np.testing.assert_array_equal(df[["px", "pz", "phi"]].to_numpy(), traj.x)
    np.testing.assert_array_equal(df[["vx", "vz", "phidot"]].to_numpy(), traj.xdot)
    np.testing.assert_array_equal(df[[f"tau_{i}" for i in range(4)]].to_numpy(), [tau] * 50)
    np.testing.assert_array_equal(df["f1_z"], traj.toe_forces[:, 1, 1])
    np.testing.assert_array_equal(df["toe0_x"], 0.2)
    assert df["contact_1"].dtype == bool and df["contact_1"].all()
    assert list(df["mode"]) == ["stance"] * 50
    u = df["u_phi"].to_numpy()
    np.testing.assert_array_equal(u[::2], np.arange(0, 50, 2))
    assert np.isnan(u[1::2]).all()
    assert (df["controller_time_s"] >= 0).all()


def test_diagnostics_columns_when_keys_change():
    """A controller's diagnostics are logged per key, NaN in rows without it, whatever the
    keys' order; ``controller_time_s`` is the measured call time even if a controller
    reports a key of that name."""
    model, x0, toes, tau0 = balanced_monoped()
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)

    def controller(s):
        step = round(s.t * 1000)
        diag = [{"a": step}, {"a": step, "b": -step}, {"b": -step, "a": step}, {}][step // 5]
        return Actuation(tau=tau0, diagnostics={**diag, "controller_time_s": -1.0})

    traj = plants.simulate(model, state, controller, SimulationOptions(t_final=0.02))
    steps = np.arange(20.0)
    a, b = traj.diagnostics["a"], traj.diagnostics["b"]
    np.testing.assert_array_equal(a[:15], steps[:15])
    np.testing.assert_array_equal(b[5:15], -steps[5:15])
    assert np.isnan(a[15:]).all() and np.isnan(b[:5]).all() and np.isnan(b[15:]).all()
    assert (traj.diagnostics["controller_time_s"] >= 0).all()


@pytest.mark.parametrize(("t_final", "periods"), [(0.0104, 10), (0.0106, 11), (1e-6, 1)])
def test_t_final_rounds_to_whole_control_periods(t_final, periods):
    """As documented in SimulationOptions: round(t_final * control_rate) periods, at least
    one; the run ends at periods / control_rate."""
    model, x0, toes, tau0 = balanced_monoped()
    state = plants.initial_state(model, x0, np.zeros(3), toes=toes)
    opts = SimulationOptions(t_final=t_final)
    traj = plants.simulate(model, state, const(tau0), opts)
    assert opts.periods == len(traj) == periods
    assert traj.final_state.t == pytest.approx(periods / 1000, abs=1e-15)


# ---------------------------------------------------------------------- 13. bad input
@pytest.mark.parametrize(
    ("kwargs", "field", "value"),
    [
        ({"t_final": 0.0}, "t_final", "0"),
        ({"control_rate": -1.0}, "control_rate", "-1"),
        ({"substeps": 0}, "substeps", "0"),
        ({"substeps": 2.0}, "substeps", "2.0"),
        ({"contact_model": "sticky"}, "contact_model", "'sticky'"),
        ({"event_tol": 1e-3}, "event_tol", "0.001"),
        ({"t_final": 1e306}, "t_final * control_rate", "1e+306 s * 1000 Hz"),
    ],
)
def test_bad_options_rejected(kwargs, field, value):
    """Each bad field raises ParameterError (a ValueError) reading "<field> = <value> ..."."""
    with pytest.raises(plants.ParameterError) as info:
        SimulationOptions(**kwargs)
    assert isinstance(info.value, ValueError)
    assert f"{field} = {value}" in str(info.value)


def test_initial_state_rejects_bad_toes_and_nan():
    model = plants.raibert_hopper()
    with pytest.raises(plants.ParameterError, match=r"toes.*\(1, 3\)"):
        plants.initial_state(model, [0.0, 0.3, 0.0], np.zeros(3), toes=[[0.0, 0.0, 0.0]])
    with pytest.raises(plants.ParameterError, match=r"^x = .*nan"):
        plants.initial_state(model, [0.0, math.nan, 0.0], np.zeros(3))
    with pytest.raises(plants.ParameterError, match="xdot"):
        plants.initial_state(model, [0.0, 0.3, 0.0], [0.0, math.inf, 0.0])
