"""Results -> tables, figures, HTML and PDF. Reads stored results; runs no simulation.

``render_report(directory)`` rebuilds ``figures/``, ``tables/`` (CSV, ``name [unit]``
headers), ``report.html`` and (optionally) ``report.pdf`` from what ``python -m study
compare`` wrote (a sweep folder gets ``sweep_report.html`` and ``sweep_results.csv``). Any
results folder renders, old or new or partial: what a folder lacks is left out or said to
be absent, never assumed. Module map: :mod:`reports.results` (reading the folder),
:mod:`reports.columns` (labels, units, formats), :mod:`reports.claims` (claims.json as
written), :mod:`reports.tables`, :mod:`reports.figures` (per scenario) with
:mod:`reports.snapshots`, :mod:`reports.contact`, :mod:`reports.timing`,
:mod:`reports.horizon`, :mod:`reports.sweep`, :mod:`reports.render` (HTML, PDF) and
:mod:`reports.pdf` (WeasyPrint and its system libraries, checked before any work). This
package imports only ``common`` and itself.
"""

from reports.errors import ReportError
from reports.pdf import check_pdf
from reports.render import render_report
from reports.results import Results, load_results

__all__ = ["ReportError", "Results", "check_pdf", "load_results", "render_report"]
