"""The PDF engine: WeasyPrint and the system libraries it loads, checked before any work.

WeasyPrint (>= 53) draws with Pango and loads these shared libraries when it is imported
(its ``text/ffi.py``): GObject, Pango, HarfBuzz (and its subset library), Fontconfig and
Pango-FT2. A missing one is an ``OSError`` at ``import weasyprint`` (after WeasyPrint
printed a paragraph on stdout); :func:`check_pdf` turns it, and a missing WeasyPrint, into
one :class:`ReportError` line naming what is missing and ``--no-pdf``.
"""

from __future__ import annotations

import contextlib
import io
import re
from typing import Any

from reports.errors import ReportError

__all__ = ["APT_PACKAGES", "SYSTEM_LIBRARIES", "check_pdf", "html_document"]

#: The libraries WeasyPrint loads (the first name it tries) -> their Debian / Ubuntu package.
SYSTEM_LIBRARIES = {
    "libgobject-2.0-0": "libglib2.0-0",
    "libpango-1.0-0": "libpango-1.0-0",
    "libharfbuzz-0": "libharfbuzz0b",
    "libharfbuzz-subset-0": "libharfbuzz-subset0",
    "libfontconfig-1": "libfontconfig1",
    "libpangoft2-1.0-0": "libpangoft2-1.0-0",
}
#: ``apt-get install`` arguments for all of them (Debian >= 11, Ubuntu >= 20.04).
APT_PACKAGES = " ".join(dict.fromkeys(SYSTEM_LIBRARIES.values()))
_NO_PDF = "or pass --no-pdf to write the HTML report only"


def _weasyprint() -> Any:
    """``import weasyprint``, its stdout banner on a failed library load swallowed."""
    with contextlib.redirect_stdout(io.StringIO()):
        import weasyprint
    return weasyprint


def check_pdf() -> None:
    """Raise :class:`ReportError` (one line) if WeasyPrint cannot be imported here: not
    installed, or a system library it loads is missing (named, with its package)."""
    try:
        _weasyprint()
    except ImportError as err:
        raise ReportError(
            f"the PDF report needs WeasyPrint ({err}): pip install 'anchoring-study[reports]', "
            f"{_NO_PDF}"
        ) from None
    except OSError as err:
        found = re.search(r"library '([^']+)'", str(err))
        library = found.group(1) if found else "a library WeasyPrint loads"
        package = SYSTEM_LIBRARIES.get(library)
        install = f"package {package}" if package else f"packages {APT_PACKAGES}"
        raise ReportError(
            f"the PDF report needs the system library {library}, missing here (Debian/Ubuntu "
            f"{install}: sudo apt-get install {APT_PACKAGES}); {_NO_PDF}"
        ) from None


def html_document(html: str, base_url: str) -> Any:
    """A ``weasyprint.HTML`` of ``html`` (:func:`check_pdf` first for a one-line error)."""
    check_pdf()
    return _weasyprint().HTML(string=html, base_url=base_url)
