"""Hostile input, as a user who tries everything would give it (issue 14).

Every bad input is refused with exit code 2 and one line on stderr, no traceback, before any
work. Every fault inside a trial is that trial's row (status ``failed`` or ``error`` with its
reason), the run exits 0, and every other trial's row is intact. A write that fails after
the work started is one line, and what was written before stays. All in this process
(:func:`study.cli.main`); the signal tests are in ``test_signals.py``.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import sqlite3
from pathlib import Path

import pandas as pd
import pytest
from helpers import one_line_error, run_main, write_file

from study.cli import main
from study.metrics import TIMING_COLUMNS
from study.outputs import MANIFEST
from study.scenarios import get_scenario

#: No report PDF, one process, no timing pass (its own tests are in test_timing_pass.py and
#: test_cli.py) and no oracle rows (tests of the study's plumbing count their feedback
#: trials; the oracle has its own tests).
FAST = ["--no-pdf", "--jobs", "1", "--timing-repeats", "0", "--set", "study.oracle=false"]
#: A study of five trials: the hopper (the trial that must stay intact) and the monoped's
#: four variants with the decoupled backend (paper_tuned skipped).
#: A small study: the hopper on the paper's pinned toe (under unilateral contact its pitch
#: correction at a touchdown with no leg force slips at once), the monoped leap as it is.
SMALL = [
    "--scenario", "hopper_slip", "--scenario", "monoped_leap", "--backend", "decoupled",
    "--set", "hopper_slip.contact_model=pinned", "--set", "study.oracle=false",
]  # fmt: skip
#: SMALL's rows: the hopper's one run and the monoped's default variants.
SMALL_ROWS = 1 + len(get_scenario("monoped_leap").default_variants)
#: SMALL's monoped rows that run with decoupled (the others are skipped pairings).
SMALL_RUN = sum(
    1 for v in get_scenario("monoped_leap").variants if v.default and not v.refusal("decoupled")
)


def compare(capsys, out: Path, *args: str) -> tuple[int, str, str]:
    return run_main(capsys, "compare", *args, *FAST, "--out", str(out))


def summary(out: Path) -> pd.DataFrame:
    """``summary.csv`` as text (empty cells stay '')."""
    return pd.read_csv(out / "summary.csv", dtype=str, keep_default_na=False)


def write(folder: Path, name: str, content: str | bytes) -> Path:
    return write_file(folder / name, content)


def ran(capsys, out: Path, *args: str) -> pd.DataFrame:
    """``compare ARGS --out OUT`` that must succeed: its summary."""
    code, _, err = compare(capsys, out, *args)
    assert code == 0, err
    return summary(out)


# ------------------------------------------------------------------- refused before any work
BAD_VALUES = [
    ("monoped_leap.touchdown_velocity=-1.5,3", "a touchdown from flight needs v_z < 0"),
    ("monoped_leap.touchdown_velocity=-2.0,-0.3", "the toe would start below the ground"),
    ("monoped_leap.contact_model=bogus", "monoped_leap.contact_model = 'bogus' is unknown"),
    ("hopper_slip.control_rate=0", "hopper_slip.control_rate = 0 Hz is out of range"),
    ("hopper_slip.control_rate=-5", "hopper_slip.control_rate = -5 Hz is out of range"),
    ("hopper_slip.substeps=0", "hopper_slip.substeps = 0; allowed: an integer from 1 to 100"),
    ("hopper_slip.substeps=100000000", "allowed: an integer from 1 to 100"),
    ("monoped_leap.kp=-1", "monoped_leap.kp = -1 N m/rad is out of range"),
    ("monoped_leap.kd=-0.5", "monoped_leap.kd = -0.5 N m s/rad is out of range"),
    ("traction_qp.q_v=-1", "traction_qp.q_v = -1 1/N^2 is out of range"),
    ("traction_qp.reg=-1e-6", "traction_qp.reg = -1e-06 is out of range"),
    ("study.success_pitch_tol=-0.1", "study.success_pitch_tol = -0.1 rad is out of range"),
    ("study.success_velocity_tol=nan", "study.success_velocity_tol = nan m/s is out of range"),
    ("biped_leap.tolerance=0", "biped_leap.tolerance = 0 m/s is out of range"),
    ("monoped_leap.t_final=0", "monoped_leap.t_final = 0 s is out of range"),
    ("monoped_leap.t_final=-1", "monoped_leap.t_final = -1 s is out of range"),
    ("monoped_leap.t_final=1e-6", "shorter than one control period (0.001 s"),
    ("monoped_leap.t_final=1e308", "allowed: at most 100000 (t_final <= 100 s)"),
    ("monoped_leap.control_rate=1e12", "allowed: at most 100000"),
    ("biped_leap.phi_target=10", "biped_leap.phi_target = 10 rad is out of range"),
    ("mpc.horizon=100000", "mpc.horizon = 100000; allowed: an integer from 1 to 1000"),
    ("monoped_leap.variants=Improved", "did you mean 'improved'?"),
    ("mpc.solvers=DAQP", "did you mean 'daqp'?"),
]


@pytest.mark.parametrize(("override", "message"), BAD_VALUES)
def test_a_bad_value_is_one_line_before_any_work(override, message, tmp_path, capsys):
    code, _, err = compare(capsys, tmp_path / "o", "--set", override)
    assert message in one_line_error(code, err)
    assert not (tmp_path / "o").exists()  # before any work: not even the folder


BAD_COMMANDS = [
    (["compar"], "unknown command 'compar'; did you mean 'compare'?"),
    (["Compare"], "did you mean 'compare'?"),
    (["compare", "--backend", "MPC"], "unknown backend 'MPC'; did you mean 'mpc'?"),
    (["compare", "--scenario", "Monoped_leap"], "did you mean 'monoped_leap'?"),
    (["compare", "--solver", "DAQP"], "unknown solver 'DAQP'; did you mean 'daqp'?"),
    (["compare", "--jobs", "0"], "0 is out of range; allowed: >= 1"),
    (["compare", "--out", ""], "--out '': an empty path"),
    (["compare", "--out", " "], "an empty path"),
    (["sweep", "--config", "sweeps/example.toml", "--out", ""], "--out '': an empty path"),
    (["sweep", "--config", "sweeps/example.toml", "--timeout", "-1"], "allowed: > 0 and <= 3600"),
    (["sweep", "--config", "sweeps/example.toml", "--timeout", "nan"], "nan is out of range"),
    (["sweep", "--config", "sweeps/example.toml", "--limit", "0"], "0 is out of range"),
    (["sweep", "--config", "sweeps/example.toml", "--dask", "remote"], "unknown dask 'remote'"),
    (["bench", "--repeats", "1000000000000"], "allowed: 1 to 1000000"),
]


@pytest.mark.parametrize(("args", "message"), BAD_COMMANDS)
def test_a_bad_command_line_is_one_line(args, message, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # sweeps/example.toml
    code, out, err = run_main(capsys, *args)
    assert message in one_line_error(code, err) and out == ""


def test_a_non_dask_scheduler_address_is_one_line(capsys):
    pytest.importorskip("distributed")
    code, _, err = run_main(
        capsys, "sweep", "--config", "sweeps/example.toml", "--scheduler", "notaurl"
    )
    assert "--scheduler notaurl: not a scheduler address" in one_line_error(code, err)


def _config_files(tmp_path: Path) -> list[tuple[str, str]]:
    blocker = write(tmp_path, "blocker", "")
    binary = write(tmp_path, "binary.toml", b"\x00\x01\x02\xff")
    latin = write(tmp_path, "latin.toml", "[study]\nseed = 1 # \xe9\n".encode("latin-1"))
    bom = write(tmp_path, "bom.toml", "\ufeff[bogus]\n".encode())
    return [
        (str(tmp_path), "is a directory, not a TOML file"),
        ("/dev/zero", "larger than 1048576 bytes"),
        (str(binary), "binary data, not a TOML file"),
        (str(latin), "not UTF-8 text"),
        (str(blocker / "c.toml"), "cannot read it (Not a directory)"),
        (str(tmp_path / "missing.toml"), "no such file"),
        (str(bom), "'bogus'"),  # the BOM is read: the section is parsed and named
    ]


@pytest.mark.parametrize("case", range(7))
def test_unreadable_config_files_are_one_line(case, tmp_path, capsys):
    path, message = _config_files(tmp_path)[case]
    for command in (["compare", "--out", str(tmp_path / "o")], ["sweep"]):
        code, _, err = run_main(capsys, *command, "--config", path)
        assert message in one_line_error(code, err)
    assert not (tmp_path / "o").exists()


SWEEP = '[sweep]\nscenario = "monoped_leap"\nbackends = ["decoupled"]\nvariants = ["improved"]\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (SWEEP + "seeds = 3\n", "sweep.seeds = 3; allowed: a non-empty list"),
        (SWEEP + "grid = 5\n", "sweep.grid = 5; allowed: a table"),
        (SWEEP.replace('["decoupled"]', '["MPC"]'), "did you mean 'mpc'?"),
        (SWEEP + '[sweep.grid]\n"mpc.horizon" = [true]\n', "mpc.horizon = True"),
    ],
)
def test_bad_sweep_files_are_one_line_on_the_command_line(text, message, tmp_path, capsys):
    path = write(tmp_path, "s.toml", text)
    code, _, err = run_main(capsys, "sweep", "--config", str(path), "--out", str(tmp_path / "o"))
    assert message in one_line_error(code, err)
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------- the output folder
def test_a_non_empty_out_is_refused_and_force_keeps_what_compare_did_not_write(tmp_path, capsys):
    """The second compare into one folder never mixes with the first: refused without
    --force; with it, only the files the first run wrote are replaced (the trajectories of
    trials it no longer runs are gone), a user's file and a ``.write-test`` survive, and a
    link the first run's file was replaced by is removed, never its target."""
    out = tmp_path / "o"
    assert len(ran(capsys, out, *SMALL)) == SMALL_ROWS
    (out / "notes.txt").write_text("mine")
    (out / ".write-test").write_text("mine too")
    outside = write(tmp_path, "outside.txt", "keep me")
    link = out / "trajectories" / "monoped_leap__decoupled__paper.csv"
    link.unlink()
    link.symlink_to(outside)
    again = [*SMALL[:2], "--backend", "decoupled"]  # the hopper alone
    code, _, err = compare(capsys, out, *again)
    assert "not empty" in one_line_error(code, err) and "--force" in err
    assert len(summary(out)) == SMALL_ROWS  # untouched
    assert list(ran(capsys, out, *again, "--force")["scenario"]) == ["hopper_slip"]
    assert sorted(p.name for p in (out / "trajectories").iterdir()) == [
        "hopper_slip__decoupled.csv"
    ]
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / ".write-test").read_text() == "mine too"
    assert outside.read_text() == "keep me" and not link.exists()
    listed = json.loads((out / MANIFEST).read_text())["files"]
    assert "notes.txt" not in listed and "summary.csv" in listed
    assert all((out / f).exists() for f in listed if not f.startswith("trajectories/"))


def test_an_interrupted_force_leaves_a_folder_force_still_takes(tmp_path, monkeypatch):
    """``outputs.json`` stays until the new run replaces it: a --force stopped while it
    removes the old files leaves their list, and the next --force finishes the job (the
    user's file survives both)."""
    from study.outputs import OutputFolder

    out = tmp_path / "o"
    old = ["summary.csv", "claims.json", "trajectories/a.csv"]
    (out / "trajectories").mkdir(parents=True)
    for name in [*old, "notes.txt"]:
        write(out, name, "x")
    manifest = {"kind": "anchoring-study compare outputs", "files": old}
    write(out, MANIFEST, json.dumps(manifest))
    real_unlink = Path.unlink
    removed: list[str] = []

    def unlink(self, missing_ok=False):
        if removed:  # the second removal is interrupted
            raise KeyboardInterrupt
        removed.append(self.name)
        return real_unlink(self, missing_ok=missing_ok)

    monkeypatch.setattr(Path, "unlink", unlink)
    with pytest.raises(KeyboardInterrupt):
        OutputFolder.prepare(str(out), force=True)
    monkeypatch.undo()
    assert removed == ["summary.csv"] and (out / "claims.json").exists()
    assert json.loads((out / MANIFEST).read_text()) == manifest  # still the old run's list
    folder = OutputFolder.prepare(str(out), force=True)
    assert not any((out / f).exists() for f in old)
    assert (out / "notes.txt").read_text() == "x"
    assert json.loads((out / MANIFEST).read_text())["files"] == []  # the new run's list
    assert folder.path == out


@pytest.mark.parametrize("what", ["no manifest", "a folder in the way", "linked subfolder"])
def test_force_refuses_what_it_cannot_tell_is_compares(what, tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    message = {
        "no manifest": "not empty and not a compare output (no outputs.json)",
        "a folder in the way": "summary.csv is a folder, not the file compare wrote",
        "linked subfolder": "trajectories is not a folder (a link or a file)",
    }[what]
    if what == "no manifest":
        (out / "precious.csv").write_text("1")
    else:
        (out / MANIFEST).write_text(
            json.dumps({"kind": "anchoring-study compare outputs", "files": ["summary.csv"]})
        )
        if what == "a folder in the way":
            (out / "summary.csv").mkdir()
        else:
            (out / "trajectories").symlink_to(tmp_path)
    code, _, err = compare(capsys, out, *SMALL, "--force")
    assert message in one_line_error(code, err)
    assert not (out / "summary.json").exists()


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    blocker = write(tmp_path, "f", "x")
    code, _, err = compare(capsys, blocker, *SMALL)
    assert "is a file, not a folder" in one_line_error(code, err)
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("fault", ["disk full", "a folder in the way", "read-only subfolder"])
def test_a_write_failure_mid_run_is_one_line_and_keeps_what_was_written(
    fault, tmp_path, capsys, monkeypatch
):
    """After the first trial is recorded, the next file cannot be written: one line naming
    it, exit code 2, and the first trial's trajectory and summary stay."""
    import study.outputs
    import study.runner

    if fault == "read-only subfolder" and os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    out = tmp_path / "o"
    real_execute, real_write = study.runner.execute, study.outputs.write_atomic
    calls = {"trials": 0}

    def execute(config, trial):
        calls["trials"] += 1
        if calls["trials"] == 2:  # the first trial is recorded: now break the folder
            if fault == "a folder in the way":
                (out / "trajectories" / "monoped_leap__decoupled__improved.csv").mkdir()
            elif fault == "read-only subfolder":
                (out / "trajectories").chmod(0o500)
        return real_execute(config, trial)

    def full(path, data):
        if calls["trials"] >= 2 and Path(path).name != MANIFEST:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(path, data)

    monkeypatch.setattr(study.runner, "execute", execute)
    if fault == "disk full":
        monkeypatch.setattr(study.outputs, "write_atomic", full)
    try:
        code, _, err = compare(capsys, out, *SMALL)
    finally:
        (out / "trajectories").chmod(0o700)
    line = one_line_error(code, err)
    assert line.startswith("error: cannot write ") and f"is kept in {out}" in line
    assert {"disk full": "No space left", "a folder in the way": "Is a directory"}.get(
        fault, "Permission denied"
    ) in line
    assert list(summary(out)["scenario"]) == ["hopper_slip"]
    assert (out / "trajectories" / "hopper_slip__decoupled.csv").is_file()
    code, _, err = run_main(capsys, "report", str(out), "--no-pdf")  # what was kept renders
    assert code == 0, err
    assert (
        f"Partial results: 1 of\n{SMALL_ROWS} planned trials" in (out / "report.html").read_text()
    )


# ------------------------------------------------------------------- damaged result folders
@pytest.fixture(scope="module")
def hopper_results(tmp_path_factory) -> Path:
    """One compare output (the hopper, decoupled, on the paper's pinned toe so that its
    trajectory exists), copied by each test that damages it."""
    out = tmp_path_factory.mktemp("hopper") / "o"
    code = main(["compare", "--scenario", "hopper_slip", "--backend", "decoupled", *FAST,
                 "--set", "hopper_slip.contact_model=pinned", "--out", str(out)])  # fmt: skip
    assert code == 0
    return out


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("summary.json", "{corrupt", "summary.json: not valid JSON"),
        ("summary.json", "", "summary.json: not valid JSON"),
        ("summary.json", '{"a": 1}', "summary.json: expected a JSON list"),
        ("config.toml", "[study\n", "config.toml: malformed TOML"),
        ("config.toml", b"\x00\xff", "config.toml: binary data"),
        ("provenance.json", "[1]", "provenance.json: expected a JSON dict"),
        ("claims.json", b"\xff\xfe", "claims.json: not valid JSON"),
        ("trajectories/hopper_slip__decoupled.csv", b"\xff\xfe\x00\x81", "not a trajectory"),
    ],
)
def test_report_of_a_damaged_folder_is_one_line(
    name, content, message, hopper_results, tmp_path, capsys
):
    out = Path(shutil.copytree(hopper_results, tmp_path / "o"))
    write(out, name, content)
    code, _, err = run_main(capsys, "report", str(out), "--no-pdf")
    assert message in one_line_error(code, err)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"SQLite format 3\x00" + b"\x00" * 80, "not a sweep results store"),  # truncated
        (b"garbage" * 200, "not a sweep results store"),  # corrupt
        (None, "no such table: trials"),  # foreign
        ("bad row", "not valid JSON"),  # a damaged stored row
    ],
)
def test_report_of_a_damaged_sweep_store_is_one_line(content, message, tmp_path, capsys):
    out = tmp_path / "s"
    out.mkdir()
    db = out / "results.sqlite"
    if isinstance(content, bytes):
        db.write_bytes(content)
    else:
        con = sqlite3.connect(db)
        if content is None:
            con.execute("CREATE TABLE other (x)")
        else:
            con.execute(
                "CREATE TABLE trials (key, scenario, backend, solver, variant, seed, params, "
                "status, error, row, seconds, finished)"
            )
            con.execute(
                "INSERT INTO trials VALUES ('k', 's', 'b', '', '', 0, '{}', 'ok', '', "
                "'{not json', 1.0, 0)"
            )
        con.commit()
        con.close()
    code, _, err = run_main(capsys, "report", str(out), "--no-pdf")
    assert message in one_line_error(code, err)


# ------------------------------------------------------------------- faults inside a trial
IN_TRIAL = [
    # (overrides and selection, the failed rows' status, a word of their reason)
    (["--set", "monoped_leap.touchdown_length=0.001"], "failed", "ended at its start"),
]


@pytest.mark.parametrize(("args", "status", "reason"), IN_TRIAL)
def test_a_trial_that_ends_at_its_start_is_a_failed_row(args, status, reason, tmp_path, capsys):
    out = tmp_path / "o"
    df = ran(capsys, out, *SMALL, *args).set_index("scenario")
    hop = df.loc["hopper_slip"]
    assert hop["status"] == "ok"  # intact
    mono = df.loc[["monoped_leap"]]
    tried = mono[mono["status"] != "skipped"]
    assert len(tried) == SMALL_RUN and (tried["status"] == status).all()
    assert tried["failure_reason"].str.contains(reason).all()
    assert (out / "report.html").exists()


def test_biped_release_and_slip_at_t0_are_failed_rows(tmp_path, capsys):
    """A release at its start (max_leg_length shorter than the legs) and a slip at its
    start (unilateral toes, feedback linearizing, pitched): failed rows; the rest intact."""
    out = tmp_path / "o"
    biped = ["--scenario", "biped_leap", "--backend", "decoupled", "--set", "biped_leap.draws=0"]
    df = ran(
        capsys, out, *biped, "--backend", "feedback_linearizing",
        "--set", "biped_leap.phi_initial=0.3", "--set", "biped_leap.target_velocity=-0.75,1.65",
        "--set", "biped_leap.contact_model=unilateral",
    ).set_index(["backend", "variant"])  # fmt: skip
    slip = df.loc[("feedback_linearizing", "unlevel")]
    assert slip["status"] == "failed" and "slip (" in slip["failure_reason"]
    # the other rows ran or ended the same way, each with its own reason; none is lost
    others = df.drop(index=[("feedback_linearizing", "unlevel")])
    assert len(others) == 3 and (others["status"] == "ok").any()
    failed = others[others["status"] != "ok"]
    assert failed["failure_reason"].str.contains("slip (", regex=False).all()
    out2 = tmp_path / "o2"
    rows = ran(capsys, out2, *biped, "--set", "biped_leap.max_leg_length=0.01")
    assert (rows["status"] == "failed").all()
    assert rows["failure_reason"].str.contains("liftoff (commanded)", regex=False).all()


def test_an_exception_inside_a_trial_is_an_error_row(tmp_path, capsys, monkeypatch):
    """Whatever a trial raises (here an OverflowError from the scenario's metrics of one
    variant) is that trial's row, ``error`` with ``Type: message``; the others are intact."""
    from study.scenarios.monoped_leap import MonopedLeap

    real = MonopedLeap.metrics

    def metrics(self, run):
        if run.variant == "paper":
            raise OverflowError("cannot convert float infinity to integer")
        return real(self, run)

    def claims(self, config):
        raise KeyError("mpc_paper_form")

    monkeypatch.setattr(MonopedLeap, "metrics", metrics)
    monkeypatch.setattr(MonopedLeap, "claims", claims)  # the claims are isolated too
    out = tmp_path / "o"
    code, stdout, err = compare(capsys, out, *SMALL)
    assert code == 0, err
    listed = {c["id"]: c for c in json.loads((out / "claims.json").read_text())}
    failed = listed["not_computed_monoped_leap"]
    assert failed["verdict"] == "not testable here"
    assert failed["notes"] == "not computed: KeyError: 'mpc_paper_form'"
    assert listed["mpc_nonzeros"]["verdict"] == "not testable here"  # its numbers are missing
    assert "not computed: KeyError" in (out / "report.html").read_text()
    df = summary(out).set_index(["scenario", "variant"])
    bad = df.loc[("monoped_leap", "paper")]
    assert bad["status"] == "error"
    assert bad["failure_reason"] == "OverflowError: cannot convert float infinity to integer"
    assert df.loc[("monoped_leap", "improved"), "status"] == "ok"
    assert df.loc[("hopper_slip", ""), "status"] == "ok"
    assert "1 error" in stdout
    assert not (out / "trajectories" / "monoped_leap__decoupled__paper.csv").exists()


def test_a_worker_that_dies_is_one_line_and_the_finished_trials_stay(tmp_path, capsys, monkeypatch):
    """A worker process killed in the middle of a trial (``os._exit`` in the forked
    worker): exit code 1, one line, the trials recorded before are kept."""
    from study.scenarios.monoped_leap import MonopedLeap

    real = MonopedLeap.metrics

    def metrics(self, run):
        if run.variant == "paper":
            os._exit(1)
        return real(self, run)

    monkeypatch.setattr(MonopedLeap, "metrics", metrics)  # inherited by the forked workers
    out = tmp_path / "o"
    code, _, err = run_main(
        capsys, "compare", *SMALL, "--no-pdf", "--jobs", "2", "--out", str(out)
    )  # fmt: skip
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("error: a worker process died") and str(out) in lines[0]
    kept = summary(out)  # what finished before the pool broke, each row whole
    # a skipped pairing finishes at once, so it may be among them: finished too, no trajectory
    assert kept["status"].isin(["ok", "skipped"]).all() and "paper" not in set(kept["variant"])
    for _, row in kept[kept["status"] == "ok"].iterrows():
        name = "__".join(p for p in (row["scenario"], "decoupled", row["variant"]) if p)
        assert (out / "trajectories" / f"{name}.csv").is_file()


def test_an_mpc_trial_that_falls_and_never_lifts_off_renders(tmp_path, capsys):
    """``rho_liftoff`` beyond the leg's reach: the MPC trials fall (rows ``ok``, not a
    success, the fall named); the report renders rows with no liftoff."""
    out = tmp_path / "o"
    df = ran(
        capsys, out, "--scenario", "monoped_leap", "--backend", "mpc",
        "--set", "monoped_leap.rho_liftoff=100", "--set", "monoped_leap.variants=improved,paper",
    )  # fmt: skip
    assert (df["status"] == "ok").all() and (df["success"] == "False").all()
    assert df["failure_reason"].str.contains("fall|no liftoff").all()
    assert (df["liftoff_vx"] == "").all()
    assert "Paper vs this study" in (out / "report.html").read_text()


# ------------------------------------------------------------------- solver failures visible
def test_failed_solves_and_fallbacks_are_counted_and_never_a_silent_success(tmp_path, capsys):
    """``q_v = 1e-300, q_phi = 1e300``: every osqp solve fails and falls back to zero toe
    force; the row counts them, is not a success, and says why. daqp solves them."""
    out = tmp_path / "o"
    df = ran(
        capsys, out, "--scenario", "hopper_slip", "--backend", "traction_qp",
        "--solver", "daqp", "--solver", "osqp", "--set", "hopper_slip.contact_model=pinned",
        "--set", "traction_qp.q_v=1e-300", "--set", "traction_qp.q_phi=1e300",
    ).set_index("solver")  # fmt: skip
    osqp, daqp = df.loc["osqp"], df.loc["daqp"]
    assert float(osqp["solves_error"]) == float(osqp["fallbacks"]) == float(osqp["solves"]) > 0
    assert osqp["success"] == "False" and "fell back" in osqp["failure_reason"]
    assert float(daqp["solves_ok"]) == float(daqp["solves"]) and float(daqp["fallbacks"]) == 0
    traj = pd.read_csv(out / "trajectories" / "hopper_slip__traction_qp__osqp.csv")
    assert set(traj["status"].dropna()) == {"error"}  # names, not codes
    html = (out / "report.html").read_text()
    assert "Solver status" in html and "solves with an error" in html
    assert "solves_time_limit" not in TIMING_COLUMNS  # a count, compared by study diff


def test_mostly_inaccurate_solves_are_not_a_success(tmp_path, capsys):
    """The biped's traction QP with Clarabel: most solves INACCURATE, so not a success."""
    out = tmp_path / "o"
    (row,) = ran(
        capsys, out, "--scenario", "biped_leap", "--backend", "traction_qp",
        "--solver", "clarabel", "--set", "biped_leap.variants=uneven",
        "--set", "biped_leap.draws=0", "--set", "study.oracle=false",
    ).to_dict("records")  # fmt: skip
    assert float(row["solves_inaccurate"]) > 0.05 * float(row["solves"])
    assert row["success"] == "False" and "inaccurate" in row["failure_reason"]


def test_an_mpc_solver_that_raises_falls_back(tmp_path, capsys, monkeypatch):
    """An exception from the MPC's warm daqp path (here a LAPACK-like error on every second
    re-plan) is status ``error`` with a fallback, counted; the trial runs to its end."""
    from controllers.solvers.daqp_ import DaqpBoxSolver

    real = DaqpBoxSolver.solve
    calls = {"n": 0}

    def solve(self, H, f, lower):
        calls["n"] += 1
        if calls["n"] % 2 == 0:
            raise ValueError("failed in LAPACK: shapes (200,) and (100,) not aligned")
        return real(self, H, f, lower)

    monkeypatch.setattr(DaqpBoxSolver, "solve", solve)
    out = tmp_path / "o"
    (row,) = ran(
        capsys, out, "--scenario", "monoped_leap", "--backend", "mpc", "--solver", "daqp",
        "--set", "monoped_leap.variants=improved",
    ).to_dict("records")  # fmt: skip
    assert row["status"] == "ok" and float(row["solves_error"]) == float(row["fallbacks"]) > 0
    assert row["success"] == "False" and "fell back" in row["failure_reason"]


# ------------------------------------------------------------------- bounded resources
def test_jobs_is_capped_by_the_work_and_said_on_one_line(tmp_path, capsys):
    from study.workers import cores, worker_count

    assert worker_count(100000, 2) == min(2, cores()) and worker_count(3, 0) == 1
    code, _, err = run_main(
        capsys, "compare", "--scenario", "hopper_slip", "--backend", "decoupled", "--no-pdf",
        "--set", "study.oracle=false", "--jobs", "100000", "--out", str(tmp_path / "o"),
    )  # fmt: skip
    assert code == 0
    assert err.strip() == f"--jobs 100000: 1 worker process (1 trials, {cores()} cores)"


def test_a_sweep_store_of_another_definition_is_one_line(tmp_path, capsys):
    path = write(tmp_path, "s.toml", SWEEP + '[sweep.grid]\n"mismatch.mass" = [0.0]\n')
    args = ["sweep", "--config", str(path), "--out", str(tmp_path / "o"), "--jobs", "1"]
    code, _, err = run_main(capsys, *args)
    assert code == 0, err
    write(tmp_path, "s.toml", SWEEP + '[sweep.grid]\n"mismatch.mass" = [0.1]\n')
    code, _, err = run_main(capsys, *args)
    assert "holds the results of another sweep definition" in one_line_error(code, err)
