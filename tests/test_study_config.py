"""The study config built through its owners: sections, types, validation, TOML round trip."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from controllers import available_backends
from controllers.anchoring.mpc import MPCBackend
from study.config import ConfigError, StudyConfig, apply_overrides, known_key, load_config, to_toml
from study.scenarios import SCENARIOS


def test_one_section_per_scenario_and_backend_with_the_owners_defaults():
    config = StudyConfig()
    names = ["study", *SCENARIOS] + [n for n, i in available_backends().items() if i.available]
    assert list(config.sections) == names
    for name, spec in SCENARIOS.items():
        assert config.section(name) == spec.default_config()
        assert config.selected(name) == (spec.default_variants if spec.has_variants else ("",))
    assert config.selected("traction_qp") == ("daqp", "osqp", "clarabel")
    assert config.selected("mpc") == MPCBackend.study_solvers  # riccati with numba, else daqp
    assert config.selected("decoupled") == ("",)  # no solver
    assert "solver" not in config.sections["mpc"].keys()  # set per trial from `solvers`


def test_toml_round_trip_gives_the_same_config(tmp_path):
    config = apply_overrides(
        StudyConfig(),
        [
            "monoped_leap.target_velocity=-1.5,2.5",
            "mpc.solvers=daqp,osqp",
            "biped_leap.variants=uneven",
            "study.seed=3",
        ],
    )
    text = to_toml(config)
    tomllib.loads(text)  # valid TOML
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert load_config(path) == config


@pytest.mark.parametrize(
    ("override", "value"),
    [
        ("hopper_slip.kp=30", 30.0),  # an integer is a number
        ("mpc.friction=false", False),
        ("mpc.horizon=50", 50),
        ("monoped_leap.contact_model=unilateral", "unilateral"),
        ("study.backends=decoupled,mpc", ("decoupled", "mpc")),
    ],
)
def test_set_values_take_the_field_type(override, value):
    key, _ = override.split("=")
    section, name = key.split(".")
    config = apply_overrides(StudyConfig(), [override])
    got = getattr(config.section(section), name)
    assert got == value and type(got) is type(value)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("mpc.horizon=1.5", "mpc.horizon = '1.5'; allowed: an integer"),
        ("mpc.horizon=true", "allowed: an integer"),
        ("hopper_slip.kp=true", "hopper_slip.kp = 'true'; allowed: a number"),
        ("mpc.cone=yes", "allowed: true or false"),
        ("monoped_leap.target_velocity=1,2,3", "allowed: 2 values"),
        ("monoped_leap.tuned_q_push=1,2", "tuned_q_push has shape (2,)"),
        ("monoped_leap.tuned_r_push=1,-1,0", "tuned_r_push = [1.0, -1.0, 0.0]; allowed: 3"),
        ("hopper_slip.substeps=0", "hopper_slip.substeps = 0; allowed: an integer from 1 to 100"),
        ("biped_leap.t_final=0", "biped_leap.t_final = 0 s is out of range"),
        ("biped_leap.phi_target=1.0", "biped_leap.phi_target = 1 rad is out of range"),
        ("monoped_leap.k_v=-1", "monoped_leap.k_v = -1 N s/m is out of range"),
        ("monoped_leap.contact_model=pined", "did you mean 'pinned'"),
        ("hopper_slip.variants=x", "unknown key hopper_slip.variants"),  # no variants
        ("decoupled.solvers=daqp", "unknown key decoupled.solvers"),  # no solver
        ("traction_qp.solver=osqp", "did you mean traction_qp.solvers"),
        ("mpc.solvers=", "mpc.solvers is empty"),
        ("study.scenarios=hoper_slip", "did you mean 'hopper_slip'"),
        ("monoped_leap.variant=paper", "it moved to monoped_leap.variants"),
        ("mpc.tuned_push_weights=1", "it moved to monoped_leap.tuned_q_push"),
    ],
)
def test_bad_values_name_the_key_and_the_allowed_values(override, message):
    with pytest.raises(ConfigError) as err:
        apply_overrides(StudyConfig(), [override])
    assert message in str(err.value)


def test_known_key_and_section():
    config = StudyConfig()
    known_key(config, "monoped_leap.phi_target")
    known_key(config, "mpc.solvers")
    with pytest.raises(ConfigError, match=r"did you mean monoped_leap\.phi_target"):
        known_key(config, "monoped_leap.phi_targt")
    with pytest.raises(ConfigError, match="did you mean 'monoped_leap'"):
        config.section("monoped_lep")
    assert dataclasses.is_dataclass(config.section("traction_qp"))


def test_seed_gives_reproducible_independent_streams():
    s = StudyConfig().study
    assert s.rng(1, 2).random() == s.rng(1, 2).random()
    assert s.rng(1, 2).random() != s.rng(2, 1).random()
    other = apply_overrides(StudyConfig(), ["study.seed=5"]).study
    assert other.rng(1).random() != s.rng(1).random()
