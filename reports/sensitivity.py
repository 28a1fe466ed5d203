"""Sensitivity of each backend's errors to each swept factor, from stored sweep trials.

Two designs, each judged against the backend's *own* nominal trial (every factor at its
nominal value), so a backend that misses the target with no perturbation is not scored by
its nominal error again:

* **one factor at a time** (a grid that varies one factor while the others sit at nominal):
  the change of a metric at the lowest and highest value of the factor (the tornado chart)
  and the local slope d(metric)/d(factor) by least squares through the nominal point, with a
  95 % interval from the fit's residuals (Student t);
* **joint random design** (every factor drawn at once, ``[sweep.random]``): a linear
  regression of the metric on all factors; per factor its slope with a 95 % interval and its
  standardized regression coefficient squared (SRC^2 = b^2 var(x) / var(y)), a variance-based
  index: the share of the metric's variance the factor explains linearly (sum <= 1; the
  rest is nonlinearity and interaction, reported as ``unexplained``).

Input: the sweep frame of :func:`reports.sweep.load_sweep_results` (``cell``, ``p:<factor>``
columns, metric columns).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

__all__ = ["Sensitivity", "joint", "one_factor", "tornado_figure"]


@dataclass(frozen=True)
class Sensitivity:
    """One (cell, factor, metric) sensitivity.

    Attributes
    ----------
    cell, factor, metric : str
        The backend cell, the swept factor (without ``p:``), the metric column.
    nominal : float
        The metric at the cell's nominal trial(s) (mean if several).
    slope, slope_low, slope_high : float
        d(metric)/d(factor) and its 95 % interval [metric unit per factor unit].
    change_low, change_high : float
        Metric change from nominal at the factor's lowest / highest swept value (one factor
        at a time; NaN in the joint design).
    index : float
        SRC^2 of the joint design (NaN one factor at a time).
    trials : int
        Trials the estimate rests on.
    """

    cell: str
    factor: str
    metric: str
    nominal: float
    slope: float
    slope_low: float
    slope_high: float
    change_low: float
    change_high: float
    index: float
    trials: int


def _factors(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if c.startswith("p:")]


def _nominal_mask(df: pd.DataFrame, factors: list[str], nominal: dict[str, float]) -> pd.Series:
    mask = pd.Series(True, index=df.index)
    for f in factors:
        mask &= np.isclose(df[f].astype(float), nominal.get(f[2:], 0.0))
    return mask


def _slope_through(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares slope of y = b x (through the origin) and its 95 % interval."""
    sxx = float(x @ x)
    if sxx == 0 or len(x) < 1:
        return math.nan, math.nan, math.nan
    b = float(x @ y) / sxx
    dof = len(x) - 1
    if dof < 1:
        return b, math.nan, math.nan
    resid = y - b * x
    se = math.sqrt(float(resid @ resid) / dof / sxx)
    half = float(stats.t.ppf(0.975, dof)) * se
    return b, b - half, b + half


def one_factor(
    df: pd.DataFrame, metric: str, nominal: dict[str, float] | None = None
) -> list[Sensitivity]:
    """One-factor-at-a-time sensitivities of ``metric`` per cell (module docstring);
    ``nominal`` gives each factor's nominal value (0 by default: mismatches and noise)."""
    nominal = nominal or {}
    factors = _factors(df)
    # a trial at a factor's base value stores no value for it (one factor at a time)
    df = df.fillna({f: nominal.get(f[2:], 0.0) for f in factors})
    out = []
    for cell, g in df.groupby("cell"):
        g = g[pd.to_numeric(g[metric], errors="coerce").notna()]
        base = g[_nominal_mask(g, factors, nominal)]
        if base.empty:
            continue
        y0 = float(pd.to_numeric(base[metric]).mean())
        for f in factors:
            others = [o for o in factors if o != f]
            line = g[_nominal_mask(g, others, nominal)]
            x = line[f].astype(float).to_numpy() - nominal.get(f[2:], 0.0)
            y = pd.to_numeric(line[metric]).to_numpy(dtype=float) - y0
            if len(np.unique(x)) < 2:
                continue
            b, lo, hi = _slope_through(x, y)
            lows, highs = y[x == x.min()], y[x == x.max()]
            out.append(
                Sensitivity(
                    str(cell),
                    f[2:],
                    metric,
                    y0,
                    b,
                    lo,
                    hi,
                    float(lows.mean()),
                    float(highs.mean()),
                    math.nan,
                    len(line),
                )
            )
    return out


def joint(df: pd.DataFrame, metric: str) -> tuple[list[Sensitivity], dict[str, float]]:
    """Joint-design sensitivities per cell and the variance each cell leaves unexplained
    by the linear model (1 - R^2) (module docstring)."""
    factors = _factors(df)
    out: list[Sensitivity] = []
    unexplained: dict[str, float] = {}
    for cell, g in df.groupby("cell"):
        y = pd.to_numeric(g[metric], errors="coerce")
        keep = y.notna()
        x = g.loc[keep, factors].astype(float).to_numpy()
        y = y[keep].to_numpy(dtype=float)
        n, k = x.shape
        if n <= k + 1 or np.var(y) == 0:
            continue
        design = np.column_stack((np.ones(n), x))
        coef, *_ = np.linalg.lstsq(design, y, rcond=None)
        resid = y - design @ coef
        dof = n - k - 1
        sigma2 = float(resid @ resid) / dof
        cov = sigma2 * np.linalg.pinv(design.T @ design)
        half = float(stats.t.ppf(0.975, dof)) * np.sqrt(np.diag(cov))
        var_y = float(np.var(y, ddof=1))
        for i, f in enumerate(factors):
            b = float(coef[i + 1])
            src2 = b * b * float(np.var(x[:, i], ddof=1)) / var_y
            out.append(
                Sensitivity(
                    str(cell),
                    f[2:],
                    metric,
                    float(coef[0]),
                    b,
                    b - half[i + 1],
                    b + half[i + 1],
                    math.nan,
                    math.nan,
                    src2,
                    n,
                )
            )
        unexplained[str(cell)] = float(resid @ resid) / float(((y - y.mean()) ** 2).sum())
    return out, unexplained


def tornado_figure(rows: list[Sensitivity], cell: str, unit: str, path):
    """Horizontal bars per factor: the metric change at the factor's low and high values
    (one factor at a time), largest swing on top. Returns ``path`` or None."""
    from reports.plotting import plain, plt, save_figure

    mine = [r for r in rows if r.cell == cell and math.isfinite(r.change_low)]
    if not mine:
        return None
    mine.sort(key=lambda r: max(abs(r.change_low), abs(r.change_high)))
    fig, ax = plt.subplots(figsize=(6.4, 0.45 * len(mine) + 1.2))
    ys = np.arange(len(mine))
    ax.barh(ys, [r.change_low for r in mine], color="tab:blue", label="lowest value")
    ax.barh(ys, [r.change_high for r in mine], color="tab:orange", alpha=0.8, label="highest")
    ax.set_yticks(ys, [plain(r.factor) for r in mine], fontsize=8)
    ax.axvline(0, color="k", lw=0.8)
    ax.set(xlabel=f"change of {plain(mine[0].metric)} from the nominal trial [{unit}]")
    ax.set_title(plain(cell), fontsize=9)
    ax.legend(fontsize=7)
    return save_figure(fig, path)
