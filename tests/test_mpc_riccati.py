"""The MPC fast path (``solver="riccati"``): ``controllers.solvers.riccati``,
``controllers.solvers.riccati_active_set``, ``controllers.anchoring.mpc_riccati``.

References, built independently of the code under test: the dense condensed QP solved by
daqp (the backend's own dense path, recorded in the closed loop), scipy's
``solve_discrete_are`` for the infinite-horizon limit, and the readable numpy recursion.

Tolerances (none copied from a run)
-----------------------------------
* Fast path vs dense daqp plan: daqp's ``plan_rtol`` (1e-8, ``tests/solver_tolerances.py``):
  both are exact KKT solves of the same QP (the fast path's final working set, daqp's), so
  they differ by round-off and daqp's primal tolerance only.
* Compiled vs reference recursion: ``RTOL_ROUNDOFF = 1e-12``, the same recursion in two
  operation orders (Householder vs SVD null-space bases; explicit loops vs BLAS): N = 100
  stages of O(1)-conditioned 6 x 6 products accumulate ~N eps ~ 2e-14 relative.
* DARE: the recursion started at the DARE solution stays there (a fixed point), so the
  plan is the LQR feedback law to round-off, RTOL_ROUNDOFF.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from solver_tolerances import TOLERANCES

pytest.importorskip("numba")
pytest.importorskip("daqp")

from controllers import (
    ControllerError,
    Status,
    TemplateCommand,
    TemplateReference,
    make_backend,
)
from controllers.anchoring.mpc import MPCBackend
from controllers.anchoring.mpc_riccati import RiccatiPlanner, stage_problem
from controllers.conformance import standard_case, standard_task
from controllers.errors import UnknownSolver
from controllers.solvers.riccati import (
    EQP_OK,
    StageQP,
    eqp_compiled,
    eqp_reference,
)
from controllers.solvers.riccati_active_set import (
    PRIMAL_TOL,
    RiccatiActiveSet,
)
from study.scenarios import get_scenario

RTOL_ROUNDOFF = 1e-12
PLAN_RTOL = TOLERANCES["daqp"].plan_rtol


def rel_err(x, ref) -> float:
    return float(np.abs(np.asarray(x) - ref).max() / np.abs(ref).max())


# ------------------------------------------------------------------ recorded problems
def _record(monkeypatch, variant, **options):
    """Run the leap with the dense MPC, keeping every re-plan as (t, StageQP, daqp plan,
    status): the dense path is wrapped, its plan and inputs kept."""
    problems = []
    replan, condensed = MPCBackend.replan, MPCBackend._plan_condensed

    def recording_replan(self, t, state, command):
        self.t_now = t
        return replan(self, t, state, command)

    def recording_condensed(self, start, lin, y0, ref, q, r, u_ref, mode, stages):
        plan = condensed(self, start, lin, y0, ref, q, r, u_ref, mode, stages)
        mu = self.mu if self.friction else None
        qp = stage_problem(lin, y0, ref, q, r, mu, stages.rows, u_ref, self.k)
        problems.append((self.t_now, qp, plan.forces.copy(), plan.status))
        return plan

    monkeypatch.setattr(MPCBackend, "replan", recording_replan)
    monkeypatch.setattr(MPCBackend, "_plan_condensed", recording_condensed)
    get_scenario("monoped_leap").run(backend="mpc", variant=variant, backend_options=options)
    monkeypatch.undo()
    return problems


@pytest.fixture(scope="module")
def recorded():
    """Re-plan problems of the closed-loop monoped leap with the dense daqp MPC, as
    (name, t, StageQP, daqp plan): the ``improved`` template (most wait re-plans meet no
    row) and the ``paper`` template (friction and effort rows bind in every re-plan), both
    under the actuator limits (the default), and ``paper`` without them (App. D's problem:
    friction rows only)."""
    runs = (
        ("improved", "improved", {}),
        ("limits", "paper", {}),
        ("no-limits", "paper", {"actuator_limits": False}),
    )
    with pytest.MonkeyPatch.context() as mp:
        out = []
        for name, variant, opts in runs:
            problems = _record(mp, variant, **opts)
            out += [(name, t, qp, plan) for t, qp, plan, ok in problems if ok is Status.OK]
    return out


def test_two_toe_fast_path_equals_the_dense_qp(monkeypatch):
    """The biped's double-stance re-plans (two toes: 4 force inputs, friction rows per toe,
    both legs' effort rows), recorded with the dense daqp MPC, solved by the fast path:
    equal to daqp's plan tolerance, every row met."""
    problems = []
    condensed = MPCBackend._plan_condensed

    def recording(self, start, lin, y0, ref, q, r, u_ref, mode, stages):
        plan = condensed(self, start, lin, y0, ref, q, r, u_ref, mode, stages)
        mu = self.mu if self.friction else None
        if plan.status is Status.OK:
            qp = stage_problem(lin, y0, ref, q, r, mu, stages.rows, u_ref, self.k)
            problems.append((qp, plan.forces.copy()))
        return plan

    monkeypatch.setattr(MPCBackend, "_plan_condensed", recording)
    get_scenario("biped_leap").run(backend="mpc", solver="daqp", variant="unlevel")
    monkeypatch.undo()
    assert problems and all(qp.B.shape[1] == 4 for qp, _ in problems)
    planner = RiccatiPlanner()
    for i, (qp, dense) in enumerate(problems):
        res = planner.plan(1e-2 * i, 1e-3, qp).solution
        assert res.status is Status.OK, (i, res.error)
        assert rel_err(res.u, dense) <= PLAN_RTOL, i
        assert _violation(qp, res.u).max() <= PRIMAL_TOL


def _violation(qp: StageQP, u: np.ndarray) -> np.ndarray:
    """Row values minus bounds, (N, nc) (<= 0: met)."""
    return np.einsum("kij,kj->ki", qp.G, u) - qp.h


def test_fast_path_plans_equal_the_dense_qp_on_recorded_problems(recorded, record_property):
    """Every recorded closed-loop re-plan, solved by the fast path warm-started along the
    run as in the loop, equals the dense daqp plan to daqp's plan tolerance; the records
    hold both unconstrained re-plans (the bound check is the optimum) and ones with binding
    friction / effort rows (asserted, so neither case is vacuous)."""
    planners = {}
    unconstrained = constrained = 0
    worst = 0.0
    for name, t, qp, dense in recorded:
        planner = planners.setdefault(name, RiccatiPlanner())
        res = planner.plan(t, 1e-3, qp).solution
        assert res.status is Status.OK, (name, t, res.error)
        err = rel_err(res.u, dense)
        worst = max(worst, err)
        assert err <= PLAN_RTOL, (name, t, err)
        assert _violation(qp, res.u).max() <= PRIMAL_TOL
        binding = np.count_nonzero(_violation(qp, dense) >= -1e-6 * np.abs(dense).max())
        if binding:
            constrained += 1
        else:
            unconstrained += 1
            assert res.active_rows == 0
    record_property("max_rel_error", worst)
    record_property("replans", {"unconstrained": unconstrained, "constrained": constrained})
    assert unconstrained > 0 and constrained > 0


def test_compiled_and_reference_recursions_agree(recorded):
    """The compiled EQP kernel and the readable numpy recursion give the same inputs,
    states and multipliers for the working sets the active set ends with (and the empty
    one) on recorded problems with binding rows; the working rows hold with equality."""
    cases = [(qp, plan) for name, _, qp, plan in recorded if name == "limits"][:4]
    for qp, plan in cases:
        final = np.abs(_violation(qp, plan)) <= 1e-7 * np.abs(plan).max()
        final &= np.cumsum(final, axis=1) <= qp.G.shape[2]  # at most m rows per stage
        for active in (np.zeros_like(final), final):
            ref = eqp_reference(qp, active)
            got = eqp_compiled(qp, active)
            assert ref.code == got.code == EQP_OK
            for a, b in zip(got[1:], ref[1:]):  # nu of an empty working set: exact zeros
                assert np.abs(a - b).max() <= RTOL_ROUNDOFF * np.abs(b).max()
            rows = _violation(qp, got.u)[active]
            assert np.abs(rows).max(initial=0.0) <= RTOL_ROUNDOFF * np.abs(qp.h).max()


# ------------------------------------------------------------------ compiled stage assembly
@pytest.mark.parametrize(
    ("scenario", "variant", "options"),
    [
        ("monoped_leap", "paper", {}),
        ("monoped_leap", "improved", {"relinearize_upsilon": True}),
        ("monoped_leap", "paper", {"reference": "constant"}),
        ("monoped_leap", "improved", {"friction": False}),
        ("biped_leap", "unlevel", {}),
    ],
    ids=["limits", "Upsilon0!=0", "constant", "no-friction", "two-toes"],
)
def test_compiled_stage_assembly_equals_the_python_one(monkeypatch, scenario, variant, options):
    """At every closed-loop re-plan the compiled StageBuilder's problem (linearization,
    ZOH, cost terms, friction and effort rows on the predicted geometry) equals the Python
    assembly's (the backend's linearize, discretize, _stage_data, _reference_forces and
    stage_problem) to round-off, and its active-row counts equal _active_rows's: one toe
    and two, a nonzero linearization force, the constant target, no friction rows."""
    from controllers.anchoring.mpc_model import discretize, linearize

    checked = []
    built = MPCBackend._plan_built

    def compare(self, start, t, y0, ups0, toes, ref, mode):
        pred = self.predicted  # the Python geometry reads it as the builder does
        plan = built(self, start, t, y0, ups0, toes, ref, mode)
        self.predicted, prediction = pred, self.predicted
        lin = discretize(linearize(y0, ups0, toes, self.params), self.dt)
        stages = self._stage_data(t, y0, toes)
        u_ref = self._reference_forces(ref, toes, stages.drift)
        q, r = self.weights[mode]
        mu = self.mu if self.friction else None
        qp = stage_problem(lin, y0, ref, q, r, mu, stages.rows, u_ref, self.k)
        for name, got, want in zip(qp._fields, self.builder.qp, qp):
            assert got.shape == want.shape, name
            scale = max(np.abs(want).max(), 1.0)
            assert np.abs(got - want).max() <= RTOL_ROUNDOFF * scale, (name, t)
        if plan is not None and plan.status is Status.OK:
            assert self.builder.counts(plan.forces) == self._active_rows(plan.forces, stages)
        self.predicted = prediction
        checked.append(t)
        return plan

    monkeypatch.setattr(MPCBackend, "_plan_built", compare)
    solver = {"solver": "riccati"}
    get_scenario(scenario).run(backend="mpc", variant=variant, backend_options=options | solver)
    assert len(checked) >= 3


def test_python_assembly_plans_like_the_compiled_one():
    """With the compiled paths off the fast path assembles its stage problem in Python (the
    reference) and plans the binding hard push as with them on, to round-off."""
    from plants.kernels import use_compiled

    model, state, _ = standard_case("CFA")
    command = TemplateCommand("push", -0.6, "CFA", reference=TemplateReference(np.array(HARD_PUSH)))
    plans = {}
    for flag in (True, False):
        previous = use_compiled(flag)
        try:
            b = make_backend("mpc", solver="riccati")
            b.reset(model, standard_task(state.stance_legs))
            assert (b.builder is not None) is flag
            assert b.replan(0.0, state, command).status is Status.OK
        finally:
            use_compiled(previous)
        plans[flag] = b.plan.copy()
    assert rel_err(plans[True], plans[False]) <= RTOL_ROUNDOFF


# ------------------------------------------------------------------ hand-checkable LQ
def _double_integrator(n_stages: int, terminal: np.ndarray, rows: int = 0) -> StageQP:
    """x_{k+1} = [[1, dt], [0, 1]] x + [dt^2 / 2, dt] u, Q = I, R = 1, no drift."""
    dt = 0.1
    a = np.array([[1.0, dt], [0.0, 1.0]])
    b = np.array([[dt * dt / 2], [dt]])
    return StageQP(
        a,
        b,
        np.zeros(2),
        np.eye(2),
        terminal,
        np.eye(1),
        np.zeros((n_stages + 1, 2)),
        np.zeros((n_stages, 1)),
        np.array([1.0, -0.5]),
        np.ones((n_stages, rows, 1)),
        np.full((n_stages, rows), np.inf),
    )


@pytest.mark.parametrize("solve", [eqp_reference, eqp_compiled], ids=["reference", "compiled"])
def test_dare_terminal_weight_gives_the_lqr_law(solve):
    """With the terminal weight P = the DARE solution of (A, B, Q, R), the recursion is at
    its fixed point at every stage, so the plan is the infinite-horizon LQR law
    u_k = K y_k, K = -(R + B^T P B)^{-1} B^T P A, along y_{k+1} = (A + B K) y_k."""
    base = _double_integrator(50, np.eye(2))
    p = scipy.linalg.solve_discrete_are(base.A, base.B, base.Q, base.R)
    qp = base._replace(P=p)
    gain = -np.linalg.solve(base.R + base.B.T @ p @ base.B, base.B.T @ p @ base.A)
    sol = solve(qp, np.zeros((50, 0), dtype=bool))
    y = qp.y0
    for k in range(50):
        assert_close = np.abs(sol.u[k] - gain @ y).max() <= RTOL_ROUNDOFF * np.abs(sol.u).max()
        assert assert_close, k
        y = (base.A + base.B @ gain) @ y


def test_an_unconstrained_solve_is_one_full_pass_and_its_flop_count():
    """No rows: the check of step 1 is the optimum, one Riccati pass over all N stages,
    with N stage_flops(n, m, m, nnz(A - I)) operations (the double integrator's A - I has
    one nonzero, dt), and the plan is the reference recursion's."""
    from controllers.solvers.riccati import stage_flops

    qp = _double_integrator(40, np.eye(2))
    res = RiccatiActiveSet().solve(qp, np.zeros((40, 1)), -1)
    assert res.status is Status.OK and (res.iterations, res.eqp_solves) == (0, 1)
    assert res.flops == 40 * stage_flops(2, 1, 1, 1)
    ref = eqp_reference(qp, np.zeros((40, 0), dtype=bool))
    assert rel_err(res.u, ref.u) <= RTOL_ROUNDOFF


def test_one_stage_bound_is_the_clipped_scalar_optimum():
    """One stage, x_1 = x_0 + u, cost 1/2 x_1^2 + 1/2 u^2: the unconstrained optimum is
    u = -x_0 / 2; with u <= h below it the optimum is u = h (a 1-D convex problem), with the
    multiplier -(dJ/du) = -(u + x_0 + u) > 0."""
    qp = StageQP(
        np.eye(1),
        np.eye(1),
        np.zeros(1),
        np.zeros((1, 1)),
        np.eye(1),
        np.eye(1),
        np.zeros((2, 1)),
        np.zeros((1, 1)),
        np.array([-4.0]),
        np.ones((1, 1, 1)),
        np.array([[1.0]]),
    )
    free = RiccatiActiveSet().solve(qp._replace(h=np.array([[3.0]])), np.zeros((1, 1)), -1)
    assert free.status is Status.OK and free.iterations == 0
    assert abs(free.u[0, 0] - 2.0) <= RTOL_ROUNDOFF * 2.0
    clipped = RiccatiActiveSet().solve(qp, np.zeros((1, 1)), -1)
    assert clipped.status is Status.OK and clipped.active_rows == 1
    assert abs(clipped.u[0, 0] - 1.0) <= RTOL_ROUNDOFF
    nu = eqp_reference(qp, np.ones((1, 1), dtype=bool)).nu[0, 0]
    assert abs(nu - 2.0) <= RTOL_ROUNDOFF * 2.0  # -(2 u + x_0) = 2


# ------------------------------------------------------------------ solver behaviour
def test_warm_start_on_the_same_problem_needs_one_pass(recorded):
    """Solved again at the same time (shift 0), a problem with binding rows starts from its
    own optimal working set: the check of step 1 is the optimum (0 iterations, 1 pass)."""
    qp = next(qp for name, _, qp, plan in recorded if name == "limits")
    solver = RiccatiActiveSet()
    first = solver.solve(qp, np.zeros(qp.r.shape), -1)
    assert first.status is Status.OK and first.active_rows > 0
    again = solver.solve(qp, np.zeros(qp.r.shape), 0)
    assert again.status is Status.OK and (again.iterations, again.eqp_solves) == (0, 1)
    assert rel_err(again.u, first.u) <= RTOL_ROUNDOFF


def test_iteration_limit_is_a_time_limit_status(recorded):
    """A binding problem with a one-change iteration limit ends with TIME_LIMIT and NaN
    inputs."""
    qp = next(qp for name, _, qp, plan in recorded if name == "limits")
    res = RiccatiActiveSet(max_iter=1).solve(qp, np.zeros(qp.r.shape), -1)
    assert res.status is Status.TIME_LIMIT and np.isnan(res.u).all()


def test_infeasible_rows_end_with_an_error_not_a_plan():
    """Rows no input meets (u <= -1 and u >= -0.5 at every stage): the guesses get stuck (the
    stage is full, a row still violated), the feasible start finds the anchor outside the
    rows: status ERROR with the reason and NaN inputs, not a wrong plan."""
    qp = _double_integrator(3, np.eye(2), rows=2)
    qp = qp._replace(
        G=np.tile([[1.0], [-1.0]], (3, 1, 1)),
        h=np.tile([-1.0, 0.5], (3, 1)),
        y0=np.array([-1.0, 0.0]),  # the unconstrained plan pushes u > 0
    )
    res = RiccatiActiveSet().solve(qp, np.zeros((3, 1)), -1)
    assert res.status is Status.ERROR and "anchor" in res.error
    assert np.isnan(res.u).all()


def test_mismatched_shapes_are_refused():
    """A StageQP whose arrays disagree on N, n, m or nc is refused before the compiled
    kernel (which does not check indices) sees it, naming the field and both shapes."""
    qp = _double_integrator(3, np.eye(2), rows=1)
    with pytest.raises(ControllerError, match=r"G has shape \(4, 1, 1\); allowed: \(3, 1, 1\)"):
        RiccatiActiveSet().solve(qp._replace(G=np.ones((4, 1, 1))), np.zeros((3, 1)), -1)
    with pytest.raises(ControllerError, match=r"anchor has shape \(3, 2\); allowed: \(3, 1\)"):
        RiccatiActiveSet().solve(qp, np.zeros((3, 2)), -1)


# ------------------------------------------------------------------ the backend option
def test_backend_replan_with_riccati_equals_daqp():
    """``make_backend("mpc", solver="riccati")`` plans the standard case like the dense
    daqp path, reports the riccati path code and the un-condensed problem size."""
    model, state, command = standard_case("CFA")
    plans = {}
    for solver in ("daqp", "riccati"):
        b = make_backend("mpc", solver=solver)
        b.reset(model, standard_task(state.stance_legs))
        res = b.replan(0.0, state, command)
        assert res.status is Status.OK and res.fallback == ""
        plans[solver] = b.plan.copy()
    assert rel_err(plans["riccati"], plans["daqp"]) <= PLAN_RTOL
    assert res.extras["qp_path"] == 7.0
    n = b.N
    assert res.problem.variables == 2 * n + 6 * (n + 1)


HARD_PUSH = (0.0, 0.0, -0.6, -4.0, -0.3, 0.0)  # -4 m/s in x within the horizon: rows bind


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"relinearize_upsilon": True},
        {"actuator_limits": False},
        {"friction": False, "actuator_limits": False},
    ],
    ids=["default", "Upsilon0!=0", "friction-only", "no-rows"],
)
@pytest.mark.parametrize("target", ["easy", "hard"])
def test_backend_plans_equal_daqp_across_options(options, target):
    """The fast path plans like the dense daqp path with the generic (non-nilpotent) A of a
    linearization about a nonzero force, with friction rows only, and with no rows at all,
    on the conformance case (``easy``) and a push far from the current velocity (``hard``,
    rows bind unless there are none)."""
    model, state, command = standard_case("CFA")
    if target == "hard":
        reference = TemplateReference(np.array(HARD_PUSH))
        command = TemplateCommand("push", -0.6, "CFA", reference=reference)
    plans = {}
    for solver in ("daqp", "riccati"):
        b = make_backend("mpc", solver=solver, **options)
        b.reset(model, standard_task(state.stance_legs))
        if options.get("relinearize_upsilon"):
            b.plan = np.tile([12.0, -35.0], (b.N, 1))  # linearize about this force [N]
        res = b.replan(0.0, state, command)
        assert res.status is Status.OK and res.fallback == ""
        plans[solver] = b.plan.copy()
    assert rel_err(plans["riccati"], plans["daqp"]) <= PLAN_RTOL


def test_backend_iteration_limit_falls_back():
    """With an iteration limit the fast path cannot meet on a binding problem, the re-plan
    reports TIME_LIMIT and the backend's fallback (zero force: no previous plan)."""
    model, state, _ = standard_case("CFA")
    command = TemplateCommand(
        "push",
        -0.6,
        "CFA",
        reference=TemplateReference(np.array(HARD_PUSH)),
    )
    b = make_backend("mpc", solver="riccati", max_iter=1, reference="constant")
    b.reset(model, standard_task(state.stance_legs))
    res = b.replan(0.0, state, command)
    assert res.status is Status.TIME_LIMIT
    assert res.fallback.startswith("zero toe force")


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"solver": "riccati", "form": "paper"}, ControllerError, "form = 'paper'"),
        ({"solver": "ricatti"}, UnknownSolver, "riccati"),
        ({"solver": "riccati", "max_iter": -1}, ControllerError, "max_iter = -1"),
    ],
)
def test_bad_fast_path_options_raise(options, error, match):
    with pytest.raises(error, match=match):
        make_backend("mpc", **options)


# ------------------------------------------------------------------ the benchmark summary
def test_bench_summary_sets_the_fast_path_beside_the_dense_path():
    """``mpc_fast_path`` of bench.json: ratios dense / fast per quantity, the targets and
    whether each is met, the cold re-plan plus the kernels' cache load, and the operation
    counts per re-plan (synthetic distributions: the arithmetic, not a timing)."""
    from study.bench_mpc import TARGETS_US, fast_path_summary
    from study.timing import Distribution

    def dist(name, median):
        return Distribution(name, 10, median, 2 * median, 3 * median, 4 * median)

    results = [
        dist("mpc.recompute.fast.riccati", 80.0),
        dist("mpc.recompute.fast.daqp", 800.0),
        dist("mpc.solve.fast.riccati", 20.0),
        dist("mpc.solve.fast.daqp", 600.0),
        dist("mpc.cold.fast.riccati", 900.0),
        dist("mpc.cold.fast.daqp", 9000.0),
    ]
    ops = {"riccati_flops": [1e5, 2e5, 3e5], "riccati_passes": [1.0, 2.0, 3.0]}
    out = fast_path_summary(results, ops, {"compile_s": None, "cache_load_s": 0.2})
    assert out["ratio_dense_over_fast"]["recompute"] == {"median": 10.0, "p90": 10.0}
    assert out["ratio_dense_over_fast"]["solve"]["median"] == 30.0
    assert out["targets_us"] == TARGETS_US
    assert out["met"] == {"recompute_median": True, "recompute_p90": True, "cold": True}
    assert out["cold_with_jit_cache_load_us"] == 900.0 + 0.2e6
    assert out["operations_per_replan"]["riccati_flops"]["median"] == 2e5
    assert out["operations_per_replan"]["riccati_passes"]["max"] == 3.0


def test_the_closed_loop_leap_is_the_dense_paths():
    """The whole monoped leap with ``solver="riccati"`` repeats the dense daqp leap: same
    steps and events, and states within the effect of plan errors at daqp's plan
    tolerance. Bound: a force error of PLAN_RTOL |F|max held over the whole run T changes
    the velocities by <= PLAN_RTOL |F|max T / m_b and the positions by <= that times T; x10
    for the loop's feedback (the MPC re-plans from the measured state, which damps rather
    than grows a perturbation over ten re-plans)."""
    spec = get_scenario("monoped_leap")
    runs = {s: spec.run(backend="mpc", solver=s, variant="paper") for s in ("daqp", "riccati")}
    dense, fast = runs["daqp"].trajectory, runs["riccati"].trajectory
    assert len(dense.t) == len(fast.t)
    assert [e.name for e in dense.events] == [e.name for e in fast.events]
    duration = float(dense.t[-1] - dense.t[0])
    force = float(np.abs(dense.toe_forces).max())
    dv = 10 * PLAN_RTOL * force * duration / runs["daqp"].controller_model.mass
    assert np.abs(fast.xdot - dense.xdot).max() <= dv
    assert np.abs(fast.x - dense.x).max() <= dv * duration


def test_an_exception_in_the_fast_path_falls_back(monkeypatch):
    """An exception from the fast path (here in every second re-plan of the leap) is status
    ERROR with the backend's fallback, as for the dense solvers: the closed-loop leap runs to
    its end, the re-plan after a failure succeeds with a fresh planner."""
    from controllers.solvers.riccati_active_set import RiccatiActiveSet as Solver

    real = Solver.solve
    calls = {"n": 0}

    def solve(self, qp, anchor, shift, check=True):
        if qp.G.shape[0] > 2:  # not the kernels' warm-up problem
            calls["n"] += 1
            if calls["n"] % 2 == 0:
                raise MemoryError("no room for the workspace")
        return real(self, qp, anchor, shift, check)

    monkeypatch.setattr(Solver, "solve", solve)
    run = get_scenario("monoped_leap").run(backend="mpc", solver="riccati", variant="paper")
    d = run.trajectory.diagnostics
    status = d["status"][d["replanned"] == 1]
    codes = list(Status)
    expected = [codes.index(Status.OK), codes.index(Status.ERROR)] * len(status)
    assert calls["n"] == len(status) >= 4
    assert status.tolist() == expected[: len(status)]


def _dense_solution(qp: StageQP) -> np.ndarray:
    """The same QP condensed (states eliminated by the batch matrices of (43)) and solved by
    daqp with the stage rows as general rows: inputs (N, m)."""
    from controllers.anchoring.mpc_model import LinearModel, batch_matrices
    from controllers.solvers.daqp_ import DaqpSolver

    nh, nc, m = qp.G.shape
    s_y, s_all = batch_matrices(LinearModel(qp.A, np.column_stack((qp.B, qp.c))), nh)
    cols = s_all.reshape(-1, nh, m + 1)
    s_u = cols[:, :, :m].reshape(-1, nh * m)
    free = s_y @ qp.y0 + cols[:, :, m].sum(axis=1)  # the drift enters every step
    weights = [qp.Q] * nh + [qp.P]
    qbar = scipy.linalg.block_diag(*weights)
    hess = s_u.T @ qbar @ s_u + np.kron(np.eye(nh), qp.R)
    grad = s_u.T @ (qbar @ free + qp.q.ravel()) + qp.r.ravel()
    rows = scipy.linalg.block_diag(*qp.G)
    solver = DaqpSolver()
    solver.setup(hess, grad, rows, np.full(nh * nc, -np.inf), qp.h.ravel())
    sol = solver.solve()
    assert sol.status is Status.OK
    return np.asarray(sol.x).reshape(nh, m)


@pytest.mark.parametrize(("n", "m", "nc"), [(4, 4, 5), (3, 1, 2), (6, 3, 4)])
def test_generic_sizes_match_a_dense_qp(n, m, nc):
    """Random stage QPs of other state and input sizes (m = 4: two toes' forces) with rows
    that bind: the fast path's plan equals the condensed QP's (daqp) to daqp's plan
    tolerance, and it meets its rows. Rows have h > 0, so the anchor 0 is feasible."""
    rng = np.random.default_rng(n * 100 + m * 10 + nc)
    nh = 30
    a = np.eye(n) + 0.05 * rng.normal(size=(n, n))
    b = 0.1 * rng.normal(size=(n, m))
    root = rng.normal(size=(n, n))
    q_mat = root @ root.T
    qp = StageQP(
        a, b, 0.05 * rng.normal(size=n), q_mat, 2 * q_mat, np.eye(m) * 0.1,
        rng.normal(size=(nh + 1, n)) * 5, rng.normal(size=(nh, m)), rng.normal(size=n),
        rng.normal(size=(nh, nc, m)), rng.uniform(0.05, 0.5, size=(nh, nc)),
    )  # fmt: skip
    dense = _dense_solution(qp)
    assert np.count_nonzero(_violation(qp, dense) >= -1e-6) > nh // 4  # rows bind
    res = RiccatiActiveSet().solve(qp, np.zeros((nh, m)), -1)
    assert res.status is Status.OK
    assert rel_err(res.u, dense) <= PLAN_RTOL
    assert _violation(qp, res.u).max() <= PRIMAL_TOL
