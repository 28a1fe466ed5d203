"""The one per-solver tolerance table of the solver tests (as osqp-python's conftest table).

Every number follows from the solver settings in ``controllers/tolerances.py`` (imported, not
copied), never from a run:

``accuracy`` (the pointwise traction QP, by returned status)
    daqp is an active-set method, exact for its final working set, primal_tol
    DAQP_PRIMAL_TOL; OSQP runs with eps_abs = eps_rel = OSQP_EPS and polishes; Clarabel with
    tol_gap_abs = tol_gap_rel = tol_feas = CLARABEL_TOL, and its "AlmostSolved" (our
    INACCURATE) meets only the reduced tolerances, which the adapter sets to
    CLARABEL_REDUCED_TOL (not Clarabel's looser defaults). A status not listed fails.
``plan_rtol`` (MPC plans, relative inf-norm of the planned forces against the daqp plan)
    daqp 1e-8 (exact active-set KKT solve: round-off cond(H) eps ~ 1e-13 and primal_tol
    1e-9 N on forces of ~1e2 N); osqp 1e-6 (eps 1e-9 with polishing; an unpolished ADMM
    iterate is cond(H) ~ 4e2 times its residual); clarabel 1e-4: an interior point with gap
    tol 1e-10 places x to ~sqrt(tol) = 1e-5 of the scale of the constrained quantities near a
    binding constraint, and with the effort rows that scale is the actuators' (the 150 N
    shank limit), up to ~5x the largest force of a limit-bound plan (~30 N on the hard
    instance), which the relative error is taken against (its worst case,
    sqrt(2 tol (1 + |J*|) / lambda_min(H)) with |J*| <= ~3e5 and lambda_min(H) >= 2 R = 0.01
    in cone coordinates, is 0.08 N, looser still); the cvxpy reference
    sqrt(CVXPY_REFERENCE_TOL) = 1e-6; riccati (the MPC fast path) 1e-8 like daqp: the
    KKT solve of its final working set, at daqp's primal tolerance.
``primal_atol``, ``primal_rtol`` (MPC friction rows, in force units [N])
    daqp: primal_tol; osqp: eps_abs + eps_rel |A x| with |A x| <= (1 + mu) |U| <= 2 |U|
    (mu <= 1 here), so primal_rtol = 2 eps_rel. None where no test needs it.
"""

from __future__ import annotations

import importlib.util
import math
from typing import NamedTuple

import pytest

from controllers import Status
from controllers.tolerances import (
    CLARABEL_REDUCED_TOL,
    CLARABEL_TOL,
    CVXPY_REFERENCE_TOL,
    DAQP_PRIMAL_TOL,
    OSQP_EPS,
)

__all__ = ["TOLERANCES", "SolverTolerance", "solver_params"]


class SolverTolerance(NamedTuple):
    """Tolerances of one solver (module docstring)."""

    accuracy: dict[Status, float]
    plan_rtol: float
    primal_atol: float | None = None
    primal_rtol: float | None = None

    def primal(self, scale: float) -> float:
        """Allowed violation of a friction row [N] for planned forces of size ``scale``."""
        assert self.primal_atol is not None and self.primal_rtol is not None
        return self.primal_atol + self.primal_rtol * scale


TOLERANCES: dict[str, SolverTolerance] = {
    "daqp": SolverTolerance({Status.OK: DAQP_PRIMAL_TOL}, 1e-8, DAQP_PRIMAL_TOL, 0.0),
    "osqp": SolverTolerance({Status.OK: OSQP_EPS}, 1e-6, OSQP_EPS, 2 * OSQP_EPS),
    "clarabel": SolverTolerance(
        {Status.OK: CLARABEL_TOL, Status.INACCURATE: CLARABEL_REDUCED_TOL}, 1e-4
    ),
    "cvxpy": SolverTolerance({}, math.sqrt(CVXPY_REFERENCE_TOL)),
    # the MPC fast path: an exact active-set KKT solve like daqp's, at daqp's primal tolerance
    "riccati": SolverTolerance({Status.OK: DAQP_PRIMAL_TOL}, 1e-8, DAQP_PRIMAL_TOL, 0.0),
}

#: The module each solver needs (the cvxpy reference needs cvxpy).
_MODULES = {
    "daqp": "daqp",
    "osqp": "osqp",
    "clarabel": "clarabel",
    "cvxpy": "cvxpy",
    "riccati": "numba",
}


def solver_params(names, ids=None):
    """``pytest.param`` per solver name, each skipped on its own when its package is missing
    (per-test skips, not a module skip). ``names`` may hold (solver, *values) tuples."""
    out = []
    for i, item in enumerate(names):
        solver = item if isinstance(item, str) else item[0]
        module = _MODULES[solver]
        missing = importlib.util.find_spec(module) is None
        mark = pytest.mark.skipif(missing, reason=f"{module} is not installed")
        values = (item,) if isinstance(item, str) else tuple(item)
        out.append(pytest.param(*values, marks=mark, id=None if ids is None else ids[i]))
    return out
