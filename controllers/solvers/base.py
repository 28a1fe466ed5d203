"""The one small interface of the persistent QP solvers, and the helpers its adapters share.

Problem form (OSQP's): minimize 1/2 x^T H x + f^T x subject to l <= A x <= u, with
l_i = u_i for equality rows and +-inf for absent bounds. A solver is set up once for a fixed
size and sparsity pattern, then :meth:`QPSolver.update` writes new values in place and
:meth:`QPSolver.solve` solves warm. Each adapter maps its solver's own status codes onto
:class:`~controllers.interface.Status`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, NamedTuple

import numpy as np
import scipy.sparse as sp

from controllers.interface import Status

__all__ = ["QPSolution", "QPSolver", "csc_with_pattern", "finite", "upper_triangle"]


class QPSolution(NamedTuple):
    """Result of one solve.

    Attributes
    ----------
    x : ndarray
        Primal solution (NaN-free only when ``status`` is OK or INACCURATE).
    status : Status
        Outcome in our vocabulary.
    iterations : int
        Solver iterations.
    solve_time_s : float
        Time of the solve call [s] (updates excluded).
    """

    x: np.ndarray
    status: Status
    iterations: int
    solve_time_s: float


class QPSolver(ABC):
    """A persistent QP solver for problems of one size and sparsity pattern.

    Constructors take the solver's settings as keywords with strict defaults
    (:mod:`controllers.tolerances`); every adapter accepts ``max_iter``.
    """

    name: ClassVar[str]

    @abstractmethod
    def setup(
        self,
        H: np.ndarray,
        f: np.ndarray,
        A: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        pattern: np.ndarray | None = None,
    ) -> None:
        """Allocate the solver. ``pattern`` (bool, like A) marks entries that may ever be
        nonzero; by default the nonzeros of ``A``. H keeps its initial pattern."""

    @abstractmethod
    def update(
        self,
        H: np.ndarray | None = None,
        f: np.ndarray | None = None,
        A: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
    ) -> None:
        """Write new values (same size and pattern)."""

    @abstractmethod
    def solve(self) -> QPSolution:
        """Solve the current problem (warm-started from the previous solution)."""


def finite(v: np.ndarray) -> bool:
    """Every entry of ``v`` is finite."""
    return bool(np.all(np.isfinite(v)))


def csc_with_pattern(values: np.ndarray, mask: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """CSC matrix of the ``mask`` entries of ``values`` (explicit zeros kept) and, for
    updates, the flat indices into ``values`` of its ``data`` in CSC order."""
    cols, rows = np.nonzero(mask.T)  # column-major: sorted by column, then row
    indptr = np.concatenate(([0], np.cumsum(np.bincount(cols, minlength=mask.shape[1]))))
    data = np.asarray(values, dtype=float)[rows, cols]
    mat = sp.csc_matrix((data, rows, indptr), shape=mask.shape)
    return mat, np.ravel_multi_index((rows, cols), mask.shape)


def upper_triangle(H: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """The upper triangle of ``H`` (its nonzeros and the whole diagonal) as CSC, with the
    flat indices for updates (:func:`csc_with_pattern`)."""
    H = np.asarray(H, dtype=float)
    mask = np.triu(H != 0) | np.eye(H.shape[0], dtype=bool)
    return csc_with_pattern(np.triu(H), mask)
