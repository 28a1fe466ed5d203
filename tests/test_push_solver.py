"""The fast push planner (controllers.templates.push_kernel, push_solver) against the
reference: its compiled rollout and derivatives against the CasADi graph IPOPT solves, its
plans against IPOPT's (objective, limits, decision variables within what the KKT
conditioning allows), and whole leaps with either planner."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_leap_planner import task, touchdown_state

import plants
from common.errors import ParameterError
from controllers.templates import leap_planner as lp
from controllers.templates import push_kernel
from controllers.templates.push_kernel import BASIS, node_rows, push_rollout
from controllers.templates.push_solver import KKT_TOL, PRIMAL_TOL
from controllers.templates.push_solver import solve as solve_sqp

#: Layouts (speed_line, frictionless) of the problem's rows.
LAYOUTS = [(False, False), (True, False), (True, True)]


def layout_task(speed_line: bool, frictionless: bool) -> lp.PushTask:
    """The Fig. 4 task with a finite torque-speed line (3 m/s, 40 rad/s) and/or mu = 0."""
    model = plants.offset_hip_monoped(
        no_load_speed=(3.0, 40.0) if speed_line else (math.inf, math.inf),
        friction=0.0 if frictionless else 1.0,
    )
    return task(model)


def off_guess(s0: np.ndarray, t: lp.PushTask) -> np.ndarray:
    """A decision vector away from any optimum (every variable moved)."""
    return lp.initial_guess(s0, t) + np.array([0.01, 0.1, 0.3, -0.2, 0.5, 0.0, 0.1, -0.2, 0.3])


def rollout(z, params, layout, tangents=True, kernel=push_rollout):
    n_rows = node_rows(*layout) * (lp.STEPS + 1)
    n_res = 2 * (lp.STEPS + 1)
    out = {
        "terminal": np.empty(3),
        "dterminal": np.empty((3, 9)),
        "rows": np.empty(n_rows),
        "drows": np.empty((n_rows, 9)),
        "residuals": np.empty(n_res),
        "dresiduals": np.empty((n_res, 9)),
        "nodes": np.empty((8, lp.STEPS + 1)),
    }
    kernel(z, params, BASIS, *layout, tangents, *out.values())
    return out


def test_the_kernel_repeats_the_planners_constants():
    assert (push_kernel._STEPS, push_kernel._FORCE, push_kernel._PITCH) == (
        lp.STEPS,
        lp.FORCE_DEGREE,
        lp.PITCH_DEGREE,
    )
    for layout in LAYOUTS:
        assert node_rows(*layout) == len(lp._node_upper(*layout))


@pytest.mark.parametrize("layout", LAYOUTS)
def test_rollout_and_derivatives_equal_the_casadi_graph(layout):
    """Terminal errors, limit rows, node states and forces, the objective sum r^2 and the
    derivatives of all of them: the kernel's hand-written forward mode against CasADi's
    algorithmic differentiation of the same expressions, equal to round-off (1e-12
    relative to each quantity's scale: both evaluate the same ~10^4 operations)."""
    t = layout_task(*layout)
    s0 = touchdown_state(0.8, -1.5)
    params = t.parameters(s0)
    z = off_guess(s0, t)
    hard, _, nodes = lp._ipopt_solvers(*layout)
    got = rollout(z, params, layout)
    terminal, rows, states, forces = (np.asarray(a) for a in nodes(z, params))
    zs = ca.SX.sym("z", 9)
    sym = nodes(zs, params)
    jac = ca.Function("nodes_jacobian", [zs], [ca.jacobian(sym[0], zs), ca.jacobian(sym[1], zs)])
    dterminal, drows = (np.asarray(a) for a in jac(z))
    f, grad = (np.asarray(a).ravel() for a in hard.get_function("nlp_grad_f")(z, params))
    r, dr = got["residuals"], got["dresiduals"]
    for mine, ref in [
        (got["terminal"], terminal.ravel()),
        (got["rows"], rows.ravel()),
        (got["nodes"], np.vstack([states, forces])),
        (got["dterminal"], dterminal),
        (got["drows"], drows),
        (np.array([r @ r]), f),
        (2 * dr.T @ r, grad),
    ]:
        assert_allclose(mine, ref, rtol=0, atol=1e-12 * max(1.0, float(np.max(np.abs(ref)))))


def test_compiled_and_python_rollouts_agree():
    """The compiled kernel and the same code run by the interpreter (``py_func``)."""
    t = task()
    s0 = touchdown_state(0.8, -1.5)
    params, z = t.parameters(s0), off_guess(s0, t)
    got = rollout(z, params, (False, False))
    ref = rollout(z, params, (False, False), kernel=push_rollout.py_func)
    for key, value in got.items():
        assert_allclose(value, ref[key], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- the NLP
def kkt_parts(solver, params, z, lam_g, lam_x, upper):
    """Objective, stationarity residual, constraint values minus their upper bounds, the
    Hessian of the Lagrangian and the constraint Jacobian at (z, lam), by CasADi."""
    f, grad = (np.asarray(a).ravel() for a in solver.get_function("nlp_grad_f")(z, params))
    g, jac = (np.asarray(a) for a in solver.get_function("nlp_jac_g")(z, params))
    triu = np.asarray(solver.get_function("nlp_hess_l")(z, params, 1.0, lam_g))
    hess = triu + triu.T - np.diag(np.diag(triu))
    stationarity = grad + jac.T @ lam_g + lam_x
    return float(f[0]), stationarity, g.ravel() - upper, hess, jac


def compare_with_ipopt(s0, t, guess=None, soft=False):
    """Solve the hard problem (or, ``soft``, the least-squares fallback) with IPOPT and
    with the SQP from the same start, and check the SQP's solution against IPOPT's:

    * its termination test holds by CasADi's evaluation (stationarity to 10 KKT_TOL: the
      two evaluate the gradient in a different order; the constraints to PRIMAL_TOL);
    * |z_sqp - z_ipopt| <= 2 |K^-1| (|r_sqp| + |r_ipopt|): K the KKT matrix on the active
      set, r each solution's KKT residual on it (first order, doubled for the second);
    * |f_sqp - f_ipopt| within the first-order change sum_i max |lam_i| |c_i(z_ip) -
      c_i(z_sqp)| + sum_j max |lam_box,j| |dz_j| + (|stat_sqp| + |stat_ip|) |dz|_1 +
      |H| |dz|^2 (the Lagrangian is stationary at both to their residuals)."""
    layout = (t.speed_line, t.frictionless)
    params = t.parameters(s0)
    lower, upper = (np.array(b) for b in lp._bounds())
    z0 = np.clip(lp.initial_guess(s0, t) if guess is None else guess, lower, upper)
    row_upper = np.array(lp._node_upper(*layout) * (lp.STEPS + 1))
    n_eq = 0 if soft else 3
    hard, fallback, _ = lp._ipopt_solvers(*layout)
    solver = fallback if soft else hard
    g_upper = np.concatenate([np.zeros(n_eq), row_upper])
    g_lower = np.concatenate([np.zeros(n_eq), np.full(row_upper.size, -math.inf)])
    sol = solver(x0=z0, p=params, lbx=lower, ubx=upper, lbg=g_lower, ubg=g_upper)
    assert solver.stats()["success"], solver.stats()["return_status"]
    z_ip = np.asarray(sol["x"]).ravel()
    lam_ip = (np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel())
    result = solve_sqp(lp._sqp_problem(params, layout), z0, soft)
    assert result.converged, result.status
    z_sqp, lam = result.z, result.multipliers
    lam_sqp = (lam[9:], lam[:9])
    f_ip, stat_ip, val_ip, _, _ = kkt_parts(solver, params, z_ip, *lam_ip, g_upper)
    f_sqp, stat_sqp, val_sqp, hess, jac = kkt_parts(solver, params, z_sqp, *lam_sqp, g_upper)
    grad = stat_sqp - jac.T @ lam_sqp[0] - lam_sqp[1]
    assert np.max(np.abs(stat_sqp)) <= 10 * KKT_TOL * max(1.0, float(np.max(np.abs(grad))))
    assert np.max(np.abs(val_sqp[:n_eq]), initial=0.0) <= PRIMAL_TOL
    assert np.max(val_sqp[n_eq:]) <= PRIMAL_TOL
    active = np.flatnonzero((lam_sqp[0] != 0) | (np.arange(val_sqp.size) < n_eq))
    box = np.flatnonzero(lam_sqp[1] != 0)
    bound_at = np.where(lam_sqp[1][box] > 0, upper[box], lower[box])
    rows = np.vstack([jac[active], np.eye(9)[box]])
    kkt = np.block([[hess, rows.T], [rows, np.zeros((rows.shape[0],) * 2)]])
    inverse = np.linalg.norm(np.linalg.inv(kkt), np.inf)

    def residual(stat, val, z):
        return float(np.max(np.abs(np.concatenate([stat, val[active], z[box] - bound_at]))))

    dz = np.abs(z_sqp - z_ip)
    r_ip, r_sqp = residual(stat_ip, val_ip, z_ip), residual(stat_sqp, val_sqp, z_sqp)
    assert np.max(dz) <= 2 * inverse * (r_ip + r_sqp)
    lam_both = np.maximum(np.abs(lam_sqp[0]), np.abs(lam_ip[0]))
    bound = (
        lam_both @ np.abs(val_ip - val_sqp)
        + np.maximum(np.abs(lam_sqp[1]), np.abs(lam_ip[1])) @ dz
        + (np.max(np.abs(stat_sqp)) + np.max(np.abs(stat_ip))) * dz.sum()
        + np.linalg.norm(hess, 2) * float(dz @ dz)
    )
    assert abs(f_sqp - f_ip) <= bound + 1e-15 * abs(f_ip)
    return result


def random_case(rng: np.random.Generator, kind: str):
    """A touchdown near Fig. 4's (angle, length, velocity, pitch error and rate, target
    drawn around it) for one of the kinds: ``reachable`` (the catalog's limits),
    ``friction`` (mu 0.35-0.5: the cone binds), ``torque`` (hip torque 6-9 N m: it binds),
    ``speed_line`` (finite torque-speed lines)."""
    angle, length = rng.uniform(0.25, 0.45), rng.uniform(0.28, 0.31)
    v_td = np.array([rng.uniform(-1.8, -1.2), rng.uniform(-0.7, -0.3)])
    e0, edot0 = rng.uniform(0.6, 1.1), rng.uniform(-1.5, 1.5)
    psi = math.atan2(math.cos(angle), math.sin(angle))
    er = np.array([math.cos(psi), math.sin(psi)])
    ell = length * (er[0] * v_td[1] - er[1] * v_td[0]) + 0.01 * edot0
    s0 = np.array([length, v_td @ er, psi, ell, e0, edot0])
    options = {
        "reachable": {},
        "friction": {"friction": rng.uniform(0.35, 0.5)},
        "torque": {"effort_limit": (150.0, rng.uniform(6.0, 9.0))},
        "speed_line": {"no_load_speed": (rng.uniform(3.0, 5.0), rng.uniform(30.0, 60.0))},
    }[kind]
    target = np.array([rng.uniform(-2.2, -1.8), rng.uniform(1.8, 2.2)])
    t = lp.PushTask.from_model(
        plants.offset_hip_monoped(**options), 0, phi_target=-1.0, rho_liftoff=0.4,
        target_velocity=target, effort_margin=0.1, friction_margin=0.1,
    )  # fmt: skip
    return s0, t


def test_fast_plan_equals_ipopts_on_the_fig4_touchdown():
    result = compare_with_ipopt(touchdown_state(), task())
    assert result.iterations < 50


@pytest.mark.parametrize("kind", ["reachable", "friction", "torque", "speed_line"])
def test_fast_plan_equals_ipopts_on_random_touchdowns(kind):
    """Random touchdowns of each kind (random_case; the draws hold targets in and out of
    reach): both planners agree on whether the target is met; the SQP's solution of the
    problem IPOPT's plan solves (hard, or the fallback) is IPOPT's (compare_with_ipopt).
    Where the SQP cannot vouch for its plan, plan_push hands the plan to IPOPT
    (leap_planner._plan_sqp): such a draw is IPOPT's plan, checked to be so."""
    rng = np.random.default_rng(["reachable", "friction", "torque", "speed_line"].index(kind))
    for _ in range(4):
        s0, t = random_case(rng, kind)
        fast, ref = lp.plan_push(s0, t, planner="sqp"), lp.plan_push(s0, t, planner="ipopt")
        assert fast.converged == ref.converged
        if fast.status == ref.status:  # handed to IPOPT: the same solve
            assert fast.duration == ref.duration
            continue
        compare_with_ipopt(s0, t, soft=not ref.converged)


def test_fast_plan_equals_ipopts_on_recorded_replans(monkeypatch):
    """The plans of a closed-loop leap that re-plans every 10 ms in wait (each from the
    recorded state with the previous plan's continuation as warm start)."""
    from test_templates import run_improved_leap

    from controllers.templates import leap

    recorded = []

    def record(s0, t, guess=None, planner=None):
        recorded.append((np.array(s0), t, None if guess is None else np.array(guess)))
        return lp.plan_push(s0, t, guess, planner)

    monkeypatch.setattr(leap, "plan_push", record)
    run_improved_leap(0.01)
    assert len(recorded) >= 3
    for s0, t, guess in recorded[::2]:
        compare_with_ipopt(s0, t, guess)


@pytest.mark.parametrize("margin", [0.5, 0.7])
def test_unreachable_targets_give_ipopts_least_squares_plan(margin):
    """Half and 30 % of the actuators' peaks: the Fig. 4 target is out of reach; both
    planners give the least-squares plan, not converged, on the limits (shank force and hip
    torque at (1 - margin) of their peaks) and the SQP's is IPOPT's (compare_with_ipopt on
    the fallback)."""
    s0, t = touchdown_state(), task(effort_margin=margin)
    fast, ref = lp.plan_push(s0, t, planner="sqp"), lp.plan_push(s0, t, planner="ipopt")
    assert not fast.converged and not ref.converged
    assert fast.violation <= lp.FEASIBILITY_TOL
    assert_allclose(fast.peak_efforts, t.limits, rtol=1e-8)
    compare_with_ipopt(s0, t, soft=True)


@pytest.mark.parametrize("backend", ["decoupled", "feedback_linearizing", "traction_qp"])
def test_whole_leaps_agree_between_planners(backend, monkeypatch):
    """monoped_leap (improved) with each pointwise backend: the liftoff velocity error with
    the SQP's plan equals the one with IPOPT's to 1e-3 of the success tolerance the claims
    use (the plans agree to the solver tolerance, the closed loops then to its effect)."""
    from study.api import run
    from study.config import StudySettings

    errors = {}
    for planner in lp.PLANNERS:
        monkeypatch.setattr(lp, "PLANNER", planner)
        row = run("monoped_leap", backend, variant="improved").summary.iloc[0]
        errors[planner] = float(row["liftoff_velocity_error"])
    tol = StudySettings().success_velocity_tol
    assert max(errors.values()) < tol
    assert abs(errors["sqp"] - errors["ipopt"]) <= 1e-3 * tol


def test_unknown_planner_is_refused():
    with pytest.raises(ParameterError, match="planner must be one of"):
        lp.plan_push(touchdown_state(), task(), planner="snopt")
