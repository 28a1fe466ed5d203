"""The timing pass (:mod:`study.timing_pass`): the replay is the closed loop's computation
(same efforts, same re-plan steps), phases are labelled from it, the statistics are
well-formed, deadline misses use the scenario's period, and trials are never pooled.

No absolute timing is asserted anywhere: only orderings, counts and identities.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from study.config import StudyConfig
from study.runner import Trial, run_study, run_trial
from study.timing import RepeatedDistribution
from study.timing_pass import (
    COLUMNS,
    PHASES,
    Recording,
    _phase_steps,
    _replay,
    _Replays,
    _rows,
    time_results_folder,
    time_study,
    timing_pass,
)

CONFIG = StudyConfig()
#: The replayed trials: the monoped with the three anchoring families, one biped backend.
TRIALS = {
    "decoupled": Trial("monoped_leap", "decoupled", "", "improved"),
    "traction_qp": Trial("monoped_leap", "traction_qp", "daqp", "paper"),
    "mpc": Trial("monoped_leap", "mpc", "daqp", "paper"),
    "biped": Trial("biped_leap", "decoupled", "", "unlevel"),
}
REPEATS = 3
STATS = ("median", "p90", "p99", "max")


@pytest.fixture(scope="module")
def runs():
    return {key: run_trial(CONFIG, trial) for key, trial in TRIALS.items()}


@pytest.fixture(scope="module")
def table(runs):
    return timing_pass(CONFIG, list(runs.values()), repeats=REPEATS, warmup=0)


def _rows_of(table, trial):
    ident = (trial.scenario, trial.backend, trial.solver, trial.variant)
    return {r.phase: r for r in table.rows if (r.scenario, r.backend, r.solver, r.variant) == ident}


@pytest.mark.parametrize("key", TRIALS)
def test_replay_reproduces_the_recorded_efforts(runs, key):
    """Plain and instrumented replays return the closed loop's commanded ``tau`` to round-off: the
    timed computation is the closed loop's, and the timing wrappers do not change it."""
    run = runs[key]
    rec = Recording.from_run(run)
    for split in (False, True):
        rep = _replay(CONFIG, rec, split)
        assert_allclose(rep.tau, run.trajectory.tau_commanded, rtol=1e-9, atol=1e-9)


def test_every_replay_is_checked(table):
    for check in table.checks:
        assert check.ok and check.tau_match
        assert check.tau_max_abs_error <= 1e-9
        assert check.replans_match is (True if check.backend == "mpc" else None)
    assert not any("differs" in w for w in table.warnings)


def test_phases_are_labelled_from_the_closed_loop(runs):
    """``mpc_replan`` is exactly the closed loop's re-plan steps, ``mpc_between`` the other
    stance steps; ``flight`` the steps with no contact; ``touchdown`` each stance's first."""
    run = runs["mpc"]
    rec = Recording.from_run(run)
    steps = _phase_steps(rec, _replay(CONFIG, rec, split=False))
    tr = run.trajectory
    stance = tr.contact.any(axis=1)
    replans = tr.diagnostics["replanned"] == 1
    assert replans.sum() > 1
    assert np.array_equal(steps["mpc_replan"], np.flatnonzero(replans))
    assert np.array_equal(steps["mpc_between"], np.flatnonzero(stance & ~replans))
    assert np.array_equal(steps["flight"], np.flatnonzero(~stance))
    assert np.array_equal(steps["stance"], np.flatnonzero(stance))
    assert np.array_equal(steps["touchdown"], [np.flatnonzero(stance)[0]])
    assert steps["touchdown"][0] in steps["mpc_replan"]  # the cold re-plan at touchdown
    assert np.all(tr.diagnostics["template_mode"][steps["flight"]] == 0)


def test_distributions_are_well_formed(table):
    assert table.rows
    for row in table.rows:
        d = row.distribution
        values = [getattr(d, f"{s}_us") for s in STATS]
        assert values == sorted(values), row
        for s in STATS:
            assert getattr(d, f"{s}_lo_us") <= getattr(d, f"{s}_us") <= getattr(d, f"{s}_hi_us")
        assert d.repeats == REPEATS and d.samples > 0
        assert 0 <= row.deadline_misses <= d.samples * REPEATS
        if row.timed == "step":
            assert row.cpu_median_us <= row.cpu_p90_us <= row.cpu_max_us
        else:
            assert np.isnan(row.cpu_median_us) and row.cpu_deadline_misses is None


def test_repeated_distribution_is_the_median_over_repeats():
    repeats = [np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 4.0]), np.array([5.0, 6.0, 7.0])]
    d = RepeatedDistribution.of("x", [r * 1e-6 for r in repeats])
    assert (d.median_lo_us, d.median_us, d.median_hi_us) == pytest.approx((2.0, 3.0, 6.0))
    assert (d.max_lo_us, d.max_us, d.max_hi_us) == pytest.approx((3.0, 4.0, 7.0))
    assert d.samples == 3 and d.repeats == 3
    assert d.coverage == pytest.approx(0.75)
    with pytest.raises(ValueError, match="equal sample counts"):
        RepeatedDistribution.of("x", [np.ones(2), np.ones(3)])


def test_deadline_misses_use_the_scenario_control_period(runs):
    """Samples are counted against the scenario's own period; thread-CPU misses and the
    closed loop's misses are counted apart. Times are planted, not measured."""
    rec = Recording.from_run(runs["decoupled"])
    n = len(rec.states)
    rep = _replay(CONFIG, rec, split=True)
    slow = np.arange(n) % 4 == 0  # every 4th step takes 1.5 ms of wall clock
    planted = rep._replace(
        step_ns=np.where(slow, 1_500_000, 100_000), cpu_ns=np.full(n, 100_000, np.int64)
    )
    closed = dataclasses.replace(rec, step_time_s=np.where(np.arange(n) == 0, 3e-3, 1e-5))
    runs_ = _Replays([planted, planted], [planted, planted])

    def step_row(config):
        return next(r for r in _rows(config, closed, runs_) if r.phase == "step")

    row = step_row(CONFIG)  # 1 kHz
    assert row.control_period_us == pytest.approx(1000.0)
    assert row.deadline_misses == 2 * slow.sum()
    assert row.cpu_deadline_misses == 0
    assert row.cpu_median_us == pytest.approx(100.0)
    assert row.closed_loop_misses == 1
    slower = CONFIG.replace("monoped_leap", control_rate=500.0)  # 2 ms
    assert step_row(slower).deadline_misses == 0
    faster = CONFIG.replace("monoped_leap", control_rate=20000.0)  # 50 us
    assert step_row(faster).deadline_misses == 2 * n
    assert step_row(faster).cpu_deadline_misses == 2 * n


def test_the_pass_never_pools_trials(table, runs):
    """One row per trial and phase; each row's steps are its own trial's."""
    keys = [(r.scenario, r.backend, r.solver, r.variant, r.phase) for r in table.rows]
    assert len(keys) == len(set(keys))
    cells = {(t.scenario, t.backend, t.solver, t.variant) for t in TRIALS.values()}
    assert {k[:4] for k in keys} == cells and {r.draw for r in table.rows} == {0}
    for key, trial in TRIALS.items():
        tr = runs[key].trajectory
        rows = _rows_of(table, trial)
        stance = int(tr.contact.any(axis=1).sum())
        assert rows["step"].distribution.samples == len(tr)
        assert rows["stance"].distribution.samples == stance
        assert rows["template"].distribution.samples == stance
        assert ("flight" in rows) == (stance < len(tr))
        assert ("mpc_replan" in rows) == (trial.backend == "mpc")
        assert set(rows) <= set(PHASES)
        assert rows["template"].cpu_deadline_misses is None
        assert rows["template"].closed_loop_misses is None
    assert "flight" not in _rows_of(table, TRIALS["biped"])


def test_a_replay_that_differs_is_flagged(runs):
    rec = Recording.from_run(runs["decoupled"])
    tau = rec.tau.copy()
    tau[-1, 0] += 1e-3
    with pytest.warns(RuntimeWarning, match="differs from the closed loop"):
        out = timing_pass(CONFIG, [dataclasses.replace(rec, tau=tau)], repeats=1, warmup=0)
    (check,) = out.checks
    assert not check.ok and check.tau_max_abs_error == pytest.approx(1e-3)
    assert any("differs" in w for w in out.warnings)


def test_outputs_and_what_was_timed(table, tmp_path):
    assert list(table.to_records()[0]) == list(COLUMNS)
    df = table.to_dataframe()
    assert list(df.columns) == list(COLUMNS) and len(df) == len(table.rows)
    payload = table.to_dict()
    text = json.dumps(payload, allow_nan=False)
    assert json.loads(text)["repeats"] == REPEATS
    machine = payload["machine"]
    for key in ("cpu", "python", "blas", "threads", "timer", "timer_resolution_s", "cpu_share"):
        assert key in machine
    assert set(payload["phases"]) == set(PHASES)
    csv_path, json_path = table.write(tmp_path)
    assert csv_path.name == "timing.csv" and json_path.name == "timing.json"


def test_results_folder_replays_the_stored_trajectories(tmp_path):
    """``time_results_folder`` rebuilds every trial from ``config.toml`` and its CSV (full
    float precision) and reproduces the efforts and the re-plan steps."""
    config = CONFIG.replace("study", scenarios=("monoped_leap",), backends=("decoupled", "mpc"))
    config = config.replace("monoped_leap", variants=("paper",))
    from study.outputs import OutputFolder

    run_study(config, OutputFolder.prepare(str(tmp_path / "o")))
    tmp_path = tmp_path / "o"
    out = time_results_folder(tmp_path, repeats=1, warmup=0)
    assert [(c.backend, c.ok) for c in out.checks] == [("decoupled", True), ("mpc", True)]
    assert out.checks[1].replans_match is True
    assert {r.phase for r in out.rows if r.backend == "mpc"} >= {"mpc_replan", "mpc_between"}


def test_compare_s_pass_writes_its_files_through_the_output_folder(tmp_path):
    """:func:`time_study` claims ``timing.json`` / ``timing.csv`` in ``outputs.json``
    before it writes them, replays every trial with a control step (a trial that ended
    before its first step is left out), and with 0 repeats writes nothing."""
    from study.outputs import MANIFEST, OutputFolder

    config = CONFIG.replace("study", scenarios=("monoped_leap",), backends=("decoupled",))
    config = config.replace("monoped_leap", variants=("paper",))
    folder = OutputFolder.prepare(str(tmp_path / "o"))
    run_study(config, folder)
    out = folder.path
    assert time_study(config, folder, repeats=0) == []
    assert not (out / "timing.json").exists()
    listed = json.loads((out / MANIFEST).read_text())["files"]
    assert "timing.json" not in listed
    rows = time_study(config, folder, repeats=1, warmup=0)
    assert {(r["backend"], r["variant"]) for r in rows} == {("decoupled", "paper")}
    listed = json.loads((out / MANIFEST).read_text())["files"]
    assert {"timing.json", "timing.csv"} <= set(listed)
    stored = json.loads((out / "timing.json").read_text())
    assert stored["rows"] == json.loads(json.dumps(rows).replace("NaN", "null"))
    header = (out / "trajectories" / "monoped_leap__decoupled__paper.csv").read_text()
    (out / "trajectories" / "monoped_leap__decoupled__paper.csv").write_text(
        header.splitlines()[0] + "\n"
    )  # a trial that ended before its first control step
    assert time_study(config, folder, repeats=1, warmup=0) == []


def _pass_row(backend: str, solver: str, variant: str, phase: str, median: float) -> dict:
    trial = {"scenario": "monoped_leap", "backend": backend, "solver": solver, "variant": variant}
    return {**trial, "phase": phase, "median_us": median, "p90_us": 2 * median}


def test_the_timing_claims_read_the_pass_when_it_ran():
    """With the pass's rows, QP cost is the traction QP's anchoring share, MPC cost a whole
    re-plan (median and p90) and the ratio the cheapest re-plan over the costliest decoupled
    anchoring; every value is a number of the rows and the verdict follows from them.
    Without them the claims keep the closed loop's summary."""
    from study.claims import build_claims, verdict_of

    timing = [
        _pass_row("traction_qp", "daqp", "paper", "anchoring", 20.0),
        _pass_row("mpc", "daqp", "paper", "mpc_replan", 2000.0),
        _pass_row("mpc", "daqp", "paper_alpha", "mpc_replan", 2500.0),
        _pass_row("mpc", "daqp", "paper", "mpc_between", 12.0),
        _pass_row("decoupled", "", "paper", "anchoring", 15.0),
        _pass_row("decoupled", "", "improved", "anchoring", 10.0),
        {**_pass_row("decoupled", "", "paper", "anchoring", 1e6), "scenario": "biped_leap"},
    ]
    rows = [
        {"scenario": "monoped_leap", "backend": "mpc", "solver": "daqp", "variant": "paper",
         "status": "ok", "step_time_p99_us": 4000.0},
        {"scenario": "monoped_leap", "backend": "decoupled", "solver": "", "variant": "paper",
         "status": "ok", "step_time_median_us": 20.0},
    ]  # fmt: skip

    def claims(**kw):
        return {c.id: c for c in build_claims(rows, {}, lambda *a: None, **kw)}

    timed = claims(timing=timing)
    assert timed["qp_cost"].values == {"traction_qp/daqp/paper": 20.0}
    assert timed["mpc_cost"].values == {
        "mpc/daqp/paper median": 2000.0,
        "mpc/daqp/paper p90": 4000.0,
        "mpc/daqp/paper_alpha median": 2500.0,
        "mpc/daqp/paper_alpha p90": 5000.0,
    }
    ratio = timed["hierarchical_cheaper"]
    assert ratio.values == {"numerator": 2000.0, "denominator": 15.0}
    assert ratio.verdict == verdict_of(ratio.comparison, ratio.values) == "reproduced"
    for cid in ("qp_cost", "mpc_cost", "hierarchical_cheaper"):
        assert timed[cid].timing and all(r.startswith("timing.json") for r in timed[cid].rests_on)
        assert "timing pass" in timed[cid].quantity
    loop = claims()
    assert loop["hierarchical_cheaper"].values == {"numerator": 4000.0, "denominator": 20.0}
    assert loop["mpc_cost"].rests_on[0].startswith("summary.csv")


def test_compare_s_pass_times_the_first_draw_of_a_case_keyed_by_draw(tmp_path):
    """A case run from drawn starting conditions: compare's pass replays its first
    (:data:`COMPARE_DRAWS`), rebuilt from the drawn config (the replay is the closed loop's
    computation), its rows keyed by the draw; the folder's pass replays every draw."""
    from study.outputs import OutputFolder
    from study.timing_pass import COMPARE_DRAWS

    config = CONFIG.replace("study", scenarios=("biped_leap",), backends=("decoupled",))
    config = config.replace("study", oracle=False).replace("biped_leap", variants=("unlevel",))
    folder = OutputFolder.prepare(str(tmp_path / "o"))
    run_study(config, folder)
    rows = time_study(config, folder, repeats=1, warmup=0)
    assert {r["draw"] for r in rows} == set(range(COMPARE_DRAWS))
    every = time_results_folder(folder.path, repeats=1, warmup=0)
    assert len(every.checks) > COMPARE_DRAWS and all(c.ok for c in every.checks)
    assert len({c.draw for c in every.checks}) == len(every.checks)
