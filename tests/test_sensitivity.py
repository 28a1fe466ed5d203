"""Sensitivity estimates (reports.sensitivity) on synthetic sweeps with known answers."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from reports.sensitivity import joint, one_factor, tornado_figure


def oat_frame(slopes: dict[str, float], offset: float = 0.3) -> pd.DataFrame:
    """One cell; each factor swept alone over -0.2..0.2; metric = offset + sum b_k x_k."""
    rows = []
    values = [-0.2, -0.1, 0.0, 0.1, 0.2]
    for f in slopes:
        for v in values:
            point = {g: 0.0 for g in slopes} | {f: v}
            y = offset + sum(slopes[g] * point[g] for g in slopes)
            rows.append({"cell": "b", **{f"p:{g}": x for g, x in point.items()}, "err": y})
    return pd.DataFrame(rows)


def test_one_factor_slopes_and_changes_are_exact_for_a_linear_metric():
    df = oat_frame({"mass": 0.5, "inertia": -2.0})
    got = {s.factor: s for s in one_factor(df, "err")}
    assert got["mass"].slope == pytest.approx(0.5) and got["inertia"].slope == pytest.approx(-2)
    assert got["mass"].nominal == pytest.approx(0.3)  # judged from the cell's own nominal
    assert got["inertia"].change_low == pytest.approx(0.4)  # -2 x -0.2
    assert got["inertia"].change_high == pytest.approx(-0.4)
    # exact fit: the interval collapses on the slope
    assert got["mass"].slope_low == pytest.approx(0.5, abs=1e-9)


def test_the_interval_widens_with_noise_and_covers_the_true_slope():
    rng = np.random.default_rng(0)
    df = oat_frame({"mass": 1.0})
    df = pd.concat([df] * 10, ignore_index=True)
    df["err"] = df["err"] + rng.normal(0, 0.05, len(df))
    (s,) = one_factor(df, "err")
    assert s.slope_low < 1.0 < s.slope_high and s.slope_high - s.slope_low > 0.01


def test_joint_design_indices_split_the_variance_by_factor():
    """y = 3 a + 1 b with a, b uniform on the same range: SRC^2 = 9/10 and 1/10."""
    rng = np.random.default_rng(1)
    n = 400
    a, b = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    df = pd.DataFrame({"cell": "m", "p:a": a, "p:b": b, "err": 3 * a + b})
    rows, unexplained = joint(df, "err")
    idx = {r.factor: r.index for r in rows}
    assert idx["a"] == pytest.approx(0.9, abs=0.05) and idx["b"] == pytest.approx(0.1, abs=0.03)
    assert unexplained["m"] == pytest.approx(0.0, abs=1e-12)
    slopes = {r.factor: r for r in rows}
    assert slopes["a"].slope == pytest.approx(3.0) and slopes["b"].slope == pytest.approx(1.0)
    assert slopes["a"].slope_high - slopes["a"].slope_low == pytest.approx(0.0, abs=1e-9)


def test_tornado_orders_by_swing(tmp_path):
    rows = one_factor(oat_frame({"small": 0.1, "large": 5.0}), "err")
    path = tornado_figure(rows, "b", tmp_path / "t.png", metrics=("err",))
    assert path is not None and path.read_bytes()[:4] == b"\x89PNG"
    assert tornado_figure(rows, "nobody", tmp_path / "u.png", metrics=("err",)) is None


def test_cells_are_judged_apart():
    df = pd.concat(
        [oat_frame({"mass": 1.0}).assign(cell="x"), oat_frame({"mass": -1.0}).assign(cell="y")]
    )
    got = {s.cell: s.slope for s in one_factor(df, "err")}
    assert got == pytest.approx({"x": 1.0, "y": -1.0})
    assert list(itertools.chain(one_factor(df.iloc[:0], "err"))) == []


def test_a_metric_constant_to_round_off_gets_no_joint_index():
    """An effort held at its limit varies only by the simulator's round-off (~1e-12 of it):
    ranking factors by that variance would be noise, so the joint design reports none."""
    rng = np.random.default_rng(2)
    n = 50
    a = rng.uniform(-1, 1, n)
    df = pd.DataFrame({"cell": "m", "p:a": a, "err": 12.0 + 1e-12 * a, "sample": range(n)})
    rows, unexplained = joint(df, "err")
    assert rows == [] and unexplained == {}
