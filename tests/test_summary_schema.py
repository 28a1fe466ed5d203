"""The summary schema: its timing columns are summary columns and hold wall-clock numbers."""

from __future__ import annotations

from study.metrics import SUMMARY_COLUMNS, TIMING_COLUMNS


def test_timing_columns_are_wall_clock_summary_columns():
    assert set(TIMING_COLUMNS) <= set(SUMMARY_COLUMNS)
    # physics and counts are compared by `study diff`, whatever their names say
    for column in ("liftoff_time_s", "solves_time_limit", "solves", "qp_nnz"):
        assert column not in TIMING_COLUMNS
    assert all(c.endswith("_us") for c in TIMING_COLUMNS if c != "deadline_misses")
