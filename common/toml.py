"""The one TOML reader and the one TOML value writer of the project.

:func:`read_toml` turns every way a file can be unreadable (missing, a directory, binary,
not UTF-8, too large, malformed) into one line naming the file and the cause; a UTF-8 byte
order mark is accepted. :func:`toml_value` writes a Python value so that ``tomllib`` reads
it back unchanged (control characters in strings are escaped).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from common.errors import ParameterError, StudyError

__all__ = ["MAX_TOML_BYTES", "read_toml", "toml_value"]

#: Largest TOML file read [bytes]: a config or sweep file is a few kB; this bounds memory for
#: a mistaken path such as ``/dev/zero``.
MAX_TOML_BYTES = 1 << 20


def read_toml(
    path: str | Path, label: str, error: type[StudyError] = ParameterError
) -> dict[str, Any]:
    """Parse the TOML file at ``path``; raise ``error`` with ``label`` (e.g. ``--config``)."""
    p = Path(path)
    where = f"{label} {p}"
    try:
        if p.is_dir():
            raise error(f"{where}: is a directory, not a TOML file")
        with p.open("rb") as fh:
            raw = fh.read(MAX_TOML_BYTES + 1)
    except FileNotFoundError:
        raise error(f"{where}: no such file") from None
    except OSError as err:
        raise error(f"{where}: cannot read it ({err.strerror})") from None
    if len(raw) > MAX_TOML_BYTES:
        raise error(f"{where}: larger than {MAX_TOML_BYTES} bytes; not a config file")
    if b"\x00" in raw:
        raise error(f"{where}: binary data, not a TOML file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"{where}: not UTF-8 text (byte {err.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{where}: malformed TOML: {err}") from None


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f"}
_ESCAPES["\r"] = "\\r"


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(v: Any) -> str:
    """``v`` (bool, int, float, str, or a list / tuple of them) as a TOML value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, tuple | list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return _string(str(v))
