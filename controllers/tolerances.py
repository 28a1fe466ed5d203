"""Named numerical tolerances of the controller layer, each with its reason.

Strict by default: a solver's stopping tolerance is set far below the force
errors that would change a trial (newtons), and every check compares against a named value
here, never an inline literal. The |c_phi|^2 threshold of (14) is the plant's
(``plants.model.C_PHI_MIN_SQ``): the same condition raises the same error in both layers.
"""

from __future__ import annotations

__all__ = [
    "ACTIVE_ROW_ATOL",
    "BASIS_RANK_RTOL",
    "CLARABEL_REDUCED_TOL",
    "CLARABEL_TOL",
    "CVXPY_REFERENCE_STATIC_REGS",
    "CVXPY_REFERENCE_TOL",
    "DAQP_PRIMAL_TOL",
    "FRICTION_MARGIN",
    "MAX_FRICTION_MARGIN",
    "OSQP_EPS",
    "PASSIVE_EFFORT_RTOL",
    "PERIOD_MULTIPLE_RTOL",
    "PROP3_MIN_RTOL",
    "REMAP_ATOL",
    "REPLAN_DUE_RTOL",
    "SATURATION_BACKOFF",
]

# ----------------------------------------------------------------------------- anchoring
#: A generalized force on an unactuated joint counts as zero below this, relative to
#: 1 + the largest joint force [-]: the pointwise laws produce exact zeros there up to the
#: round-off of a 2 x 2 solve (~1e-15 relative), so 1e-8 refuses only a real violation of
#: Prop. 1's realizability.
PASSIVE_EFFORT_RTOL = 1e-8

#: Singular values of the reachable, pitch-neutral toe-force map below this, relative to the
#: largest (or 1), span no template direction (rank cut of Prop. 2's basis) [-].
BASIS_RANK_RTOL = 1e-9

#: Prop. 3 fails at this configuration when |B^T A_theta^dagger c_phi|^2 is below this
#: times max(1, |c_phi|^2) [-]: (42) would divide by round-off.
PROP3_MIN_RTOL = 1e-12

#: The pointwise laws saturate to (1 - SATURATION_BACKOFF) times their model's actuator
#: region [-]: the plant evaluates the same region (its torque-speed line from its own joint
#: speeds) with round-off of ~1e-16 relative, so a command saturated on the controller's
#: boundary would otherwise be clipped by the plant by an ulp; 1e-9 is far above that and
#: far below any physical effort difference.
SATURATION_BACKOFF = 1e-9

#: A friction or effort row of the traction QP or the MPC counts as active within this of
#: its bound [N or N m] (diagnostics ``active_friction_rows``, ``active_limit_rows`` only;
#: 100x the solvers' primal tolerances).
ACTIVE_ROW_ATOL = 1e-7

#: The MPC re-plans when the time since the last plan reaches the re-plan period up to this
#: relative slack [-]: the loop's clock accumulates one rounding per step (~1e-16 relative).
REPLAN_DUE_RTOL = 1e-9

#: The MPC re-maps a planned toe force when, through the current geometry, it leaves the
#: friction cone or the effort bounds by more than this [N or N m]: a plan meets its rows to
#: the solver's primal tolerance (<= 1e-9 relative, <= ~1e-6 absolute on these ~1e2 N forces),
#: which is round-off, not a geometry change; anything physical is far larger (the contact
#: tolerance is ~3e-4 N on the 3 kg monoped).
REMAP_ATOL = 1e-5

#: The MPC's re-plan period must be a multiple of the control period up to this relative
#: error [-] (decimal periods such as 0.01 / 0.001 are not exact in binary).
PERIOD_MULTIPLE_RTOL = 1e-9

# ----------------------------------------------------------------------------- contact
#: Default relative friction margin of the traction QP and the MPC [-]: they plan with
#: mu_c = (1 - margin) mu. Why: the plant holds the efforts over a control period (ZOH), and
#: under a held effort the toe force turns with the leg (f = -A_theta^{-T} B tau): on the
#: monoped leaps (shank ~2 m/s on 0.3 m, hip and pitch ~10 rad/s) by up to 0.012 rad per
#: 1 ms period (|f_x| / f_z changes by up to 0.018), measured on the traction QP's and the
#: MPC's closed loops. A force planned on the boundary of the cone of half-angle atan(mu)
#: then leaves it, and the simulator's contact tolerance (1e-5) rightly does not absorb it.
#: The margin narrows the cone by ~margin mu / (1 + mu^2) rad (0.025 rad at mu = 1), twice
#: that turn at 1 kHz, and stays below the uncertainty of a real mu (a few per cent).
FRICTION_MARGIN = 0.05

#: Largest friction margin accepted [-]: mu_c = 0.1 mu still spans a cone (the MPC's cone
#: coordinates need mu_c > 0); a larger margin discards the friction the robot has.
MAX_FRICTION_MARGIN = 0.9

# ----------------------------------------------------------------------------- QP solvers
#: OSQP eps_abs = eps_rel [-]: its default 1e-3 gives newton-sized force errors here
#: (measured on the traction QP); with polishing the active-set solution is exact anyway.
OSQP_EPS = 1e-9

#: Clarabel tol_gap_abs = tol_gap_rel = tol_feas [-] (its default 1e-8 leaves ~1e-4 N).
CLARABEL_TOL = 1e-10

#: Clarabel's "almost solved" (our INACCURATE) is judged at these reduced tolerances [-]; its
#: defaults (1e-4 feasibility, 5e-5 gap) would accept newton-sized force errors.
CLARABEL_REDUCED_TOL = 1e-6

#: daqp primal feasibility tolerance [N] (an exact active-set method otherwise). The MPC's
#: bound-constrained path uses it too: "the unconstrained minimizer satisfies the bounds
#: w >= lower - tol" makes it the QP's optimum (KKT with no active bound).
DAQP_PRIMAL_TOL = 1e-9

#: Gap and feasibility tolerance of the MPC's cvxpy (Clarabel) reference [-]: a reference
#: must be stricter than every solver it checks; plans agree to ~sqrt(tol) = 1e-6.
CVXPY_REFERENCE_TOL = 1e-12

#: Clarabel's KKT static regularization in the cvxpy reference [-] (default 1e-8), tried in
#: this order until a solve ends "optimal" (not "almost solved") at CVXPY_REFERENCE_TOL: low
#: regularization reaches the strict tolerance on most test instances (1e-8 leaves the hard
#: instance at ~5e-6 of the exact plan), but stalls on some with the effort rows, where the
#: next value reaches it.
CVXPY_REFERENCE_STATIC_REGS = (1e-10, 1e-9, 1e-8)
