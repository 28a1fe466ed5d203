"""Is a trial physically realizable? Its contact, effort and energy metrics, and the
conditions a success must meet beyond the task (unilateral Coulomb contact, actuator limits).

Columns (units; NaN where a column does not apply):

=============================  ==========================================================
contact_model                  ``unilateral`` (physical) or ``pinned`` (the paper's
                               idealization: sticking, bilateral toes; violations recorded)
min_normal_force               smallest normal force of the ground on a stance toe over every
                               state the integrator accepted, between control samples too
                               (``Trajectory.contact_extremes``) [N]
min_friction_margin            smallest mu f_z - |f_x| over the same states [N]; < 0: outside
                               the friction cone
max_friction_ratio             largest |f_x| / f_z over the stance samples with f_z > 0 [-]
cone_violations                located contact events: ``slip`` (unilateral) or
                               ``cone_violation`` and ``unilateral_violation`` (pinned); the
                               event log's count, between samples included
slip_events                    ``slip`` events (a unilateral toe left the friction cone)
peak_shank_force               largest |shank force| applied in stance [N]
peak_hip_torque                largest |hip torque| applied in stance [N m]
peak_power_w                   largest total positive mechanical power of the actuators,
                               sum_i max(tau_i qdot_i, 0), over the stance samples [W]
positive_work_j                stance integral of that power, per stance [J]
energy_j                       stance integral of sum_i |tau_i qdot_i| (no regeneration),
                               per stance [J]
saturated_steps                stance steps where the plant clipped a command to its
                               actuator limits (``tau != tau_commanded``)
controller_saturated_steps     stance steps where the backend saturated its own efforts
                               (its ``saturated`` diagnostic > 0)
=============================  ==========================================================

Efforts and joint rates are the logged control samples: efforts are held over a period
(ZOH) while the joint rates move, so power and work are left Riemann sums with an O(dt)
error. Effort columns are named from the leg kinematics' joint names: ``shank`` gives a
force, ``hip`` a torque, any other joint ``peak_<name>_effort``.

A trial that meets its task is a success only if it is also realizable
(:func:`realizability_failures`): no slip, no pull on the ground (min normal force >=
-eps m_b g, eps = :data:`plants.contact.CONTACT_TOLERANCE`), no cone or unilateral
violation (pinned toes record them instead of acting on them) and no command the plant had
to clip.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from plants.contact import CONTACT_TOLERANCE

if TYPE_CHECKING:
    from study.scenarios import ScenarioRun

__all__ = [
    "REALIZABLE_COLUMNS",
    "VIOLATION_EVENTS",
    "contact_metrics",
    "effort_metrics",
    "realizability_failures",
]

REALIZABLE_COLUMNS = [
    "contact_model", "min_normal_force", "min_friction_margin", "max_friction_ratio",
    "cone_violations", "slip_events", "peak_shank_force", "peak_hip_torque", "peak_power_w",
    "positive_work_j", "energy_j", "saturated_steps", "controller_saturated_steps",
]  # fmt: skip

#: Events that break contact physics (slip ends a unilateral trial; pinned toes record).
VIOLATION_EVENTS = ("slip", "cone_violation", "unilateral_violation")

#: Effort column by joint name (RP legs (20)): the shank carries a force, the hip a torque.
_EFFORT_NAMES = {"shank": "peak_shank_force", "hip": "peak_hip_torque"}


def _finite_min(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else math.nan


def contact_metrics(run: ScenarioRun) -> dict[str, Any]:
    """``contact_model``, the realized contact extremes, the sampled friction ratio and the
    located violation events (module docstring)."""
    tr = run.trajectory
    out: dict[str, Any] = {"contact_model": run.contact_model}
    names = [e.name for e in tr.events]
    out["cone_violations"] = sum(n in VIOLATION_EVENTS for n in names)
    out["slip_events"] = names.count("slip")
    ext = tr.contact_extremes
    if ext is not None:
        out["min_normal_force"] = _finite_min(np.asarray(ext.min_normal_force))
        out["min_friction_margin"] = _finite_min(np.asarray(ext.min_friction_margin))
    f = tr.toe_forces[tr.contact]  # (stance toe samples, 2)
    pos = f[:, 1] > 0 if f.size else np.zeros(0, dtype=bool)
    if pos.any():
        out["max_friction_ratio"] = float((np.abs(f[pos, 0]) / f[pos, 1]).max())
    return out


def effort_metrics(run: ScenarioRun) -> dict[str, Any]:
    """Peak efforts per joint kind, mechanical power, work and energy per stance, and the
    saturated steps (module docstring)."""
    tr = run.trajectory
    stance = tr.contact.any(axis=1)
    out: dict[str, Any] = {}
    if not stance.any():
        return out
    model = run.plant
    joints = model.actuator_joints  # index into theta of each actuator's joint
    names = [model.legs[q // 2].kinematics.joint_names[q % 2] for q in joints]
    tau = tr.tau[stance]
    for name in dict.fromkeys(names):
        cols = [i for i, n in enumerate(names) if n == name]
        out[_EFFORT_NAMES.get(name, f"peak_{name}_effort")] = float(np.abs(tau[:, cols]).max())
    power = tau * tr.theta_dot[stance][:, joints]  # (samples, m) [W]
    dt = float(np.median(np.diff(tr.t))) if len(tr.t) > 1 else 0.0
    stances = int(np.count_nonzero(np.diff(np.concatenate(([0], stance.astype(int)))) == 1))
    out["peak_power_w"] = float(np.clip(power, 0.0, None).sum(axis=1).max())
    out["positive_work_j"] = float(np.clip(power, 0.0, None).sum() * dt / stances)
    out["energy_j"] = float(np.abs(power).sum() * dt / stances)
    clipped = tr.saturated[stance].any(axis=1)
    out["saturated_steps"] = int(clipped.sum())
    own = tr.diagnostics.get("saturated")
    if own is not None:
        out["controller_saturated_steps"] = int(np.count_nonzero(np.nan_to_num(own[stance]) > 0))
    return out


def realizability_failures(run: ScenarioRun, row: dict[str, Any]) -> list[str]:
    """Why a trial that met its task would still not be realizable ([] if it is)."""
    reasons = []
    model = run.plant

    def count(key: str) -> int:
        v = row.get(key)
        return int(v) if isinstance(v, int | float) and math.isfinite(v) else 0

    pull = -CONTACT_TOLERANCE * model.mass * model.gravity
    if count("slip_events"):
        reasons.append(f"the toe slipped ({count('slip_events')} slip event(s))")
    other = count("cone_violations") - count("slip_events")
    if other > 0:
        reasons.append(f"{other} contact violation(s) of the pinned idealization")
    fz = row.get("min_normal_force")
    if fz is not None and math.isfinite(fz) and fz < pull:
        reasons.append(f"the toe pulled on the ground (normal force {fz:.3g} N < 0)")
    if count("saturated_steps"):
        reasons.append(
            f"efforts beyond the actuator limits in {count('saturated_steps')} step(s) "
            "(clipped by the plant)"
        )
    return reasons
