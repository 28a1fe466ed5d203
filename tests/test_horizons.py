"""The MPC's predicted horizons reach the output (``horizons/<trial>.csv``): each starts at
the state the re-plan measured, on the MPC's own time grid; pointwise backends write none."""

from __future__ import annotations

import numpy as np
import pytest

from study.config import load_config
from study.metrics import horizon_table
from study.runner import Trial, execute
from study.scenarios import get_scenario


@pytest.fixture(scope="module")
def mpc_run():
    return get_scenario("monoped_leap").run(backend="mpc", variant="improved")


def test_every_plan_starts_at_the_measured_state_on_the_mpc_grid(mpc_run):
    horizons = mpc_run.horizons
    assert len(horizons) >= 2  # re-plans every 10 ms over a ~0.17 s stance
    tr = mpc_run.trajectory
    for h in horizons:
        n = len(h.t)
        assert h.states.shape == (n, 6)
        np.testing.assert_allclose(np.diff(h.t), 1e-3, rtol=1e-9)  # MPCOptions.dt
        i = int(np.argmin(np.abs(tr.t - h.t_plan)))
        assert tr.t[i] == pytest.approx(h.t_plan, abs=1e-12)
        measured = np.r_[tr.x[i], tr.xdot[i]]
        np.testing.assert_allclose(h.states[0], measured, atol=1e-12)


def test_the_horizon_table_and_file(mpc_run, tmp_path):
    table = horizon_table(mpc_run)
    assert list(table.columns) == ["t_plan", "t", "px", "pz", "phi", "vx", "vz", "phidot"]
    assert table["t_plan"].nunique() == len(mpc_run.horizons)
    config = load_config(overrides=["monoped_leap.variants=improved"])
    outcome = execute(config, Trial("monoped_leap", "decoupled", "", "improved"))
    assert outcome.row["status"] == "ok" and outcome.horizons is None  # pointwise: none


def test_compare_writes_the_horizons_and_the_report_draws_them(compare_run):
    files = sorted((compare_run / "horizons").glob("*__mpc__*.csv"))
    assert files and all("__mpc__" in f.name for f in (compare_run / "horizons").iterdir())
    drawn = {f.name for f in (compare_run / "figures").glob("*__horizon_mpc*.png")}
    assert drawn, "no horizon figure in the report"
