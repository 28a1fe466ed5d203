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
from typing import Any

from common.suggest import did_you_mean, unknown_choice
from controllers.errors import ControllerError, UnknownBackend
from controllers.interface import AnchoringBackend
from controllers.plugins import Entry

__all__ = [
    "BackendInfo",
    "available_backends",
    "backend_class",
    "make_backend",
    "register_backend",
]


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
        summary="traction-aware QP, Sec. III-B (27)-(29)",
    )
)
register_backend(
    BackendInfo(
        "mpc",
        "controllers.anchoring.mpc:MPCBackend",
        requires=("daqp",),
        extra="qp",
        summary="batch MPC whole-body control, App. D (43)-(44)",
    )
)
