"""A lazily imported plug-in entry, shared by the backend registry (``controllers.registry``)
and the QP solver registry (``controllers.solvers``): availability is probed with
``importlib.util.find_spec`` without importing anything heavy."""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass
from typing import Any

from controllers.errors import BackendUnavailable

__all__ = ["Entry"]


@dataclass(frozen=True)
class Entry:
    """A lazily imported plug-in (a backend here, a QP solver in ``controllers.solvers``).

    Attributes
    ----------
    name : str
        Registered name.
    entry_point : str
        ``"module:Class"`` imported on first use.
    requires : tuple of str
        Importable modules it needs.
    extra : str
        The ``pip install 'anchoring-study[<extra>]'`` extra that provides them.
    summary : str
        One line for ``python -m study list``.
    """

    name: str
    entry_point: str
    requires: tuple[str, ...] = ()
    extra: str = ""
    summary: str = ""

    def missing(self) -> list[str]:
        """Required modules that are not importable here."""
        return [m for m in self.requires if importlib.util.find_spec(m) is None]

    @property
    def available(self) -> bool:
        return not self.missing()

    @property
    def reason(self) -> str:
        """Why it is unavailable ('' when available)."""
        missing = self.missing()
        if not missing:
            return ""
        return f"needs {', '.join(missing)}: pip install 'anchoring-study[{self.extra}]'"

    def load(self, kind: str) -> Any:
        """Import and return the entry point's object; ``kind`` names it in the error."""
        if not self.available:
            raise BackendUnavailable(f"{kind} {self.name!r} {self.reason}")
        module, attr = self.entry_point.split(":")
        return getattr(importlib.import_module(module), attr)
