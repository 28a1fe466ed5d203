"""Results -> tables, figures, HTML and PDF. Reads stored results; runs no simulation.

``render_report(directory)`` rebuilds ``figures/``, ``report.html`` and (optionally)
``report.pdf`` from what ``python -m study compare`` wrote. This package imports neither
``plants`` nor ``controllers``.
"""

from reports.errors import ReportError
from reports.render import render_report
from reports.results import Results, load_results

__all__ = ["ReportError", "Results", "load_results", "render_report"]
