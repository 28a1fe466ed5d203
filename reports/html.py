"""The report's HTML: one stylesheet and Jinja templates (the study report and the sweep
report). The PDF is WeasyPrint's print rendering of the same HTML: ``.screen`` items (the
animation) are hidden in print and ``.print`` items (its frame strip) on screen."""

from __future__ import annotations

__all__ = ["REPORT", "SWEEP"]

_STYLE = """
<style>
 @page { size: A4 landscape; margin: 1cm; }
 body { font-family: "DejaVu Sans", sans-serif; margin: 1.5em auto; max-width: 1500px;
        font-size: 14px; line-height: 1.4; color: #222; }
 h1 { font-size: 24px; } h2 { font-size: 19px; margin-top: 1.8em; border-bottom: 1px solid #ccc; }
 h3 { font-size: 16px; margin-top: 1.4em; } h4 { font-size: 14px; margin: 1em 0 0.3em; }
 table { border-collapse: collapse; margin: 0.3em 0 1em; font-size: 12px; }
 th, td { border: 1px solid #c8c8c8; padding: 3px 6px; vertical-align: top; }
 th { background: #eef1f5; font-weight: 600; text-align: center; }
 td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
 td.text { text-align: left; } td.lines { white-space: pre-line; }
 td.small { font-size: 11px; color: #444; } td.quote { font-style: italic; max-width: 26em; }
 td.bad { color: #b00020; font-weight: 600; } tr.start td { border-top: 2px solid #777; }
 td.verdict { font-weight: 600; white-space: nowrap; }
 td.v-reproduced { background: #c8ecc9; } td.v-partly { background: #fff1b8; }
 td.v-not-reproduced { background: #ffd5c2; } td.v-refuted { background: #f7a8a8; }
 td.v-not-testable-here { background: #e3e3e3; }
 .caption, figcaption { color: #444; font-size: 13px; }
 img { max-width: 100%; } figure { margin: 1em 0 1.6em; page-break-inside: avoid; }
 pre { background: #f6f6f6; padding: 0.6em; font-size: 12px; white-space: pre-wrap; }
 nav.toc { background: #f7f8fa; border: 1px solid #dde; padding: 0.4em 1.2em; }
 nav.toc > ul { margin: 0.2em 0; padding-left: 1.2em; } nav.toc li { margin: 0.15em 0; }
 nav.toc li ul { display: inline; padding: 0; margin-left: 0.6em; }
 nav.toc li li { display: inline; font-size: 12px; }
 nav.toc li li + li::before { content: " · "; color: #888; }
 .glance { display: flex; flex-wrap: wrap; gap: 0 2em; align-items: flex-start; }
 .print { display: none; }
 @media print {
  body { font-size: 10pt; margin: 0; max-width: none; }
  table { font-size: 8pt; } td.small { font-size: 7.5pt; } .caption, figcaption { font-size: 9pt; }
  h2.scenario, h2.appendix { page-break-before: always; }
  figure img { max-height: 16cm; max-width: 100%; width: auto; }
  table { page-break-inside: auto; } tr { page-break-inside: avoid; }
  .screen { display: none; } .print { display: block; }
  a { color: inherit; text-decoration: none; }
 }
</style>
"""

_MACROS = """
{% macro table(t) -%}
{% if t.rows %}
<table id="{{ t.name }}"><thead><tr>{% for h in t.headers %}<th>{{ h }}</th>{% endfor %}</tr>
</thead><tbody>
{% for row in t.rows %}<tr{% if loop.index0 in t.starts %} class="start"{% endif %}>
{%- for c in row %}<td class="{{ c.css }}">{{ c.text }}</td>{% endfor %}</tr>
{% endfor %}</tbody></table>
{% else %}<p class="caption">(no rows)</p>{% endif %}
{%- endmacro %}
{% macro figure(f) -%}
<figure id="{{ f.id }}" class="{{ f.media }}"><img src="data:{{ f.mime }};base64,{{ f.data }}"
 alt="{{ f.caption }}"><figcaption>{{ f.caption }}</figcaption></figure>
{%- endmacro %}
"""

#: The study report (``report.html``).
REPORT = (
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>anchoring-study report</title>"""
    + _STYLE
    + """</head><body>"""
    + _MACROS
    + """
<h1>Anchoring strategies compared: De et al., IEEE Access 2022</h1>
<p>{{ rows_ok }} trials simulated, {{ rows_skipped }} pairings skipped or failed.
{% if run %}Run {{ run }}.{% endif %}
Generated from the stored results in <code>{{ directory }}</code>.</p>
{% if planned and rows_total < planned %}<p><strong>Partial results: {{ rows_total }} of
{{ planned }} planned trials</strong> (the run was interrupted or could not write; run
compare again with --force to complete it).</p>{% endif %}

<nav class="toc"><strong>Contents</strong><ul>
{% for s in toc %}<li><a href="#{{ s.id }}">{{ s.title }}</a>
{% if s.children %}<ul>{% for c in s.children %}<li><a href="#{{ c.id }}">{{ c.title }}</a></li>
{% endfor %}</ul>{% endif %}</li>
{% endfor %}</ul></nav>

<h2 id="glance" class="first">At a glance</h2>
<p class="caption">Per scenario, each backend's best row: accuracy, contact feasibility,
efforts and time per step (per re-plan for a horizon backend); units in the headers. The
paper's values are beside them where claims.json states them.</p>
{% for s in scenarios %}
<h3 id="glance-{{ s.name }}">{{ s.name }}</h3>
{% if s.summary %}<p class="caption">{{ s.summary }}</p>{% endif %}
<div class="glance"><div>{% if s.headline %}{{ table(s.headline) }}
<p class="caption">{{ s.headline.caption }}</p>{% else %}<p>No trial of this scenario
simulated.</p>{% endif %}</div>
{% if s.paper %}<div><h4>{{ s.paper.title }}</h4>{{ table(s.paper) }}</div>{% endif %}</div>
{% endfor %}

<h2 id="claims">{{ claims.title }}</h2>
<p class="caption">{{ claims.caption }}</p>
{{ table(claims) }}

{% for s in scenarios %}
<h2 id="scenario-{{ s.name }}" class="scenario">{{ s.name }}</h2>
{% if s.summary %}<p>{{ s.summary }}
{%- if s.template %} (template {{ s.template }}){% endif %}.</p>{% endif %}
<p>Full table: <a href="{{ s.csv }}">{{ s.csv }}</a> (every row, stored units in the headers).</p>
{% for t in s.tables %}
<h4 id="{{ t.name }}-title">{{ t.title }}</h4>
<p class="caption">{{ t.caption }}</p>
{{ table(t) }}
{% endfor %}
<h3 id="figures-{{ s.name }}">Figures: {{ s.name }}</h3>
{% for f in s.figures %}{{ figure(f) }}
{% endfor %}
{% endfor %}

{% if across %}
<h2 id="across" class="scenario">Across scenarios</h2>
{% for f in across %}{{ figure(f) }}
{% endfor %}
{% if bench %}<h3 id="bench">{{ bench.title }}</h3><p class="caption">{{ bench.caption }}</p>
{{ table(bench) }}{% endif %}
{% endif %}

<h2 id="skipped">{{ skipped.title }}</h2>
<p class="caption">{{ skipped.caption }}</p>
{{ table(skipped) }}

<h2 id="downloads">Downloads</h2>
<ul>{% for d in downloads %}<li><a href="{{ d.href }}">{{ d.href }}</a>: {{ d.what }}</li>
{% endfor %}</ul>

<h2 id="provenance" class="appendix">Provenance</h2>
<pre>{{ provenance }}</pre>
<h2 id="config">Resolved configuration</h2>
<pre>{{ config }}</pre>
</body></html>
"""
)

#: The sweep report (``sweep_report.html``).
SWEEP = (
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>anchoring-study sweep</title>"""
    + _STYLE
    + """</head><body>"""
    + _MACROS
    + """
<h1>Robustness sweep: {{ scenario }}</h1>
<p>{{ n }} of {{ planned }} planned trials stored ({{ errors }} with status error)
{%- if n < planned %}: a partial sweep; run the same command again to finish it{% endif %}.</p>
<p>All trials: {% for d in downloads %}<a href="{{ d.href }}">{{ d.href }}</a>
{%- if not loop.last %}, {% endif %}{% endfor %} (units in the column names).</p>
{% for s in sections %}<h{{ s.level }}{% if loop.first %} class="first"{% endif %}>
{{- s.title }}</h{{ s.level }}>
{% if s.caption %}<p class="caption">{{ s.caption }}</p>{% endif %}
{% for t in s.tables %}{% if t.title != s.title %}<h4>{{ t.title }}</h4>
<p class="caption">{{ t.caption }}</p>{% endif %}{{ table(t) }}
{% endfor %}{% for f in s.figures %}{{ figure(f) }}
{% endfor %}{% endfor %}
<h2>Sweep definition</h2>
<pre>{{ definition }}</pre>
</body></html>
"""
)
