"""One cheap registry of anchoring backends: lazy imports, availability probed without import.

``available_backends()`` lists every registered name with whether it can be built here and
why not; ``make_backend(name, **options)`` builds one. An unknown name raises
:class:`~controllers.errors.UnknownBackend` with a close-match suggestion; a missing optional
dependency raises :class:`~controllers.errors.BackendUnavailable` naming the extra to install.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
from dataclasses import dataclass

from controllers.errors import BackendUnavailable, UnknownBackend
from controllers.interface import AnchoringBackend

__all__ = ["BackendInfo", "available_backends", "make_backend", "register_backend"]


@dataclass(frozen=True)
class BackendInfo:
    """A registry entry.

    Attributes
    ----------
    name : str
        Registered name.
    entry_point : str
        ``"module:Class"`` imported on first use.
    requires : tuple of str
        Importable modules the backend needs (any one of ``any_of`` groups separately).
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


_REGISTRY: dict[str, BackendInfo] = {}


def register_backend(info: BackendInfo) -> None:
    """Add (or replace) a registry entry."""
    _REGISTRY[info.name] = info


def _lookup(name: str) -> BackendInfo:
    try:
        return _REGISTRY[name]
    except KeyError:
        close = difflib.get_close_matches(str(name), list(_REGISTRY), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownBackend(
            f"unknown backend {name!r}{hint} (registered: {', '.join(sorted(_REGISTRY))})"
        ) from None


def available_backends() -> dict[str, BackendInfo]:
    """Every registered backend by name (check ``.available`` and ``.reason``)."""
    return dict(sorted(_REGISTRY.items()))


def make_backend(name: str, **options) -> AnchoringBackend:
    """Build backend ``name`` with keyword ``options`` (e.g. ``solver="daqp"``, ``kp=20``)."""
    info = _lookup(name)
    if not info.available:
        raise BackendUnavailable(f"backend {name!r} {info.reason}")
    module, cls = info.entry_point.split(":")
    return getattr(importlib.import_module(module), cls)(**options)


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
