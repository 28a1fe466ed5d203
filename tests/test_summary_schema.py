"""The summary schema: its timing columns are summary columns and hold wall-clock numbers."""

from __future__ import annotations

from study.metrics import SUMMARY_COLUMNS, TIMING_COLUMNS


def test_timing_columns_are_wall_clock_summary_columns():
    assert set(TIMING_COLUMNS) <= set(SUMMARY_COLUMNS)
    # physics and counts are compared by `study diff`, whatever their names say
    for column in ("liftoff_time_s", "solves_time_limit", "solves", "qp_nnz"):
        assert column not in TIMING_COLUMNS
    assert all(c.endswith("_us") for c in TIMING_COLUMNS if c != "deadline_misses")


def test_python_m_study_pins_one_blas_thread_before_numpy_loads():
    """``import study`` loads no numpy (the API is imported on first use), so
    ``python -m study`` sets OPENBLAS_NUM_THREADS = 1 before OpenBLAS reads it."""
    import subprocess
    import sys

    code = (
        "import sys, study; print('numpy' in sys.modules); study.run; print('numpy' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == ["False", "True"]
