"""The traction-aware QP of Sec. III-B, (27)-(29): ``make_backend("traction_qp", ...)``.

Sign conventions (plants/model.py): ``toe_forces`` is the force of the ground
ON the robot, f; lambda = c_phi^dagger u_phi + v~ (14) is the commanded force of the robot on
the ground, so f = f_0 - lambda with f_0 the toe force at zero effort (springs, damping). The
friction rows (29), F(mu) f_j <= 0, i.e. |f_jx| <= mu f_jz, are written on f.

The reference QP below is built here from the paper, independently of the backend: decision
x = (u_phi, v~) in R^{1+2k},

    phi(x) = Q_phi (u_phi - u_des)^2 + Q_v |v_des + I_bar v~|^2 + eps Q_v |v~|^2   (27)
           = 1/2 x^T H x + g^T x + const,
    H = 2 blockdiag(Q_phi, Q_v (I_bar^T I_bar + eps I)),  g = (-2 Q_phi u_des, 2 Q_v I_bar^T v_des),
    c_phi . v~ = 0                                                                   (28)
    |f_jx| <= mu f_jz,  f = f_0 - (c_phi^dagger u_phi + v~)                          (29)

with u_des = k_p (phi - phi*) + k_d phidot + c_phi . f_0 (15) and, for an underactuated leg
(the UA hopper), Prop. 1's realizability (A_theta^T lambda)_i = 0 on unactuated joints.

Tolerances (never numbers copied from runs)
-------------------------------------------
* Solver accuracy: the shared table ``tests/solver_tolerances.py`` (``TOLERANCES[s].accuracy``,
  from the settings in controllers/tolerances.py), per returned status.
* Where a solution is unique and the QP reduces to an equality-constrained one (no friction
  row active), it is the Tikhonov-regularised Prop. 1 solution; ``RTOL_EXACT`` below.
* Otherwise solutions are compared in the objective's own metric |d|_H = sqrt(d^T H d): for
  convex phi, any feasible x obeys 1/2 |x - x*|_H^2 <= phi(x) - phi(x*) (first-order
  optimality of x*), and each solver stops when its gap / residuals are below tol x (size of
  the objective's terms). This is tight in the directions the objective cares about (pitch
  input, net CoM force) and, correctly, loose in the internal squeezing direction between two
  toes, whose only curvature is 2 eps Q_v (regularize slightly or solvers
  disagree).
"""

from __future__ import annotations

import dataclasses
import math
import re
from functools import cache
from typing import NamedTuple

import numpy as np
import pytest
from numpy.testing import assert_allclose
from solver_tolerances import TOLERANCES, solver_params

import controllers
import plants
from controllers import ControllerError, Status, TemplateCommand, UnknownBackend
from controllers.anchoring.traction_qp import SOLVERS  # daqp, osqp, clarabel
from controllers.conformance import standard_case, standard_task

SOLVER_PARAMS = solver_params(SOLVERS)
TEMPLATES = ("UA", "CFA", "FA")  # hopper (hip only, spring), offset monoped, biped

KP, KD = 20.0, 1.6  # (15) pitch gains of the task
Q_PHI, Q_V = 100.0, 1.0  # (27) weights (the backend's defaults)
REG_DEFAULT = 1e-6  # eps of (27), the backend's default, used where friction binds
REG_SMALL = 1e-9  # eps for the comparisons with Prop. 1 (decoupled)
SAFETY = 10.0  # margin over a solver's stated tolerance (inf- vs 2-norms, row scaling)
EPS_MACH = float(np.finfo(float).eps)

REF_TOL = 1e-9  # tolerances of the cvxpy (Clarabel) reference solve

#: Relative agreement with Prop. 1 when no friction row is active. Budget: the eps bias is
#: <= eps / sigma_min(I_bar on c_phi^perp)^2 <= eps = 1e-9 relative (Tikhonov; sigma_min^2 >= 1
#: because I_bar I_bar^T = 2 I loses at most one direction to c_phi^perp), and exactly
#: 1 - 1/(1 + eps) for one leg; roundoff of the KKT solve is amplified along the squeezing
#: direction by 1 / (2 eps Q_v): EPS_MACH * |g| / (2 eps Q_v) ~ 2e-16 * 5e2 / 2e-9 ~ 5e-5 N,
#: i.e. ~1e-6 of the ~50 N forces here. So 1e-6 relative to each vector's largest entry.
RTOL_EXACT = 1e-6

#: A "hard" instance: Prop. 1's (unconstrained) toe forces leave the cone by more than this [N].
HARD_MARGIN = 1.0
#: An "inside" instance: Prop. 1's toe forces are inside the cone by at least this [N].
INSIDE_MARGIN = 1.0


# ---------------------------------------------------------------------- helpers
#: The paper's QP as printed: the friction rows (29) with the model's mu itself and no effort
#: rows (the backend's defaults add a friction margin and the model's actuator limits; the
#: tests of sections 9-10 check those).
PAPER_FORM = {"friction_margin": 0.0, "actuator_limits": False}


def make_qp(solver: str, **options):
    opts = dict(q_phi=Q_PHI, q_v=Q_V, **PAPER_FORM)
    opts.update(options)
    return controllers.make_backend("traction_qp", solver=solver, **opts)


def make_decoupled():
    return controllers.make_backend("decoupled")


def started(backend, model, legs):
    backend.reset(model, standard_task(legs, pitch_gains=(KP, KD)))
    return backend


def with_friction(model: plants.FloatingTorsoModel, mu: float) -> plants.FloatingTorsoModel:
    """The controller's model with friction coefficient ``mu`` (the QP's rows use it)."""
    return dataclasses.replace(model, friction=mu)


class Instance(NamedTuple):
    model: plants.FloatingTorsoModel
    legs: tuple[int, ...]
    state: plants.HybridState
    command: TemplateCommand


def without_limits(model: plants.FloatingTorsoModel) -> plants.FloatingTorsoModel:
    """The model with unlimited actuators: the paper's robots (it gives no limits), on which
    the pointwise laws the QP is compared with (Prop. 1) apply their efforts unsaturated."""
    unlimited = (math.inf, math.inf)
    legs = tuple(dataclasses.replace(leg, effort_limit=unlimited) for leg in model.legs)
    return dataclasses.replace(model, legs=legs)


def sample_state(template: str, rng: np.random.Generator, limited: bool = False) -> Instance:
    """A random stance state near the standard case (legs far from singular), on the
    catalog robot (``limited``) or the same robot without actuator limits.

    The hopper's CoM is only lowered (pz offset <= 0), so its spring (rest length 0.3 m) stays
    compressed and the leg tilts < 20 deg: f_0 lies inside the mu = 1 cone and zero commanded
    force is feasible for (29), as the paper assumes (Sec. III-B).
    """
    model, base, command = standard_case(template)
    model = model if limited else without_limits(model)
    low = np.array([-0.03, -0.03, -0.5])  # [m, m, rad] around the standard case
    high = np.array([0.03, 0.0 if template == "UA" else 0.03, 0.5])
    x = base.x + rng.uniform(low, high)
    xdot = rng.uniform(-2.0, 2.0, 3)
    state = plants.initial_state(model, x, xdot, toes=base.toes.copy())
    return Instance(model, state.stance_legs, state, command)


def with_command(inst: Instance, phi_target: float, force) -> Instance:
    cmd = TemplateCommand("push", float(phi_target), inst.command.template, force=np.array(force))
    return inst._replace(command=cmd)


def true_toe_forces(inst: Instance, tau: np.ndarray) -> np.ndarray:
    """Force of the ground on the robot for efforts tau, from the plant itself."""
    sub = inst.model.restrict(inst.legs)
    tau_stance = np.asarray(tau)[inst.model.actuator_slice(inst.legs)]
    return sub.toe_forces(
        inst.state.x, inst.state.toes[list(inst.legs)], tau_stance, inst.state.xdot
    )


def cone_violation(forces: np.ndarray, mu: float) -> float:
    """max_j (|f_jx| - mu f_jz) [N]: <= 0 inside every friction cone (29)."""
    forces = np.asarray(forces).reshape(-1, 2)
    return float(np.max(np.abs(forces[:, 0]) - mu * forces[:, 1]))


def distance_to_cone(p: np.ndarray, mu: float) -> float:
    """Euclidean distance of a planar force p from the cone {|x| <= mu z} [N]."""
    if abs(p[0]) <= mu * p[1]:
        return 0.0
    best = float(np.linalg.norm(p))  # the apex
    for ray in (np.array([mu, 1.0]), np.array([-mu, 1.0])):
        ray = ray / np.linalg.norm(ray)
        t = float(p @ ray)
        if t > 0:
            best = min(best, float(np.linalg.norm(p - t * ray)))
    return best


def x_of(res) -> np.ndarray:
    """The QP's decision vector (u_phi, v~) from a ControlResult."""
    return np.concatenate(([res.u_phi], np.asarray(res.u_T, dtype=float)))


class PaperQP:
    """(27)-(29) for one instance, from the paper and the plant's Table 1 quantities only."""

    def __init__(self, inst: Instance, reg: float, mu: float | None):
        model, legs, state, cmd = inst
        sub = model.restrict(legs)
        toes = state.toes[list(legs)]
        x, xdot = state.x, state.xdot
        k = len(legs)
        self.k, self.reg, self.mu = k, reg, mu
        self.f0 = sub.toe_forces(x, toes, np.zeros(sub.m), xdot).ravel()  # zero effort
        self.c = sub.c_phi(x, toes)
        self.c_dag = sub.c_phi_dagger(x, toes)
        self.A_theta = sub.A_theta(x, toes)
        self.passive = np.setdiff1d(np.arange(sub.n), sub.actuator_joints)
        self.u_des = KP * (x[2] - cmd.phi_target) + KD * xdot[2] + float(self.c @ self.f0)
        self.v_des = np.asarray(cmd.force, dtype=float)
        self.i_bar = np.tile(np.eye(2), (1, k))
        nv = 1 + 2 * k
        h = np.zeros((nv, nv))
        h[0, 0] = 2 * Q_PHI
        h[1:, 1:] = 2 * Q_V * (self.i_bar.T @ self.i_bar + reg * np.eye(2 * k))
        self.H = h
        self.g = np.concatenate(([-2 * Q_PHI * self.u_des], 2 * Q_V * self.i_bar.T @ self.v_des))
        self.L = np.hstack((self.c_dag[:, None], np.eye(2 * k)))  # lambda = L x

    def toe_forces(self, x: np.ndarray) -> np.ndarray:
        return (self.f0 - self.L @ x).reshape(-1, 2)

    def objective(self, x: np.ndarray) -> float:
        """phi(x) of (27) (with the eps term)."""
        u, v = x[0], x[1:]
        return float(
            Q_PHI * (u - self.u_des) ** 2
            + Q_V * np.sum((self.v_des + self.i_bar @ v) ** 2)
            + self.reg * Q_V * np.sum(v**2)
        )

    def solve_reference(self) -> np.ndarray | None:
        """cvxpy solve of (27)-(29); None if not 'optimal' (skips the test without cvxpy)."""
        cp = pytest.importorskip("cvxpy")
        u = cp.Variable()
        v = cp.Variable(2 * self.k)
        lam = self.c_dag * u + v
        f = self.f0 - lam
        cost = (
            Q_PHI * cp.square(u - self.u_des)
            + Q_V * cp.sum_squares(self.v_des + self.i_bar @ v)
            + self.reg * Q_V * cp.sum_squares(v)
        )
        cons = [self.c @ v == 0]
        if self.passive.size:  # Prop. 1: B tau = A_theta^T lambda must vanish where B does
            cons.append((self.A_theta.T @ lam)[self.passive] == 0)
        if self.mu is not None:
            cons += [cp.abs(f[2 * j]) <= self.mu * f[2 * j + 1] for j in range(self.k)]
        prob = cp.Problem(cp.Minimize(cost), cons)
        prob.solve(solver="CLARABEL", tol_gap_abs=REF_TOL, tol_gap_rel=REF_TOL, tol_feas=REF_TOL)
        if prob.status != "optimal":
            return None
        return np.concatenate(([float(u.value)], np.asarray(v.value, dtype=float)))

    def h_norm(self, d: np.ndarray) -> float:
        return math.sqrt(max(float(d @ self.H @ d), 0.0))

    def h_radius(self, x_star: np.ndarray, tol: float) -> float:
        """Bound on |x - x*|_H for a solution meeting relative tolerance ``tol``.

        |x - x*|_H^2 <= 2 (phi(x) - phi(x*)); solvers stop on gaps / residuals relative to the
        size of the objective's terms, S = |g||x| + x^T H x + |H x + g||x| (the last is the
        multipliers' share, |A^T y||x|, since H x* + g = -A^T y at the optimum).
        """
        x = x_star
        size = max(
            1.0,
            np.linalg.norm(self.g) * np.linalg.norm(x)
            + float(x @ self.H @ x)
            + np.linalg.norm(self.H @ x + self.g) * np.linalg.norm(x),
        )
        return math.sqrt(2.0 * SAFETY * tol * size)


def solver_tol(solver: str, status: Status) -> float:
    accuracy = TOLERANCES[solver].accuracy
    assert status in accuracy, f"{solver} returned status {status!r}"
    return accuracy[status]


def feasibility_tol(solver: str, status: Status, res) -> float:
    """Allowed violation of a constraint row of the QP: each solver's primal tolerance is
    relative to the magnitude of the row values (forces [N], efforts) and iterates."""
    scale = max(
        1.0,
        float(np.max(np.abs(res.toe_forces))),
        float(np.max(np.abs(x_of(res)))),
        float(np.max(np.abs(res.tau))),
    )
    return SAFETY * solver_tol(solver, status) * scale


#: Recomputing toe forces from tau through the 2x2 leg Jacobians is roundoff only: RP-leg
#: Jacobians have condition ~ 1 / leg length, and the legs here are >= ~3 cm long (hips at
#: >= 0.14 - 0.2 sin 0.6 m height), so ~1e2 * EPS_MACH << 1e-9 relative to the largest force.
RTOL_PLANT = 1e-9


class Pool(NamedTuple):
    hard: list  # (Instance, PaperQP at REG_DEFAULT, x_ref)
    net_infeasible: list  # (Instance, distance of Prop. 1's net force to the cone)
    inside: list  # Instance


@cache
def pool(template: str) -> Pool:
    """Deterministic random instances, classified by where Prop. 1's toe forces fall."""
    rng = np.random.default_rng({"UA": 11, "CFA": 12, "FA": 13}[template])
    dec = None
    hard, net, inside = [], [], []
    for _ in range(2000):
        if len(hard) >= 10 and len(net) >= 6 and len(inside) >= 6:
            break
        base = sample_state(template, rng)
        if dec is None:
            dec = started(make_decoupled(), base.model, base.legs)
        mu = base.model.friction
        if rng.random() < 0.7:  # large template forces and pitch errors
            inst = with_command(
                base, rng.uniform(-1.0, 1.0), rng.uniform([-200.0, -50.0], [200.0, 300.0])
            )
        else:  # gentle: mostly vertical force, small pitch error
            inst = with_command(
                base,
                base.state.x[2] + rng.uniform(-0.1, 0.1),
                rng.uniform([-20.0, 60.0], [20.0, 150.0]),
            )
        ref_res = dec.compute(0.0, inst.state, inst.command)
        viol = cone_violation(ref_res.toe_forces, mu)
        if viol > HARD_MARGIN:
            d_net = distance_to_cone(ref_res.toe_forces.sum(axis=0), mu)
            if d_net > HARD_MARGIN and len(net) < 6:
                net.append((inst, d_net))
            if len(hard) < 10:
                qp = PaperQP(inst, REG_DEFAULT, mu)
                x_ref = qp.solve_reference()
                if x_ref is not None:
                    hard.append((inst, qp, x_ref))
        elif viol < -INSIDE_MARGIN and len(inside) < 6:
            inside.append(inst)
    assert len(hard) == 10 and len(net) == 6 and len(inside) == 6, (
        f"{template}: could not draw enough instances ({len(hard)}, {len(net)}, {len(inside)})"
    )
    return Pool(hard, net, inside)


def random_instances(template: str, n: int, seed: int, limited: bool = False) -> list[Instance]:
    rng = np.random.default_rng(seed)
    model, state, command = standard_case(template)
    model = model if limited else without_limits(model)
    state = plants.initial_state(model, state.x, state.xdot, toes=state.toes)
    out = [Instance(model, state.stance_legs, state, command)]
    for _ in range(n):
        base = sample_state(template, rng, limited)
        out.append(
            with_command(base, rng.uniform(-1.0, 1.0), rng.uniform([-150.0, 0.0], [150.0, 250.0]))
        )
    return out


# ---------------------------------------------------------------------- 1. no friction = Prop. 1
@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_without_friction_rows_the_qp_is_prop1(solver, template):
    """(27)-(28) alone: u_phi = u_des and I_bar v~ = -v_des projected, i.e. exactly (14)."""
    instances = random_instances(template, 10, seed=100 + TEMPLATES.index(template))
    model, legs = instances[0].model, instances[0].legs
    qp = started(make_qp(solver, reg=REG_SMALL, friction=False), model, legs)
    dec = started(make_decoupled(), model, legs)
    for inst in instances:  # one persistent solver through all of them
        res = qp.compute(0.0, inst.state, inst.command)
        want = dec.compute(0.0, inst.state, inst.command)
        assert res.status is Status.OK and res.fallback == ""
        for got, exp, what in (
            (res.tau, want.tau, "tau"),
            (res.toe_forces, want.toe_forces, "toe_forces"),
        ):
            atol = RTOL_EXACT * max(1.0, float(np.max(np.abs(exp))))
            assert_allclose(got, exp, rtol=RTOL_EXACT, atol=atol, err_msg=f"{what} {template}")
        # pitch input untouched: H is block diagonal and (28) does not involve u_phi
        assert_allclose(res.u_phi, want.u_phi, rtol=RTOL_EXACT, atol=RTOL_EXACT)
        v = np.asarray(res.u_T)
        if len(legs) == 1:
            # one leg: minimizing Q_v|v_des + v|^2 + eps Q_v|v|^2 on c_phi^perp shrinks Prop.
            # 1's v~ by exactly Q_v / (Q_v (1 + eps))
            v = v * (1.0 + REG_SMALL)
        atol = RTOL_EXACT * max(1.0, float(np.max(np.abs(want.u_T))))
        assert_allclose(v, want.u_T, rtol=RTOL_EXACT, atol=atol)


REG_LARGE = 0.1  # an eps large enough for its effect to be measured


@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_regularization_is_eps_q_v_times_v_squared(solver, template):
    """With a large eps, (27)-(28) still has the closed form of its KKT system
    [[H, E^T], [E, 0]] [x; y] = [-g; 0] (E: (28) and realizability rows), and for one leg
    Prop. 1's v~ shrunk by exactly 1 / (1 + eps). Tolerance: a solver meeting tol on the
    residuals (relative to |g|, |H x|) is within tol * scale * |K^-1|_2 of the solution."""
    instances = random_instances(template, 4, seed=200 + TEMPLATES.index(template))
    model, legs = instances[0].model, instances[0].legs
    qp = started(make_qp(solver, reg=REG_LARGE, friction=False), model, legs)
    dec = started(make_decoupled(), model, legs)
    for inst in instances:
        res = qp.compute(0.0, inst.state, inst.command)
        paper = PaperQP(inst, REG_LARGE, None)
        rows = [np.concatenate(([0.0], paper.c))]
        rows += [(paper.A_theta.T @ paper.L)[q] for q in paper.passive]
        e = np.array(rows)
        nv, ne = paper.H.shape[0], len(rows)
        kkt = np.block([[paper.H, e.T], [e, np.zeros((ne, ne))]])
        x_star = np.linalg.solve(kkt, np.concatenate((-paper.g, np.zeros(ne))))[:nv]
        scale = max(1.0, float(np.max(np.abs(paper.g))), float(np.max(np.abs(paper.H @ x_star))))
        atol = (
            SAFETY * solver_tol(solver, res.status) * scale * np.linalg.norm(np.linalg.inv(kkt), 2)
        )
        assert_allclose(x_of(res), x_star, rtol=0, atol=atol)
        if len(legs) == 1:
            want = dec.compute(0.0, inst.state, inst.command)
            assert_allclose(np.asarray(res.u_T) * (1 + REG_LARGE), want.u_T, rtol=0, atol=atol)


# ---------------------------------------------------------------------- 2. friction respected
@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_friction_cone_holds_on_hard_instances_and_matches_reference(solver, template):
    p = pool(template)
    model, legs = p.hard[0][0].model, p.hard[0][0].legs
    mu = model.friction
    qp = started(make_qp(solver, reg=REG_DEFAULT, friction=True), model, legs)
    for inst, ref, x_ref in p.hard:
        res = qp.compute(0.0, inst.state, inst.command)
        tol = solver_tol(solver, res.status)
        # an "almost solved" answer is used, and says so (ControlResult.fallback)
        expected = "inaccurate solution used" if res.status is Status.INACCURATE else ""
        assert res.fallback == expected
        ftol = feasibility_tol(solver, res.status, res)
        # predicted force of the ground on the robot (the QP's own rows)
        assert cone_violation(res.toe_forces, mu) <= ftol, res.toe_forces
        # the plant's toe forces for the returned efforts: the same, and in the cone
        true = true_toe_forces(inst, res.tau)
        scale = max(1.0, float(np.max(np.abs(true))))
        assert_allclose(true, res.toe_forces, rtol=RTOL_PLANT, atol=RTOL_PLANT * scale)
        assert cone_violation(true, mu) <= ftol + RTOL_PLANT * scale, true
        # the backend's prediction is f_0 - lambda for its own (u_phi, v~)
        assert_allclose(
            res.toe_forces, ref.toe_forces(x_of(res)), rtol=RTOL_PLANT, atol=RTOL_PLANT * scale
        )
        # the same minimizer as the independent cvxpy formulation, in the objective's metric
        radius = ref.h_radius(x_ref, tol) + ref.h_radius(x_ref, REF_TOL)
        assert ref.h_norm(x_of(res) - x_ref) <= radius, (x_of(res), x_ref)


@pytest.mark.parametrize("template", TEMPLATES)
def test_solvers_agree_with_each_other_when_friction_binds(template):
    for solver in SOLVERS:
        pytest.importorskip(solver)
    p = pool(template)
    model, legs = p.hard[0][0].model, p.hard[0][0].legs
    backends = {s: started(make_qp(s, reg=REG_DEFAULT), model, legs) for s in SOLVERS}
    for inst, ref, x_ref in p.hard:
        results = {s: b.compute(0.0, inst.state, inst.command) for s, b in backends.items()}
        for i, a in enumerate(SOLVERS):
            for b in SOLVERS[i + 1 :]:
                ra, rb = results[a], results[b]
                radius = ref.h_radius(x_ref, solver_tol(a, ra.status)) + ref.h_radius(
                    x_ref, solver_tol(b, rb.status)
                )
                dist = ref.h_norm(x_of(ra) - x_of(rb))
                assert dist <= radius, f"{a} vs {b}: |dx|_H = {dist:.3g} > {radius:.3g}"


@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_zero_friction_means_no_tangential_toe_force(solver):
    """mu = 0: the rows only fix f_x = 0, so the unilateral row -f_z <= 0 is added."""
    inst, _, _ = pool("FA").hard[0]
    qp = started(make_qp(solver), with_friction(inst.model, 0.0), inst.legs)
    for inst, _, _ in pool("FA").hard[:4]:
        res = qp.compute(0.0, inst.state, inst.command)
        ftol = feasibility_tol(solver, res.status, res)
        assert np.all(np.abs(res.toe_forces[:, 0]) <= ftol), res.toe_forces
        assert np.all(res.toe_forces[:, 1] >= -ftol), res.toe_forces
    assert res.problem.constraints == 1 + 2 * 2 + 2


# ---------------------------------------------------------------------- 3. what binding trades
@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_binding_friction_trades_pitch_or_com_force_not_the_cone(solver, template):
    """If Prop. 1's net toe force is outside the cone, no toe-force split inside the cones
    (a convex cone: sums stay inside) can give it, so the QP must give up u_phi or F_T.

    Net force on the robot N = I_bar (f_0 - c_phi^dagger u_phi - v~), so for the QP's
    solution |N_qp - N_dec| <= |I_bar c_phi^dagger| |u_phi - u_des| + |I_bar (v~ - v~_dec)|,
    and |N_qp - N_dec| >= dist(N_dec, cone)."""
    p = pool(template)
    model, legs = p.net_infeasible[0][0].model, p.net_infeasible[0][0].legs
    mu = model.friction
    qp = started(make_qp(solver, reg=REG_DEFAULT), model, legs)
    dec = started(make_decoupled(), model, legs)
    for inst, d_net in p.net_infeasible:
        res = qp.compute(0.0, inst.state, inst.command)
        want = dec.compute(0.0, inst.state, inst.command)
        ftol = feasibility_tol(solver, res.status, res)
        paper = PaperQP(inst, REG_DEFAULT, mu)
        assert_allclose(res.extras["u_phi_des"], want.u_phi, rtol=1e-12, atol=1e-12)
        i_bar = paper.i_bar
        trade = float(np.linalg.norm(i_bar @ paper.c_dag)) * abs(res.u_phi - want.u_phi) + float(
            np.linalg.norm(i_bar @ (np.asarray(res.u_T) - np.asarray(want.u_T)))
        )
        assert trade >= d_net - ftol, (trade, d_net)
        assert cone_violation(res.toe_forces, mu) <= ftol
        # the unconstrained minimizer is infeasible, so the constrained one is on the boundary
        assert cone_violation(res.toe_forces, mu) >= -ftol, res.toe_forces


@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_friction_rows_change_nothing_when_prop1_is_inside_the_cone(solver, template):
    """With no row active the QP is (27)-(28), i.e. Prop. 1 (test 1). daqp (empty working set)
    and OSQP (polished on the empty active set) then solve the same equality-constrained KKT
    system as without the rows: RTOL_EXACT. Clarabel's interior point keeps every slack
    positive and stops on a relative gap, so only the objective metric is guaranteed."""
    p = pool(template)
    model, legs = p.inside[0].model, p.inside[0].legs
    qp = started(make_qp(solver, reg=REG_SMALL, friction=True), model, legs)
    dec = started(make_decoupled(), model, legs)
    for inst in p.inside:
        res = qp.compute(0.0, inst.state, inst.command)
        want = dec.compute(0.0, inst.state, inst.command)
        tol = solver_tol(solver, res.status)
        assert res.fallback == ""
        if solver == "clarabel":
            paper = PaperQP(inst, REG_SMALL, model.friction)
            x_dec = x_of(want)  # the eps -> 0 minimizer; its O(eps) bias is negligible in |.|_H
            # one radius for the solver, one (ample) for x_dec's O(eps) bias, ~eps |v| |H|^1/2
            assert paper.h_norm(x_of(res) - x_dec) <= 2 * paper.h_radius(x_dec, tol)
            continue
        for got, exp in ((res.tau, want.tau), (res.toe_forces, want.toe_forces)):
            atol = RTOL_EXACT * max(1.0, float(np.max(np.abs(exp))))
            assert_allclose(got, exp, rtol=RTOL_EXACT, atol=atol)
        assert_allclose(res.u_phi, want.u_phi, rtol=RTOL_EXACT, atol=RTOL_EXACT)


# ---------------------------------------------------------------------- 4. problem size
@pytest.mark.parametrize(
    "template, friction, mu, limits",
    [
        ("FA", True, None, False),
        ("FA", False, None, False),
        ("FA", True, 0.0, False),
        ("FA", True, None, True),
        ("CFA", True, None, False),
        ("CFA", False, None, True),
        ("UA", True, None, False),
    ],
)
def test_problem_size(template, friction, mu, limits):
    model, state, command = standard_case(template)
    legs = state.stance_legs
    k = len(legs)
    sub = model.restrict(legs)
    n_passive = sub.n - sub.m
    torque_limits = np.full(model.m, 1e3) if limits else ()
    own = model if mu is None else with_friction(model, mu)
    qp = started(
        make_qp("daqp", friction=friction, actuator_limits=limits, torque_limits=torque_limits),
        own,
        legs,
    )
    size = qp.compute(0.0, state, command).problem
    assert size.variables == 1 + 2 * k
    # Hessian upper triangle: Q_phi, then Q_v (I_bar^T I_bar + eps I): 2k diagonal entries and
    # one off-diagonal I_2 block (2 entries) per pair of legs
    assert size.nnz_objective == 1 + 2 * k + 2 * (k * (k - 1) // 2)
    # the paper's count (Sec. IV-B2.b): objective triangle + orthogonality row (28) (2k)
    assert size.nnz_paper == size.nnz_objective + 2 * k
    if template == "FA":
        assert size.nnz_paper == 11  # 7 + 4, as printed
    if k == 1:
        assert size.nnz_paper == 5  # 3 + 2
    rows = 1 + n_passive  # (28) and Prop. 1 realizability
    if friction:
        rows += 2 * k + (k if mu == 0.0 else 0)  # (29), plus -f_z <= 0 when mu = 0
    if limits:
        rows += sub.m
    assert size.constraints == rows
    # (28) touches v~ only (2k); every other row one leg's (u_phi, v~_j): 3 entries
    assert size.nnz_constraints == 2 * k + 3 * (rows - 1)


# ---------------------------------------------------------------------- 5. torque limits
@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_torque_limits_are_respected(solver, template):
    instances = random_instances(template, 4, seed=300 + TEMPLATES.index(template))
    model, legs = instances[0].model, instances[0].legs
    mu = model.friction
    free = started(make_qp(solver), model, legs)
    for inst in instances:
        tau_free = free.compute(0.0, inst.state, inst.command).tau
        # half of what the unlimited QP uses (floor 0.5 N / N m keeps every limit positive)
        limits = np.maximum(0.5 * np.abs(tau_free), 0.5)
        qp = started(make_qp(solver, actuator_limits=True, torque_limits=limits), model, legs)
        res = qp.compute(0.0, inst.state, inst.command)
        assert res.fallback == ""
        ftol = feasibility_tol(solver, res.status, res)
        assert np.all(np.abs(res.tau) <= limits + ftol), (res.tau, limits)
        if np.any(np.abs(tau_free) > limits + ftol):
            # the unlimited minimizer is cut off: some row (torque or friction) is active
            active = np.max(np.abs(res.tau) - limits) >= -ftol or (
                cone_violation(res.toe_forces, mu) >= -ftol
            )
            assert active, (res.tau, limits, res.toe_forces)
        true = true_toe_forces(inst, res.tau)
        scale = max(1.0, float(np.max(np.abs(true))))
        assert cone_violation(true, mu) <= ftol + RTOL_PLANT * scale


# ---------------------------------------------------------------------- 6. fallback
def nan_force(command: TemplateCommand) -> TemplateCommand:
    return command._replace(force=np.array([math.nan, 40.0]))


def assert_zero_force_fallback(res, model, state, legs):
    assert res.status is not Status.OK
    assert res.fallback == "zero toe force"
    assert np.all(np.isfinite(res.tau)) and np.all(res.tau == 0.0), res.tau
    assert math.isfinite(res.u_phi)
    # lambda = 0: the predicted toe force is the zero-effort one, f_0 (finite)
    sub = model.restrict(legs)
    f0 = sub.toe_forces(state.x, state.toes[list(legs)], np.zeros(sub.m), state.xdot)
    assert_allclose(res.toe_forces, f0, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_nan_template_force_is_rejected_before_the_solver(solver, template):
    """A non-finite template force is a clear ControllerError (field, value), never a silent
    NaN and never handed to the solver: on a fresh and on a warm solver."""
    model, state, command = standard_case(template)
    legs = state.stance_legs
    for warm in (False, True):
        qp = started(make_qp(solver), model, legs)
        if warm:
            qp.compute(0.0, state, command)
        with pytest.raises(ControllerError, match=r"force = \[nan, 40.0\] N"):
            qp.compute(0.0, state, nan_force(command))


@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_backend_recovers_after_a_nan_command(solver, template):
    """After a rejected NaN command the persistent solver still answers like a fresh one."""
    model, state, command = standard_case(template)
    legs = state.stance_legs
    qp = started(make_qp(solver), model, legs)
    qp.compute(0.0, state, command)
    with pytest.raises(ControllerError):
        qp.compute(0.0, state, nan_force(command))
    res = qp.compute(0.0, state, command)
    assert res.status is Status.OK, res.status
    fresh = started(make_qp(solver), model, legs).compute(0.0, state, command)
    paper = PaperQP(Instance(model, legs, state, command), REG_DEFAULT, model.friction)
    tol = solver_tol(solver, res.status)
    assert paper.h_norm(x_of(res) - x_of(fresh)) <= 2 * paper.h_radius(x_of(fresh), tol)


def test_osqp_warm_start_is_not_poisoned_by_a_non_finite_solve():
    """If OSQP ever returns a non-finite iterate, the next solve does not warm-start from it."""
    from controllers.solvers import make_solver

    h = np.diag([2.0, 2.0])
    a = np.eye(2)
    solver = make_solver("osqp")
    solver.setup(h, np.array([1.0, -1.0]), a, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    solver.update(f=np.array([np.nan, 1.0]))
    assert solver.solve().status is not Status.OK
    solver.update(f=np.array([1.0, -1.0]))
    sol = solver.solve()
    assert sol.status is Status.OK
    np.testing.assert_allclose(sol.x, [-0.5, 0.5], atol=1e-7)


@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_iteration_limit_falls_back_to_zero_toe_force(solver, template):
    model, state, command = standard_case(template)
    legs = state.stance_legs
    qp = started(make_qp(solver, max_iter=1), model, legs)
    for _ in range(2):  # setup call and warm call
        assert_zero_force_fallback(qp.compute(0.0, state, command), model, state, legs)


@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_iteration_limit_is_reported_as_time_limit(solver):
    """Our vocabulary: iteration and time limits are TIME_LIMIT (as the adapters map daqp's
    EXIT_ITERLIMIT, OSQP's OSQP_MAX_ITER_REACHED and Clarabel's MaxIterations)."""
    model, state, command = standard_case("FA")
    qp = started(make_qp(solver, max_iter=1), model, state.stance_legs)
    assert qp.compute(0.0, state, command).status is Status.TIME_LIMIT


# ---------------------------------------------------------------------- 7. bad input
def test_misspelled_solver_suggests_the_close_match():
    with pytest.raises(UnknownBackend, match=re.escape("did you mean 'daqp'")):
        controllers.make_backend("traction_qp", solver="daqpp")


@pytest.mark.parametrize(
    "field, value, shown",
    [
        ("q_phi", -1.0, "q_phi = -1 1/(N m)^2 is out of range; allowed: > 0 1/(N m)^2"),
        ("q_v", 0.0, "q_v = 0 1/N^2 is out of range; allowed: > 0 1/N^2"),
        ("reg", -1e-3, "reg = -0.001 is out of range; allowed: >= 0"),
        ("friction", "yes", "friction = 'yes'; allowed: true or false"),
        (
            "torque_limits",
            [1.0, 0.0],
            "torque_limits = (1.0, 0.0); allowed: any number of finite values > 0 N or N m",
        ),
        ("max_iter", -1, "max_iter = -1; allowed: an integer from 0 to 1000000"),
        ("max_iter", 2.5, "max_iter = 2.5; allowed: an integer from 0 to 1000000"),
        ("solver", "xyz", "solver = 'xyz': unknown solver 'xyz' (allowed: daqp, osqp, clarabel)"),
    ],
)
def test_bad_option_names_the_field(field, value, shown):
    """Each option error starts with the field, shows the value and the allowed range."""
    with pytest.raises(ControllerError) as info:
        controllers.make_backend("traction_qp", **{field: value})
    assert str(info.value).startswith(shown), str(info.value)


def test_torque_limits_of_the_wrong_length_are_refused_at_reset():
    model, state, _ = standard_case("FA")
    qp = make_qp("daqp", actuator_limits=True, torque_limits=[10.0, 10.0])
    with pytest.raises(
        ControllerError, match=re.escape(f"torque_limits has 2 entries; expected {model.m}")
    ):
        qp.reset(model, standard_task(state.stance_legs))


# ---------------------------------------------------------------------- 8. persistent solver
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_one_persistent_solver_per_stance(solver):
    hard = pool("FA").hard
    model, legs = hard[0][0].model, hard[0][0].legs
    qp = started(make_qp(solver), model, legs)
    first = None
    for inst, ref, x_ref in hard[:5]:
        res = qp.compute(0.0, inst.state, inst.command)
        first = qp.solver if first is None else first
        assert qp.solver is first  # updated in place, not rebuilt
        # update() wrote every piece of data: a freshly built solver gives the same minimizer
        fresh = started(make_qp(solver), model, legs).compute(0.0, inst.state, inst.command)
        radius = ref.h_radius(x_ref, solver_tol(solver, res.status)) + ref.h_radius(
            x_ref, solver_tol(solver, fresh.status)
        )
        assert ref.h_norm(x_of(res) - x_of(fresh)) <= radius
    # a new stance rebuilds (the old object is kept alive, so ids cannot be recycled)
    started(qp, model, legs)
    inst = hard[0][0]
    qp.compute(0.0, inst.state, inst.command)
    assert qp.solver is not None and qp.solver is not first
    # ... also for a different contact set: one leg of the biped, a 3-variable problem
    second = qp.solver
    x, xdot, toes = inst.state.x, inst.state.xdot, inst.state.toes
    one = plants.initial_state(model, x, xdot, toes=toes, contact=(False, True))
    started(qp, model, one.stance_legs)
    res = qp.compute(0.0, one, inst.command)
    assert qp.solver is not second and qp.solver is not first
    assert res.problem.variables == 3 and res.problem.nnz_paper == 5
    assert res.tau.shape == (model.m,) and np.all(res.tau[model.actuator_slice((0,))] == 0.0)
    fresh = started(make_qp(solver), model, (1,)).compute(0.0, one, inst.command)
    paper = PaperQP(Instance(model, (1,), one, inst.command), REG_DEFAULT, model.friction)
    x_fresh = x_of(fresh)
    assert paper.h_norm(x_of(res) - x_fresh) <= 2 * paper.h_radius(
        x_fresh, solver_tol(solver, fresh.status)
    )


# ---------------------------------------------------------------------- 9. the model's limits
INACC = "inaccurate solution used"
#: The backend's default friction margin (controllers.tolerances.FRICTION_MARGIN).
FRICTION_MARGIN = controllers.make_backend("traction_qp").options.friction_margin


def make_default_qp(solver: str, **options):
    """The backend as the study runs it: the friction margin and the model's limits."""
    return controllers.make_backend("traction_qp", solver=solver, q_phi=Q_PHI, q_v=Q_V, **options)


@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_the_models_limits_bound_the_efforts_exactly(solver, template):
    """By default the effort rows carry the controller's model's ``effort_limits``: the
    returned efforts never exceed them (exactly - the round-off of the solver's primal
    tolerance is clipped, ``limit_roundoff`` within it), so the plant clips nothing; where
    the unlimited QP needs more, the solution sits on the boundary of an effort or friction
    row (reported in ``active_limit_rows`` / ``active_friction_rows``)."""
    instances = random_instances(template, 8, seed=400 + TEMPLATES.index(template), limited=True)
    model, legs = instances[0].model, instances[0].legs
    peaks = model.effort_limits
    limited = np.isfinite(peaks)
    free = started(make_qp(solver, friction_margin=FRICTION_MARGIN), model, legs)
    qp = started(make_default_qp(solver), model, legs)
    mu_c = (1 - FRICTION_MARGIN) * model.friction
    cut = 0
    for inst in instances:
        res = qp.compute(0.0, inst.state, inst.command)
        assert res.status in (Status.OK, Status.INACCURATE) and res.fallback in ("", INACC)
        assert np.all(np.abs(res.tau[limited]) <= peaks[limited])
        ftol = feasibility_tol(solver, res.status, res)
        assert res.extras["limit_roundoff"] <= ftol
        assert cone_violation(res.toe_forces, mu_c) <= ftol
        tau_free = free.compute(0.0, inst.state, inst.command).tau
        if np.any(np.abs(tau_free[limited]) > peaks[limited] + ftol):
            cut += 1
            on_limit = np.max(np.abs(res.tau[limited]) - peaks[limited]) >= -ftol
            on_cone = cone_violation(res.toe_forces, mu_c) >= -ftol
            assert on_limit or on_cone, (res.tau, res.toe_forces)
            assert res.extras["active_limit_rows"] + res.extras["active_friction_rows"] >= 1
    assert cut >= 3  # the limits bind in most of these instances (not a vacuous check)


@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_a_finite_torque_speed_line_derates_the_bounds_at_the_joint_speeds(solver):
    """With finite no-load speeds the bounds are the plant's own (plants.effort_bounds at the
    joint speeds of (2) with the toe fixed, as the plant evaluates them at the control
    instant): the efforts stay within them exactly and some bind on a derated bound."""
    model = plants.offset_hip_monoped(no_load_speed=(1.5, 20.0))
    rng = np.random.default_rng(17)
    qp = None
    derated = 0
    for _ in range(12):
        inst = sample_state("CFA", rng, limited=True)
        state = plants.initial_state(model, inst.state.x, inst.state.xdot, toes=inst.state.toes)
        command = TemplateCommand(
            "push", rng.uniform(-1, 1), "CFA", force=rng.uniform([-150, 0], [150, 250])
        )
        if qp is None:
            qp = started(make_default_qp(solver), model, state.stance_legs)
        res = qp.compute(0.0, state, command)
        speeds = model.joint_velocities(state.x, state.xdot, state.toes)
        bounds = plants.effort_bounds(model.effort_limits, model.no_load_speeds, speeds)
        assert np.all(res.tau >= bounds.lower) and np.all(res.tau <= bounds.upper)
        ftol = feasibility_tol(solver, res.status, res)
        below_peak = np.minimum(-bounds.lower, bounds.upper) < model.effort_limits
        on = (res.tau >= bounds.upper - ftol) | (res.tau <= bounds.lower + ftol)
        derated += int(np.any(on & below_peak))
    assert derated >= 1


@pytest.mark.parametrize("template", TEMPLATES)
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_the_friction_margin_is_honoured(solver, template):
    """The rows (29) use mu_c = (1 - friction_margin) mu: on the hard instances the toe
    forces stay in the mu_c cone, so inside the model's cone by margin mu f_z; where Prop. 1's
    net force is outside every cone the solution is on the mu_c boundary, not on mu's."""
    p = pool(template)
    model, legs = p.hard[0][0].model, p.hard[0][0].legs
    mu = model.friction
    mu_c = (1 - FRICTION_MARGIN) * mu
    qp = started(make_qp(solver, friction_margin=FRICTION_MARGIN), model, legs)
    for inst, _, _ in p.hard:
        res = qp.compute(0.0, inst.state, inst.command)
        ftol = feasibility_tol(solver, res.status, res)
        f = res.toe_forces
        assert cone_violation(f, mu_c) <= ftol
        assert np.all(mu * f[:, 1] - np.abs(f[:, 0]) >= FRICTION_MARGIN * mu * f[:, 1] - ftol)
    for inst, _ in p.net_infeasible:
        res = qp.compute(0.0, inst.state, inst.command)
        f = res.toe_forces
        # on the mu_c boundary to sqrt(tol) (an interior point stays inside by ~sqrt(tol)),
        # far from the mu boundary, margin mu f_z away
        scale = max(1.0, float(np.abs(f).max()))
        tol = math.sqrt(solver_tol(solver, res.status)) * scale
        assert abs(cone_violation(f, mu_c)) <= tol
        assert tol < 0.1 * FRICTION_MARGIN * mu * f[:, 1].max()


@pytest.mark.parametrize(
    "options, shown",
    [
        ({"friction_margin": 0.95}, "friction_margin = 0.95 is out of range; allowed: >= 0"),
        ({"actuator_limits": "yes"}, "actuator_limits = 'yes'; allowed: true or false"),
        (
            {"actuator_limits": False, "torque_limits": (10.0, 10.0)},
            "torque_limits = (10.0, 10.0) with actuator_limits = false; allowed: torque_limits",
        ),
    ],
)
def test_bad_limit_options_name_the_field(options, shown):
    with pytest.raises(ControllerError) as info:
        controllers.make_backend("traction_qp", **options)
    assert str(info.value).startswith(shown), str(info.value)


# ---------------------------------------------------------------------- 10. the monoped leap
@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_monoped_leap_under_the_limits_is_realizable(solver, record_property):
    """The scenario's leap with unilateral contact and the catalog's limits: no slip, no
    pull (f_z >= -eps m_b g), no command clipped by the plant, efforts within the limits,
    every applied toe force at a control instant in the mu_c cone. The liftoff errors are
    recorded, not asserted: the QP is pointwise and trades, step by step, the template force
    it is given against the pitch (Q_phi >> Q_v) inside the limits, so it meets the target
    exactly when the template's forces are realizable; a leap template whose push servo asks
    for several times the shank's 150 N cannot be anchored to the target by any pointwise
    law (the oracle shows the task itself is feasible)."""
    from study.scenarios import get_scenario

    spec = get_scenario("monoped_leap")
    cfg = dataclasses.replace(spec.default_config(), contact_model="unilateral")
    run = spec.run(cfg, "traction_qp", solver)
    tr, plant = run.trajectory, run.plant
    assert tr.termination == "liftoff" and not tr.events_named("slip")
    weight = plant.mass * plant.gravity
    assert np.min(tr.contact_extremes.min_normal_force) >= -plants.CONTACT_TOLERANCE * weight
    assert np.array_equal(tr.tau, tr.tau_commanded)
    peaks = np.abs(tr.tau).max(axis=0)
    assert np.all(peaks <= plant.effort_limits)
    stance = tr.contact[:, 0].astype(bool)
    f = tr.toe_forces[stance, 0]
    mu_c = (1 - FRICTION_MARGIN) * plant.friction
    tol = SAFETY * TOLERANCES[solver].accuracy[Status.OK] * float(np.abs(f).max())
    assert np.all(np.abs(f[:, 0]) <= mu_c * f[:, 1] + tol)
    lo = run.liftoff
    record_property("liftoff_velocity", list(lo.xdot[:2]))
    record_property("velocity_error", float(np.hypot(*(np.array(lo.xdot[:2]) - (-2.0, 2.0)))))
    record_property("pitch_error", float(abs(lo.x[2] - run.phi_target)))
    record_property("peak_efforts", peaks.tolist())


@pytest.mark.parametrize("solver", SOLVER_PARAMS)
def test_the_scalar_path_reports_the_general_paths_active_rows(solver):
    """The one-leg scalar path counts its active friction and effort rows from the forces
    and efforts it computes; the general path from the rows of A: the same counts."""
    instances = random_instances("CFA", 10, seed=500, limited=True)
    model, legs = instances[0].model, instances[0].legs
    fast, general = (started(make_default_qp(solver), model, legs) for _ in range(2))
    assert fast.fast
    general.fast = False
    seen = set()
    for inst in instances:
        a = fast.compute(0.0, inst.state, inst.command).extras
        b = general.compute(0.0, inst.state, inst.command).extras
        for key in ("active_friction_rows", "active_limit_rows"):
            assert a[key] == b[key], (key, a, b)
        seen.add((a["active_friction_rows"] > 0, a["active_limit_rows"] > 0))
    assert len(seen) >= 2  # different row sets bind across the instances
