"""HTML (self-contained, figures embedded) and PDF (WeasyPrint, from the same HTML)."""

from __future__ import annotations

import base64
import json
from pathlib import Path

from reports.figures import make_figures
from reports.results import Results, load_results
from reports.tables import TABLES, claims_table, tables

__all__ = ["ReportError", "render_report"]


class ReportError(ValueError):
    """The results directory cannot be rendered (missing files, unwritable output)."""


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>anchoring-study report</title>
<style>
 body { font-family: sans-serif; margin: 1.5em; font-size: 11px; }
 h1 { font-size: 20px; } h2 { font-size: 15px; margin-top: 1.6em; }
 table { border-collapse: collapse; margin: 0.4em 0 1em; }
 th, td { border: 1px solid #bbb; padding: 2px 5px; text-align: right; }
 th { background: #eee; } td.text { text-align: left; }
 img { max-width: 100%; } figure { margin: 1em 0; page-break-inside: avoid; }
 pre { background: #f6f6f6; padding: 0.6em; font-size: 9px; white-space: pre-wrap; }
 .caption { color: #444; }
</style></head><body>
<h1>Anchoring strategies compared: De et al., IEEE Access 2022</h1>
<p>{{ rows_ok }} trials simulated, {{ rows_skipped }} pairings skipped or failed.
Generated from stored results in <code>{{ directory }}</code>.</p>

<h2>Paper vs this study</h2>
{{ claims | safe }}

{% for t in tables %}
<h2 id="{{ t.name }}">{{ t.title }}</h2>
<p class="caption">{{ t.caption }}</p>
{{ t.html | safe }}
{% endfor %}

<h2>Skipped and failed pairings</h2>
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

    Raises
    ------
    ReportError
        If the directory holds no study results or the outputs cannot be written.
    """
    from jinja2 import Environment

    d = Path(directory)
    try:
        results: Results = load_results(d)
    except FileNotFoundError as err:
        raise ReportError(str(err)) from None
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
    out = {"html": d / "report.html"}
    try:
        out["html"].write_text(html)
        if pdf:
            from weasyprint import HTML

            out["pdf"] = d / "report.pdf"
            HTML(string=html, base_url=str(d)).write_pdf(out["pdf"])
    except OSError as err:
        raise ReportError(f"cannot write the report in {d}: {err.strerror}") from None
    return out
