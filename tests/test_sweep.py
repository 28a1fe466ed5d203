"""Robustness sweeps: store, resume after SIGKILL, Dask = local pool, errors, bad input."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from study.config import ConfigError, StudyConfig
from study.metrics import TIMING_COLUMNS
from study.sweep import load_sweep, plan_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "CI": "1"}


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def rows(db: Path) -> dict[str, dict]:
    con = sqlite3.connect(db)
    try:
        out = {}
        for key, status, error, row, params in con.execute(
            "SELECT key, status, error, row, params FROM trials"
        ):
            data = json.loads(row) if row != "null" else None
            if data:
                for col in TIMING_COLUMNS:
                    data.pop(col, None)
            out[key] = {"status": status, "error": error, "row": data, "params": json.loads(params)}
        return out
    finally:
        con.close()


SMALL = """
[sweep]
scenario = "monoped_leap"
backends = ["decoupled"]
variants = ["improved"]
seeds = [0]
[sweep.grid]
"mismatch.mass" = [-0.2, 0.2]
"""


def test_local_pool_and_dask_store_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = load_sweep(write(tmp_path, SMALL))
    run_sweep(spec, tmp_path / "pool", lambda: ProcessPoolExecutor(2))
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    client = distributed.Client(cluster)
    try:
        run_sweep(spec, tmp_path / "dask", lambda: client.get_executor(pure=False))
    finally:
        client.close()
        cluster.close()
    a, b = rows(tmp_path / "pool" / "results.sqlite"), rows(tmp_path / "dask" / "results.sqlite")
    assert len(a) == 2 and a == b
    assert all(r["status"] == "ok" for r in a.values())


def test_sigkill_mid_sweep_then_resume_without_recomputing(tmp_path):
    cfg = write(tmp_path, SMALL.replace("[-0.2, 0.2]", "[-0.3, -0.2, -0.1, 0.0, 0.1, 0.2]"))
    out = tmp_path / "out"
    db = out / "results.sqlite"
    cmd = [
        sys.executable,
        "-m",
        "study",
        "sweep",
        "--config",
        str(cfg),
        "--out",
        str(out),
        "--jobs",
        "1",
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.time() + 240
    stored = 0
    while time.time() < deadline and proc.poll() is None:
        if db.exists():
            try:
                stored = len(rows(db))
            except sqlite3.DatabaseError:
                stored = 0
            if stored >= 2:
                break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    before = rows(db)
    assert 2 <= len(before) < 6, "the sweep must be killed mid-run"
    again = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(before)} already stored, {6 - len(before)} computed" in again.stdout
    after = rows(db)
    assert len(after) == 6
    for key, value in before.items():  # finished trials untouched
        assert after[key] == value
    con = sqlite3.connect(db)
    count, distinct = con.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM trials").fetchone()
    con.close()
    assert count == distinct == 6


def test_a_trial_that_raises_is_stored_as_error(tmp_path, monkeypatch):
    """Whatever a trial raises (here an arbitrary exception from inside the trial) is stored
    with its reason; the other trials run and are stored."""
    import study.sweep.execution as sweep_module

    spec = load_sweep(write(tmp_path, SMALL))
    real = sweep_module._run

    def faulty(trial):
        if dict(trial.params)["mismatch.mass"] == -0.2:
            raise OverflowError("something deep inside the trial")
        return real(trial)

    monkeypatch.setattr(sweep_module, "_run", faulty)
    outcome = run_sweep(spec, tmp_path / "o")
    stored = rows(tmp_path / "o" / "results.sqlite")
    assert outcome.computed == 2 and outcome.errors == 1
    errors = [r for r in stored.values() if r["status"] == "error"]
    assert len(errors) == 1
    assert errors[0]["error"] == "OverflowError: something deep inside the trial"
    ok = [r for r in stored.values() if r["status"] == "ok"]
    assert len(ok) == 1 and ok[0]["row"]["success"]


def test_zero_mismatch_point_reproduces_compare(tmp_path):
    from study.runner import Trial, execute

    spec = load_sweep(write(tmp_path, SMALL.replace("[-0.2, 0.2]", "[0.0]")))
    run_sweep(spec, tmp_path / "o")
    (swept,) = rows(tmp_path / "o" / "results.sqlite").values()
    reference = execute(StudyConfig(), Trial("monoped_leap", "decoupled", "", "improved")).row
    for col in TIMING_COLUMNS:
        reference.pop(col)
    ref = {k: (None if isinstance(v, float) and v != v else v) for k, v in reference.items()}
    assert swept["row"] == ref


def test_noise_delay_and_friction_keys_run(tmp_path):
    spec = load_sweep(
        write(
            tmp_path,
            """
[sweep]
scenario = "monoped_leap"
backends = ["decoupled", "traction_qp:daqp"]
variants = ["improved"]
seeds = [3]
samples = 2
[sweep.random]
"noise.phi" = [0.0, 0.02]
"mismatch.toe_x" = [-0.01, 0.01]
"monoped_leap.touchdown_velocity" = [[-1.6, -1.4], [-0.6, -0.5]]
[sweep.grid]
"delay.steps" = [0, 2]
"env.friction" = [0.6]
[base]
"monoped_leap.contact_model" = "unilateral"
""",
        )
    )
    trials = plan_sweep(spec)
    assert len(trials) == 2 * 2 * 2  # cells x grid points x samples
    assert len({t.key for t in trials}) == len(trials)
    assert plan_sweep(spec) == trials  # seeded: the same draws every time
    outcome = run_sweep(spec, tmp_path / "o")
    assert outcome.computed == 8 and outcome.errors == 0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (SMALL.replace('"mismatch.mass"', '"mismatch.mas"'), "did you mean 'mismatch.mass'"),
        (
            SMALL.replace('"mismatch.mass"', '"monoped_leap.phi_targt"'),
            "did you mean monoped_leap.phi_target",
        ),
        (SMALL.replace("[-0.2, 0.2]", "[]"), "is empty"),
        (SMALL + '[sweep.random]\n"noise.phi" = [0.3, 0.1]\n', "low <= high"),
        (
            SMALL.replace('backends = ["decoupled"]', 'backends = ["decoupld"]'),
            "sweep.backends: unknown backend 'decoupld'; did you mean 'decoupled'?",
        ),
    ],
)
def test_bad_sweep_files(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_sweep(write(tmp_path, text))


def test_unanswering_scheduler_is_a_clear_bounded_error(tmp_path):
    pytest.importorskip("distributed")
    cfg = write(tmp_path, SMALL)
    out = tmp_path / "never"
    start = time.time()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "study",
            "sweep",
            "--config",
            str(cfg),
            "--out",
            str(out),
            "--scheduler",
            "tcp://127.0.0.1:9",
            "--timeout",
            "2",
        ],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "--scheduler tcp://127.0.0.1:9: no answer within 2 s" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert time.time() - start < 60
    assert not (out / "results.sqlite").exists()


def test_sweep_report_renders(tmp_path):
    spec = load_sweep(write(tmp_path, SMALL))
    run_sweep(spec, tmp_path / "o")
    proc = subprocess.run(
        [sys.executable, "-m", "study", "report", str(tmp_path / "o"), "--no-pdf"],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    html = (tmp_path / "o" / "sweep_report.html").read_text()
    assert "Success rate per cell" in html and "data:image/png;base64," in html
    assert "2 of 2 planned trials stored" in html and "partial" not in html


def test_a_partial_sweep_report_says_how_much_is_missing(tmp_path):
    from reports import render_report

    run_sweep(load_sweep(write(tmp_path, SMALL)), tmp_path / "o")
    con = sqlite3.connect(tmp_path / "o" / "results.sqlite")
    con.execute("DELETE FROM trials WHERE rowid = (SELECT MIN(rowid) FROM trials)")
    con.commit()
    con.close()
    render_report(tmp_path / "o", pdf=False)
    html = (tmp_path / "o" / "sweep_report.html").read_text()
    assert "1 of 2 planned trials stored" in html and "a partial sweep" in html


def test_a_killed_worker_keeps_finished_trials_and_resumes(tmp_path, monkeypatch):
    """A worker that dies mid-trial (os._exit in the forked worker) breaks the pool; the
    trials stored before stay, and a re-run computes only the rest, each trial once."""
    from concurrent.futures.process import BrokenProcessPool

    import study.sweep.execution as sweep_module

    spec = load_sweep(write(tmp_path, SMALL.replace("[-0.2, 0.2]", "[-0.2, 0.0, 0.2]")))
    real = sweep_module._run

    def dying(trial):
        if dict(trial.params)["mismatch.mass"] == 0.2:
            os._exit(1)  # the worker process is killed in the middle of this trial
        return real(trial)

    monkeypatch.setattr(sweep_module, "_run", dying)  # inherited by the forked worker
    with pytest.raises(BrokenProcessPool):
        run_sweep(spec, tmp_path / "o", lambda: ProcessPoolExecutor(1))
    before = rows(tmp_path / "o" / "results.sqlite")
    assert 0 < len(before) < 3
    monkeypatch.setattr(sweep_module, "_run", real)
    outcome = run_sweep(spec, tmp_path / "o")
    after = rows(tmp_path / "o" / "results.sqlite")
    assert outcome.skipped == len(before) and outcome.computed == 3 - len(before)
    assert len(after) == 3 and all(after[k] == v for k, v in before.items())


GRID = '[sweep]\nscenario = "monoped_leap"\nbackends = ["decoupled"]\nvariants = ["improved"]\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GRID + "seeds = 3\n", "sweep.seeds = 3; allowed: a non-empty list of integers >= 0"),
        (GRID + "seeds = [true]\n", "sweep.seeds = [True]"),
        (GRID + "grid = 5\n", "sweep.grid = 5; allowed: a table"),
        (GRID + "random = 5\n", "sweep.random = 5; allowed: a table"),
        (GRID + "samples = 1000000000\n", "sweep.samples = 1000000000; allowed: an integer"),
        (GRID + "samples = 1.5\n", "sweep.samples = 1.5"),
        (
            GRID + 'samples = 2\n[sweep.grid]\n"noise.phi" = [0.1]\n[sweep.random]\n'
            '"noise.phi" = [0.0, 0.1]\n',
            "'noise.phi' is in both [sweep.grid] and [sweep.random]",
        ),
        (GRID + '[sweep.grid]\n"mismatch.mass" = [-1.5]\n', "mismatch.mass = -1.5 is out of range"),
        (GRID + '[sweep.grid]\n"delay.steps" = [1.5]\n', "delay.steps = 1.5; allowed: an integer"),
        (
            GRID + '[sweep.grid]\n"delay.steps" = [true]\n',
            "delay.steps = True; allowed: an integer",
        ),
        (GRID + '[sweep.grid]\n"noise.phi" = [-0.1]\n', "noise.phi = -0.1 is out of range"),
        (
            GRID.replace('["decoupled"]', '["traction_qp:daqpp"]'),
            "unknown traction_qp solver 'daqpp'; did you mean 'daqp'?",
        ),
        (GRID.replace('["improved"]', '["Improved"]'), "did you mean 'improved'?"),
        (GRID.replace('"monoped_leap"', '"Monoped_leap"'), "did you mean 'monoped_leap'?"),
        (
            GRID + 'samples = 2\n[sweep.random]\n"delay.steps" = [0, 3]\n',
            "whole numbers are swept in [sweep.grid]",
        ),
        (GRID + '[sweep.grid]\n"monoped_leap.phi_target" = ["a"]\n', "monoped_leap.phi_target"),
        (
            GRID + '[sweep.grid]\n"monoped_leap.touchdown_velocity" = [[1.0, 2.0, 3.0]]\n',
            "monoped_leap.touchdown_velocity",
        ),
        (GRID + '[sweep.grid]\n"mismatch.mass" = 0.1\n', "allowed: a non-empty list of values"),
        ("base = 5\n" + GRID, "base = 5; allowed: a [base] table"),
    ],
)
def test_hostile_sweep_files_are_one_line_before_any_work(tmp_path, text, message):
    with pytest.raises(ConfigError) as info:
        load_sweep(write(tmp_path, text))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_seeds_multiply_only_trials_that_use_them(tmp_path):
    """Without measurement noise a trial is deterministic: three seeds are one trial."""
    plain = load_sweep(write(tmp_path, SMALL.replace("seeds = [0]", "seeds = [0, 1, 2]")))
    assert len(plan_sweep(plain)) == 2
    noisy = load_sweep(
        write(
            tmp_path,
            SMALL.replace("seeds = [0]", "seeds = [0, 1, 2]") + '"noise.phi" = [0.0, 0.01]\n',
        )
    )
    trials = plan_sweep(noisy)
    with_noise = [t for t in trials if dict(t.params)["noise.phi"]]
    assert len(with_noise) == 2 * 3 and len(trials) == 2 * 3 + 2


def test_a_changed_sweep_on_the_same_out_is_refused_and_nothing_mixes(tmp_path):
    from study.sweep import StoreError

    run_sweep(load_sweep(write(tmp_path, SMALL)), tmp_path / "o")
    changed = SMALL + '[base]\n"monoped_leap.contact_model" = "unilateral"\n'
    with pytest.raises(StoreError, match=r"another sweep definition \(changed: sweep\)"):
        run_sweep(load_sweep(write(tmp_path, changed, "b.toml")), tmp_path / "o")
    assert len(rows(tmp_path / "o" / "results.sqlite")) == 2  # untouched


def test_a_second_sweep_on_a_locked_out_refuses_at_once(tmp_path):
    from study.sweep import StoreError, SweepStore
    from study.sweep.spec import definition

    spec = load_sweep(write(tmp_path, SMALL))
    (tmp_path / "o").mkdir()
    holder = SweepStore(tmp_path / "o", definition(spec))  # a sweep writing there now
    try:
        with pytest.raises(StoreError, match="another sweep is writing there now"):
            run_sweep(spec, tmp_path / "o")
    finally:
        holder.close()
    assert run_sweep(spec, tmp_path / "o").computed == 2  # free again


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"not a database at all, just text" * 100, "not a sweep results store"),
        (None, "holds 1 trials of an unknown definition"),
    ],
)
def test_foreign_or_old_stores_are_refused(tmp_path, content, message):
    from study.sweep import StoreError

    (tmp_path / "o").mkdir()
    db = tmp_path / "o" / "results.sqlite"
    if content is not None:
        db.write_bytes(content)
    else:  # an older store: the trials table without the definition it was made for
        con = sqlite3.connect(db)
        con.execute("CREATE TABLE trials (key TEXT PRIMARY KEY, status TEXT)")
        con.execute("INSERT INTO trials VALUES ('k', 'ok')")
        con.commit()
        con.close()
    with pytest.raises(StoreError, match=message):
        run_sweep(load_sweep(write(tmp_path, SMALL)), tmp_path / "o")


def test_error_rows_are_retried_on_request(tmp_path, monkeypatch):
    import study.sweep.execution as sweep_module

    spec = load_sweep(write(tmp_path, SMALL))
    real = sweep_module._run

    def flaky(trial):
        raise RuntimeError("transient")

    monkeypatch.setattr(sweep_module, "_run", flaky)
    assert run_sweep(spec, tmp_path / "o").errors == 2
    monkeypatch.setattr(sweep_module, "_run", real)
    assert run_sweep(spec, tmp_path / "o").computed == 0  # errors are stored results
    again = run_sweep(spec, tmp_path / "o", retry_errors=True)
    assert again.computed == 2 and again.errors == 0


def test_the_executor_never_holds_more_than_its_window(tmp_path, monkeypatch):
    """Trials are submitted in a bounded window: at no time are more than ``window`` trials
    submitted whose result is not stored yet (all-at-once submission would reach 4)."""
    from concurrent.futures import ThreadPoolExecutor

    from study.sweep.store import SweepStore

    spec = load_sweep(write(tmp_path, SMALL.replace("[-0.2, 0.2]", "[-0.2, -0.1, 0.0, 0.1]")))
    counts = {"submitted": 0, "stored": 0, "peak": 0}

    class Counting(ThreadPoolExecutor):
        def submit(self, fn, *args, **kwargs):
            counts["submitted"] += 1
            counts["peak"] = max(counts["peak"], counts["submitted"] - counts["stored"])
            return super().submit(fn, *args, **kwargs)

    real_add = SweepStore.add

    def add(self, result):
        counts["stored"] += 1
        real_add(self, result)

    monkeypatch.setattr(SweepStore, "add", add)
    outcome = run_sweep(spec, tmp_path / "o", lambda: Counting(1), window=2)
    assert outcome.computed == 4 and counts["peak"] == 2


MULTI = """
[sweep]
scenario = ["monoped_leap", "biped_leap"]
backends = ["decoupled", "mpc"]
variants = {monoped_leap = ["improved"], biped_leap = ["unlevel"]}
[sweep.oat]
"mismatch.mass" = [-0.2, 0.2]
"monoped_leap.touchdown_velocity" = [[-1.6, -0.5]]
"""


def test_several_scenarios_and_one_factor_at_a_time():
    """Two scenarios in one sweep: every backend runs on both (the MPC anchors the biped's
    FA template in double stance, so no cell is skipped); each factor is varied alone from
    the base point; a key of the monoped's section does not multiply the biped's trials."""
    spec = load_sweep(write(Path(__import__("tempfile").mkdtemp()), MULTI))
    assert spec.scenarios == ("monoped_leap", "biped_leap")
    assert ("biped_leap", "decoupled", "", "unlevel") in spec.cells
    assert any(c[:2] == ("biped_leap", "mpc") for c in spec.cells) and not spec.skipped
    trials = plan_sweep(spec)
    by_scenario = {}
    for t in trials:
        by_scenario.setdefault((t.scenario, t.backend), []).append(dict(t.params))
    # monoped: base + 2 mass + 1 touchdown point; biped: base + 2 mass (the monoped key drops)
    assert len(by_scenario[("monoped_leap", "decoupled")]) == 4
    assert len(by_scenario[("biped_leap", "decoupled")]) == 3
    assert {} in by_scenario[("biped_leap", "decoupled")]
    assert all(len(p) <= 1 for ps in by_scenario.values() for p in ps)  # one at a time


def test_the_model_reliance_sweep_plans_at_least_2000_trials():
    spec = load_sweep(ROOT / "sweeps" / "model_reliance.toml")
    assert set(spec.scenarios) == {"monoped_leap", "biped_leap"}
    backends = {c[1] for c in spec.cells}
    assert {"decoupled", "feedback_linearizing", "traction_qp", "mpc"} <= backends
    assert len(plan_sweep(spec)) >= 2000


def test_cli_dry_run_limit_and_retry_errors(tmp_path, capsys, monkeypatch):
    """``--dry-run`` plans and times without storing; ``--limit 1`` runs one trial of the
    plan (the same one every time; the report says 1 of 2); ``--retry-errors`` reruns the
    trials stored as errors."""
    from helpers import run_main

    import study.sweep.execution as sweep_module

    cfg = write(tmp_path, SMALL)
    out = tmp_path / "o"
    args = ["sweep", "--config", str(cfg), "--out", str(out), "--jobs", "1"]
    code, text, err = run_main(capsys, *args, "--dry-run")
    assert code == 0, err
    assert text.startswith("2 trials planned: 0 already stored, 2 to run; about ")
    assert "decoupled/improved" in text and not out.exists()
    code, text, err = run_main(capsys, *args, "--limit", "1")
    assert code == 0, err
    first = rows(out / "results.sqlite")
    assert "2 trials (1 selected by --limit): 0 already stored, 1 computed" in text
    assert len(first) == 1
    code, text, _ = run_main(capsys, *args, "--limit", "1")
    assert "1 already stored, 0 computed" in text  # the same trial
    code, text, _ = run_main(capsys, "report", str(out), "--no-pdf")
    assert "1 of 2 planned trials stored" in (out / "sweep_report.html").read_text()
    real = sweep_module._run

    def flaky(trial):
        raise RuntimeError("transient")

    monkeypatch.setattr(sweep_module, "_run", flaky)
    code, text, _ = run_main(capsys, *args)
    assert "1 computed" in text and "1 with status error" in text
    monkeypatch.setattr(sweep_module, "_run", real)
    code, text, _ = run_main(capsys, *args, "--dry-run")
    assert "2 already stored, 0 to run" in text
    code, text, _ = run_main(capsys, *args, "--dry-run", "--retry-errors")
    assert "1 already stored, 1 to run" in text
    code, text, _ = run_main(capsys, *args, "--retry-errors")
    assert "1 already stored, 1 computed" in text and "0 with status error" in text


RELIANCE = """
[sweep]
scenario = "monoped_leap"
backends = ["traction_qp:daqp", "mpc:daqp"]
variants = ["improved"]
samples = 5
[sweep.oat]
"mismatch.mass" = [-0.2, 0.2]
"monoped_leap.touchdown_velocity" = [[-1.6, -0.5]]
[sweep.random]
"mismatch.mass" = [-0.2, 0.2]
"mismatch.hip_offset_x" = [-0.01, 0.01]
"""


def _liftoff_errors(db: Path) -> dict[tuple[str, tuple], float]:
    """(backend, sorted swept items) -> the stored liftoff velocity error [m/s]."""
    out = {}
    for key, r in rows(db).items():
        params = tuple(sorted((k, str(v)) for k, v in r["params"].items()))
        out[(key, params)] = r["row"]["liftoff_velocity_error"]
    con = sqlite3.connect(db)
    backend = dict(con.execute("SELECT key, backend FROM trials").fetchall())
    con.close()
    return {(backend[k], p): v for (k, p), v in out.items()}


def test_the_model_reliance_report_shows_sensitivities_tornados_and_the_verdict(tmp_path):
    """A tiny exact-plant sweep (one factor at a time and a 5-draw random design, traction QP
    and MPC): claims.json holds the verdict the rule gives its own numbers, each swing is
    the largest |change| of the stored liftoff error from the cell's own nominal trial, and
    the report shows the per-cell tables, the tornado charts and the verdict."""
    from reports import render_report
    from study.claims import verdict_of

    out = tmp_path / "o"
    run_sweep(load_sweep(write(tmp_path, RELIANCE)), out)
    (claim,) = json.loads((out / "claims.json").read_text())
    assert claim["id"] == "less_reliant_on_model"
    assert "on the exact plant" in claim["quantity"]  # it keeps Assumption 1: say so
    assert claim["verdict"] == verdict_of(claim["comparison"], claim["values"]) != ""
    errors = _liftoff_errors(out / "results.sqlite")
    swing = {}
    for backend in ("traction_qp", "mpc"):
        y0 = errors[(backend, ())]
        swing[backend] = max(
            abs(errors[(backend, (("mismatch.mass", str(v)),))] - y0) for v in (-0.2, 0.2)
        )
        cell = f"monoped_leap: {backend}/daqp/improved"
        assert claim["values"][f"swing:{cell}:mismatch.mass"] == pytest.approx(swing[backend])
    # the only model factor here is the mass: the totals are its swings
    assert claim["values"]["numerator"] == pytest.approx(swing["mpc"])
    assert claim["values"]["denominator"] == pytest.approx(swing["traction_qp"])
    sweep = json.loads((out / "sweep.json").read_text())
    assert (
        sweep["nominal"]["monoped_leap"]["monoped_leap.touchdown_velocity[x]"]
        == (StudyConfig().section("monoped_leap").touchdown_velocity[0])
    )
    render_report(out, pdf=False)
    html = (out / "sweep_report.html").read_text()
    for cell in ("traction_qp/daqp/improved", "mpc/daqp/improved"):
        assert f"monoped_leap: {cell}: one factor at a time" in html
        assert f"monoped_leap: {cell}: joint random design" in html
    assert "Verdict on the paper&#39;s claim" in html and claim["verdict"] in html
    assert "true body mass error [-]" in html and "touchdown velocity, x [m/s]" in html
    assert "Error distributions" in html and "Failure reasons" in html
    figures = {p.name for p in (out / "figures").iterdir()}
    assert {f"tornado_monoped_leap_{b}_daqp_improved.png" for b in ("traction_qp", "mpc")} <= (
        figures
    )
    assert "monoped_leap__curve_p_mismatch_mass.png" in figures


def test_a_limit_subset_goes_by_whole_points_nominal_first(tmp_path):
    """--limit ranks the nominal point first, then alternates a point of the one-factor
    design and one of the random design, every cell's trial of a point together; a smaller
    limit is a prefix of a larger one's choice."""
    from study.sweep.execution import select

    spec = load_sweep(write(tmp_path, RELIANCE))
    trials = plan_sweep(spec)
    cells = len(spec.cells)
    small = select(spec, trials, 3 * cells)
    points: dict[tuple, int] = {}
    for t in small:
        points[t.params] = points.get(t.params, 0) + 1
    assert set(points.values()) == {cells} and () in points  # whole points, nominal among
    assert sum("_sample" in dict(p) for p in points) == 1 and len(points) == 3
    assert {t.key for t in small} < {t.key for t in select(spec, trials, 3 * cells + 1)}
    assert select(spec, trials, None) == trials


def test_nominal_values_and_units_come_from_the_resolved_config():
    """Each factor's nominal value: no perturbation for a special key, the robot's mu for
    friction, the [base] value (leg mass) or the config default (touchdown velocity, per
    component) for a config key; units from the scenario's Config docstring."""
    from study.config import apply_overrides
    from study.scenarios import get_scenario
    from study.sweep.factors import factor_units, nominal_values

    spec = load_sweep(ROOT / "sweeps" / "model_reliance.toml")
    nominal, units = nominal_values(spec), factor_units(spec)
    config = apply_overrides(StudyConfig(), list(spec.base))
    for scenario in ("monoped_leap", "biped_leap"):
        mine = nominal[scenario]
        assert mine[f"{scenario}.leg_mass"] == config.section(scenario).leg_mass > 0
        assert mine["env.friction"] == get_scenario(scenario).robot().friction
        assert mine["mismatch.mass"] == mine["noise.phi"] == mine["delay.steps"] == 0.0
        assert units[f"{scenario}.leg_mass"] == "kg"
        assert units[f"{scenario}.contact_time_constant"] == "s"
    assert "monoped_leap.leg_mass" not in nominal["biped_leap"]
    vx, vz = config.section("monoped_leap").touchdown_velocity
    assert nominal["monoped_leap"]["monoped_leap.touchdown_velocity[x]"] == vx
    assert nominal["monoped_leap"]["monoped_leap.touchdown_velocity[z]"] == vz
    assert units["monoped_leap.touchdown_velocity[z]"] == "m/s"
    assert units["mismatch.hip_offset_x"] == "m" and units["noise.phidot"] == "rad/s"
