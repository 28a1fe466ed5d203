"""Independent cross-check of the stance dynamics (5)/(11) against a constrained Lagrangian.

The reference is derived here from scratch in CasADi (``casadi.SX``) on the full coordinates
q = (theta (n joints), x = (p_x, p_z, phi)), using none of the model's Table-1 methods:

* forward kinematics g_j(theta_j) of the RP leg (20) and of the two-link leg, written here;
* toe constraint (1) a_j(q) = p + R(phi)(d_j + g_j(theta_j)), R = [[c, -s], [s, c]];
* Lagrangian (4) L = m/2 |pdot|^2 + i/2 phidot^2 - gamma(q) with
  gamma = m g p_z + sum_j k_j/2 (|g_j| - rho0_j)^2 (24);
* generalized forces Q = B tau - C thetadot (B from the legs' ``actuated`` flags, C the joint
  damping), mass matrix M = blockdiag(0_n, m, m, i) (massless legs, Assumption 1);
* A = D_q a (CasADi jacobian) and the KKT system

      [[M, A^T], [A, 0]] [qddot; lam] = [Q - D_q gamma; -(dA/dt) qdot].

With this sign, M qddot = Q - D_q gamma - A^T lam, so lam is the force the robot exerts on
the ground (the paper's lambda in (5)) and the ground pushes the robot with f = -lam, which is
what the model's ``toe_forces`` reports.

States are sampled valid: joint angles away from singularities, toes from the forward
kinematics written here, and joint velocities from A_theta thetadot = -A_x xdot with the
symbolic A, so that A qdot = 0 (the toes stay pinned).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pytest

import plants
from plants import RPLeg, TwoLinkLeg

N_SAMPLES = 20
SEED = 20220531

ROBOTS = {
    "raibert_hopper": lambda: plants.raibert_hopper(),
    "offset_hip_monoped": lambda: plants.offset_hip_monoped(),
    "sagittal_biped": lambda: plants.sagittal_biped(),
    "hopper_damped": lambda: plants.raibert_hopper(joint_damping=(3.0, 0.5)),
    "monoped_spring_offset": lambda: plants.offset_hip_monoped(
        leg_stiffness=500.0, hip_offsets=[(0.1, -0.05)]
    ),
    "monoped_two_link": lambda: plants.offset_hip_monoped(kinematics=plants.TwoLinkLeg(0.2, 0.2)),
}


# ---------------------------------------------------------------------- symbolic reference
def _sym_rotation(phi: ca.SX) -> ca.SX:
    c, s = ca.cos(phi), ca.sin(phi)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def _sym_leg_forward(kin: object, t: ca.SX) -> ca.SX:
    """g(theta) in the body frame, written independently of plants.kinematics."""
    if isinstance(kin, RPLeg):
        # (20): theta = (length, angle from the body -z axis, ccw)
        return t[0] * ca.vertcat(-ca.sin(t[1]), -ca.cos(t[1]))
    if isinstance(kin, TwoLinkLeg):
        l1, l2 = kin.thigh, kin.shin
        return -l1 * ca.vertcat(ca.sin(t[0]), ca.cos(t[0])) - l2 * ca.vertcat(
            ca.sin(t[0] + t[1]), ca.cos(t[0] + t[1])
        )
    raise NotImplementedError(f"no reference kinematics for {kin!r}")


@dataclass
class Reference:
    """A robot model plus the compiled CasADi reference functions and valid samples."""

    name: str
    model: plants.FloatingTorsoModel
    n: int
    k: int
    fk: ca.Function  # (q) -> stacked toes a(q), (2k,)
    jac: ca.Function  # (q) -> A = D_q a, (2k, n+3)
    kkt: ca.Function  # (q, qdot, tau) -> (K, rhs)
    samples: list[dict[str, np.ndarray]]


def _build_reference(name: str) -> Reference:
    model = ROBOTS[name]()
    legs = model.legs
    k, n = len(legs), 2 * len(legs)
    q = ca.SX.sym("q", n + 3)
    qd = ca.SX.sym("qd", n + 3)
    theta, p, phi = q[:n], q[n : n + 2], q[n + 2]
    rot = _sym_rotation(phi)

    # actuation matrix B from the actuated flags, actuators in joint order (leg by leg)
    act = [2 * j + i for j, leg in enumerate(legs) for i in range(2) if leg.actuated[i]]
    n_act = len(act)
    tau = ca.SX.sym("tau", n_act) if n_act else ca.SX(0, 1)
    b = np.zeros((n + 3, n_act))
    for col, row in enumerate(act):
        b[row, col] = 1.0

    toes = []
    gamma = model.mass * model.gravity * p[1]
    damping = np.zeros(n + 3)
    for j, leg in enumerate(legs):
        g = _sym_leg_forward(leg.kinematics, theta[2 * j : 2 * j + 2])
        d = ca.DM(list(leg.hip_offset))
        toes.append(p + rot @ (d + g))
        if leg.stiffness:
            length = ca.sqrt(g[0] ** 2 + g[1] ** 2)
            gamma += 0.5 * leg.stiffness * (length - leg.rest_length) ** 2
        damping[2 * j : 2 * j + 2] = leg.damping
    a = ca.vertcat(*toes)
    amat = ca.jacobian(a, q)
    adot_qdot = ca.jacobian(amat @ qd, q) @ qd  # (d/dt A) qdot

    mass = np.zeros((n + 3, n + 3))
    mass[n, n] = mass[n + 1, n + 1] = model.mass
    mass[n + 2, n + 2] = model.inertia
    generalized = (ca.DM(b) @ tau if n_act else ca.DM.zeros(n + 3)) - ca.DM(damping) * qd
    kmat = ca.vertcat(ca.horzcat(ca.DM(mass), amat.T), ca.horzcat(amat, ca.DM.zeros(2 * k, 2 * k)))
    rhs = ca.vertcat(generalized - ca.gradient(gamma, q), -adot_qdot)

    fk = ca.Function("toe_fk", [q], [a])
    jac = ca.Function("contact_jac", [q], [amat])
    kkt = ca.Function("kkt_system", [q, qd, tau], [kmat, rhs])

    rng = np.random.default_rng([SEED, sum(map(ord, name))])
    samples = []
    for _ in range(N_SAMPLES):
        th = np.empty(n)
        for j, leg in enumerate(legs):
            if isinstance(leg.kinematics, RPLeg):
                th[2 * j] = rng.uniform(0.15, 0.4)  # leg length [m]
                th[2 * j + 1] = rng.uniform(-0.8, 0.8)  # leg angle [rad]
            else:  # two-link, knee = +1 branch: theta2 in (0, pi), away from 0 and pi
                assert leg.kinematics.knee == 1
                th[2 * j] = rng.uniform(-0.8, 0.8)
                th[2 * j + 1] = rng.uniform(0.5, 2.6)
        x = np.array([rng.uniform(-1, 1), rng.uniform(0.2, 1.0), rng.uniform(-1, 1)])
        xdot = rng.uniform(-2, 2, size=3)
        qv = np.concatenate([th, x])
        avals = np.asarray(jac(qv))
        thdot = np.linalg.solve(avals[:, :n], -avals[:, n:] @ xdot)
        samples.append(
            {
                "theta": th,
                "x": x,
                "xdot": xdot,
                "toes": np.asarray(fk(qv)).reshape(k, 2),
                "theta_dot": thdot,
                "q": qv,
                "qdot": np.concatenate([thdot, xdot]),
                "tau": rng.uniform(-50, 50, size=n_act),
            }
        )
    return Reference(name, model, n, k, fk, jac, kkt, samples)


@pytest.fixture(scope="module", params=list(ROBOTS), ids=list(ROBOTS))
def ref(request: pytest.FixtureRequest) -> Reference:
    return _build_reference(request.param)


def _solve_reference(ref: Reference, s: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(qddot, ground-on-robot toe forces (k, 2)) from the KKT system."""
    kmat, rhs = ref.kkt(s["q"], s["qdot"], s["tau"])
    sol = np.linalg.solve(np.asarray(kmat), np.asarray(rhs).ravel())
    qddot, lam = sol[: ref.n + 3], sol[ref.n + 3 :]
    return qddot, -lam.reshape(ref.k, 2)


# ---------------------------------------------------------------------- sanity of the reference
def test_samples_are_pinned_and_valid(ref: Reference) -> None:
    """A qdot = 0 for every sample, and the model's forward kinematics reproduces the toes."""
    for s in ref.samples:
        avals = np.asarray(ref.jac(s["q"]))
        np.testing.assert_allclose(avals @ s["qdot"], 0.0, atol=1e-12, rtol=0)
        np.testing.assert_allclose(
            ref.model.toe_positions(s["x"], s["theta"]), s["toes"], atol=1e-12, rtol=0
        )


# ---------------------------------------------------------------------- dynamics cross-check
def test_solve_stance_matches_constrained_lagrangian(ref: Reference) -> None:
    """solve_stance: xddot and toe forces equal the KKT solution; theta, theta_dot too."""
    for s in ref.samples:
        qddot, forces = _solve_reference(ref, s)
        sol = ref.model.solve_stance(s["x"], s["xdot"], s["toes"], s["tau"])
        np.testing.assert_allclose(sol.xddot, qddot[ref.n :], atol=1e-9, rtol=0)
        np.testing.assert_allclose(sol.toe_forces, forces, atol=1e-9, rtol=0)
        np.testing.assert_allclose(sol.theta_dot, s["theta_dot"], atol=1e-9, rtol=0)
        dtheta = np.angle(np.exp(1j * (sol.theta - s["theta"])))
        np.testing.assert_allclose(dtheta, 0.0, atol=1e-12, rtol=0)


def test_public_wrappers_match_constrained_lagrangian(ref: Reference) -> None:
    """stance_acceleration and toe_forces(x, toes, tau, xdot) equal the KKT solution."""
    for s in ref.samples:
        qddot, forces = _solve_reference(ref, s)
        xddot = ref.model.stance_acceleration(s["x"], s["xdot"], s["toes"], s["tau"])
        np.testing.assert_allclose(xddot, qddot[ref.n :], atol=1e-9, rtol=0)
        f = ref.model.toe_forces(s["x"], s["toes"], s["tau"], s["xdot"])
        np.testing.assert_allclose(f, forces, atol=1e-9, rtol=0)
        np.testing.assert_allclose(
            ref.model.joint_velocities(s["x"], s["xdot"], s["toes"]),
            s["theta_dot"],
            atol=1e-9,
            rtol=0,
        )


def test_toe_forces_default_xdot_is_rest(ref: Reference) -> None:
    """toe_forces without xdot equals the KKT forces with the body (and joints) at rest."""
    for s in ref.samples[:5]:
        rest = dict(s, xdot=np.zeros(3), qdot=np.zeros(ref.n + 3))
        _, forces = _solve_reference(ref, rest)
        f = ref.model.toe_forces(s["x"], s["toes"], s["tau"])
        np.testing.assert_allclose(f, forces, atol=1e-9, rtol=0)


def test_joint_acceleration_keeps_toes_pinned(ref: Reference) -> None:
    """The KKT thetaddot (constraint row) equals d/dt of the model's joint_velocities.

    Central difference along the reference motion x(t) = x + t xdot + t^2/2 xddot,
    xdot(t) = xdot + t xddot (its O(t^3) error cancels in the central difference). At
    h = 1e-6 the truncation O(h^2 |d^3 theta/dt^3|) is <~3e-8 here (thetaddot up to ~2e3)
    and the round-off O(eps |theta_dot| / h) ~1e-8, both far below atol = 1e-5.
    """
    h = 1e-6
    for s in ref.samples:
        qddot, _ = _solve_reference(ref, s)
        xdd = qddot[ref.n :]

        def thetadot_at(t: float, s: dict[str, np.ndarray] = s, xdd: np.ndarray = xdd):
            x_t = s["x"] + t * s["xdot"] + 0.5 * t * t * xdd
            return ref.model.joint_velocities(x_t, s["xdot"] + t * xdd, s["toes"])

        fd = (thetadot_at(h) - thetadot_at(-h)) / (2 * h)
        np.testing.assert_allclose(fd, qddot[: ref.n], atol=1e-5, rtol=1e-6)


# ---------------------------------------------------------------------- Table-1 quantities
def test_contact_jacobian_blocks(ref: Reference) -> None:
    """(2)-(3): model A_theta and A_x are the blocks of the symbolic D_q a."""
    for s in ref.samples:
        avals = np.asarray(ref.jac(s["q"]))
        np.testing.assert_allclose(
            ref.model.A_theta(s["x"], s["toes"]), avals[:, : ref.n], atol=1e-12, rtol=0
        )
        np.testing.assert_allclose(
            ref.model.A_x(s["x"], s["toes"]), avals[:, ref.n :], atol=1e-12, rtol=0
        )


def test_A_theta_dagger_T_is_left_inverse(ref: Reference) -> None:
    """(8): A_theta^{dagger T} A_theta^T = I."""
    for s in ref.samples:
        a_theta = ref.model.A_theta(s["x"], s["toes"])
        dag = ref.model.A_theta_dagger_T(s["x"], s["toes"])
        np.testing.assert_allclose(dag @ a_theta.T, np.eye(ref.n), atol=1e-12, rtol=0)


def test_c_phi_is_last_column_of_A_x(ref: Reference) -> None:
    """(10): c_phi = J (a_j - p) stacked equals the phi column of the symbolic A_x."""
    for s in ref.samples:
        avals = np.asarray(ref.jac(s["q"]))
        np.testing.assert_allclose(
            ref.model.c_phi(s["x"], s["toes"]), avals[:, ref.n + 2], atol=1e-12, rtol=0
        )


def test_joint_angles_round_trip(ref: Reference) -> None:
    """Inverse kinematics of (1) recovers the sampled theta (angles compared mod 2 pi)."""
    for s in ref.samples:
        th = ref.model.joint_angles(s["x"], s["toes"])
        diff = th - s["theta"]
        for j, leg in enumerate(ref.model.legs):
            for i, unit in enumerate(leg.kinematics.joint_units):
                if unit == "rad":
                    d = diff[2 * j + i]
                    diff[2 * j + i] = math.remainder(d, 2 * math.pi)
        np.testing.assert_allclose(diff, 0.0, atol=1e-12, rtol=0)


# ---------------------------------------------------------------------- conventions
@pytest.mark.parametrize("phi", np.linspace(-3.0, 3.0, 13))
def test_rotation_derivative_is_J_R(phi: float) -> None:
    """dR/dphi = J R (central difference: error h^2/6 + eps/h ~ 1e-11 at h = 1e-5)."""
    h = 1e-5
    fd = (plants.rotation(phi + h) - plants.rotation(phi - h)) / (2 * h)
    np.testing.assert_allclose(fd, plants.J @ plants.rotation(phi), atol=1e-8, rtol=0)
    # and R itself is the ccw body-to-world rotation used in the reference above
    np.testing.assert_allclose(
        plants.rotation(phi), np.asarray(ca.evalf(_sym_rotation(ca.DM(phi)))), atol=1e-15, rtol=0
    )
