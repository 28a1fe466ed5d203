"""Every backend runs on either plant by a config key (<scenario>.plant = exact | mujoco)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from common.errors import ParameterError
from study.metrics import summary_row
from study.scenarios import get_scenario

pytest.importorskip("mujoco")


@pytest.mark.parametrize(
    ("scenario", "backend"),
    [
        ("monoped_leap", "decoupled"),
        ("monoped_leap", "feedback_linearizing"),
        ("monoped_leap", "traction_qp"),
        ("monoped_leap", "mpc"),
        ("biped_leap", "decoupled"),
        ("hopper_slip", "decoupled"),
    ],
)
def test_each_backend_runs_once_on_mujoco(scenario, backend):
    spec = get_scenario(scenario)
    cfg = replace(spec.default_config(), plant="mujoco", leg_mass=0.02)
    run = spec.run(cfg, backend)
    row = summary_row(run, 0.1, 0.05, 1e-3)
    assert row["status"] == "ok" and len(run.trajectory) > 0
    assert row["contact_model"] == "unilateral"


def test_the_oracle_replays_on_mujoco():
    spec = get_scenario("monoped_leap")
    run = spec.run_oracle(replace(spec.default_config(), plant="mujoco", leg_mass=0.03))
    assert run.backend == "oracle" and run.liftoff is not None


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"leg_mass": 0.05}, "leg_mass = 0.05 kg on plant = 'exact'; allowed: 0"),
        ({"plant": "mujoco", "leg_mass": 0.0}, "leg_mass = 0 kg is out of range"),
        ({"plant": "mujoco", "leg_mass": 0.1, "contact_model": "pinned"}, "'unilateral'"),
        ({"plant": "bullet"}, "plant"),
    ],
)
def test_bad_plant_settings_are_refused_before_any_work(changes, message):
    spec = get_scenario("monoped_leap")
    with pytest.raises(ParameterError, match=message):
        replace(spec.default_config(), **changes)
