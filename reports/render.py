"""HTML (self-contained, figures embedded) and PDF (WeasyPrint, from the same HTML)."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import pandas as pd

from common.files import write_atomic, write_atomic_with
from reports.errors import ReportError
from reports.figures import make_figures
from reports.results import Results, load_results, read_json
from reports.tables import TABLES, claims_table, tables

__all__ = ["ReportError", "render_report"]


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>anchoring-study report</title>
<style>
 @page { size: A4 landscape; margin: 1cm; }
 body { font-family: sans-serif; margin: 1.5em; font-size: 11px; }
 h1 { font-size: 20px; } h2 { font-size: 15px; margin-top: 1.6em; }
 table { border-collapse: collapse; margin: 0.4em 0 1em; font-size: 8px; }
 th, td { border: 1px solid #bbb; padding: 1px 3px; text-align: right; }
 th { background: #eee; } td.text { text-align: left; }
 img { max-width: 100%; } figure { margin: 1em 0; page-break-inside: avoid; }
 pre { background: #f6f6f6; padding: 0.6em; font-size: 9px; white-space: pre-wrap; }
 .caption { color: #444; }
</style></head><body>
<h1>Anchoring strategies compared: De et al., IEEE Access 2022</h1>
<p>{{ rows_ok }} trials simulated, {{ rows_skipped }} pairings skipped or failed.
Generated from stored results in <code>{{ directory }}</code>.</p>
{% if planned and rows_total < planned %}<p><strong>Partial results: {{ rows_total }} of
{{ planned }} planned trials</strong> (the run was interrupted or could not write; run
compare again with --force to complete it).</p>{% endif %}

<h2>Paper vs this study</h2>
{{ claims | safe }}

{% for t in tables %}
<h2 id="{{ t.name }}">{{ t.title }}</h2>
<p class="caption">{{ t.caption }}</p>
{{ t.html | safe }}
{% endfor %}

<h2>Skipped and failed pairings</h2>
<p class="caption">Status: skipped (unsupported pairing), failed (refused, a controller or
plant error, or no control step), error (an unexpected exception, with its type).</p>
{{ skipped | safe }}

<h2>Figures</h2>
{% for f in figures %}
<figure><img src="data:image/png;base64,{{ f.data }}" alt="{{ f.caption }}">
<figcaption class="caption">{{ f.caption }}</figcaption></figure>
{% endfor %}

<h2>Provenance</h2>
<pre>{{ provenance }}</pre>
<h2>Resolved configuration</h2>
<pre>{{ config }}</pre>
</body></html>
"""


def _html_table(df) -> str:
    return df.to_html(index=False, border=0, escape=True, na_rep="")


def render_report(directory: str | Path, pdf: bool = True) -> dict[str, Path]:
    """Render ``figures/``, ``report.html`` and (if ``pdf``) ``report.pdf`` in ``directory``.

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
    try:
        figures = make_figures(results, d / "figures")
    except OSError as err:
        raise ReportError(f"cannot write figures in {d}: {err.strerror}") from None
    tabs = tables(results)
    env = Environment(autoescape=True)
    html = env.from_string(_TEMPLATE).render(
        directory=str(d),
        rows_ok=int((results.summary["status"] == "ok").sum()),
        rows_skipped=int((results.summary["status"] != "ok").sum()),
        rows_total=len(results.summary),
        planned=_planned(results.provenance),
        claims=_html_table(claims_table(results)),
        tables=[
            {"name": name, "title": title, "caption": caption, "html": _html_table(tabs[name])}
            for name, (title, _cols, caption) in TABLES.items()
        ],
        skipped=_html_table(tabs["skipped"]),
        figures=[
            {"caption": caption, "data": base64.b64encode(path.read_bytes()).decode("ascii")}
            for caption, path in figures
        ],
        provenance=json.dumps(results.provenance, indent=1),
        config=results.config_text,
    )
    written = _write(html, d, "report", pdf)
    written.update((f"figures/{path.name}", path) for _caption, path in figures)
    return written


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
            from weasyprint import HTML

            out["pdf"] = directory / f"{stem}.pdf"
            document = HTML(string=html, base_url=str(directory))
            write_atomic_with(out["pdf"], lambda tmp: document.write_pdf(tmp))
    except OSError as err:
        raise ReportError(f"cannot write {stem} in {directory}: {err.strerror}") from None
    return out


_SWEEP_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>anchoring-study sweep</title>
<style>
 @page { size: A4 landscape; margin: 1cm; }
 body { font-family: sans-serif; margin: 1.5em; font-size: 11px; }
 table { border-collapse: collapse; margin: 0.4em 0 1em; font-size: 8px; }
 th, td { border: 1px solid #bbb; padding: 2px 5px; } th { background: #eee; }
 img { max-width: 100%; } pre { background: #f6f6f6; padding: 0.6em; white-space: pre-wrap; }
</style></head><body>
<h1>Robustness sweep: {{ scenario }}</h1>
<p>{{ n }} of {{ planned }} planned trials stored ({{ errors }} with status error)
{%- if n < planned %}: a partial sweep; run the same command again to finish it{% endif %}.</p>
<h2>Success rate per cell</h2>
<p>With the solves of all its trials that were inaccurate or fell back (the solver's
fallback applied instead of its solution).</p>
{{ rates | safe }}
<h2>Failure reasons</h2>
{{ reasons | safe }}
<h2>Figures</h2>
{% for f in figures %}
<figure><img src="data:image/png;base64,{{ f.data }}" alt="{{ f.caption }}">
<figcaption>{{ f.caption }}</figcaption></figure>
{% endfor %}
<h2>Sweep definition</h2>
<pre>{{ definition }}</pre>
</body></html>
"""


#: Solver status counts summed per cell in the sweep report (column -> heading).
_DEGRADED = {"solves_inaccurate": "inaccurate solves", "fallbacks": "fallbacks"}


def render_sweep_report(directory: Path, pdf: bool = True) -> dict[str, Path]:
    """``sweep_report.html`` (and ``.pdf``) of a sweep directory (``results.sqlite``)."""
    from jinja2 import Environment

    from reports.sweep import load_sweep_results, sweep_figures

    df = load_sweep_results(directory)
    if df.empty:
        raise ReportError(f"{directory}/results.sqlite holds no trials yet")
    try:
        figures = sweep_figures(df, directory / "figures")
    except OSError as err:
        raise ReportError(f"cannot write figures in {directory}: {err.strerror}") from None
    cell = df["backend"] + df["solver"].map(lambda s: f"/{s}" if s else "")
    rates = (
        df.assign(cell=cell, success=df["success"].fillna(False).astype(bool))
        .groupby("cell")["success"]
        .agg(["count", "sum", "mean"])
        .rename(columns={"count": "trials", "sum": "successes", "mean": "success rate"})
    )
    counts = df[list(_DEGRADED)].apply(pd.to_numeric, errors="coerce").assign(cell=cell)
    degraded = counts.groupby("cell").sum(min_count=1)
    rates = rates.join(degraded).rename(columns=_DEGRADED).reset_index()
    reasons = (
        df[~df["success"].fillna(False).astype(bool)]
        .assign(cell=cell, reason=df["failure_reason"].fillna("").str.split(";").str[0])
        .groupby(["cell", "reason"])
        .size()
        .rename("trials")
        .reset_index()
    )
    definition_path = directory / "sweep.json"
    stored = read_json(definition_path, dict) if definition_path.exists() else {}
    definition = json.dumps(stored, indent=1) if stored else ""
    planned = stored.get("trials", len(df))
    if isinstance(planned, bool) or not isinstance(planned, int):
        raise ReportError(f"{definition_path}: trials = {planned!r}; expected a count")
    html = (
        Environment(autoescape=True)
        .from_string(_SWEEP_TEMPLATE)
        .render(
            scenario=str(df["scenario"].iloc[0]),
            n=len(df),
            planned=int(planned),
            errors=int((df["status"] != "ok").sum()),
            rates=_html_table(rates),
            reasons=_html_table(reasons),
            figures=[
                {"caption": c, "data": base64.b64encode(p.read_bytes()).decode("ascii")}
                for c, p in figures
            ],
            definition=definition,
        )
    )
    return _write(html, directory, "sweep_report", pdf)
