"""Shared fixtures of the report tests: one small real ``compare`` output per session (its
report rendered by ``compare`` itself) and a copy of it with everything the study may add
later (:mod:`report_data`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from report_data import describe, enrich

ROOT = Path(__file__).resolve().parents[1]
#: The session fixtures that run a whole study; with pytest-xdist (``-n``, in ``addopts``)
#: every test using one goes to the same worker (``--dist loadgroup``), so each runs once.
SESSION_RUNS = ("compare_run", "rich_run", "quick_run")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Group the tests of one session study on one xdist worker (:data:`SESSION_RUNS`)."""
    for item in items:
        if any(name in getattr(item, "fixturenames", ()) for name in SESSION_RUNS):
            item.add_marker(pytest.mark.xdist_group("compare_run"))


@pytest.fixture
def record_property(record_property):
    """pytest's ``record_property`` with numpy values stored as plain Python (lists, floats):
    xdist sends a test's properties to the controller, and its serializer takes no numpy."""

    def record(name: str, value: object) -> None:
        plain = json.dumps(value, default=lambda v: getattr(v, "tolist", lambda: str(v))())
        record_property(name, json.loads(plain))

    return record


@pytest.fixture(scope="session")
def compare_run(tmp_path_factory) -> Path:
    """``python -m study compare --quick`` (HTML and PDF) into a fresh folder, once per
    session for every test that reads a real compare output (read-only for tests: copy it
    before changing anything)."""
    out = tmp_path_factory.mktemp("compare") / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "study", "compare", "--quick", "--out", str(out)],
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
    (:func:`report_data.enrich`), rendered (HTML only); what every figure drew (labels,
    ticks, legends: :func:`report_data.describe`) is kept in ``drawn.json`` beside it."""
    import shutil

    import matplotlib.pyplot as plt

    from reports import render_report

    d = tmp_path_factory.mktemp("rich") / "out"
    shutil.copytree(compare_run, d)
    enrich(d)
    drawn: list[dict] = []
    close = plt.close

    def record(fig=None):
        if fig is not None and hasattr(fig, "axes"):
            drawn.append(describe(fig))
        close(fig)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plt, "close", record)
        render_report(d, pdf=False)
    (d.parent / "drawn.json").write_text(json.dumps(drawn))
    return d
