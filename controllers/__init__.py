"""State -> torques: template controllers and anchoring backends behind one interface.

* :mod:`controllers.interface`: ``TemplateCommand``, ``ControlResult``, ``AnchoringBackend``.
* :mod:`controllers.registry`: ``available_backends()``, ``backend_class(name)``,
  ``make_backend(name, **options)``.
* :mod:`controllers.templates`: what the CoM should do (template controllers (30)-(36),
  the virtual CoM, template models).
* :mod:`controllers.anchoring`: how the body does it (the backends).
* :mod:`controllers.solvers`: one adapter per QP solver.
* :class:`~controllers.stack.ControlStack` joins a template controller and a backend into a
  ``plants.Controller``; it always works from the controller's own model.
"""

from controllers.errors import (
    BackendUnavailable,
    ControllerError,
    UnknownBackend,
    UnsupportedPairing,
)
from controllers.interface import (
    AnchoringBackend,
    AnchoringTask,
    Capabilities,
    ControlResult,
    ProblemSize,
    Status,
    Support,
    TemplateCommand,
    TemplateController,
    TemplateReference,
    TemplateState,
)
from controllers.registry import (
    available_backends,
    backend_class,
    make_backend,
    register_backend,
)
from controllers.stack import ControlStack
from controllers.templates.virtual_com import VirtualCoM, virtual_com

__all__ = [
    "AnchoringBackend",
    "AnchoringTask",
    "BackendUnavailable",
    "Capabilities",
    "ControlResult",
    "ControlStack",
    "ControllerError",
    "ProblemSize",
    "Status",
    "Support",
    "TemplateCommand",
    "TemplateController",
    "TemplateReference",
    "TemplateState",
    "UnknownBackend",
    "UnsupportedPairing",
    "VirtualCoM",
    "available_backends",
    "backend_class",
    "make_backend",
    "register_backend",
    "virtual_com",
]
