"""HTML (self-contained, figures embedded) and PDF (WeasyPrint, from the same HTML).

``report.html`` reads top-down: a table of contents, the headline panel (each backend's
best row per scenario, the paper's values beside it), the paper-vs-study claims, one
section per scenario (its tables, a CSV of all its rows, its figures), the figures across
scenarios, the pairings that did not run, downloads, provenance and the resolved config.
Next to it: ``figures/`` and ``tables/`` (CSV, headers ``name [unit]``).
"""

from __future__ import annotations

import base64
import json
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from common.files import write_atomic, write_atomic_with
from reports.errors import ReportError
from reports.figures import Figure, make_figures
from reports.html import REPORT, SWEEP
from reports.pdf import html_document
from reports.results import Results, load_results, read_json
from reports.tables import (
    bench_table,
    claims_table,
    headline,
    paper_beside,
    scenario_tables,
    skipped_table,
    timing_pass_tables,
    write_csvs,
)

__all__ = ["ReportError", "render_report"]

_MIME = {".png": "image/png", ".gif": "image/gif"}


def _figure(f: Figure) -> dict[str, str]:
    """The template's view of a figure: its HTML id, caption, media and embedded data."""
    parts = [p for p in ("fig", f.scenario, f.key, f.variant) if p]
    return {
        "id": re.sub(r"[^A-Za-z0-9_-]+", "-", "-".join(parts)),
        "caption": f.caption,
        "media": f.media,
        "mime": _MIME.get(f.path.suffix, "application/octet-stream"),
        "data": base64.b64encode(f.path.read_bytes()).decode("ascii"),
    }


def _run_line(results: Results) -> str:
    """When and from which commit the results were computed (provenance.json)."""
    p = results.provenance
    bits = [
        p.get("date", ""),
        f"commit {str(p.get('git_commit', ''))[:10]}" if p.get("git_commit") else "",
    ]
    return ", ".join(b for b in bits if b)


def _scenario(
    results: Results, name: str, figures: list[Figure], csv: Path, root: Path
) -> dict[str, Any]:
    entry = results.scenarios.get(name, {})
    tables = scenario_tables(results, name) + timing_pass_tables(results, name)
    return {
        "name": name,
        "summary": entry.get("summary", "") if isinstance(entry, dict) else "",
        "template": entry.get("template", "") if isinstance(entry, dict) else "",
        "headline": headline(results, name),
        "paper": paper_beside(results, name),
        "tables": tables,
        "csv": csv.relative_to(root).as_posix(),
        "figures": [_figure(f) for f in figures if f.scenario == name],
    }


def _toc(scenarios: list[dict[str, Any]], across: bool) -> list[dict[str, Any]]:
    """The table of contents: sections, and per scenario its tables and figures."""

    def item(id_: str, title: str, children: list[dict[str, Any]] | None = None):
        return {"id": id_, "title": title, "children": children or []}

    toc = [
        item("glance", "At a glance", [item(f"glance-{s['name']}", s["name"]) for s in scenarios]),
        item("claims", "Paper vs this study"),
    ]
    for s in scenarios:
        children = [item(f"{t.name}-title", t.title) for t in s["tables"]]
        children.append(item(f"figures-{s['name']}", "Figures"))
        toc.append(item(f"scenario-{s['name']}", s["name"], children))
    if across:
        toc.append(item("across", "Across scenarios"))
    toc += [
        item("skipped", "Skipped and failed pairings"),
        item("downloads", "Downloads"),
        item("provenance", "Provenance"),
        item("config", "Resolved configuration"),
    ]
    return toc


def _downloads(results: Results, csvs: dict[str, Path]) -> list[dict[str, str]]:
    """Links to the CSV tables written beside the report and to the raw result files."""
    root = results.directory
    out = [
        {"href": path.relative_to(root).as_posix(), "what": f"{name}, headers with units"}
        for name, path in csvs.items()
    ]
    for name, what in (
        ("summary.csv", "the study's own summary (units: study/metrics.py)"),
        ("claims.json", "the claims as the study wrote them"),
        ("config.toml", "the resolved configuration"),
        ("provenance.json", "machine, packages, commit"),
        ("bench.json", "benchmarks"),
        ("timing.json", "the timing pass"),
        ("cases.csv", "each case over its drawn starting conditions"),
    ):
        if (root / name).exists():
            out.append({"href": name, "what": what})
    return out


def render_report(directory: str | Path, pdf: bool = True, jobs: int = 1) -> dict[str, Path]:
    """Render ``figures/``, ``tables/``, ``report.html`` and (if ``pdf``) ``report.pdf`` in
    ``directory`` (a sweep folder gets ``sweep_report.html``, :func:`render_sweep_report`);
    the figures on up to ``jobs`` processes.

    Returns
    -------
    dict of str to Path
        ``html``, ``pdf`` (if rendered) and ``figures/<name>`` for every figure written.

    Raises
    ------
    ReportError
        If the directory holds no study results or the outputs cannot be written.
    """
    from jinja2 import Environment

    d = Path(directory)
    if (d / "results.sqlite").exists() and not (d / "summary.json").exists():
        return render_sweep_report(d, pdf)
    results: Results = load_results(d)
    with _rendering(d):
        figures = make_figures(results, d / "figures", jobs)
        csvs = write_csvs(results, d / "tables")
        scenarios = [
            _scenario(results, name, figures, csvs[name], d) for name in results.scenario_names()
        ]
        across = [_figure(f) for f in figures if f.scenario is None]
        html = (
            Environment(autoescape=True)
            .from_string(REPORT)
            .render(
                directory=str(d),
                run=_run_line(results),
                rows_ok=int((results.summary["status"] == "ok").sum()),
                rows_total=len(results.summary),
                planned=_planned(results.provenance),
                rows_skipped=int((results.summary["status"] != "ok").sum()),
                toc=_toc(scenarios, bool(across)),
                scenarios=scenarios,
                claims=claims_table(results),
                across=across,
                bench=bench_table(results),
                skipped=skipped_table(results),
                downloads=_downloads(results, csvs),
                provenance=json.dumps(results.provenance, indent=1),
                config=results.config_text,
            )
        )
    written = _write(html, d, "report", pdf)
    written.update((f"figures/{f.path.name}", f.path) for f in figures)
    return written


@contextmanager
def _rendering(directory: Path) -> Iterator[None]:
    """Figures and tables of stored results: a write failure, or data that passed the
    loaders' checks but cannot be drawn (a trajectory without a column a figure needs, a
    value of the wrong kind deep in a file), is one :class:`ReportError`."""
    try:
        yield
    except ReportError:
        raise
    except OSError as err:
        raise ReportError(
            f"cannot write figures or tables in {directory}: {err.strerror or err}"
        ) from None
    except (KeyError, ValueError, TypeError, IndexError, AttributeError) as err:
        reason = " ".join(f"{type(err).__name__}: {err}".split())
        raise ReportError(f"{directory}: these results cannot be rendered ({reason})") from None


def _planned(provenance: dict) -> int:
    """The trials the run planned (``provenance.json``), 0 if it does not say."""
    planned = provenance.get("planned_trials")
    return planned if isinstance(planned, int) and not isinstance(planned, bool) else 0


def _write(html: str, directory: Path, stem: str, pdf: bool) -> dict[str, Path]:
    """``<stem>.html`` and, if ``pdf``, ``<stem>.pdf`` rendered from it by WeasyPrint."""
    out = {"html": directory / f"{stem}.html"}
    try:
        write_atomic(out["html"], html)
        if pdf:
            out["pdf"] = directory / f"{stem}.pdf"
            document = html_document(html, str(directory))
            write_atomic_with(out["pdf"], lambda tmp: document.write_pdf(tmp))
    except OSError as err:
        raise ReportError(f"cannot write {stem} in {directory}: {err.strerror}") from None
    return out


def render_sweep_report(directory: Path, pdf: bool = True) -> dict[str, Path]:
    """``sweep_report.html`` (and ``.pdf``) of a sweep directory (``results.sqlite``), with
    ``sweep_results.csv`` (and ``.parquet`` when pyarrow is installed) beside it."""
    from jinja2 import Environment

    from reports.sweep import export, load_sweep_results, sweep_sections

    df = load_sweep_results(directory)
    if df.empty:
        raise ReportError(f"{directory}/results.sqlite holds no trials yet")
    definition_path = directory / "sweep.json"
    definition = definition_path.read_text() if definition_path.exists() else ""
    spec = read_json(definition_path, dict) if definition else {}
    claims_path = directory / "claims.json"
    claims = read_json(claims_path, list) if claims_path.exists() else None
    with _rendering(directory):
        sections = sweep_sections(df, directory / "figures", spec, claims)
        exported = export(df, directory, spec)
        html = (
            Environment(autoescape=True)
            .from_string(SWEEP)
            .render(
                scenario=", ".join(sorted(df["scenario"].unique())),
                n=len(df),
                planned=int(spec.get("trials", len(df))),
                errors=int((df["status"] != "ok").sum()),
                sections=[
                    {**vars(s), "figures": [_figure(f) for f in s.figures]} for s in sections
                ],
                downloads=[{"href": p.name} for p in exported],
                definition=definition,
            )
        )
    return _write(html, directory, "sweep_report", pdf)
