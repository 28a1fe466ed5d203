"""The report layer reads a results folder it did not write as untrusted input: every damaged
file is one ``ReportError`` naming the file, never a traceback from json, tomllib or pandas."""

from __future__ import annotations

import json

import pytest
from helpers import write_file

from reports import ReportError, load_results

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
        ({"summary.json": "[1, 2]"}, "every row must be a JSON object"),
        ({"summary.json": '[{"scenario": "s"}]'}, "lack the column(s) backend"),
        ({"summary.json": b"\xff\xfe\x00binary"}, "summary.json: not valid JSON"),
        ({"claims.json": "[1]"}, "claims.json: expected a JSON dict, got list"),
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
