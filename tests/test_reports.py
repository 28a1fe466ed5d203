"""The report layer: it reads a results folder it did not write as untrusted input (every
damaged file is one ``ReportError`` naming the file, never a traceback from json, tomllib or
pandas), renders the claims exactly as claims.json states them, and its tables carry units,
one format per column, a table of contents and CSV downloads, on old, new and partial
folders alike."""

from __future__ import annotations

import ast
import json
import re
import shutil
from html import unescape
from pathlib import Path

import pandas as pd
import pytest
from helpers import write_file
from report_data import UNHEARD_OF, VERDICTS, synthetic_claims

from reports import ReportError, load_results, render_report
from reports.claims import verdict_class
from reports.columns import SUMMARY, format_value, header
from reports.results import READ_COLUMNS
from reports.tables import GROUPS, claims_table, headline, scenario_tables

ROW = {"scenario": "s", "backend": "b", "solver": "", "variant": "", "status": "ok"}


def folder(tmp_path, **files: bytes | str):
    d = tmp_path / "results"
    (d / "trajectories").mkdir(parents=True)
    files.setdefault("summary.json", json.dumps([ROW]))
    for name, content in files.items():
        write_file(d / name, content)
    return d


def test_a_valid_folder_loads(tmp_path):
    res = load_results(folder(tmp_path, **{"config.toml": "[study]\nseed = 0\n"}))
    assert list(res.summary["scenario"]) == ["s"] and res.config == {"study": {"seed": 0}}


@pytest.mark.parametrize(
    "files, message",
    [
        ({"summary.json": "{not json"}, "summary.json: not valid JSON"),
        ({"summary.json": ""}, "summary.json: not valid JSON"),
        ({"summary.json": "[]"}, "summary.json: holds no rows"),
        ({"summary.json": "{}"}, "summary.json: expected a JSON list, got dict"),
        ({"summary.json": "[1, 2]"}, "row 0 is not a JSON object"),
        ({"summary.json": '[{"scenario": "s"}]'}, "row 0 lacks the column(s) backend"),
        ({"summary.json": json.dumps([ROW, {**ROW, "status": 3}])}, "row 1: status = 3; exp"),
        ({"summary.json": json.dumps([{**ROW, "qp_nnz": "x"}])}, "qp_nnz = 'x'; expected a"),
        ({"summary.json": json.dumps([{**ROW, "success": 1}])}, "success = 1; expected true"),
        ({"summary.json": json.dumps([{**ROW, "solver": None}])}, "solver = None; expected"),
        ({"summary.json": json.dumps([{**ROW, "new_col": [1]}])}, "new_col = [1]; expected"),
        ({"summary.json": b"\xff\xfe\x00binary"}, "summary.json: not valid JSON"),
        ({"claims.json": "[1]"}, "claims.json: every item must be a JSON object"),
        ({"claims.json": '"text"'}, "claims.json: expected a JSON list or dict, got str"),
        ({"scenarios.json": "[]"}, "scenarios.json: expected a JSON dict, got list"),
        ({"bench.json": "{"}, "bench.json: not valid JSON"),
        ({"timing.json": '"x"'}, "timing.json: expected a JSON list or dict, got str"),
        ({"timing.json": '{"rows": {}}'}, "timing.json: rows must be a list of JSON objects"),
        ({"timing.json": '{"rows": [1]}'}, "timing.json: rows must be a list of JSON objects"),
        ({"provenance.json": "nul"}, "provenance.json: not valid JSON"),
        ({"config.toml": "[study\n"}, "config.toml: malformed TOML"),
        ({"config.toml": b"\x00\x01"}, "config.toml: binary data"),
    ],
)
def test_damaged_files_are_one_report_error_naming_the_file(tmp_path, files, message):
    with pytest.raises(ReportError) as info:
        load_results(folder(tmp_path, **files))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_binary_trajectory_is_a_report_error(tmp_path):
    res = load_results(folder(tmp_path, **{"trajectories/s__b.csv": b"\xff\xfe\xfd\x00\x81"}))
    with pytest.raises(ReportError, match=r"s__b\.csv: not a trajectory table"):
        res.trajectory("s", "b")


def test_a_folder_without_summary_is_refused(tmp_path):
    with pytest.raises(ReportError, match=r"has no summary\.json"):
        load_results(tmp_path)


def test_labels_with_dollar_signs_are_not_mathtext(tmp_path):
    """A ``$`` in a solver or variant name reaches matplotlib as text, not as mathtext."""
    from reports.plotting import plain, plt, save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], label=plain("osqp$\\frac{$x"))  # raw: a mathtext parse error
    ax.set_title(plain("cost in $"))
    ax.legend()
    path = save_figure(fig, tmp_path / "f.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- the rendered report ------------------------------------------------------------------


REPORTS = Path(__file__).resolve().parents[1] / "reports"


def cells(html: str, table_id: str) -> list[list[str]]:
    """The text of every body cell of one table of the HTML, row by row."""
    m = re.search(rf'<table id="{re.escape(table_id)}">(.*?)</table>', html, re.S)
    assert m, f"no table {table_id}"
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", m.group(1), re.S)
    return [[unescape(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", r, re.S)] for r in rows[1:]]


def test_list_form_claims_come_through_as_written(rich_run):
    """Every verdict, value, reference, threshold and reason of claims.json reaches the
    table unchanged, coloured by its verdict; an unknown verdict is shown too."""
    html = (rich_run / "report.html").read_text()
    body = cells(html, "claims")
    claims = synthetic_claims()
    assert len(body) == len(claims)
    for claim, row in zip(claims, body):
        text = " ".join(row)
        assert claim["verdict"] in row
        if claim["verdict"]:
            css = f'class="text verdict {verdict_class(claim["verdict"])}"'
            assert css in html
        comparison = claim["comparison"]
        assert f"{comparison['reference']:.4g} {claim['unit']}" in text
        for label, value in claim.get("values", {}).items():
            assert f"{label}: {value:.4g} {claim['unit']}" in text
        if "threshold" in comparison:
            assert f"{comparison['threshold']:.4g}" in text
            assert comparison["reason"] in text and comparison["rule"] in text
    assert UNHEARD_OF in html and set(VERDICTS) <= {r[8] for r in body}


def test_no_verdict_is_a_literal_of_the_report_code():
    """No string constant of the reports package is a verdict word: verdicts only come
    from claims.json (the stylesheet colours them by a derived CSS class)."""
    words = {v.lower() for v in (*VERDICTS, "consistent", "met", "weak", "differs")}
    for path in REPORTS.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                assert node.value.strip().lower() not in words, (path.name, node.value)


def test_the_headline_puts_the_papers_values_beside_each_scenario(rich_run):
    html = (rich_run / "report.html").read_text()
    paper = cells(html, "monoped_leap-paper")
    assert [r[3] for r in paper] == ["reproduced", "refuted"]  # those resting on monoped_leap
    assert cells(html, "hopper_slip-paper")[0][3] == "partly"
    assert 'id="monoped_leap-headline"' in html


def test_the_headline_has_one_best_row_per_backend_and_the_oracle(rich_run):
    from reports import load_results

    res = load_results(rich_run)
    table = headline(res, "monoped_leap")
    backends = [row[0].text for row in table.rows]
    assert backends == ["decoupled", "feedback_linearizing", "traction_qp", "mpc", "oracle"]
    for name in ("peak shank force [N]", "peak hip torque [N m]", "saturated steps [steps]"):
        assert name in table.headers
    assert "re-plan step time, median [µs]" in table.headers
    mpc = table.rows[3][table.headers.index("re-plan step time, median [µs]")].text
    assert re.fullmatch(r"\d+\.\d", mpc)


def test_old_dict_claims_render_as_a_key_value_table(compare_run, tmp_path):
    """An output of an earlier version (dict-form claims.json) still renders."""
    old = Path(shutil.copytree(compare_run, tmp_path / "old"))
    (old / "claims.json").write_text(json.dumps({"mpc_paper_form": {"nnz_H": 70000}}))
    render_report(old, pdf=False)
    body = cells((old / "report.html").read_text(), "claims")
    assert ["mpc_paper_form.nnz_H", "70000"] in body


def test_the_compare_claims_are_a_judged_list(compare_run):
    """compare writes claims as data: every entry judged by its own rule."""
    from study.claims import verdict_of

    data = json.loads((compare_run / "claims.json").read_text())
    assert isinstance(data, list) and data
    for claim in data:
        assert verdict_of(claim["comparison"], claim["values"]) == claim["verdict"]


def test_every_numeric_header_has_a_unit_and_numbers_share_a_format(compare_run):
    from reports import load_results

    res = load_results(compare_run)
    for scenario in res.scenario_names():
        for table in scenario_tables(res, scenario):
            for h in table.headers:
                name = next((c for c in SUMMARY if header(c) == h), None)
                if name and SUMMARY[name].numeric:
                    assert h.endswith("]"), h
    for column in SUMMARY:
        col = SUMMARY[column]
        if col.fmt.startswith("."):
            decimals = int(col.fmt[1:-1])
            assert re.fullmatch(rf"−?\d+\.\d{{{decimals}}}", format_value(column, 1.5)), column


def test_tables_are_grouped_per_scenario_with_a_toc_and_csv_links(compare_run):
    html = (compare_run / "report.html").read_text()
    toc = re.search(r'<nav class="toc">(.*?)</nav>', html, re.S).group(1)
    for target in re.findall(r'href="#([^"]+)"', toc):
        assert f'id="{target}"' in html, target
    for scenario in ("hopper_slip", "monoped_leap", "biped_leap"):
        assert f'href="#scenario-{scenario}"' in toc
        for group in ("accuracy", "timing"):
            assert f'<table id="{scenario}-{group}">' in html
        href = f"tables/{scenario}.csv"
        assert f'href="{href}"' in html
        df = pd.read_csv(compare_run / href)
        assert set(df.iloc[:, 0]) == {scenario}
        assert "liftoff_velocity_error [m/s]" in df.columns
        assert "virtual_vs_template_rms_m [m]" in df.columns  # stored unit, not the shown mm
    # --quick runs no variant with a compute delay: its table is left out like any empty one
    for title in (
        g.title for g in GROUPS.values() if g.title not in ("Efforts", "Compute latency")
    ):
        assert f">{title}</h4>" in html
    assert ">Compute latency</h4>" not in html


def test_text_is_never_smaller_than_10_px():
    from reports.html import REPORT, SWEEP

    for template in (REPORT, SWEEP):
        px = [float(v) for v in re.findall(r"font-size:\s*([\d.]+)px", template)]
        pt = [float(v) for v in re.findall(r"font-size:\s*([\d.]+)pt", template)]
        assert px and min(px) >= 10 and min(pt) * 4 / 3 >= 10


def _partial(compare_run: Path, tmp_path: Path) -> Path:
    """The compare output with rows that never lifted off, a failed row and columns gone."""
    d = tmp_path / "partial"
    shutil.copytree(compare_run, d)
    df = pd.read_json(d / "summary.json")
    lift = [c for c in df.columns if "liftoff" in c] + ["success"]
    df[lift] = df[lift].astype(object)
    df.loc[df["scenario"] == "biped_leap", lift] = None
    df = df.drop(columns=["qp_nnz", "solve_time_median_us", "alpha_std"])
    failed = df.iloc[[0]].assign(status="failed", failure_reason="controller_error: boom")
    pd.concat([df, failed]).to_json(d / "summary.json", orient="records")
    return d


def test_rows_without_liftoff_failed_rows_and_missing_columns_render(compare_run, tmp_path):
    d = _partial(compare_run, tmp_path)
    render_report(d, pdf=False)
    html = (d / "report.html").read_text()
    for bad in (">nan<", ">None<", ">NaN<"):
        assert bad not in html
    assert "controller_error: boom" in cells(html, "skipped")[-1][1] or "boom" in html
    biped = cells(html, "biped_leap-accuracy")
    assert biped and all(row[-1] == "" or "liftoff" not in row[-1] for row in biped)
    assert 'id="fig-biped_leap-fig6"' in html


def test_a_minimal_folder_renders(tmp_path):
    """Only the required summary columns and a trajectory of the body state: no figure or
    table needs anything else."""
    d = folder(tmp_path)
    t = [0.0, 0.001, 0.002]
    pd.DataFrame(
        {"t": t, "px": t, "pz": [0.3] * 3, "phi": [0.0] * 3, "vx": [1.0] * 3, "vz": [0.0] * 3}
    ).to_csv(d / "trajectories" / "s__b.csv", index=False)
    out = render_report(d, pdf=False)
    html = out["html"].read_text()
    assert 'href="#scenario-s"' in html and 'id="fig-s-fig6"' in html


def test_claims_table_without_claims_is_empty(tmp_path):
    res = load_results(folder(tmp_path))
    assert claims_table(res).rows == []


def test_a_summary_of_an_older_version_gets_the_missing_columns_empty(tmp_path):
    """Every column the report knows is there, empty, when an older summary lacks it; a
    column it does not know (a newer output) passes through with any scalar."""
    row = {**ROW, "newer_column": "text", "newer_number": 2.5}
    res = load_results(folder(tmp_path, **{"summary.json": json.dumps([row])}))
    df = res.summary
    assert set(READ_COLUMNS) <= set(df.columns)
    assert df["draw"].isna().all() and (df["failure_reason"] == "").all()
    assert df["success"].isna().all() and (df["start"] == "").all()
    assert list(df["newer_column"]) == ["text"] and list(df["newer_number"]) == [2.5]
    filled = set(df.attrs["filled"])
    assert {"draw", "start"} <= filled and not {"newer_column", "scenario"} & filled
    from reports.tables import write_csvs

    exported = pd.read_csv(write_csvs(res, tmp_path / "tables")["summary"])
    assert not any(c.split(" [")[0] in filled for c in exported.columns)  # not the folder's


def test_results_that_cannot_be_rendered_are_one_report_error(tmp_path):
    """A folder that passes the loaders with data no figure can draw (a trajectory without
    the columns a figure needs) is one ReportError naming the folder, not a traceback."""
    row = {**ROW, "scenario": "monoped_leap", "backend": "decoupled", "success": True}
    d = folder(
        tmp_path,
        **{
            "summary.json": json.dumps([row]),
            "trajectories/monoped_leap__decoupled.csv": "t,phi\n0,0\n",
        },
    )
    with pytest.raises(ReportError, match=r"results cannot be rendered \((KeyError|ValueError)"):
        render_report(d, pdf=False)


def test_timing_json_of_the_pass_loads_with_its_machine(tmp_path):
    """The timing pass's object form: its rows, and the rest (machine, repeats) apart."""
    rows = [{**ROW, "phase": "step", "median_us": 12.5, "median_lo_us": 12.0}]
    payload = {"repeats": 3, "machine": {"cpu": "Some CPU"}, "rows": rows}
    res = load_results(folder(tmp_path, **{"timing.json": json.dumps(payload)}))
    assert res.timing == rows
    assert res.timing_info == {"repeats": 3, "machine": {"cpu": "Some CPU"}}


def test_a_case_s_draws_are_one_timing_row_per_phase():
    """The draws of one case combine: the median of their medians, the largest maximum,
    the widest interval, the summed deadline counts; other cases keep their values."""
    from reports.timing import by_case

    def row(variant, draw, median, high, misses):
        return {"scenario": "biped_leap", "backend": "decoupled", "solver": "",
                "variant": variant, "draw": draw, "phase": "step", "median_us": median,
                "median_lo_us": median - 1, "median_hi_us": median + 1, "max_us": high,
                "deadline_misses": misses, "cpu_deadline_misses": None}  # fmt: skip

    frame = pd.DataFrame(
        [row("unlevel", 0, 10.0, 50.0, 1), row("unlevel", 1, 20.0, 90.0, 2),
         row("unlevel", 2, 40.0, 60.0, 0), row("uneven", 0, 7.0, 8.0, 0)]
    )  # fmt: skip
    out = by_case(frame).set_index("variant")
    assert list(out.index) == ["unlevel", "uneven"]
    case = out.loc["unlevel"]
    assert case["draws"] == 3 and case["median_us"] == 20.0 and case["max_us"] == 90.0
    assert (case["median_lo_us"], case["median_hi_us"]) == (9.0, 41.0)
    assert case["deadline_misses"] == 3 and pd.isna(case["cpu_deadline_misses"])
    single = out.loc["uneven"]
    assert single["draws"] == 1 and single["median_us"] == 7.0 and single["max_us"] == 8.0
