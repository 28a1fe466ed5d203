"""Robustness sweeps: model mismatch, sensor noise, delay, friction, touchdown state.

The package is split by job: :mod:`~study.sweep.spec` (the sweep file, its trials and their
keys), :mod:`~study.sweep.perturb` (the true plant and the measurement model a trial
perturbs), :mod:`~study.sweep.factors` (each factor's nominal value and unit),
:mod:`~study.sweep.store` (the SQLite results store), :mod:`~study.sweep.execution`
(running trials on an executor) and :mod:`~study.sweep.verdict` (the model-reliance claim
judged from the stored trials, ``claims.json``).


A sweep file (``sweeps/example.toml``) names the scenario, the (backend, solver, variant)
cells, the seeds, and the swept keys as a grid or as seeded uniform samples::

    [sweep]
    scenario = "monoped_leap"
    backends = ["decoupled", "traction_qp:daqp", "mpc:daqp"]
    variants = ["improved"]
    seeds = [0]
    samples = 0                      # > 0: that many random draws from [sweep.random]

    [sweep.grid]
    "mismatch.mass" = [-0.3, 0.0, 0.3]

    [sweep.random]
    "noise.phi" = [0.0, 0.02]

    [base]                           # --set-style keys applied to every trial
    "monoped_leap.contact_model" = "unilateral"

Swept keys are any study-config key (``monoped_leap.touchdown_velocity``, vectors as lists;
random ranges per component) or one of :data:`SPECIAL_KEYS`: ``mismatch.mass`` /
``mismatch.inertia`` / ``mismatch.rest_length`` (relative error of the *true plant* against
the controller's model, 0.1 = +10 %), ``mismatch.hip_offset_x`` / ``_z`` [m] (absolute),
``mismatch.toe_x`` [m] (error of the toe position estimate the controller sees),
``noise.<px|pz|phi|vx|vz|phidot>`` (std of white Gaussian measurement noise, SI units,
seeded per trial), ``delay.steps`` (whole control periods of measurement delay) and
``env.friction`` (the true ground's friction coefficient, known to the controller).

Every trial is keyed by a hash of its fully resolved definition and stored in
``DIR/results.sqlite`` in its own transaction as soon as it finishes; a re-run skips stored
trials, so an interrupted sweep resumes without recomputing or corrupting anything. A trial
that raises is stored with status ``error`` and its message. Execution goes through a
``concurrent.futures`` executor: a local process pool, or a Dask cluster's executor
(``--dask local`` or ``--scheduler tcp://host:port``) - the same code path.
"""

from study.sweep.execution import (
    SweepEstimate,
    SweepOutcome,
    estimate_sweep,
    execute_trial,
    run_sweep,
)
from study.sweep.spec import SPECIAL_KEYS, SweepSpec, SweepTrial, load_sweep, plan_sweep
from study.sweep.store import StoreError, SweepStore

__all__ = [
    "SPECIAL_KEYS",
    "StoreError",
    "SweepEstimate",
    "SweepOutcome",
    "SweepSpec",
    "SweepStore",
    "SweepTrial",
    "estimate_sweep",
    "execute_trial",
    "load_sweep",
    "plan_sweep",
    "run_sweep",
]
