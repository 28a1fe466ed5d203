"""The CLI and its outputs: ``python -m study compare / list / report / bench / diff``, and
bad input. One subprocess smoke test per command; everything else calls
:func:`study.cli.main` in this process."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import zlib
from html import unescape
from pathlib import Path

import pandas as pd
import pytest
from helpers import ENV, ROOT, one_line_error, run_main, study

from study.metrics import SUMMARY_COLUMNS, TIMING_COLUMNS
from study.workers import cores


def pdf_pages(data: bytes) -> int:
    """Count /Type /Page objects, looking inside compressed object streams too."""
    chunks = [data]
    for m in re.finditer(rb"stream\r?\n(.*?)\r?\nendstream", data, re.S):
        try:
            chunks.append(zlib.decompress(m.group(1)))
        except zlib.error:
            continue
    return sum(len(re.findall(rb"/Type\s*/Page(?!s)", c)) for c in chunks)


@pytest.fixture
def quick_run(compare_run) -> Path:
    """The session's ``compare --quick`` output (``conftest.compare_run``)."""
    return compare_run


def test_compare_quick_writes_the_schema(quick_run):
    df = pd.read_csv(quick_run / "summary.csv", keep_default_na=False)
    assert list(df.columns) == SUMMARY_COLUMNS
    assert set(df["scenario"]) == {"hopper_slip", "monoped_leap", "biped_leap"}
    feedback = {"decoupled", "feedback_linearizing", "traction_qp", "mpc"}
    assert set(df["backend"]) == feedback | {"oracle"}  # the oracle's rows beside them
    ran = df[df["status"] == "ok"]
    assert len(ran) >= 10
    for _, row in ran.iterrows():
        draw = int(row["draw"]) if row["start"] else None  # a drawn starting condition
        name = "__".join(
            [row["scenario"], row["backend"]] + [p for p in (row["solver"], row["variant"]) if p]
        ) + (f"__d{draw:02d}" if draw is not None else "")
        traj = pd.read_csv(quick_run / "trajectories" / f"{name}.csv")
        for col in (
            "t",
            "mode",
            "px",
            "pz",
            "phi",
            "vx",
            "vz",
            "phidot",
            "rx",
            "rz",
            "rvx",
            "rvz",
            "step_time_us",
            "f0_x",
            "f0_z",
            "tau_0",
        ):
            assert col in traj.columns, (name, col)
        if row["backend"] != "oracle":  # an open-loop replay has no anchoring diagnostics
            assert {"u_phi", "u_c"} <= set(traj.columns), name
    skipped = df[df["status"] == "skipped"]
    assert (skipped["failure_reason"] != "").all()  # every skip says why
    summary_json = json.loads((quick_run / "summary.json").read_text())
    assert len(summary_json) == len(df) and set(summary_json[0]) == set(SUMMARY_COLUMNS)
    for name in ("config.toml", "provenance.json", "claims.json", "cases.csv", "cases.json"):
        assert (quick_run / name).exists()
    prov = json.loads((quick_run / "provenance.json").read_text())
    assert {"packages", "git_commit", "cpu", "python", "date", "seed", "command"} <= set(prov)


def test_report_html_and_pdf(quick_run):
    html = (quick_run / "report.html").read_text()
    for title in (
        "Paper vs this study",
        "Accuracy",
        "Traction",
        "Timing",
        "Problem size",
        "Provenance",
        "Resolved configuration",
    ):
        assert title in html
    assert "data:image/png;base64," in html  # self-contained figures
    assert "<script" not in html
    data = (quick_run / "report.pdf").read_bytes()
    assert data.startswith(b"%PDF-") and pdf_pages(data) >= 1


def test_report_rerenders_stored_results_without_simulating(quick_run, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(quick_run, copy)
    (copy / "report.html").unlink()
    # the reports package must not even import the physics or the controllers
    code = (
        "import sys; from reports import render_report; "
        f"render_report({str(copy)!r}, pdf=False); "
        "bad = [m for m in ('plants', 'controllers', 'study') if m in sys.modules]; "
        "sys.exit(3 if bad else 0)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    old = (quick_run / "report.html").read_text()
    new = (copy / "report.html").read_text()
    table = re.compile(r"<table.*?</table>", re.S)
    assert table.findall(new) == table.findall(old)


def test_set_override_reaches_the_scenario(tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = run_main(
        capsys,
        "compare",
        "--scenario",
        "monoped_leap",
        "--backend",
        "decoupled",
        "--set",
        "monoped_leap.variants=improved",
        "--set",
        # a target the catalog's actuator limits allow ((-1.5, 2.5) needs 146 N of 150 N
        # and 11.9 of 12 N m even for the oracle: beyond the leap's planning margin)
        "monoped_leap.target_velocity=-2.5,1.5",
        "--set",
        "study.oracle=false",
        "--no-pdf",
        "--jobs",
        "1",
        "--out",
        str(out),
    )
    assert code == 0, err
    df = pd.read_csv(out / "summary.csv")
    assert len(df) == 1
    assert df["target_vx"][0] == -2.5 and df["target_vz"][0] == 1.5
    assert df["liftoff_velocity_error"][0] < 0.1  # and the controller aimed there
    assert "target_velocity = [-2.5, 1.5]" in (out / "config.toml").read_text()


def test_same_config_gives_the_same_summary_apart_from_timing(tmp_path, capsys):
    args = [
        "compare",
        "--scenario",
        "monoped_leap",
        "--backend",
        "decoupled",
        "--backend",
        "traction_qp",
        "--solver",
        "daqp",
        "--set",
        "monoped_leap.variants=paper",
        "--no-pdf",
        "--seed",
        "7",
        "--jobs",
        "1",
    ]
    frames = []
    for name in ("a", "b"):
        code, _, err = run_main(capsys, *args, "--out", str(tmp_path / name))
        assert code == 0, err
        frames.append(pd.read_csv(tmp_path / name / "summary.csv").drop(columns=TIMING_COLUMNS))
    pd.testing.assert_frame_equal(frames[0], frames[1])
    assert json.loads((tmp_path / "a" / "provenance.json").read_text())["seed"] == 7
    code, out, _ = run_main(capsys, "diff", str(tmp_path / "a"), str(tmp_path / "b"))
    assert code == 0 and "summary: 0 values differ" in out  # the diff tool agrees


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["compare", "--scenario", "hoper_slip"], "did you mean 'hopper_slip'"),
        (["compare", "--backend", "decoupld"], "did you mean 'decoupled'"),
        (
            ["compare", "--set", "monoped_leap.targt_velocity=1,2"],
            "did you mean monoped_leap.target_velocity",
        ),
        (
            ["compare", "--set", "monoped_leap.touchdown_angle=5"],
            "monoped_leap.touchdown_angle = 5 rad is out of range",
        ),
        (["compare", "--set", "mpcc.horizon=3"], "did you mean 'mpc'"),
        (["compare", "--set", "mpc.horizon=0"], "mpc.horizon = 0"),
        (["compare", "--set", "nokey"], "expected section.key=value"),
        (["report", "/nonexistent/dir"], "has no summary.json"),
        (["compare", "--jobs", "0"], "0 is out of range"),
        (["compare", "--set", "mpc.horizon=1.5"], "mpc.horizon = '1.5'; allowed: an integer"),
        (["compare", "--set", "mpc.friction=1"], "mpc.friction = '1'; allowed: true or false"),
        (["compare", "--set", "mpc.solvers=cvxpi"], "did you mean 'cvxpy'"),
        (["compare", "--set", "monoped_leap.variants=papr"], "did you mean 'paper'"),
        (["compare", "--set", "hopper_slip.control_rate=0"], "hopper_slip.control_rate = 0 Hz"),
        (
            ["compare", "--set", "study.traction_qp_solvers=daqp"],
            "it moved to traction_qp.solvers",
        ),
        (
            ["compare", "--backend", "traction_qp", "--solver", "cvxpy"],
            "--solver cvxpy: no selected backend (traction_qp) accepts it; accepted by: mpc",
        ),
        (["compare", "--solver", "qpoases"], "unknown solver 'qpoases'"),
        (["diff", "/nonexistent/a", "/nonexistent/b"], "no such file"),
        (["diff", "a", "b", "--tol", "-1"], "-1 is out of range"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, message, tmp_path, capsys):
    out = ["--out", str(tmp_path / "o")] if args[0] == "compare" else []
    code, _, err = run_main(capsys, *args, *out)
    assert message in one_line_error(code, err)
    assert not (tmp_path / "o" / "summary.csv").exists()  # before any work


def test_malformed_toml_and_unwritable_out(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[monoped_leap\nphi_target = -1\n")
    code, _, err = run_main(capsys, "compare", "--config", str(bad), "--out", str(tmp_path / "o"))
    assert "malformed TOML" in one_line_error(code, err)
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run_main(capsys, "compare", "--quick", "--out", str(blocker / "sub"))
    assert "cannot write there" in one_line_error(code, err)


def test_config_file_values_are_checked_against_the_field_types(tmp_path, capsys):
    """TOML values are not coerced: a bool is not a number, 1.5 is not an integer."""
    for text, message in (
        ("[mpc]\nhorizon = 1.5\n", "mpc.horizon = 1.5; allowed: an integer"),
        ("[mpc]\nhorizon = true\n", "mpc.horizon = True; allowed: an integer"),
        ("[hopper_slip]\nkp = true\n", "hopper_slip.kp = True; allowed: a number"),
        ("[study]\nbackends = 3\n", "study.backends = 3; allowed: a list"),
        ("study = 1\n", "top-level key 'study' must be a [section] table"),
    ):
        cfg = tmp_path / "c.toml"
        cfg.write_text(text)
        code, _, err = run_main(
            capsys, "compare", "--config", str(cfg), "--out", str(tmp_path / "o")
        )
        assert message in one_line_error(code, err)


def test_config_file_sets_keys(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        '[study]\nscenarios = ["hopper_slip"]\nbackends = ["decoupled"]\noracle = false\n'
        "[hopper_slip]\nphi_target = -0.8\n"
    )
    code, _, err = run_main(
        capsys,
        "compare",
        "--config",
        str(cfg),
        "--no-pdf",
        "--jobs",
        "1",
        "--out",
        str(tmp_path / "o"),
    )
    assert code == 0, err
    df = pd.read_csv(tmp_path / "o" / "summary.csv")
    assert list(df["scenario"]) == ["hopper_slip"] and df["pitch_target"][0] == -0.8


def test_list_shows_availability():
    proc = study("list")
    assert proc.returncode == 0
    for name in (
        "decoupled",
        "feedback_linearizing",
        "traction_qp",
        "mpc",
        "daqp",
        "osqp",
        "clarabel",
    ):
        assert name in proc.stdout


def test_bench_writes_distributions_and_ratios(tmp_path):
    """``bench --quick --out DIR``: one process, every backend and solver, the MPC forms;
    each entry has the distribution (median <= p90 <= p99 <= max) and the ratio to decoupled."""
    proc = study("bench", "--quick", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    payload = json.loads((tmp_path / "bench.json").read_text())
    names = {r["name"] for r in payload["results"]}
    for name in (
        "step.decoupled",
        "step.feedback_linearizing",
        "step.traction_qp.daqp",
        "step.traction_qp.osqp",
        "step.traction_qp.clarabel",
        "qp.daqp",
        "mpc.recompute.fast.daqp",
        "mpc.recompute.paper.osqp",
        "mpc.recompute.paper.clarabel",
        "mpc.cold.fast.daqp",
    ):
        assert name in names
    for r in payload["results"]:
        assert r["samples"] >= 1
        assert 0 < r["median_us"] <= r["p90_us"] <= r["p99_us"] <= r["max_us"]
        assert r["ratio_to_decoupled"] > 0
    base = next(r for r in payload["results"] if r["name"] == "step.decoupled")
    assert base["ratio_to_decoupled"] == pytest.approx(1.0)
    assert "median" in proc.stdout and "x decoupled" in proc.stdout


def test_diff_names_what_differs_and_exits_1(quick_run, tmp_path):
    """``diff`` (subprocess smoke): a directory against itself is equal (exit 0); a changed
    physics value, a changed config key and a missing row are each reported (exit 1), a
    changed timing value is not, and ``--tol`` absorbs a small change."""
    same = study("diff", str(quick_run), str(quick_run))
    assert same.returncode == 0, same.stdout + same.stderr
    copy = tmp_path / "copy"
    shutil.copytree(quick_run, copy, ignore=shutil.ignore_patterns("trajectories", "figures"))
    df = pd.read_csv(copy / "summary.csv", keep_default_na=False)
    first = df.index[(df["status"] == "ok") & (df["liftoff_vx"] != "")][0]
    df.loc[first, "liftoff_vx"] = repr(float(df.loc[first, "liftoff_vx"]) * (1 + 1e-9))
    df.loc[first, "step_time_max_us"] = "1e9"
    df = df.drop(index=df.index[-1])
    df.to_csv(copy / "summary.csv", index=False)
    config = (copy / "config.toml").read_text().replace("deadline = 0.001", "deadline = 0.002")
    (copy / "config.toml").write_text(config)
    proc = study("diff", str(quick_run), str(copy))
    assert proc.returncode == 1, proc.stderr
    name = "/".join(str(df.loc[first, c]) for c in ("scenario", "backend", "solver", "variant"))
    assert f"{name}: liftoff_vx" in proc.stdout
    assert "step_time_max_us  " not in proc.stdout and "study.deadline" in proc.stdout
    assert "summary: 2 values differ" in proc.stdout  # the changed value and the lost row
    loose = study("diff", str(quick_run), str(copy), "--tol", "1e-6", "--no-config")
    assert loose.returncode == 1 and "summary: 1 values differ" in loose.stdout


def test_solver_option_is_checked_per_selected_backend():
    """``--solver`` applies to each selected backend that accepts it; the others keep
    their solvers."""
    from study.cli import _compare_config, build_parser

    def config(*args: str):
        return _compare_config(build_parser().parse_args(["compare", *args]))

    cvx = config("--backend", "mpc", "--solver", "cvxpy")
    assert cvx.study.backends == ("mpc",) and cvx.selected("mpc") == ("cvxpy",)
    both = config("--solver", "osqp")
    assert both.selected("mpc") == both.selected("traction_qp") == ("osqp",)
    mixed = config("--solver", "cvxpy", "--solver", "clarabel")
    assert mixed.selected("mpc") == ("cvxpy", "clarabel")
    assert mixed.selected("traction_qp") == ("clarabel",)
    assert config("--solver", "cvxpy").selected("traction_qp") == ("daqp", "osqp", "clarabel")


# ------------------------------------------------------------------- the command line itself
def test_no_command_prints_the_usage_and_exits_2(capsys):
    """``python -m study`` alone: the commands it offers on stderr, exit code 2 (as for any
    incomplete command line), nothing on stdout."""
    code, out, err = run_main(capsys)
    assert code == 2 and out == ""
    assert err.startswith("usage: python -m study")
    for command in ("compare", "list", "report", "sweep", "bench", "diff"):
        assert command in err


def test_version_is_the_package_version(capsys):
    from importlib import metadata

    code, out, _ = run_main(capsys, "--version")
    assert code == 0 and out.strip() == f"python -m study {metadata.version('anchoring-study')}"


@pytest.mark.parametrize(
    ("command", "defaults"),
    [
        (["compare"], ["(default: study-output)", "(default: 2)"]),
        (["sweep"], ["(default: sweep-output)", "(default: 10.0)"]),
        (["bench"], ["(default: 2000)"]),
        (["diff"], ["(default: 0.0)"]),
    ],
)
def test_every_help_shows_the_defaults(command, defaults, capsys):
    from study.cli import COMPARE_TIMING_REPEATS, build_parser

    code, out, _ = run_main(capsys, *command, "--help")
    text = " ".join(out.split())
    assert code == 0
    for default in defaults:
        assert default in text, default
    assert "(default: None)" not in text and "(default: False)" not in text
    if command == ["compare"]:
        timing = next(a for a in build_parser()._actions if a.dest == "command")
        sub = timing.choices["compare"]  # type: ignore[index]
        assert sub.get_default("timing_repeats") == COMPARE_TIMING_REPEATS
        assert "--jobs" in text and "default:" in text.split("--jobs", 2)[-1]


def test_the_jobs_cap_is_said_only_for_a_jobs_given(capsys):
    """The default is capped silently; an explicit --jobs the cap lowers is one line."""
    from argparse import Namespace

    from study.cli import _capped

    assert _capped(Namespace(jobs=None, default_jobs=2), 1) == 1
    assert capsys.readouterr().err == ""
    assert _capped(Namespace(jobs=8, default_jobs=2), 1) == 1
    said = capsys.readouterr().err.strip()
    assert said == f"--jobs 8: 1 worker process (1 trials, {cores()} cores)"


# ------------------------------------------------------------------- the PDF's system libraries
class _BrokenWeasyPrint:
    """A meta path finder whose ``import weasyprint`` fails as WeasyPrint does without Pango
    (cffi's dlopen error, after its stdout banner)."""

    def find_spec(self, name, path=None, target=None):
        if name == "weasyprint":
            print("\n-----\nWeasyPrint could not import some external libraries.\n-----\n")
            raise OSError(
                "cannot load library 'libpango-1.0-0': libpango-1.0-0: cannot open shared "
                "object file: No such file or directory"
            )
        return None


@pytest.mark.parametrize("failure", ["system library", "not installed"])
@pytest.mark.parametrize("command", ["compare", "report"])
def test_a_missing_pdf_library_is_one_line_before_any_work(
    failure, command, tmp_path, capsys, monkeypatch
):
    """Found at argument checking: one line naming the library (and its package) or
    WeasyPrint, and --no-pdf; exit code 2; nothing written, nothing on stdout."""
    for name in [m for m in sys.modules if m == "weasyprint" or m.startswith("weasyprint.")]:
        monkeypatch.delitem(sys.modules, name)
    if failure == "system library":
        monkeypatch.setattr(sys, "meta_path", [_BrokenWeasyPrint(), *sys.meta_path])
    else:
        monkeypatch.setitem(sys.modules, "weasyprint", None)  # import raises ImportError
    out = tmp_path / "o"
    args = ["--out", str(out), "--scenario", "hopper_slip"] if command == "compare" else [str(out)]
    code, stdout, err = run_main(capsys, command, *args)
    line = one_line_error(code, err)
    assert "--no-pdf" in line and stdout == ""
    if failure == "system library":
        assert "system library libpango-1.0-0" in line and "package libpango-1.0-0" in line
        assert "sudo apt-get install" in line
    else:
        assert "needs WeasyPrint" in line and "anchoring-study[reports]" in line
    assert not out.exists()  # before any work


# ------------------------------------------------------------------- the timing pass in compare
def test_compare_runs_the_timing_pass_and_the_claims_read_it(quick_run):
    """After the trials: timing.json / timing.csv (listed in outputs.json), one set of rows
    per simulated feedback trial, every replay the closed loop's computation; the timing
    claims rest on it and their values are its numbers; the report shows it with the
    deadline misses apart and says what was timed."""
    from study.timing_pass import COLUMNS, COMPARE_DRAWS

    listed = json.loads((quick_run / "outputs.json").read_text())["files"]
    assert {"timing.json", "timing.csv"} <= set(listed)
    data = json.loads((quick_run / "timing.json").read_text())
    rows = data["rows"]
    assert data["repeats"] == 2 and all(c["tau_match"] for c in data["checks"])
    csv = pd.read_csv(quick_run / "timing.csv")
    assert list(csv.columns) == list(COLUMNS) and len(csv) == len(rows)
    df = pd.read_csv(quick_run / "summary.csv", keep_default_na=False)
    fed = df[(df["status"] == "ok") & (df["backend"] != "oracle")]
    timed = {(r["scenario"], r["backend"], r["solver"], r["variant"], r["draw"]) for r in rows}
    stepped = {
        (r.scenario, r.backend, r.solver, r.variant, int(r.draw) if r.start else 0)
        for r in fed.itertuples()
        if (not r.start or int(r.draw) < COMPARE_DRAWS)  # a case's first draws
        and len(pd.read_csv(quick_run / "trajectories" / _name(r)))
    }
    assert timed == stepped
    claims = {c["id"]: c for c in json.loads((quick_run / "claims.json").read_text())}

    def of(backend: str, phase: str) -> list[dict]:
        return [
            r
            for r in rows
            if (r["scenario"], r["backend"], r["phase"]) == ("monoped_leap", backend, phase)
        ]

    replans = of("mpc", "mpc_replan")
    assert replans
    mpc = claims["mpc_cost"]
    assert mpc["timing"] and mpc["rests_on"][0].startswith("timing.json")
    for r in replans:
        label = "/".join(p for p in (r["backend"], r["solver"], r["variant"]) if p)
        assert mpc["values"][f"{label} median"] == r["median_us"]
    ratio = claims["hierarchical_cheaper"]["values"]
    decoupled = [r["median_us"] for r in of("decoupled", "anchoring")]
    assert ratio["numerator"] == min(r["median_us"] for r in replans)
    assert ratio["denominator"] == max(decoupled)
    html = (quick_run / "report.html").read_text()
    assert "Timing pass" in html and "Deadline misses: timing pass vs closed loop" in html
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", html, re.S)
    timing = [c for c in captions if "timing" in c.lower() and "Timed" in c]
    assert len(timing) >= 2 * len(set(df["scenario"]))  # closed loop and pass, per scenario
    for caption in timing:
        text = unescape(" ".join(caption.split()))
        assert "Python wall clock" in text and "CPU " in text and "OPENBLAS_NUM_THREADS" in text


def _name(row) -> str:
    """A summary row's trajectory file (``__d<draw>`` for a drawn starting condition)."""
    parts = [row.scenario, row.backend] + [p for p in (row.solver, row.variant) if p]
    return "__".join(parts) + (f"__d{int(row.draw):02d}" if row.start else "") + ".csv"
