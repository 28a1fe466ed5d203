"""The batch MPC of App. D, (43)-(44): ``controllers.anchoring.mpc_model``, ``make_backend("mpc")``.

Conventions (controllers/anchoring/mpc_model.py): MPC state
y = (p_x, p_z, phi, pdot_x, pdot_z, phidot); Upsilon = (f_x, f_z) is the toe force of the
ROBOT ON THE GROUND (lambda), so App. D's friction rows A_mu u <= 0 read
|f_x| <= -mu f_z, f_z <= 0. The model (App. D, one toe at a) is

    M_x xddot + G = -A_x^T Upsilon,  M_x = diag(m, m, i),  G = (0, m g, 0),
    A_x^T = [I_2; (J (a - p))^T],  J = [[0, -1], [1, 0]].

Everything reference-side below is built here from those formulas (or by brute force:
matrix powers, step-by-step rollouts, finite differences, RK4, the non-condensed cvxpy
problem), independently of the structured code under test.

Tolerances (none copied from a run)
-----------------------------------
* Round-off ``RTOL_ROUNDOFF = 1e-12``: rollouts / batch products / condensed sums of
  N <= 100 terms of O(1)-conditioned products accumulate ~N * eps ~ 2e-14 relative; 1e-12
  leaves a 50x margin for the inf-norm over entries of different size.
* QP solutions (relative inf-norm of the planned forces) and friction-row feasibility:
  the shared per-solver table ``tests/solver_tolerances.py`` (``plan_rtol``, ``primal``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from solver_tolerances import TOLERANCES, solver_params

import plants
import study.scenarios.base as scenario_base
from common.errors import ParameterError
from controllers import (
    ControllerError,
    Status,
    TemplateCommand,
    TemplateReference,
    UnknownBackend,
    make_backend,
)
from controllers.anchoring.mpc import PAPER_WEIGHTS, MPCBackend
from controllers.anchoring.mpc_model import (
    LinearModel,
    batch_matrices,
    condensed_cost,
    discretize,
    dynamics,
    linearize,
)
from controllers.conformance import standard_case, standard_task
from study.scenarios import get_scenario

EPS = float(np.finfo(float).eps)
DT = 1e-3  # App. D: 1 ms
N = 100  # App. D: horizon 100
RTOL_ROUNDOFF = 1e-12
J = np.array([[0.0, -1.0], [1.0, 0.0]])
UPS_NONZERO = np.array([12.0, -35.0])  # pushing down and forward on the ground [N]
FORMS = {
    "paper": {"form": "paper"},
    "fast-cone": {"form": "fast", "cone": True},
    "fast-rows": {"form": "fast", "cone": False},
}
MONOPED = get_scenario("monoped_leap")

#: Push weights of the tuned variant of the leap test (App. D's wait weights kept).
TUNED_WEIGHTS = {"q_push": (0.0, 0.0, 50.0, 2000.0, 2000.0, 10.0), "r_push": (0.002, 0.002, 0.0)}


# ---------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def case():
    """(model, state, command, y0, toe, params) of the standard monoped stance case."""
    model, state, command = standard_case("CFA")
    y0 = np.concatenate((state.x, state.xdot))
    toe = np.asarray(state.toes[0], float)
    params = (model.mass, model.inertia, model.gravity)
    return model, state, command, y0, toe, params


def hand_dynamics(y, ups, toe, params):
    """App. D's f(y, Upsilon) from M_x xddot + G = -A_x^T Upsilon, written out here."""
    m, inertia, g = params
    p = y[:2]
    a_xt = np.vstack((np.eye(2), (J @ (toe - p))[None, :]))  # A_x^T, 3 x 2
    acc = -np.linalg.solve(np.diag([m, m, inertia]), a_xt @ ups + np.array([0.0, m * g, 0.0]))
    return np.concatenate((y[3:], acc))


def rel_err(x, ref):
    return float(np.abs(np.asarray(x) - ref).max() / np.abs(ref).max())


def backend(model, state, **options) -> MPCBackend:
    b = make_backend("mpc", **options)
    b.reset(model, standard_task(state.stance_legs))  # the 1 kHz loop
    return b


def push_command(target, phi_target=-0.6):
    return TemplateCommand(
        "push", phi_target, "CFA", reference=TemplateReference(np.asarray(target, float))
    )


def cone_slack(plan, mu):
    """w = T Upsilon of the cone coordinates, T = [[-1, -mu], [1, -mu]] (w >= 0: in the cone)."""
    return np.column_stack((-plan[:, 0] - mu * plan[:, 1], plan[:, 0] - mu * plan[:, 1]))


# --------------------------------------------------------------- 1. batch form and ZOH
@pytest.mark.parametrize("ups0", [np.zeros(2), UPS_NONZERO], ids=["Upsilon0=0", "Upsilon0!=0"])
def test_batch_matrices_reproduce_the_stepwise_rollout(case, ups0):
    """Ybar = S_y y0 + S_u Ubar (43) equals y_{k+1} = A y_k + B u_k stepped N times, with
    random forces and the constant third input u_3 = 1; S_y's top block is I_6 (App. D
    prints I_3) and S_u's top block row is zero."""
    _, _, _, y0, toe, params = case
    a, b = discretize(linearize(y0, ups0, toe, params), DT)
    s_y, s_u = batch_matrices(LinearModel(a, b), N)
    assert s_y.shape == (6 * (N + 1), 6) and s_u.shape == (6 * (N + 1), 3 * N)
    assert_array_equal(s_y[:6], np.eye(6))
    assert not s_u[:6].any()
    rng = np.random.default_rng(1)
    u = np.column_stack((rng.normal(0, 60.0, (N, 2)), np.ones(N)))
    ys = [y0]
    for k in range(N):
        ys.append(a @ ys[-1] + b @ u[k])
    steps = np.concatenate(ys)
    assert rel_err(s_y @ y0 + s_u @ u.ravel(), steps) <= RTOL_ROUNDOFF


def _rk4_flow(aug, dt, substeps):
    """Phi(dt) of Phi' = aug Phi, Phi(0) = I, by classical RK4."""
    h = dt / substeps
    phi = np.eye(aug.shape[0])
    for _ in range(substeps):
        k1 = aug @ phi
        k2 = aug @ (phi + h / 2 * k1)
        k3 = aug @ (phi + h / 2 * k2)
        k4 = aug @ (phi + h * k3)
        phi = phi + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return phi


@pytest.mark.parametrize("ups0", [np.zeros(2), UPS_NONZERO], ids=["nilpotent", "series"])
def test_zoh_matches_rk4_of_the_continuous_model_with_held_input(case, ups0):
    """[A_d B_d] equals the flow over dt of ydot = A_c y + B_c u with u held (the augmented
    generator [A_c B_c; 0 0]), integrated by RK4 in 20 substeps. With Upsilon0 = 0 A_c^2 = 0
    (closed-form path), otherwise A_c^2 != 0 (expm path).

    Tolerance: A_c = [[0, I], [K, 0]] with K nonzero only in the phi row's p columns, so
    K^2 = 0, A_c^4 = 0 and the augmented generator is nilpotent (aug^5 = 0, asserted): each
    RK4 step is the degree-4 Taylor polynomial of expm, hence exact; only round-off remains.
    """
    _, _, _, y0, toe, params = case
    cont = linearize(y0, ups0, toe, params)
    nilpotent = not np.any(cont.A @ cont.A)
    assert nilpotent == (not np.any(ups0))
    aug = np.zeros((9, 9))
    aug[:6, :6], aug[:6, 6:] = cont.A, cont.B
    assert not np.any(np.linalg.matrix_power(aug, 5))
    flow = _rk4_flow(aug, DT, 20)
    disc = discretize(cont, DT)
    assert rel_err(disc.A, flow[:6, :6]) <= RTOL_ROUNDOFF
    assert rel_err(disc.B, flow[:6, 6:]) <= RTOL_ROUNDOFF
    assert_array_equal(flow[6:, 6:], np.eye(3))


# ------------------------------------------------------------------- 2. linearization
def test_linearization_at_zero_force_is_three_double_integrators(case):
    """Upsilon0 = 0: A_c = [[0, I], [0, 0]] exactly; B_c = [-M^{-1} A_x^T, c] below zero
    position rows, with c = -M^{-1}(G - Gamma0 x0) = (0, 0, 0, 0, -g, 0) (Gamma0 = 0)."""
    _, _, _, y0, toe, params = case
    m, inertia, g = params
    a_c, b_c = linearize(y0, np.zeros(2), toe, params)
    expected_a = np.zeros((6, 6))
    expected_a[:3, 3:] = np.eye(3)
    assert_array_equal(a_c, expected_a)
    expected_b = np.zeros((6, 3))
    a_xt = np.vstack((np.eye(2), (J @ (toe - y0[:2]))[None, :]))
    expected_b[3:, :2] = -np.diag([1 / m, 1 / m, 1 / inertia]) @ a_xt
    expected_b[:, 2] = [0.0, 0.0, 0.0, 0.0, -g, 0.0]
    # one multiply and one divide per entry in CasADi and here: a few ulps
    assert_allclose(b_c, expected_b, rtol=4 * EPS, atol=0)


def test_linearization_matches_finite_differences_and_corrected_affine_term(case):
    """Upsilon0 != 0: (i) the nonlinear f of mpc_model equals App. D's f written out here;
    (ii) A_c = df/dy and B_U = df/dUpsilon equal central differences; (iii) A_c has App. D's
    form [[0, I], [-M^{-1} Gamma0, 0]], Gamma0 = [[0, 0], [(J Upsilon0)^T, 0]]; (iv) the
    affine column equals f(y0, U0) - A_c y0 - B_U U0 = -M^{-1}(G - Gamma0 x0), the corrected
    sign, and not App. D's printed -M^{-1}(G + Gamma0 x0).

    FD tolerance: f is linear in the velocities and at most bilinear in (p, Upsilon), so
    central differences have no truncation error (third derivatives vanish) and only the
    round-off eps |f| / h of the difference quotient remains (x 64 for the sum of terms).
    """
    _, _, _, y0, toe, params = case
    m, inertia, g = params
    u0 = UPS_NONZERO
    f0 = dynamics(y0, u0, toe, params)
    assert_allclose(f0, hand_dynamics(y0, u0, toe, params), rtol=8 * EPS, atol=8 * EPS)
    a_c, b_c = linearize(y0, u0, toe, params)
    h = 1e-3
    scale = max(1.0, float(np.abs(f0).max()))
    tol = 64 * EPS * scale / h
    fd_a = np.column_stack(
        [
            (dynamics(y0 + h * e, u0, toe, params) - dynamics(y0 - h * e, u0, toe, params))
            / (2 * h)
            for e in np.eye(6)
        ]
    )
    fd_b = np.column_stack(
        [
            (dynamics(y0, u0 + h * e, toe, params) - dynamics(y0, u0 - h * e, toe, params))
            / (2 * h)
            for e in np.eye(2)
        ]
    )
    assert_allclose(a_c, fd_a, rtol=0, atol=tol)
    assert_allclose(b_c[:, :2], fd_b, rtol=0, atol=tol)
    m_inv = np.diag([1 / m, 1 / m, 1 / inertia])
    gamma0 = np.zeros((3, 3))
    gamma0[2, :2] = J @ u0
    paper_a = np.zeros((6, 6))
    paper_a[:3, 3:] = np.eye(3)
    paper_a[3:, :3] = -m_inv @ gamma0
    assert_allclose(a_c, paper_a, rtol=4 * EPS, atol=0)
    affine = b_c[:, 2]
    assert_allclose(affine, f0 - a_c @ y0 - b_c[:, :2] @ u0, rtol=0, atol=8 * EPS * scale)
    x0, grav = y0[:3], np.array([0.0, m * g, 0.0])
    corrected = np.concatenate((np.zeros(3), -m_inv @ (grav - gamma0 @ x0)))
    printed = np.concatenate((np.zeros(3), -m_inv @ (grav + gamma0 @ x0)))
    assert_allclose(affine, corrected, rtol=0, atol=8 * EPS * scale)
    assert np.abs(affine - printed).max() > 1e3 * 8 * EPS * scale  # the printed sign is wrong


# ------------------------------------------------------------------- 3. condensing
def _random_spd(rng, n, rank=None):
    f = rng.normal(size=(n, rank or n))
    return f @ f.T


@pytest.mark.parametrize("with_affine", [False, True], ids=["u3-input", "affine"])
@pytest.mark.parametrize("ups0", [np.zeros(2), UPS_NONZERO], ids=["nilpotent", "generic"])
def test_condensed_cost_equals_the_batch_matrix_formula(case, ups0, with_affine):
    """condensed_cost == H = 2 (S_u^T Qbar S_u + Rbar), f = 2 S_u^T Qbar (S_y y0 + c-response
    - Ybar*) - 2 Rbar u*, Qbar = blockdiag(Q, ..., Q, P) (App. D's f without its stray
    leading R^T), with S_y, S_u from batch_matrices; non-diagonal symmetric Q, P != Q, a
    full R and u* != 0. ``affine`` (the fast form's substituted u_3 = 1) enters through its
    free response sum_{j<k} A^j c; without it the paper's 3-column B is condensed."""
    _, _, _, y0, toe, params = case
    a, b = discretize(linearize(y0, ups0, toe, params), DT)
    nilpotent = not np.any((a - np.eye(6)) @ (a - np.eye(6)))
    assert nilpotent == (not np.any(ups0))
    rng = np.random.default_rng(7)
    q = _random_spd(rng, 6, rank=4)  # PSD, singular, dense
    p = _random_spd(rng, 6)
    ref = y0 + rng.normal(0, 0.3, (N + 1, 6))
    if with_affine:
        b_in, affine = b[:, :2], b[:, 2]
    else:
        b_in, affine = b, None
    m = b_in.shape[1]
    r = _random_spd(rng, m) * 1e-2
    u_ref = rng.normal(0, 5.0, m)
    cost = condensed_cost(LinearModel(a, b_in), N, y0, ref, q, p, r, u_ref=u_ref, affine=affine)

    s_y, s_u = batch_matrices(LinearModel(a, b_in), N)
    free = s_y @ y0
    if with_affine:
        s_c = batch_matrices(LinearModel(a, affine[:, None]), N)[1]
        free = free + s_c @ np.ones(N)
    q_bar = np.kron(np.eye(N + 1), q)
    q_bar[-6:, -6:] = p
    r_bar = np.kron(np.eye(N), r)
    h_ref = 2 * (s_u.T @ q_bar @ s_u + r_bar)
    f_ref = 2 * s_u.T @ q_bar @ (free - ref.ravel()) - 2 * r_bar @ np.tile(u_ref, N)
    assert cost.H.shape == (m * N, m * N)
    assert rel_err(cost.H, h_ref) <= RTOL_ROUNDOFF
    assert rel_err(cost.f, f_ref) <= RTOL_ROUNDOFF
    assert rel_err(cost.free.ravel(), free) <= RTOL_ROUNDOFF


# ------------------------------------------------------------------- 4. nnz(H) = 70000
@pytest.mark.parametrize("mode", ["wait", "push"])
def test_paper_form_hessian_has_70000_nonzeros(case, mode):
    """App. D at Upsilon0 = 0, N = 100, its diagonal weights: nnz(H) = 70000 = 7/9 of 300^2
    (in each 3x3 block only (f_x, u_3) and (u_3, f_x) vanish: f_x moves p_x and phi, u_3
    = gravity only p_z), from condensed_cost and as ``nnz_paper`` of a paper-form replan."""
    model, state, command, y0, toe, params = case
    q, r = (np.diag(w) for w in PAPER_WEIGHTS[mode])
    lin = discretize(linearize(y0, np.zeros(2), toe, params), DT)
    ref = np.tile(command.reference.target, (N + 1, 1))
    cost = condensed_cost(lin, N, y0, ref, q, q, r)
    assert np.count_nonzero(cost.H) == 70000 == 7 * 300**2 // 9
    blocks = cost.H.reshape(N, 3, N, 3).transpose(0, 2, 1, 3)
    zero = blocks == 0
    assert zero[:, :, 0, 2].all() and zero[:, :, 2, 0].all()
    assert np.count_nonzero(zero) == 2 * N * N

    b = backend(model, state, form="paper", horizon=N)
    res = b.compute(0.0, state, command._replace(mode=mode))
    assert res.extras["replanned"] == 1.0
    assert res.problem.nnz_paper == 70000
    assert res.problem.variables == 3 * N
    # upper triangle: the 300 diagonal entries and half of the other 69700
    assert res.problem.nnz_objective == 300 + (70000 - 300) // 2


# ------------------------------------------------------------------- 5. forms and solvers
HARD_TARGET = (0.0, 0.0, -0.6, -4.0, -0.3, 0.0)  # -2.8 m/s in x within the horizon: cone binds


def _instance(case, name):
    model, state, command, *_ = case
    return model, state, (command if name == "easy" else push_command(HARD_TARGET))


def _plan(model, state, command, ups0=None, **options):
    b = backend(model, state, horizon=N, relinearize_upsilon=ups0 is not None, **options)
    if ups0 is not None:  # linearize about this force (the generic condensing path)
        b.plan = np.tile(ups0, (N, 1))
    res = b.replan(0.0, state, command)
    assert res.status is Status.OK and res.fallback == ""
    return b.plan.copy(), b


@pytest.mark.parametrize("limits", [False, True], ids=["no-limits", "limits"])
@pytest.mark.parametrize("relin", [False, True], ids=["Upsilon0=0", "Upsilon0!=0"])
@pytest.mark.parametrize("name", ["easy", "hard"])
def test_forms_and_solvers_give_the_same_plan(case, name, relin, limits, record_property):
    """Paper form (3N inputs, A_g, A_mu), fast form in cone coordinates (bounds, plus the
    effort rows) and with friction rows, and the non-condensed cvxpy problem plan the same
    toe forces; every solver matches the daqp plan to its stated tolerance (module
    docstring). ``easy``: the conformance case, no friction row active; ``hard``: a push
    target far from the current velocity, many cone rows active (the cone of the planning
    mu_c = (1 - friction_margin) mu). ``limits``: the model's actuator limits as effort rows
    (App. D's problem without them); some bind in both instances (asserted, so the check of
    the rows in every form is not vacuous)."""
    model, state, command = _instance(case, name)
    ups0 = UPS_NONZERO if relin else None
    opts_limits = {"actuator_limits": limits}
    ref, b = _plan(model, state, command, ups0, **opts_limits)  # daqp, fast, cone coordinates
    mu = b.mu
    assert mu == (1 - b.options.friction_margin) * model.friction
    scale = float(np.abs(ref).max())
    slack = cone_slack(ref, mu)
    active = int(np.count_nonzero(slack <= 1e-6 * scale))
    record_property("active_cone_rows", active)
    if name == "easy":
        assert active == 0 and np.all(ref[:, 1] < -1e-6 * scale)
    else:
        assert active >= N // 5  # at least 20 of the 200 rows bind
    tau = np.abs(np.einsum("kij,kj->ki", _stage_rows(b, state), ref))
    peaks = model.effort_limits
    if limits:  # within the limits, on them in some stages
        tol = TOLERANCES["daqp"].primal(scale) + RTOL_ROUNDOFF * peaks
        assert np.all(tau <= peaks + tol)
        binding = int(np.count_nonzero(tau >= peaks - tol))
        record_property("active_limit_rows", binding)
        assert binding > 0
    else:  # App. D's plan needs more than the actuators have
        assert np.any(tau > peaks)
    pytest.importorskip("cvxpy")
    ref_cvx, _ = _plan(model, state, command, ups0, solver="cvxpy", **opts_limits)
    errors = {"cvxpy-reference": rel_err(ref_cvx, ref)}
    assert errors["cvxpy-reference"] <= TOLERANCES["cvxpy"].plan_rtol
    for form, opts in FORMS.items():
        for solver in ("daqp", "osqp", "clarabel"):
            plan, _ = _plan(model, state, command, ups0, solver=solver, **opts, **opts_limits)
            errors[f"{form}/{solver}"] = err = rel_err(plan, ref)
            assert err <= TOLERANCES[solver].plan_rtol, (form, solver, err)
    record_property("max_rel_error_by_form_solver", errors)


def _stage_rows(b: MPCBackend, state) -> np.ndarray:
    """W_k^T (N, 2, 2) of the first plan of a stance: the re-plan state's leg Jacobian at
    every stage (no previous prediction), from the plant model itself."""
    toes = state.toes[list(state.stance_legs)]
    jac = b.full_model.restrict(state.stance_legs).A_theta(state.x, toes)
    return np.tile(jac.T, (b.N, 1, 1))


def test_cvxpy_reference_is_strict_by_default(case):
    """The backend's test reference (``solver="cvxpy"``) at its default settings agrees with
    the exact daqp plan to the reference tolerance sqrt(1e-12) (strict by default)."""
    pytest.importorskip("cvxpy")
    model, state, command = _instance(case, "hard")
    ref, _ = _plan(model, state, command)
    plan, _ = _plan(model, state, command, solver="cvxpy")
    assert rel_err(plan, ref) <= TOLERANCES["cvxpy"].plan_rtol


# ------------------------------------------------------------------- closed-loop helper
class RecordingMPC(MPCBackend):
    """The MPC backend, keeping (t, result, plan, linearization force) and the effort rows
    of every replan."""

    def __init__(self, options):
        super().__init__(options)
        self.log = []
        self.rows_log = []  # the effort rows of every replan (None without limits)

    def _stage_data(self, t, y0, toes):
        stages = super()._stage_data(t, y0, toes)
        self.last_rows = stages.rows
        return stages

    def replan(self, t, state, command):
        ups0 = (
            self.plan[0].copy()
            if (self.options.relinearize_upsilon and self.plan is not None)
            else np.zeros(2)
        )
        res = super().replan(t, state, command)
        self.log.append((t, res, self.plan.copy(), ups0))
        self.rows_log.append(self.last_rows)
        return res


def _recorded_leap(monkeypatch, variant, controller_model=None, run_kwargs=None, **options):
    made = []

    def factory(name, **opts):
        if name != "mpc":
            return make_backend(name, **opts)
        made.append(RecordingMPC(MPCBackend.Options(**opts)))
        return made[-1]

    monkeypatch.setattr(scenario_base, "make_backend", factory)
    run = MONOPED.run(
        backend="mpc",
        variant=variant,
        controller_model=controller_model,
        backend_options=options,
        **(run_kwargs or {}),
    )
    assert len(made) == 1
    return run, made[0]


# ------------------------------------------------------------------- 6. friction cone
@pytest.mark.parametrize(
    ("solver", "options", "mu"),
    solver_params(
        [
            ("daqp", {"form": "fast", "cone": True}, None),
            ("daqp", {"form": "paper"}, None),
            ("osqp", {"form": "fast", "cone": False}, None),
            ("daqp", {"form": "fast", "cone": True}, 0.3),
        ],
        ids=["daqp-cone", "daqp-paper", "osqp-rows", "daqp-cone-mu0.3"],
    ),
)
def test_every_planned_force_is_in_the_friction_cone(monkeypatch, solver, options, mu):
    """Along the closed-loop leap every replan's whole plan satisfies |f_x| <= -mu f_z + tol
    and f_z <= tol (lambda convention), tol from the solver's primal tolerance mapped through
    the cone coordinates (f_z = -(w_1 + w_2) / 2 mu) plus round-off; the cone binds in many
    of them (asserted, so the check is not vacuous). ``mu``: the controller's model's
    friction coefficient (the plant's, 1, by default), whose mu_c the MPC's rows use."""
    own = None if mu is None else dataclasses.replace(plants.offset_hip_monoped(), friction=mu)
    run, b = _recorded_leap(
        monkeypatch,
        "paper",
        controller_model=own,
        solver=solver,
        **options,
    )
    assert run.trajectory.termination == "liftoff"
    assert len(b.log) >= 5
    mu = b.mu  # the planning mu_c = (1 - friction_margin) mu
    assert mu == (1 - b.options.friction_margin) * (1.0 if own is None else 0.3)
    binding = 0
    for t, res, plan, _ in b.log:
        assert res.status is Status.OK, (t, res.status)
        scale = float(np.abs(plan).max())
        tol = TOLERANCES[solver].primal(scale) * (1 + 1 / mu) + 16 * EPS * scale
        assert np.all(np.abs(plan[:, 0]) <= -mu * plan[:, 1] + tol), t
        assert np.all(plan[:, 1] <= tol), t
        binding += int(np.any(cone_slack(plan, mu) <= 1e-6 * scale))
    assert binding >= 3


# ------------------------------------------------------------------- 7. closed-loop leap
def _liftoff(run):
    lo = run.liftoff
    assert lo is not None, f"no liftoff: {run.trajectory.termination}"
    v = np.array(lo.xdot[:2])
    return (
        v,
        float(np.linalg.norm(v - np.array(run.target_velocity))),
        abs(lo.x[2] - run.phi_target),
    )


#: App. D as printed: its weights and a constant per-mode target.
APP_D = {"weights": "paper", "reference": "constant"}
#: The paper's setting for the App. D tests: pinned toes and a robot without actuator limits
#: (the paper gives none; the catalog's limits are this study's, and the paper template's
#: push asks for several times them, see ``test_mpc_leap_under_the_limits_is_realizable``).
PAPER_ROBOT = plants.offset_hip_monoped(effort_limit=(math.inf, math.inf))
PAPER_SETTING = {
    "config": dataclasses.replace(MONOPED.default_config(), contact_model="pinned"),
    "plant": PAPER_ROBOT,
    "controller_model": PAPER_ROBOT,
}


def test_mpc_leap_with_paper_weights(monkeypatch, record_property):
    """Paper variant, total-momentum guard, App. D weights and constant targets, in the
    paper's setting (pinned toes, no actuator limits): lifts off in push (template_mode 2 at
    the last logged step), relinearizing at the measured state at least every recompute
    period (10 steps), |phi - phi*| <= 0.1 rad at liftoff, the liftoff velocity within
    0.3 m/s of the decoupled backend's on the same template controller and within 0.4 m/s
    of the target (issue bounds). The wait target is the template's wait height over the toe
    (``CFALeap._reference``); with the touchdown height instead the target error was
    0.41 m/s."""
    setting = dict(PAPER_SETTING)
    own = setting.pop("controller_model")
    run, b = _recorded_leap(monkeypatch, "paper", own, setting, **APP_D)
    tr = run.trajectory
    assert tr.termination == "liftoff"
    assert tr.diagnostics["template_mode"][-1] == 2
    stance = np.flatnonzero(tr.contact[:, 0])
    replans = np.flatnonzero(tr.diagnostics["replanned"] == 1)
    assert replans[0] == stance[0]
    assert np.diff(replans).max() <= round(b.options.recompute_period / b.task.control_period)
    logged = [t for t, *_ in b.log]
    assert_array_equal(logged[: len(replans)], tr.t[replans])
    # a re-plan at the release instant itself is the trial's last call, whose row the
    # simulator does not log (the trial ends at that liftoff)
    assert logged[len(replans) :] in ([], [tr.final_state.t])
    for _, _, _, ups0 in b.log:
        assert not ups0.any()  # default: Upsilon0 = 0 at the measured state
    v, v_err, phi_err = _liftoff(run)
    v_dec, v_err_dec, _ = _liftoff(
        MONOPED.run(backend="decoupled", variant="paper", **PAPER_SETTING)
    )
    record_property("mpc_paper_weights_liftoff_velocity", v.tolist())
    record_property("mpc_paper_weights_target_error", v_err)
    record_property("mpc_paper_weights_pitch_error", phi_err)
    record_property("decoupled_liftoff_velocity", v_dec.tolist())
    record_property("decoupled_target_error", v_err_dec)
    record_property("mpc_vs_decoupled", float(np.linalg.norm(v - v_dec)))
    assert phi_err <= 0.1
    assert np.linalg.norm(v - v_dec) <= 0.3
    assert v_err <= 0.4


def test_mpc_leap_tuned_push_weights_meets_the_target(record_property):
    """With push weights (0, 0, 50, 2000, 2000, 10), R = (0.002, 0.002, 0) (App. D's wait
    weights and constant targets kept), in the paper's setting, the MPC leap lifts off
    within 0.4 m/s of (-2, 2), in push, |phi - phi*| <= 0.1 rad."""
    tuned = MONOPED.variant("paper_tuned").options(MONOPED.default_config(), "mpc")
    assert tuned == TUNED_WEIGHTS  # the study's paper_tuned variant runs these weights
    run = MONOPED.run(
        backend="mpc", variant="paper", backend_options={**APP_D, **tuned}, **PAPER_SETTING
    )
    assert run.trajectory.termination == "liftoff"
    assert run.trajectory.diagnostics["template_mode"][-1] == 2
    v, v_err, phi_err = _liftoff(run)
    record_property("mpc_tuned_liftoff_velocity", v.tolist())
    record_property("mpc_tuned_target_error", v_err)
    record_property("mpc_tuned_pitch_error", phi_err)
    assert v_err <= 0.4
    assert phi_err <= 0.1


def test_mpc_leap_paper_literal_alpha_guard_is_reported(record_property):
    """App. D's literal guard (alpha about psi = angle(p - a), momentum="alpha") runs to
    liftoff; its errors are recorded, not asserted (the alpha of (31) is shifted by the
    pitch transient)."""
    run = MONOPED.run(backend="mpc", variant="paper_alpha")
    record_property("mpc_alpha_guard_termination", run.trajectory.termination)
    v, v_err, phi_err = _liftoff(run)
    record_property("mpc_alpha_guard_liftoff_velocity", v.tolist())
    record_property("mpc_alpha_guard_target_error", v_err)
    record_property("mpc_alpha_guard_pitch_error", phi_err)
    assert math.isfinite(v_err) and math.isfinite(phi_err)


# ------------------------------------------------------------------- 8. fallbacks
@pytest.mark.parametrize("solver", solver_params(MPCBackend.solvers))
def test_iteration_limit_without_previous_plan_falls_back_to_zero_force(case, solver):
    """A solve stopped at one iteration (``max_iter=1``) on the hard instance (the cone
    binds, so no solver finishes in one step) on the first replan: status TIME_LIMIT,
    fallback 'zero toe force', the plan is zero and tau finite (zero)."""
    model, state, command = _instance(case, "hard")
    b = backend(model, state, solver=solver, max_iter=1)
    res = b.compute(0.0, state, command)
    assert res.extras["replanned"] == 1.0
    assert res.fallback == "zero toe force"
    assert_array_equal(b.plan, np.zeros((b.N, 2)))
    assert np.all(np.isfinite(res.tau)) and not res.tau.any()
    assert res.status is Status.TIME_LIMIT


POISON = solver_params(
    [
        ("daqp", {}),
        ("daqp", {"form": "paper"}),
        ("daqp", {"cone": False}),
        ("osqp", {}),
        ("clarabel", {}),
        ("cvxpy", {}),
    ],
    ids=["daqp-cone", "daqp-paper", "daqp-rows", "osqp", "clarabel", "cvxpy"],
)


@pytest.mark.parametrize(("solver", "options"), POISON)
def test_failed_replan_keeps_the_previous_plan(case, solver, options):
    """A replan at t = 10 ms with a NaN in the reference fails: the status is not OK, the
    fallback is 'previous plan', the stored plan is the previous one (same array, same
    plan time) and the applied force is the previous plan's entry 10 steps on; tau finite."""
    model, state, command, *_ = case
    b = backend(model, state, solver=solver, **options)
    first = b.compute(0.0, state, command)
    assert first.status is Status.OK and first.fallback == ""
    previous, t_prev = b.plan, b.t_plan
    target = np.array(command.reference.target, float)
    target[2] = np.nan
    res = b.compute(0.01, state, command._replace(reference=TemplateReference(target)))
    assert res.extras["replanned"] == 1.0
    assert res.status is not Status.OK
    assert res.fallback.startswith("previous plan")
    assert b.plan is previous and b.t_plan == t_prev
    assert_array_equal(res.u_T, previous[10])
    assert np.all(np.isfinite(res.tau))


# ------------------------------------------------------------------- 9. bad input
BAD_OPTIONS = [
    ({"horizon": 0}, ParameterError, r"horizon = 0; allowed: an integer from 1 to 1000$"),
    ({"horizon": 2.5}, ParameterError, r"horizon = 2\.5; allowed: an integer from 1 to"),
    ({"horizon": 1001}, ParameterError, r"horizon = 1001; allowed: an integer from 1 to 1000"),
    ({"dt": 0.0}, ParameterError, r"dt = 0 s is out of range; allowed: > 0 s"),
    ({"dt": -1e-3}, ParameterError, r"dt = -0\.001 s"),
    (
        {"q_wait": (0, -1, 2000, 0, 50, 2)},
        ParameterError,
        r"q_wait = \(0\.0, -1\.0, 2000\.0, 0\.0, 50\.0, 2\.0\); allowed: 6 finite values >= 0",
    ),
    ({"r_push": (0.01, 0.01)}, ParameterError, r"r_push = \(0\.01, 0\.01\); allowed: 3 finite"),
    ({"recompute_period": -0.01}, ParameterError, r"recompute_period = -0\.01 s is out of"),
    ({"solver": "daqpp"}, UnknownBackend, r"^solver = 'daqpp': .*did you mean 'daqp'"),
    ({"form": "slow"}, ParameterError, r"^form = 'slow': unknown form 'slow' \(allowed: fast"),
    ({"reference": "nope"}, ParameterError, r"^reference = 'nope'"),
    ({"friction": 1}, ParameterError, r"^friction = 1; allowed: true or false"),
    ({"warm_start": True}, ParameterError, r"backend 'mpc' has no option 'warm_start'"),
    ({"max_iter": -1}, ParameterError, r"^max_iter = -1; allowed: an integer from 0 to"),
    ({"control_period": 1e-3}, ParameterError, r"backend 'mpc' has no option 'control_period'"),
    ({"mu": 0.3}, ParameterError, r"backend 'mpc' has no option 'mu'"),
    (
        {"friction_margin": 0.95},
        ParameterError,
        r"^friction_margin = 0\.95 is out of range; allowed: >= 0 and <= 0\.9$",
    ),
    ({"friction_margin": -0.01}, ParameterError, r"^friction_margin = -0\.01 is out of range"),
    ({"actuator_limits": "yes"}, ParameterError, r"^actuator_limits = 'yes'; allowed: true or"),
    ({"weights": "papr"}, ParameterError, r"^weights = 'papr': .*did you mean 'paper'"),
]


@pytest.mark.parametrize(
    ("options", "error", "match"), BAD_OPTIONS, ids=[next(iter(o)) for o, _, _ in BAD_OPTIONS]
)
def test_bad_options_raise_naming_field_and_value(options, error, match):
    """Each bad option raises the project's error naming the field, the bad value and the
    allowed range: ControllerError (a ParameterError, a ValueError) or, for an unknown
    solver, UnknownSolver (a ControllerError and an UnknownBackend) with a close-match
    suggestion. The control period and mu are no options: the task and the controller's
    model carry them."""
    with pytest.raises(error, match=match) as info:
        make_backend("mpc", **options)
    assert isinstance(info.value, ControllerError)


@pytest.mark.parametrize(
    ("period", "recompute", "ok"),
    [(1e-3, 0.0105, False), (3e-3, 0.01, False), (2e-3, 0.01, True), (1e-2, 1e-3, False)],
)
def test_recompute_period_must_be_a_multiple_of_the_tasks_control_period(
    case, period, recompute, ok
):
    """The loop's control period reaches the MPC with the task; a re-plan period that is no
    positive multiple of it is refused at reset, naming both periods."""
    model, state, command, *_ = case
    b = make_backend("mpc", recompute_period=recompute)
    task = standard_task(state.stance_legs, control_period=period)
    if not ok:
        with pytest.raises(
            ControllerError,
            match=rf"recompute_period = {recompute:g} s is not a positive multiple of the "
            rf"control period {period:g} s",
        ):
            b.reset(model, task)
        return
    b.reset(model, task)
    replanned = [
        b.compute(i * period, state, command).extras["replanned"] for i in range(11)
    ]  # a 500 Hz loop: every 5th step re-plans
    assert replanned == [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]


@pytest.mark.parametrize("on", [True, False])
def test_recompute_on_mode_change(case, on):
    """With ``recompute_on_mode_change`` a wait -> push switch between re-plan times
    re-plans at once (with the push weights); without it the wait plan is kept until the
    period is due. Without effort rows: with them the re-plan's geometry comes from the wait
    plan's prediction, which a fresh backend has not."""
    model, state, command, *_ = case
    b = backend(model, state, recompute_on_mode_change=on, actuator_limits=False)
    wait = command._replace(mode="wait")
    assert b.compute(0.0, state, wait).extras["replanned"] == 1.0
    assert b.compute(1e-3, state, wait).extras["replanned"] == 0.0
    wait_plan = b.plan
    res = b.compute(2e-3, state, command)  # push, 8 ms before the period is due
    assert res.extras["replanned"] == float(on)
    assert (b.plan is not wait_plan) == on
    if on:  # the push plan from this state
        push = backend(model, state, actuator_limits=False).compute(2e-3, state, command)
        assert_array_equal(res.u_T, push.u_T)
    due = (2e-3 if on else 0.0) + 0.01
    assert b.compute(due - 1e-3, state, command).extras["replanned"] == 0.0
    assert b.compute(due, state, command).extras["replanned"] == 1.0


def test_compute_without_reference_raises(case):
    """A command without a TemplateReference (a horizon target) is a ValueError naming it."""
    model, state, command, *_ = case
    b = backend(model, state)
    with pytest.raises(ControllerError, match=r"reference") as info:
        b.compute(0.0, state, command._replace(reference=None))
    assert isinstance(info.value, ValueError)


# ------------------------------------------------------------------- 10. records
@pytest.mark.parametrize(
    ("solver", "options"),
    [
        ("daqp", {}),
        ("daqp", {"form": "paper"}),
        ("daqp", {"friction": False}),
        ("osqp", {}),
        ("clarabel", {"cone": False}),
        ("cvxpy", {}),
    ],
    ids=["daqp-cone", "daqp-paper", "no-friction", "osqp", "clarabel-rows", "cvxpy"],
)
def test_replanning_steps_record_times_iterations_and_status(case, solver, options):
    """Replanning steps carry build_time_s > 0, solve_time_s > 0, iterations >= 0, a Status
    and the problem size; the step after (no replan) carries no solve. Times are not
    bounded here (benchmarks live elsewhere)."""
    model, state, command, *_ = case
    b = backend(model, state, solver=solver, **options)
    res = b.compute(0.0, state, command)
    assert res.extras["replanned"] == 1.0
    assert isinstance(res.status, Status) and res.status is Status.OK
    assert res.build_time_s > 0 and res.solve_time_s > 0 and res.total_time_s > 0
    assert isinstance(res.iterations, int) and res.iterations >= 0
    assert res.problem is not None and res.problem.variables > 0
    nxt = b.compute(1e-3, state, command)
    assert nxt.extras["replanned"] == 0.0 and nxt.extras["plan_index"] == 1.0
    assert nxt.solve_time_s == 0.0 and nxt.iterations == 0
    assert_array_equal(nxt.u_T, b.plan[1])


def test_rollout_reference_starts_at_the_state_and_drives_a_leap():
    """``reference="rollout"``: the template's own rollout over the horizon (y*_0 = the
    measured CoM state, phi* throughout) is what the MPC tracks; the leap still lifts off."""
    from controllers.templates.leap import PaperLeap
    from controllers.templates.state import template_state

    model, state, _ = standard_case("CFA")
    leap = PaperLeap()
    ts = template_state(model, state, leap.phi_target, "physical")
    leap.touchdown(model, state, ts)
    cmd = leap.stance(model, state, ts, reference=True)
    y0 = np.concatenate((state.x, state.xdot))
    ref = cmd.reference.rollout_fn(y0, 50, 1e-3)
    assert ref.shape == (51, 6)
    assert_allclose(ref[0, [0, 1, 3, 4]], y0[[0, 1, 3, 4]], atol=1e-12)
    assert np.all(ref[:, 2] == leap.phi_target) and np.all(ref[:, 5] == 0.0)
    # the template falls under gravity: its vertical speed changes along the horizon
    assert abs(ref[-1, 4] - ref[0, 4]) > 1e-3
    run = MONOPED.run(backend="mpc", variant="paper", backend_options={"reference": "rollout"})
    assert run.trajectory.termination == "liftoff"


# ------------------------------------------------------------------- 11. realizability
#: The monoped task of issue 10 under unilateral contact and the catalog's actuator limits.
UNILATERAL = dataclasses.replace(MONOPED.default_config(), contact_model="unilateral")
#: The task's success tolerances on the liftoff velocity [m/s] and pitch [rad].
VELOCITY_TOL, PITCH_TOL = 0.1, 0.05


def realizable(run) -> dict[str, float]:
    """Assert the trial's contact and efforts were physically realizable and return its
    numbers: lifted off, no slip, the normal force never below -eps m_b g (the plant's one
    contact tolerance), no command clipped by the plant (the backend kept its efforts inside
    the limits itself), peak efforts within the limits."""
    tr, plant = run.trajectory, run.plant
    assert tr.termination == "liftoff", tr.termination
    assert not tr.events_named("slip")
    weight = plant.mass * plant.gravity
    assert np.min(tr.contact_extremes.min_normal_force) >= -plants.CONTACT_TOLERANCE * weight
    assert_array_equal(tr.tau, tr.tau_commanded)
    peaks = np.abs(tr.tau).max(axis=0)
    assert np.all(peaks <= plant.effort_limits)
    _, v_err, phi_err = _liftoff(run)
    return {"v_err": v_err, "phi_err": phi_err, "peak_shank": peaks[0], "peak_hip": peaks[1]}


def test_mpc_leap_under_the_limits_is_realizable(monkeypatch, record_property):
    """The scenario's leap (default template and MPC options) with unilateral contact and the
    catalog's limits: realizable (:func:`realizable`); every recorded plan keeps its stages'
    efforts inside the limits with the stages' own geometry and some stages on them (the rows
    bind), and every applied toe force at a control instant lies in the planning cone mu_c
    (the plant's force at the instant is the applied one: same model). The liftoff errors are
    recorded, not asserted: they are the template's as much as the MPC's. A leap template
    that plans its push without the limits (a push servo asking for several times the 150 N
    the shank has) gives no reference the MPC can follow and misses the target;
    ``test_mpc_meets_the_task_tracking_a_feasible_reference`` shows the MPC meets the task
    when its reference is feasible."""
    run, b = _recorded_leap(monkeypatch, None, run_kwargs={"config": UNILATERAL})
    numbers = realizable(run)
    for key, value in numbers.items():
        record_property(key, value)
    assert run.trajectory.diagnostics["template_mode"][-1] == 2
    binding = 0
    for (_, res, plan, _), rows in zip(b.log, b.rows_log):
        assert res.status is Status.OK and rows is not None
        tau = rows.apply(plan.ravel())
        tol = TOLERANCES["daqp"].primal(float(np.abs(plan).max())) + RTOL_ROUNDOFF * rows.upper
        assert np.all(tau <= rows.upper + tol) and np.all(tau >= rows.lower - tol)
        binding += int(np.any(np.abs(tau) >= rows.upper - tol))
        assert res.extras["active_limit_rows"] >= 0 and res.extras["active_friction_rows"] >= 0
    record_property("plans_with_binding_limits", binding)
    assert binding >= 1
    tr = run.trajectory
    stance = tr.contact[:, 0].astype(bool)
    f = tr.toe_forces[stance, 0]
    scale = float(np.abs(f).max())
    assert np.all(np.abs(f[:, 0]) <= b.mu * f[:, 1] + 1e-9 * scale)
    record_property("remap_clipped_steps", float(np.nansum(tr.diagnostics["remap_clipped"])))


def _oracle_reference(model, state):
    """The oracle's plan from ``state`` (:mod:`controllers.oracle`) as a TemplateController
    whose horizon reference is the plan's states (linear between its 1 ms boundaries,
    ballistic after its end) and which releases the leg when the plan ends."""
    from controllers.interface import TemplateController
    from controllers.oracle import OracleTask, solve_oracle

    cfg = UNILATERAL
    task = OracleTask(
        target_velocity=cfg.target_velocity, phi_target=cfg.phi_target, max_reach=cfg.rho_liftoff
    )
    plan = solve_oracle(model, state, task)
    assert plan.converged
    period, steps, end = plan.control_period, plan.steps, plan.states[-1]
    g = model.gravity

    def states_at(t: np.ndarray) -> np.ndarray:
        i = np.clip(t / period, 0.0, steps)
        lo = np.minimum(np.floor(i).astype(int), steps - 1)
        a = (i - lo)[:, None]
        out = (1 - a) * plan.states[lo] + a * plan.states[lo + 1]
        s = np.maximum(t - plan.duration, 0.0)[:, None]  # ballistic after the plan
        flight = end + s * np.r_[end[3:], 0.0, -g, 0.0] - np.r_[0, 0.5 * g, 0, 0, 0, 0] * s**2
        return np.where(s > 0, flight, out)

    class OracleTrack(TemplateController):
        template = "CFA"
        uses_template_coordinates = False
        phi_target = cfg.phi_target

        def flight(self, model, state):
            return TemplateCommand("flight", self.phi_target, "CFA")

        def touchdown(self, model, state, ts):
            self.t0 = state.t

        def stance(self, model, state, ts, *, reference=False):
            t = state.t - self.t0
            target = np.array([0.0, 0.0, self.phi_target, *cfg.target_velocity, 0.0])

            def rollout(y0, n, dt):
                return states_at(t + dt * np.arange(n + 1))

            return TemplateCommand(
                "push",
                self.phi_target,
                "CFA",
                reference=TemplateReference(target, rollout),
                release=t >= plan.duration - 0.5 * period,
            )

    return OracleTrack(), plan


def test_mpc_meets_the_task_tracking_a_feasible_reference(record_property):
    """Given a reference it can follow - the oracle's plan on the same model and limits,
    from the touchdown state - the MPC (default options: push weights, the input cost about
    the reference's own force, effort rows, re-map) meets the monoped task by the study's
    realizable definition: liftoff velocity within 0.1 m/s, pitch within 0.05 rad, no slip,
    no pull, no clipped command, efforts within the limits."""
    from controllers.stack import ControlStack
    from study.scenarios.monoped_leap import initial_state

    model = plants.offset_hip_monoped()
    cfg = dataclasses.replace(UNILATERAL, time_before_touchdown=0.0)
    state = initial_state(model, cfg)
    template, plan = _oracle_reference(model, state)
    stack = ControlStack(
        model,
        template,
        make_backend("mpc"),
        control_period=cfg.control_period,
        pitch_gains=cfg.pitch_gains,
    )
    options = MONOPED.simulation_options(cfg)
    traj = plants.simulate(model, state, stack, options)
    run = scenario_base.ScenarioRun(
        scenario="monoped_leap",
        backend="mpc",
        solver="daqp",
        variant="oracle_reference",
        trajectory=traj,
        plant=model,
        controller_model=model,
        phi_target=cfg.phi_target,
        target_velocity=cfg.target_velocity,
        template="CFA",
        capabilities=MPCBackend.capabilities,
        reference=None,
    )
    numbers = realizable(run)
    for key, value in numbers.items():
        record_property(key, value)
    record_property("oracle_peak_efforts", plan.peak_efforts.tolist())
    assert numbers["v_err"] <= VELOCITY_TOL
    assert numbers["phi_err"] <= PITCH_TOL


def test_remap_keeps_the_applied_force_realizable_between_replans(case):
    """Between re-plans the planned force of the step goes through the current geometry:
    (a) at the re-plan state it is applied as planned (stage 0's rows are exact), no re-map;
    (b) at a state whose leg geometry differs (body pitched 0.3 rad back), a planned
    force on the hip-torque limit leaves it: the step re-maps (``remap_clipped`` 1) to the
    nearest force inside the limits and the mu_c cone (the same two-variable projection
    solved here by cvxpy), with the efforts exactly within the limits; (c) a planned force
    outside the cone is projected into it."""
    model, state, command = _instance(case, "hard")
    b = backend(model, state)
    first = b.compute(0.0, state, command)
    assert first.extras["remap_clipped"] == 0.0 and first.extras["remap_correction"] == 0.0
    assert_array_equal(first.u_T, b.plan[0])
    peaks = model.effort_limits
    x = state.x + np.array([0.0, 0.0, 0.3])
    moved = plants.initial_state(model, x, state.xdot, toes=state.toes.copy())
    jac = model.restrict(state.stance_legs).A_theta(moved.x, moved.toes).T  # W^T
    k = next(i for i in range(1, 10) if np.any(np.abs(jac @ b.plan[i]) > peaks * (1 + 1e-3)))
    res = b.compute(k * b.dt, moved, command)
    assert res.extras["replanned"] == 0.0 and res.extras["remap_clipped"] == 1.0
    assert np.all(np.abs(res.tau) <= peaks)  # exactly: the plant clips nothing
    applied = res.u_T
    assert np.all(cone_slack(applied[None, :], b.mu) >= -1e-9 * np.abs(applied).max())
    cp = pytest.importorskip("cvxpy")
    u = cp.Variable(2)
    cons = [jac @ u <= peaks, jac @ u >= -peaks]
    cons += [-u[0] - b.mu * u[1] >= 0, u[0] - b.mu * u[1] >= 0]
    cp.Problem(cp.Minimize(cp.sum_squares(u - b.plan[k])), cons).solve(solver=cp.CLARABEL)
    assert_allclose(applied, u.value, rtol=0, atol=1e-6 * np.abs(applied).max())
    assert res.extras["remap_correction"] == pytest.approx(np.linalg.norm(applied - b.plan[k]))
    b.plan[k + 1] = np.array([-50.0, -10.0])  # |f_x| = 5 f_z: far outside the cone
    out = b.compute((k + 1) * b.dt, state, command)
    assert out.extras["remap_clipped"] == 1.0
    assert np.all(cone_slack(out.u_T[None, :], b.mu) >= -1e-9 * 50.0)
    assert np.all(np.abs(out.tau) <= peaks)


def test_predict_equals_the_stepwise_rollout(case):
    """mpc_model.predict (closed form for A = I + E, E^2 = 0; steps otherwise) equals
    y_{k+1} = A y_k + B_U Upsilon_k + c stepped N times, to round-off."""
    from controllers.anchoring.mpc_model import predict

    _, _, _, y0, toe, params = case
    rng = np.random.default_rng(3)
    forces = rng.normal(0, 60.0, (N, 2))
    for ups0 in (np.zeros(2), UPS_NONZERO):
        lin = discretize(linearize(y0, ups0, toe, params), DT)
        ys = [y0]
        for k in range(N):
            ys.append(lin.A @ ys[-1] + lin.B[:, :2] @ forces[k] + lin.B[:, 2])
        assert rel_err(predict(lin, y0, forces), np.array(ys)) <= RTOL_ROUNDOFF


def test_the_effort_rows_count_in_the_problem_size(case):
    """Cone form with the monoped's two limited actuators: 2N bounds and 2N effort rows
    (block-diagonal, 4 entries per stage); without limits only the bounds."""
    model, state, command, *_ = case
    with_rows = backend(model, state).compute(0.0, state, command).problem
    without = backend(model, state, actuator_limits=False).compute(0.0, state, command).problem
    assert without.constraints == 2 * N and without.nnz_constraints == 2 * N
    assert with_rows.constraints == 4 * N and with_rows.nnz_constraints == 2 * N + 4 * N
    assert with_rows.nnz_paper == without.nnz_paper  # H does not change


def test_weight_sets_and_overrides():
    """``weights`` names App. D's set or this study's (push pitch 2000 instead of 10, the rest
    App. D's); an explicit ``q_push`` replaces the set's entry, an empty one keeps it."""
    from controllers.anchoring.mpc import LEAP_WEIGHTS, WEIGHT_SETS

    assert {m: WEIGHT_SETS["paper"][m] for m in PAPER_WEIGHTS} == PAPER_WEIGHTS
    assert LEAP_WEIGHTS["wait"] == PAPER_WEIGHTS["wait"]
    q_leap, q_paper = np.array(LEAP_WEIGHTS["push"][0]), np.array(PAPER_WEIGHTS["push"][0])
    assert np.flatnonzero(q_leap != q_paper).tolist() == [2] and q_leap[2] == 2000.0
    opts = MPCBackend.Options(weights="paper", q_push=TUNED_WEIGHTS["q_push"])
    assert opts.mode_weights("push") == (TUNED_WEIGHTS["q_push"], PAPER_WEIGHTS["push"][1])
    assert opts.mode_weights("wait") == PAPER_WEIGHTS["wait"]
    assert MPCBackend.Options().mode_weights("push") == LEAP_WEIGHTS["push"]


def test_box_solver_with_effort_rows_matches_a_general_solver():
    """DaqpBoxSolver with block-diagonal rows (the cone form with effort rows): the same
    minimizer as OSQP on the explicit problem A = [I; C] (to OSQP's plan tolerance), the
    bounds and rows met to daqp's primal tolerance, and the row order (``rotation``, only for
    the warm start) changes nothing but round-off."""
    from controllers.solvers import make_solver
    from controllers.solvers.daqp_ import BlockRows, DaqpBoxSolver

    rng = np.random.default_rng(11)
    n_stages, n = 40, 80
    f_h = rng.normal(size=(n, n))
    h = f_h @ f_h.T / n + 0.1 * np.eye(n)
    f = rng.normal(size=n) * 3.0
    blocks = rng.normal(size=(n_stages, 2, 2))
    rows = BlockRows(blocks, np.full(2 * n_stages, -0.5), np.full(2 * n_stages, 0.5))
    lower = np.zeros(n)
    x0, path = DaqpBoxSolver().solve(h, f, lower, rows, n_stages, 0)
    assert path == "ldp" and x0.status is Status.OK
    x1, _ = DaqpBoxSolver().solve(h, f, lower, rows, n_stages, 17)
    assert_allclose(x1.x, x0.x, rtol=0, atol=1e-9 * np.abs(x0.x).max())
    tol = TOLERANCES["daqp"].primal(1.0)
    assert np.all(x0.x >= lower - tol) and rows.feasible(x0.x, tol)
    assert np.any(np.abs(rows.apply(x0.x)) >= 0.5 - tol)  # some rows bind
    osqp = make_solver("osqp")
    a = np.vstack((np.eye(n), rows.dense()))
    lo = np.concatenate((lower, rows.lower))
    up = np.concatenate((np.full(n, np.inf), rows.upper))
    osqp.setup(h, f, a, lo, up, pattern=np.vstack((np.eye(n, dtype=bool), rows.pattern())))
    ref = osqp.solve()
    assert ref.status is Status.OK
    assert rel_err(x0.x, ref.x) <= TOLERANCES["osqp"].plan_rtol


def test_the_remap_projection_is_the_nearest_realizable_force(case):
    """The re-map's projection (one violated half-plane's boundary when that point is
    feasible, else daqp's two-variable QP for a vertex) equals cvxpy's nearest point of
    {T U >= 0, |W^T U| <= tau_max} for forces scattered around the polygon, vertex cases
    (two constraints active at the answer) included."""
    cp = pytest.importorskip("cvxpy")
    model, state, *_ = case
    b = backend(model, state)
    peaks = model.effort_limits
    jac = model.restrict(state.stance_legs).A_theta(state.x, state.toes)  # W
    rng = np.random.default_rng(5)
    vertex = 0
    for lam in rng.uniform(-300.0, 300.0, (40, 2)):
        got = b._project(0, lam, jac, (-peaks).tolist(), peaks.tolist())
        u = cp.Variable(2)
        cons = [jac.T @ u <= peaks, jac.T @ u >= -peaks, b.cone_rows @ u >= 0]
        cp.Problem(cp.Minimize(cp.sum_squares(u - lam)), cons).solve(solver=cp.CLARABEL)
        assert_allclose(got, u.value, rtol=0, atol=1e-6 * (1 + np.abs(lam).max()))
        slack = np.r_[peaks - jac.T @ got, jac.T @ got + peaks, b.cone_rows @ got]
        assert np.all(slack >= -1e-9 * (1 + np.abs(lam).max()))
        vertex += int(np.count_nonzero(slack <= 1e-6 * (1 + np.abs(lam).max())) >= 2)
    assert vertex >= 3


@pytest.mark.parametrize(
    ("scenario", "variant", "robot", "options"),
    [
        ("monoped_leap", "paper", {}, {}),
        ("monoped_leap", "improved", {"no_load_speed": (6.0, 25.0)}, {}),
        ("biped_leap", "unlevel", {}, {}),
    ],
    ids=["monoped", "torque-speed-line", "two-toes"],
)
def test_compiled_remap_equals_the_python_one(monkeypatch, scenario, variant, robot, options):
    """At every control step of a closed-loop MPC trial the compiled re-map
    (:mod:`controllers.anchoring.mpc_remap`) gives the applied forces, the efforts and the
    correction of the reference ``_realizable`` to round-off (the same scalar formulas:
    libm and the 2 x 2 solve of the joint speeds differ in the last bit), on steps that
    re-map (the monoped's: most of the push) and steps that do not; the steps it hands back
    (a vertex nearest) are the reference's own. One toe and two, flat limits and the
    torque-speed line."""
    pytest.importorskip("numba")
    from controllers.anchoring.mpc_remap import REMAP_VERTEX
    from plants import kernels

    counts = {"compared": 0, "clipped": 0, "handed back": 0}
    applied = MPCBackend._applied

    def compare(self, row, state):
        out = applied(self, row, state)
        toes = state.toes[self.legs]
        y = np.concatenate((state.x, state.xdot))
        code, change = self.remapper.remap(y, toes, np.ascontiguousarray(row))
        v, drift, tau, want_change = self._realizable(row, state, toes)
        assert code in (0, REMAP_VERTEX) and not np.any(drift)  # no passive forces
        if code == REMAP_VERTEX:
            counts["handed back"] += 1
            return out
        scale = max(1.0, float(np.abs(v).max()))
        assert np.abs(self.remapper.forces - v).max() <= RTOL_ROUNDOFF * scale
        assert np.abs(self.remapper.tau - tau).max() <= RTOL_ROUNDOFF * scale
        assert abs(change - want_change) <= RTOL_ROUNDOFF * scale
        counts["compared"] += 1
        counts["clipped"] += int(want_change > 0.0)
        return out

    monkeypatch.setattr(MPCBackend, "_applied", compare)
    spec = get_scenario(scenario)
    models = {"plant": spec.robot(**robot), "controller_model": spec.robot(**robot)}
    previous = kernels.use_compiled(True)
    try:
        opts = options | {"solver": "riccati"}
        spec.run(backend="mpc", variant=variant, backend_options=opts, **models)
    finally:
        kernels.use_compiled(previous)
    assert counts["compared"] >= 50 and counts["clipped"] > 0, counts


@pytest.mark.parametrize(
    "options", [{}, {"actuator_limits": False}, {"friction": False}], ids=["both", "cone", "limits"]
)
def test_compiled_remap_equals_the_python_one_on_scattered_forces(case, options):
    """Planned forces scattered around the realizable polygon (inside, past one row, past a
    vertex) at the standard stance state: the compiled re-map applies the reference's
    force and efforts to round-off wherever it does not hand the step back, and hands back
    only steps whose nearest realizable force is a vertex (the reference's daqp branch);
    the cone and the effort rows each alone too."""
    pytest.importorskip("numba")
    from controllers.anchoring.mpc_remap import REMAP_VERTEX

    model, state, *_ = case
    b = backend(model, state, **options)
    assert b.remapper is not None
    toes = state.toes[b.legs]
    y = np.concatenate((state.x, state.xdot))
    rng = np.random.default_rng(7)
    seen = set()
    for row in rng.uniform(-300.0, 300.0, (200, 2)):
        code, change = b.remapper.remap(y, toes, row)
        v, _, tau, want_change = b._realizable(row, state, toes)
        seen.add("vertex" if code == REMAP_VERTEX else "clipped" if want_change else "as planned")
        if code == REMAP_VERTEX:
            assert want_change > 0.0
            continue
        assert code == 0
        scale = max(1.0, float(np.abs(v).max()))
        assert np.abs(b.remapper.forces - v).max() <= RTOL_ROUNDOFF * scale
        assert np.abs(b.remapper.tau - tau).max() <= RTOL_ROUNDOFF * scale
        assert abs(change - want_change) <= RTOL_ROUNDOFF * scale
    assert seen == {"vertex", "clipped", "as planned"}


def test_the_compiled_remap_follows_the_compiled_paths_switch(case):
    """The compiled re-map is set up at reset only with the compiled paths on (the
    reference ``_realizable`` runs otherwise), and both apply the same force at a step."""
    pytest.importorskip("numba")
    from plants import kernels

    model, state, command, *_ = case
    applied = {}
    for flag in (True, False):
        previous = kernels.use_compiled(flag)
        try:
            b = backend(model, state)
            assert (b.remapper is not None) is flag
            applied[flag] = b.compute(0.0, state, command).u_T
        finally:
            kernels.use_compiled(previous)
    assert_allclose(applied[True], applied[False], rtol=RTOL_ROUNDOFF, atol=0)
