"""Shared fixtures of the report tests: one small real ``compare`` output per session (its
report rendered by ``compare`` itself) and a copy of it with everything the study may add
later (:mod:`report_data`)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from report_data import enrich

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def compare_run(tmp_path_factory) -> Path:
    """``python -m study compare --quick --no-pdf`` into a fresh folder (read-only for
    tests: copy it before changing anything)."""
    out = tmp_path_factory.mktemp("compare") / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "study", "compare", "--quick", "--no-pdf", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "CI": "1"},
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="session")
def rich_run(compare_run, tmp_path_factory) -> Path:
    """A copy of :func:`compare_run` with everything the study may add later
    (:func:`report_data.enrich`), rendered (HTML only)."""
    import shutil

    from reports import render_report

    d = tmp_path_factory.mktemp("rich") / "out"
    shutil.copytree(compare_run, d)
    enrich(d)
    render_report(d, pdf=False)
    return d
