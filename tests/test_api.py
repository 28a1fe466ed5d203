"""The Python API (study.run), the README's example block and the examples/ scripts."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import study
from controllers.anchoring.mpc import MPCBackend
from study.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def test_run_returns_the_summary_row_and_the_trajectory():
    result = study.run("monoped_leap", "decoupled", phi_target=-0.8)
    row = result.summary.iloc[0]
    assert row["scenario"] == "monoped_leap" and row["variant"] == "improved"
    assert row["pitch_target"] == -0.8 and result.config.section("monoped_leap").phi_target == -0.8
    assert len(result.trajectory) == len(result.run.trajectory)
    assert result.success == bool(row["success"])


def test_overrides_reach_the_backend_and_bad_names_are_one_line_errors():
    result = study.run("monoped_leap", "mpc", horizon=40)
    assert result.config.section("mpc").horizon == 40
    assert result.run.solver == MPCBackend.study_solvers[0]
    with pytest.raises(ConfigError, match="did you mean 'phi_target'"):
        study.run("monoped_leap", "decoupled", phi_targt=1.0)
    with pytest.raises(ConfigError, match="horizon"):
        study.run("monoped_leap", "mpc", horizon=0)


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_the_readme_python_example_runs_as_written_from_any_folder(tmp_path):
    blocks = _python_blocks((ROOT / "README.md").read_text())
    assert blocks, "the README has a ```python example"
    for block in blocks:
        proc = subprocess.run(
            [sys.executable, "-c", block],
            cwd=tmp_path,
            env=ENV,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("script", sorted((ROOT / "examples").glob("*.py")), ids=lambda p: p.name)
def test_every_example_script_runs(tmp_path, script):
    proc = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()
