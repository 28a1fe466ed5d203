"""One cheap registry of anchoring backends: lazy imports, availability probed without import.

``available_backends()`` lists every registered name with whether it can be built here and
why not; ``backend_class(name)`` imports and returns the class (its ``Options``, ``solvers``,
``capabilities`` describe it); ``make_backend(name, **options)`` builds one from its options.
An unknown name raises :class:`~controllers.errors.UnknownBackend` with a close-match
suggestion; a missing optional dependency raises
:class:`~controllers.errors.BackendUnavailable` naming the extra to install; an unknown option
raises :class:`~controllers.errors.ControllerError` listing the backend's options.

Adding a backend is one module (an :class:`~controllers.interface.AnchoringBackend` subclass
with its ``Options``) plus one :func:`register_backend` call.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
from dataclasses import dataclass
from typing import Any

from common.suggest import did_you_mean, unknown_choice
from controllers.errors import BackendUnavailable, ControllerError, UnknownBackend
from controllers.interface import AnchoringBackend

__all__ = [
    "BackendInfo",
    "Entry",
    "available_backends",
    "backend_class",
    "make_backend",
    "register_backend",
]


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


class BackendInfo(Entry):
    """A registry entry of an anchoring backend (fields of :class:`Entry`)."""


_REGISTRY: dict[str, BackendInfo] = {}


def register_backend(info: BackendInfo) -> None:
    """Add (or replace) a registry entry."""
    _REGISTRY[info.name] = info


def available_backends() -> dict[str, BackendInfo]:
    """Every registered backend by name (check ``.available`` and ``.reason``)."""
    return dict(sorted(_REGISTRY.items()))


def backend_class(name: str) -> type[AnchoringBackend]:
    """The class of backend ``name`` (imported on first use).

    Raises
    ------
    UnknownBackend
        No backend of that name (the message suggests a close match).
    BackendUnavailable
        A dependency is missing (the message names the extra to install).
    """
    info = _REGISTRY.get(name)
    if info is None:
        raise UnknownBackend(unknown_choice("backend", name, sorted(_REGISTRY)))
    return info.load("backend")


def make_backend(name: str, **options: Any) -> AnchoringBackend:
    """Build backend ``name`` from keyword ``options``, the fields of its ``Options``
    (e.g. ``solver="daqp"``, ``horizon=50``); an unknown key is a ControllerError."""
    cls = backend_class(name)
    fields = [f.name for f in dataclasses.fields(cls.Options)]
    for key in options:
        if key not in fields:
            raise ControllerError(
                f"{key} = {options[key]!r}: backend {name!r} has no option {key!r}"
                f"{did_you_mean(key, fields)} (options: {', '.join(fields) or 'none'})"
            )
    return cls(cls.Options(**options))


register_backend(
    BackendInfo(
        "decoupled",
        "controllers.anchoring.decoupled:DecoupledBackend",
        summary="input-decoupled anchoring, Prop. 1 (14)-(15)",
    )
)
register_backend(
    BackendInfo(
        "feedback_linearizing",
        "controllers.anchoring.feedback_linearizing:FeedbackLinearizingBackend",
        summary="classical pitch-first anchoring on the physical CoM, Prop. 3 (42)",
    )
)
register_backend(
    BackendInfo(
        "traction_qp",
        "controllers.anchoring.traction_qp:TractionQPBackend",
        requires=("daqp",),
        extra="qp",
        summary="traction-aware QP, Sec. III-B (27)-(29); solvers daqp, osqp, clarabel",
    )
)
register_backend(
    BackendInfo(
        "mpc",
        "controllers.anchoring.mpc:MPCBackend",
        requires=("daqp",),
        extra="qp",
        summary="batch MPC whole-body control, App. D (43)-(44); daqp, osqp, clarabel, cvxpy",
    )
)
