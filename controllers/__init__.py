"""State -> torques: template controllers and anchoring backends behind one interface.

* :mod:`controllers.interface`: ``TemplateCommand``, ``ControlResult``, ``AnchoringBackend``.
* :mod:`controllers.registry`: ``available_backends()``, ``make_backend(name, **options)``.
* Template controllers: :class:`~controllers.leap.CFALeap` (30)-(34),
  :class:`~controllers.waitpush.WaitPush` (35)-(36), :class:`~controllers.servo.FAServo`,
  :class:`~controllers.servo.PassiveTemplate`.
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
    Capabilities,
    ControlResult,
    ProblemSize,
    Status,
    Support,
    TemplateCommand,
    TemplateReference,
)
from controllers.registry import available_backends, make_backend, register_backend
from controllers.stack import ControlStack, TemplateController
from controllers.virtual_com import VirtualCoM, virtual_com

__all__ = [
    "AnchoringBackend",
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
    "UnknownBackend",
    "UnsupportedPairing",
    "VirtualCoM",
    "available_backends",
    "make_backend",
    "register_backend",
    "virtual_com",
]
