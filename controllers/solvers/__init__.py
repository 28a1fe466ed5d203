"""QP solvers behind one small interface: one adapter module per solver, one registry.

* :mod:`controllers.solvers.base`: :class:`QPSolver` (setup once, update in place, solve
  warm) and its :class:`QPSolution`.
* :mod:`controllers.solvers.daqp_`, :mod:`~controllers.solvers.osqp_`,
  :mod:`~controllers.solvers.clarabel_`: the adapters, each mapping its solver's own status
  codes onto :class:`~controllers.interface.Status`.

``make_solver(name, **settings)`` builds one (lazy import); an unknown name is
:class:`~controllers.errors.UnknownBackend` with a close match, a solver that is not
installed :class:`~controllers.errors.BackendUnavailable` naming the extra. Adding a solver
is one adapter module plus one :data:`SOLVERS` entry.
"""

from __future__ import annotations

from typing import Any

from common.suggest import unknown_choice
from controllers.errors import UnknownBackend
from controllers.registry import Entry
from controllers.solvers.base import QPSolution, QPSolver

__all__ = [
    "SOLVERS",
    "QPSolution",
    "QPSolver",
    "SolverInfo",
    "available_solvers",
    "make_solver",
    "solver_class",
]


class SolverInfo(Entry):
    """A registry entry of a QP solver adapter (fields of :class:`~controllers.registry.Entry`)."""


#: Solver name -> its entry.
SOLVERS: dict[str, SolverInfo] = {
    info.name: info
    for info in (
        SolverInfo(
            "daqp",
            "controllers.solvers.daqp_:DaqpSolver",
            ("daqp",),
            "qp",
            "dual active set, dense; the fast default",
        ),
        SolverInfo("osqp", "controllers.solvers.osqp_:OsqpSolver", ("osqp",), "qp", "ADMM, sparse"),
        SolverInfo(
            "clarabel",
            "controllers.solvers.clarabel_:ClarabelSolver",
            ("clarabel",),
            "qp",
            "interior point, sparse",
        ),
    )
}


def available_solvers() -> dict[str, SolverInfo]:
    """Every registered solver by name (check ``.available`` and ``.reason``)."""
    return dict(SOLVERS)


def solver_class(name: str) -> type[QPSolver]:
    """The adapter class of solver ``name``; raises UnknownBackend or BackendUnavailable."""
    info = SOLVERS.get(name)
    if info is None:
        raise UnknownBackend(unknown_choice("solver", name, SOLVERS))
    return info.load("solver")


def make_solver(name: str, **settings: Any) -> QPSolver:
    """Build solver ``name`` with its constructor ``settings`` (e.g. ``max_iter``)."""
    return solver_class(name)(**settings)
