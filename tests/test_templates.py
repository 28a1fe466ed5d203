"""Template controllers and scenarios: leap accuracy, SLIP resemblance, FA servo, (35)-(36)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import plants
from controllers import TemplateCommand
from controllers.templates.leap import CFALeap, ImprovedLeap, PaperLeap
from controllers.templates.leap_planner import paper_plan
from controllers.templates.models import rollout, slip_force
from controllers.templates.waitpush import WaitPush, raibert_angle
from study.scenarios import HopperSlipConfig, MonopedLeapConfig, get_scenario
from study.scenarios.biped_leap import BipedLeapConfig

HOPPER, MONOPED, BIPED = (get_scenario(n) for n in ("hopper_slip", "monoped_leap", "biped_leap"))


def liftoff_errors(run):
    lo = run.liftoff
    assert lo is not None, f"no liftoff: {run.trajectory.termination}"
    v_err = math.hypot(lo.xdot[0] - run.target_velocity[0], lo.xdot[1] - run.target_velocity[1])
    return v_err, abs(lo.x[2] - run.phi_target)


#: The scenario's success bounds on the liftoff velocity [m/s] and pitch [rad] (the issue's).
VELOCITY_TOL, PITCH_TOL = 0.1, 0.05


def assert_realizable_success(run, record_property=None):
    """The integrator's definition of a realizable success: unilateral contact, liftoff
    velocity and pitch within the bounds, no slip, the toe never pulls on the ground beyond
    the contact tolerance, and the plant never clipped a command (catalog limits). Also
    asserted: the pointwise law itself never had to saturate (the template asked only for
    realizable efforts)."""
    tr = run.trajectory
    assert run.plant.has_effort_limits
    v_err, phi_err = liftoff_errors(run)
    weight = run.plant.mass * run.plant.gravity
    ext = tr.contact_extremes
    stance = tr.contact.any(axis=1)
    if record_property is not None:
        record_property("liftoff_velocity_error", v_err)
        record_property("pitch_error", phi_err)
        record_property("min_normal_force", float(np.min(ext.min_normal_force)))
        record_property("peak_efforts", np.abs(tr.tau_commanded[stance]).max(axis=0).tolist())
    assert v_err < VELOCITY_TOL
    assert phi_err < PITCH_TOL
    assert not tr.events_named("slip")
    assert np.all(ext.min_normal_force >= -plants.CONTACT_TOLERANCE * weight)
    assert not tr.saturated.any()
    assert np.nansum(tr.diagnostics["saturated"][stance]) == 0


def unilateral(**case) -> MonopedLeapConfig:
    return MonopedLeapConfig(contact_model="unilateral", **case)


# ---------------------------------------------------------------------- monoped leap
LEAP_CASES = [
    {},  # the paper's task: TD (-1.5, -0.5), target (-2, 2), phi* = -1
    # (-1.5, 2.5) was here: under the catalog limits even the oracle needs 146 N and
    # 11.9 N m for it (of 150 N and 12 N m), beyond a plan with a 10 % margin; see
    # test_an_unreachable_target_keeps_the_best_plan_and_says_so
    {"target_velocity": (-1.75, 2.25)},
    {"target_velocity": (-2.5, 1.5)},
    {"touchdown_velocity": (-1.2, -0.8), "target_velocity": (-1.8, 2.2)},
    {"touchdown_velocity": (-1.8, -0.6), "phi_target": -0.6},
]


@pytest.mark.parametrize(
    "case", LEAP_CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()) or "paper"
)
def test_improved_leap_hits_the_target(case, record_property):
    """Improved CFA controller + decoupled, nominal model, unilateral Coulomb contact and the
    catalog's actuator limits: a realizable success (liftoff velocity within 0.1 m/s of the
    target, |phi - phi*| within 0.05 rad, no slip, no pull, no clipped effort)."""
    run = MONOPED.run(unilateral(**case), "decoupled")
    assert_realizable_success(run, record_property)
    assert run.trajectory.diagnostics["plan_converged"][run.trajectory.contact[:, 0]].all()


def test_improved_leap_is_realizable_with_feedback_linearizing(record_property):
    """The same plan under Prop. 3's anchoring (42): its pitch input adds a radial force the
    plan does not predict, which the radial servo absorbs; still a realizable success."""
    assert_realizable_success(MONOPED.run(unilateral(), "feedback_linearizing"), record_property)


def test_an_unreachable_target_keeps_the_best_plan_and_says_so():
    """(-1.5, 2.5) m/s is beyond the plan's limits (the oracle needs 98 % of the shank force
    and 99 % of the hip torque for it): the planner reports plan_converged = 0 and a
    residual above TARGET_TOL, and its best plan still respects the limits in the loop."""
    from controllers.templates.leap_planner import TARGET_TOL

    run = MONOPED.run(unilateral(target_velocity=(-1.5, 2.5)), "decoupled")
    tr = run.trajectory
    stance = tr.contact[:, 0]
    assert np.all(tr.diagnostics["plan_converged"][stance] == 0.0)
    assert np.all(tr.diagnostics["plan_residual"][stance] > TARGET_TOL)
    assert run.liftoff is not None and not tr.events_named("slip")
    assert not tr.saturated.any()


def test_planned_push_respects_the_limits_and_the_cone_in_plan_and_loop():
    """The nominal plan: predicted shank force and hip torque within (1 - effort_margin) of
    the peaks, the predicted toe force inside the mu_ctrl cone with f_z >= 0 (all at the
    plan's nodes, to IPOPT's feasibility tolerance); in the closed loop the commanded
    efforts stay within the peaks, every logged toe force inside the true cone with
    f_z > 0, and the commanded radial force has no step: it changes per control period by
    no more than the planned profile's largest rate allows (a bound from its Bernstein
    control points), at the wait -> push switch as everywhere else (the last hold period is
    the exception by design: it holds only the part of the push the plan has left)."""
    from controllers.templates.leap_planner import FEASIBILITY_TOL

    run = MONOPED.run(unilateral(), "decoupled")
    tr, model = run.trajectory, run.controller_model
    stance = tr.contact[:, 0]
    diag = {k: v[stance] for k, v in tr.diagnostics.items()}
    template = ImprovedLeap()
    peaks = model.effort_limits
    keep = 1.0 - template.effort_margin
    assert diag["plan_peak_shank_force"][0] <= keep * peaks[0] * (1 + FEASIBILITY_TOL)
    assert diag["plan_peak_hip_torque"][0] <= keep * peaks[1] * (1 + FEASIBILITY_TOL)
    weight = model.mass * model.gravity
    assert diag["plan_min_friction_margin"][0] >= -FEASIBILITY_TOL * weight
    assert np.all(np.abs(tr.tau_commanded[stance]) <= peaks)
    f = tr.toe_forces[stance, 0]
    assert np.all(f[:, 1] > 0) and np.all(np.abs(f[:, 0]) <= model.friction * f[:, 1])
    assert np.all(tr.contact_extremes.min_friction_margin >= 0)
    # the plan's force profile, rebuilt from the controller's own planner at touchdown
    plan = touchdown_plan(run)
    steps = np.abs(np.diff(diag["u_c"][:-1]))
    assert np.all(steps <= plan.max_force_rate * run_period(run))
    switch = np.flatnonzero(np.diff(diag["template_mode"]) != 0)
    assert switch.size == 1  # one wait -> push switch, without a step


def run_period(run) -> float:
    return float(np.median(np.diff(run.trajectory.t)))


def touchdown_plan(run):
    """The plan ImprovedLeap made at touchdown, made again from the logged touchdown state."""
    from controllers.templates.state import template_state

    tr = run.trajectory
    i = int(np.flatnonzero(tr.contact[:, 0])[0])
    state = plants.HybridState(tr.t[i], tr.x[i], tr.xdot[i], (True,), tr.toes[i], np.zeros((1, 2)))
    cfg = MonopedLeapConfig()
    leap = ImprovedLeap(
        target_velocity=cfg.target_velocity,
        phi_target=cfg.phi_target,
        rho_liftoff=cfg.rho_liftoff,
        pitch_gains=cfg.pitch_gains,
    )
    model = run.controller_model
    leap.touchdown(model, state, template_state(model, state, cfg.phi_target, "physical"))
    assert leap.plan is not None
    return leap.plan


def test_paper_leap_runs_and_its_error_is_reported(record_property):
    """The paper-faithful (30)-(34) variant, on the paper's pinned toe, lifts off with a larger
    error (reported, not asserted away: docs/errata.md E10); only that it completes the leap
    is asserted. Under unilateral contact and the actuator limits it commands more than the
    toe can take and the trial ends on that, with the reason recorded (E12)."""
    pinned = MonopedLeapConfig(contact_model="pinned")
    run = MONOPED.run(pinned, backend="decoupled", variant="paper")
    v_err, phi_err = liftoff_errors(run)
    record_property("paper_liftoff_velocity_error", v_err)
    record_property("paper_pitch_error", phi_err)
    assert run.trajectory.termination == "liftoff"
    assert math.isfinite(v_err)
    real = MONOPED.run(backend="decoupled", variant="paper").trajectory
    assert real.termination in ("liftoff", "slip")
    if real.termination == "slip":
        assert real.events[-1].cause


def test_paper_plan_satisfies_eqs_32_to_34():
    """(32)-(34) evaluated by paper_plan reproduce the target under their own assumptions:
    with alpha conserved and rhodot = rhodot_p, rdot_LO = rhodot_p rhat + alpha/rho J rhat."""
    target = np.array([-2.0, 2.0])
    alpha, rho_p, rho_lo = 0.42, 0.3, 0.4
    plan = paper_plan(alpha, rho_p, rho_lo, target, psi_now=1.2)
    rhat = np.array([math.cos(plan.psi_lo), math.sin(plan.psi_lo)])
    rdot = plan.rhodot_p * rhat + (alpha / rho_lo) * (plants.J @ rhat)
    assert_allclose(rdot, target, atol=1e-12)
    assert 0 < plan.psi_lo < math.pi and plan.psi_lo > 1.2  # above ground, ahead
    assert plan.psi_lo - plan.psi_p == pytest.approx(
        alpha / plan.rhodot_p * (1 / rho_p - 1 / rho_lo), rel=1e-12
    )


@pytest.mark.parametrize("cls", [PaperLeap, ImprovedLeap])
def test_leap_controller_rejects_bad_input(cls):
    with pytest.raises(ValueError, match="phi_target = nan"):
        cls(phi_target=math.nan)
    with pytest.raises(ValueError, match="k_v = -1"):
        cls(k_v=-1.0)
    with pytest.raises(ValueError, match=r"target_velocity = \[0, 0\]"):
        cls(target_velocity=(0.0, 0.0))


def test_each_leap_controller_rejects_its_own_bad_options():
    with pytest.raises(ValueError, match="momentum = 'fancy'"):
        PaperLeap(momentum="fancy")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"alpha_filter = -0\.1"):
        PaperLeap(alpha_filter=-0.1)
    with pytest.raises(ValueError, match=r"pitch_gains = \[nan, 1.0\]"):
        ImprovedLeap(pitch_gains=(math.nan, 1.0))
    with pytest.raises(ValueError, match=r"replan_period = -0\.01"):
        ImprovedLeap(replan_period=-0.01)
    with pytest.raises(TypeError):  # each class takes only the options it uses
        PaperLeap(pitch_gains=(20.0, 1.6))  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        ImprovedLeap(switch_sharpness=50.0)  # type: ignore[call-arg]
    with pytest.raises(TypeError):  # the shared base is abstract
        CFALeap()  # type: ignore[abstract]


def run_improved_leap(replan_period: float):
    """The nominal monoped leap (decoupled, unilateral contact) with an ImprovedLeap that
    re-plans every period."""
    from controllers import ControlStack, make_backend
    from study.scenarios.monoped_leap import initial_state

    cfg = MonopedLeapConfig()
    model = plants.offset_hip_monoped()
    gains = (cfg.kp, cfg.kd)
    template = ImprovedLeap(
        target_velocity=cfg.target_velocity,
        phi_target=cfg.phi_target,
        rho_liftoff=cfg.rho_liftoff,
        touchdown_angle=cfg.touchdown_angle,
        touchdown_length=cfg.touchdown_length,
        pitch_gains=gains,
        replan_period=replan_period,
    )
    backend = make_backend("decoupled")
    stack = ControlStack(model, template, backend, control_period=1e-3, pitch_gains=gains)
    options = plants.SimulationOptions(
        t_final=cfg.t_final, stop_on=("liftoff",), contact_model="unilateral"
    )
    traj = plants.simulate(model, initial_state(model, cfg), stack, options)
    lo = traj.events_named("liftoff")[0]
    return traj, math.hypot(
        lo.xdot[0] - cfg.target_velocity[0], lo.xdot[1] - cfg.target_velocity[1]
    )


def test_replan_period_replans_during_wait_and_keeps_the_nominal_result():
    """replan_period = 10 ms: a new plan (plan_time) on every 10th wait step and none in
    push, every one converged and none saturating; in the nominal case a re-plan only
    re-solves from a state the sampled-data error moved, so both runs keep the accuracy of
    the loop itself: the liftoff error within g h of the target (gravity's speed change over
    one hold period h, the scale of what a loop that releases only at its instants leaves;
    ~1 cm/s, far inside the 0.1 m/s bound)."""
    once, err_once = run_improved_leap(0.0)
    traj, err = run_improved_leap(0.01)
    for tr, plans in ((once, lambda n: 1), (traj, lambda n: 1 + (n - 1) // 10)):
        mode, made = tr.diagnostics["template_mode"], tr.diagnostics["plan_time"]
        wait, push = mode == 1, mode == 2
        assert np.unique(made[wait]).size == plans(int(wait.sum()))
        assert np.unique(made[push]).size == 1  # no re-plan after the switch
        assert np.all(tr.diagnostics["plan_converged"][wait | push] == 1.0)
        assert not tr.saturated.any()
    g_h = plants.offset_hip_monoped().gravity * 1e-3
    assert err_once < g_h and err < g_h


def test_plan_tolerances_are_consistent_and_the_nominal_plan_meets_them():
    """A converged plan's terminal residual is below TARGET_TOL, three orders below the
    closed loop's error; the nominal plan meets it in every stance step."""
    from controllers.templates import leap_planner

    assert leap_planner.FEASIBILITY_TOL < leap_planner.TARGET_TOL
    traj, _ = run_improved_leap(0.0)
    stance = traj.diagnostics["template_mode"] >= 1
    assert np.all(traj.diagnostics["plan_residual"][stance] < leap_planner.TARGET_TOL)
    assert np.all(traj.diagnostics["plan_converged"][stance] == 1.0)
    assert leap_planner.TARGET_TOL < 1e-3 * VELOCITY_TOL


# ---------------------------------------------------------------------- hopper / SLIP
def test_level_hopper_is_exactly_slip():
    """Remark 4: with zero pitch error the decoupled hopper's CoM obeys SLIP (26). The
    simulator's RK4 at 1 kHz x 8 substeps has error ~(h w)^4 rho ~ 1e-11 m, far below the
    1e-8 m bound; the SLIP reference is DOP853 at rtol 1e-12."""
    cfg = HopperSlipConfig(phi_initial=-1.0, phi_target=-1.0, substeps=8)
    run = HOPPER.run(cfg, "decoupled")
    tr, slip = run.trajectory, run.reference
    assert tr.termination == "liftoff"
    com = tr.x[:, :2] - tr.toes[:, 0]
    assert_allclose(com, slip.r[: len(com)], atol=1e-8)


def test_hopper_virtual_com_is_closer_to_slip_than_the_physical_com(record_property):
    """Fig. 3's observation (b): the anchored hopper's virtual CoM resembles SLIP (26) more
    closely than its physical CoM does, while the pitch converges; both RMS gaps reported.
    The paper's simulation pins the toe (docs/errata.md E12): so does this test."""
    from controllers.templates.state import template_state

    run = HOPPER.run(HopperSlipConfig(contact_model="pinned"), "decoupled")
    tr, slip = run.trajectory, run.reference
    virt = np.array(
        [
            template_state(
                run.controller_model,
                plants.HybridState(t, x, xd, (True,), toes, np.zeros((1, 2))),
                run.phi_target,
            ).r
            for t, x, xd, toes in zip(tr.t, tr.x, tr.xdot, tr.toes)
        ]
    )
    phys = tr.x[:, :2] - tr.toes[:, 0]
    rms_virtual = float(np.sqrt(np.mean(np.sum((virt - slip.r) ** 2, axis=1))))
    rms_physical = float(np.sqrt(np.mean(np.sum((phys - slip.r) ** 2, axis=1))))
    record_property("virtual_vs_slip_rms_m", rms_virtual)
    record_property("physical_vs_slip_rms_m", rms_physical)
    assert abs(tr.x[-1, 2] - run.phi_target) < abs(tr.x[0, 2] - run.phi_target)
    assert rms_virtual < rms_physical


def test_slip_rollout_conserves_energy():
    """The SLIP template model (26) is conservative: DOP853 keeps E to 1e-10 relative."""
    k, rho0, m, g = 2000.0, 0.3, 3.0, 9.81
    out = rollout(
        np.array([0.05, 0.28]),
        np.array([-1.0, -0.5]),
        np.linspace(0, 0.1, 50),
        m,
        g,
        slip_force(k, rho0),
    )
    rho = np.linalg.norm(out.r, axis=1)
    energy = (
        0.5 * m * np.sum(out.rdot**2, axis=1) + m * g * out.r[:, 1] + 0.5 * k * (rho - rho0) ** 2
    )
    assert np.ptp(energy) < 1e-10 * energy[0]


# ---------------------------------------------------------------------- biped (FA)
@pytest.mark.parametrize("case", ["unlevel", "uneven"])
@pytest.mark.parametrize("backend", ["decoupled", "traction_qp"])
def test_biped_levels_the_pitch_while_servoing_the_com(case, backend):
    """Sec. V-B: the pitch goes to level and the CoM velocity to the takeoff target."""
    run = BIPED.run(backend=backend, variant=case)
    lo = run.liftoff
    assert lo is not None
    assert abs(lo.x[2]) < 0.03
    v_err = math.hypot(lo.xdot[0] - run.target_velocity[0], lo.xdot[1] - run.target_velocity[1])
    assert v_err < 0.1


@pytest.mark.parametrize("case", ["unlevel", "uneven"])
@pytest.mark.parametrize("backend", ["decoupled", "feedback_linearizing"])
def test_biped_leap_is_realizable(case, backend, record_property):
    """Fig. 6 under unilateral contact and the biped's limits (150 N, 10 N m per leg): the
    saturation-aware FA servo reaches a realizable success with both pointwise backends."""
    run = BIPED.run(BipedLeapConfig(contact_model="unilateral"), backend, variant=case)
    assert_realizable_success(run, record_property)


def test_fa_servo_scales_its_acceleration_into_the_limits_and_the_cone():
    """At rest in double stance, 0.15 rad off level, the full servo (k_v |v*| ~ 45 m/s^2)
    would exceed the shanks: the servo scale sigma < 1 keeps the predicted efforts of the
    decoupled anchoring (template + pitch input, through the model's legs) within
    (1 - effort_margin) of the limits, with one of them on that bound, and every toe force
    in the mu_ctrl cone."""
    from controllers import make_backend
    from controllers.conformance import standard_task
    from controllers.templates.state import template_state

    cfg = BipedLeapConfig()
    model = plants.sagittal_biped()
    state = BIPED.initial_state(model, cfg, BIPED.variant("unlevel"))
    servo = BIPED.template(cfg, BIPED.variant("unlevel"), model)
    ts = template_state(model, state, cfg.phi_target)
    servo.touchdown(model, state, ts)
    cmd = servo.stance(model, state, ts)
    sigma = cmd.diagnostics["servo_scale"]
    assert 0.0 < sigma < 1.0
    be = make_backend("decoupled")
    be.reset(model, standard_task((0, 1), pitch_gains=cfg.pitch_gains))
    res = be.compute(0.0, state, cmd)
    keep = 1.0 - servo.effort_margin
    ratio = np.abs(res.tau) / (keep * model.effort_limits)
    assert ratio.max() == pytest.approx(1.0, rel=1e-9)
    assert res.extras["saturated"] == 0
    f = res.toe_forces
    mu_ctrl = (1.0 - servo.friction_margin) * model.friction
    assert np.all(np.abs(f[:, 0]) <= mu_ctrl * f[:, 1])


# ---------------------------------------------------------------------- (35), (36)
def test_raibert_angle_eq36():
    psi = raibert_angle(xdot=1.0, stance_time=0.2, leg_length=0.3, k_x=0.05, xdot_des=0.5)
    assert math.sin(psi) == pytest.approx(1.0 * 0.2 / 0.6 + 0.05 * 0.5 / 0.3, rel=1e-12)
    assert raibert_angle(-1.0, 0.2, 0.3) == pytest.approx(-raibert_angle(1.0, 0.2, 0.3))
    assert raibert_angle(50.0, 1.0, 0.3) == pytest.approx(math.pi / 2)  # clipped


def test_wait_push_switches_on_the_epsilon_ball():
    from controllers.templates.state import template_state

    model = plants.offset_hip_monoped()
    ctrl = WaitPush(phi_target=0.0, epsilon=0.1, rho_des=0.3, k_spring=1000.0)
    toes = np.array([[0.0, 0.0]])
    far = plants.initial_state(model, [0.0, 0.28, 0.3], [0, 0, 0], toes=toes)
    ts = template_state(model, far, 0.0)
    ctrl.touchdown(model, far, ts)
    cmd = ctrl.stance(model, far, ts)
    assert cmd.mode == "wait" and cmd.u_c == pytest.approx(1000.0 * (0.3 - ts.rho))
    near = far._replace(x=np.array([0.0, 0.28, 0.05]), xdot=np.array([0.0, 0.0, 0.05]))
    cmd = ctrl.stance(model, near, template_state(model, near, 0.0))
    assert cmd.mode == "push" and cmd.u_c == ctrl.push_force
    # the switch is latched: pitch leaving the ball again does not go back to wait
    assert ctrl.stance(model, far, ts).mode == "push"


def test_template_command_force_is_along_the_virtual_leg_for_cfa():
    """F_T = u_c rhat for the paper variant (central force, (23))."""
    from controllers.templates.state import template_state

    model = plants.offset_hip_monoped()
    state = plants.initial_state(model, [0.05, 0.28, -0.4], [-1.5, -0.3, 1.0], toes=[[0.0, 0.0]])
    ctrl = PaperLeap()
    ts = template_state(model, state, ctrl.phi_target)
    ctrl.touchdown(model, state, ts)
    cmd: TemplateCommand = ctrl.stance(model, state, ts)
    r = np.asarray(ts.r)
    assert abs(cmd.force[0] * r[1] - cmd.force[1] * r[0]) < 1e-12 * np.linalg.norm(cmd.force)
    assert cmd.force @ r == pytest.approx(cmd.u_c * ts.rho, rel=1e-12)


def test_cfa_rollout_conserves_momentum_without_gravity():
    """The CFA template model: with g = 0 a central force has no moment about the toe, so
    alpha = r x rdot (31) is conserved (DOP853, rtol 1e-12) while the radius is driven."""
    from controllers.templates.models import cfa_force

    force = cfa_force(lambda t, r, rdot: 40.0 + 100.0 * t)
    out = rollout(
        np.array([0.05, 0.28]), np.array([-1.5, -0.5]), np.linspace(0, 0.1, 40), 3.0, 0.0, force
    )
    alpha = out.r[:, 0] * out.rdot[:, 1] - out.r[:, 1] * out.rdot[:, 0]
    assert np.ptp(alpha) < 1e-10 * abs(alpha[0])
    assert np.linalg.norm(out.r[-1]) > np.linalg.norm(out.r[0])  # the push extends the leg


#: The paper variants whose reference the MPC re-plans on (PaperLeap's rollout).
PAPER_VARIANTS = ("paper", "paper_alpha", "paper_tuned")
#: Compiled vs Python rollout: the same semi-implicit Euler in the same operation order,
#: so only libm's last bit may differ (the loop accumulates ~N eps over N = 100 steps).
ROLLOUT_RTOL = 1e-12


def _paper_mpc_trial(variant: str):
    return MONOPED.run(backend="mpc", solver="riccati", variant=variant).trajectory


def test_paper_rollout_kernel_equals_its_python_reference_on_recorded_replans(monkeypatch):
    """Every re-plan's reference of the MPC trials of the paper variants (the template's
    rollout from the measured state, (30) with the switch plan (32)-(34) frozen): the
    compiled loop and its Python reference give the same horizon to round-off, on rollouts
    that start in wait, cross the switch and reach the release (ballistic)."""
    pytest.importorskip("numba")
    import controllers.templates.leap as leap
    from controllers.templates.leap_kernel import paper_rollout_kernel, paper_rollout_python
    from plants import kernels

    recorded = []

    def recording(state, params, dt, out):
        paper_rollout_kernel(state, params, dt, out)
        recorded.append((state.copy(), params.copy(), dt, out.copy()))

    monkeypatch.setattr(leap, "paper_rollout_kernel", recording)
    previous = kernels.use_compiled(True)
    try:
        for variant in PAPER_VARIANTS:
            _paper_mpc_trial(variant)
    finally:
        kernels.use_compiled(previous)
    starts, released = set(), 0
    for state, params, dt, got in recorded:
        want = np.empty_like(got)
        paper_rollout_python(state, params, dt, want)
        assert_allclose(got, want, rtol=ROLLOUT_RTOL, atol=ROLLOUT_RTOL * np.abs(want).max())
        starts.add(params[10])  # pushing at the start
        toe = params[:2]
        released += int(np.any(np.hypot(*(got[:, :2] - toe).T) >= params[6]))  # rho >= rho_LO
    assert len(recorded) >= 3 * 10 and starts == {0.0, 1.0} and released > 0


@pytest.mark.parametrize("variant", PAPER_VARIANTS)
def test_paper_mpc_trials_equal_with_the_python_rollout(monkeypatch, variant):
    """A whole MPC trial of a paper variant with the compiled rollout and with its Python
    reference in its place: the same trajectory to round-off (the references agree to
    ROLLOUT_RTOL, and the plans on them then agree as the QP's data do)."""
    pytest.importorskip("numba")
    import controllers.templates.leap as leap
    from controllers.templates.leap_kernel import paper_rollout_python

    fast = _paper_mpc_trial(variant)
    monkeypatch.setattr(leap, "paper_rollout_kernel", paper_rollout_python)
    python = _paper_mpc_trial(variant)
    assert_allclose(python.t, fast.t, rtol=0, atol=0)
    for name in ("x", "xdot", "tau", "toe_forces"):
        want = getattr(python, name)
        got = getattr(fast, name)
        assert_allclose(got, want, rtol=0, atol=ROLLOUT_RTOL * np.abs(want).max(), err_msg=name)
