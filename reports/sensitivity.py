"""Sensitivity of each backend's errors to each swept factor, from stored sweep trials.

Two designs, each judged against the backend's *own* nominal trial (every factor at its
nominal value), so a backend that misses the target with no perturbation is not scored by
its nominal error again:

* **one factor at a time** (trials outside the random design, ``sample`` missing, that vary
  one factor while the others sit at nominal): the change of a metric at the lowest and
  highest value of the factor (the tornado chart) and the local slope d(metric)/d(factor)
  by least squares through the nominal point, with a 95 % interval from the fit's residuals
  (Student t, n - 1 degrees of freedom; none from a single swept value);
* **joint random design** (the trials of ``[sweep.random]``, ``sample`` set: every factor
  drawn at once): a linear regression of the metric on all its factors; per factor its
  slope with a 95 % interval and its standardized regression coefficient squared
  (SRC^2 = b^2 var(x) / var(y)), a variance-based index: the share of the metric's variance
  the factor explains linearly (sum <= 1; the rest is nonlinearity and interaction,
  reported as ``unexplained`` = 1 - R^2).

Input: the sweep frame of :func:`reports.sweep.load_sweep_results` (``cell``, ``p:<factor>``
columns, ``sample``, metric columns). Only factors with a value in the frame count (a
factor of another scenario is all missing).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from reports.columns import column, header
from reports.tables import Cell, Table

__all__ = [
    "METRICS",
    "Sensitivity",
    "at_nominal",
    "factor_curves",
    "joint",
    "joint_table",
    "on_line",
    "one_factor",
    "one_factor_table",
    "one_factor_trials",
    "tornado_figure",
]

#: The errors whose sensitivities are reported: liftoff velocity and pitch, the friction
#: use (max |f_x| / f_z; the friction margin is mu minus it, and ``min_friction_margin`` is
#: 0 at every one-leg touchdown, so it says nothing), and the peak efforts.
METRICS = (
    "liftoff_velocity_error",
    "pitch_error_at_liftoff",
    "max_friction_ratio",
    "peak_shank_force",
    "peak_hip_torque",
)


#: A metric whose spread over a cell's trials is below this share of its magnitude is
#: constant (e.g. an effort held at its actuator limit; the spread left is the simulator's
#: round-off, ~1e-12): it gets no joint-design index, which would only rank round-off.
CONSTANT = 1e-9


@dataclass(frozen=True)
class Sensitivity:
    """One (cell, factor, metric) sensitivity.

    Attributes
    ----------
    cell, factor, metric : str
        The backend cell, the swept factor (without ``p:``), the metric column.
    nominal : float
        The metric at the cell's nominal trial(s) (mean if several); in the joint design
        the regression's intercept.
    slope, slope_low, slope_high : float
        d(metric)/d(factor) and its 95 % interval [metric unit per factor unit].
    change_low, change_high : float
        Metric change from nominal at the factor's lowest / highest swept value (one factor
        at a time; NaN in the joint design).
    index : float
        SRC^2 of the joint design (NaN one factor at a time).
    trials : int
        Trials the estimate rests on.
    low, high : float
        The factor's lowest and highest value in those trials [factor unit].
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
    low: float = math.nan
    high: float = math.nan

    @property
    def swing(self) -> float:
        """The largest |change| from nominal over the swept values (NaN in the joint design)."""
        return max(abs(self.change_low), abs(self.change_high))


def _factors(df: pd.DataFrame) -> list[str]:
    """The ``p:`` columns with at least one value in ``df``."""
    return [c for c in df.columns if c.startswith("p:") and df[c].notna().any()]


def _design(df: pd.DataFrame, random: bool) -> pd.DataFrame:
    """The trials of the random design (``random``) or the others."""
    if "sample" not in df:
        return df.iloc[:0] if random else df
    return df[df["sample"].notna() == random]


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


def one_factor_trials(df: pd.DataFrame, nominal: dict[str, float]) -> pd.DataFrame:
    """The trials outside the random design with every missing factor at its nominal value
    (a trial at a factor's base value stores no value for it)."""
    df = _design(df, random=False)
    return df.fillna({f: nominal.get(f[2:], 0.0) for f in _factors(df)})


def on_line(df: pd.DataFrame, factor: str, nominal: dict[str, float]) -> pd.DataFrame:
    """The trials of :func:`one_factor_trials` ``df`` whose factors other than ``factor``
    (``p:`` name) sit at nominal: the line one factor at a time moves along."""
    others = [o for o in _factors(df) if o != factor]
    return df[_nominal_mask(df, others, nominal)]


def at_nominal(df: pd.DataFrame, nominal: dict[str, float]) -> pd.DataFrame:
    """The trials of :func:`one_factor_trials` ``df`` with every factor at nominal."""
    return df[_nominal_mask(df, _factors(df), nominal)]


def one_factor(
    df: pd.DataFrame, metric: str, nominal: dict[str, float] | None = None
) -> list[Sensitivity]:
    """One-factor-at-a-time sensitivities of ``metric`` per cell (module docstring);
    ``nominal`` gives each factor's nominal value (0 by default: mismatches and noise)."""
    nominal = nominal or {}
    df = one_factor_trials(df, nominal)
    factors = _factors(df)
    out = []
    for cell, g in df.groupby("cell"):
        g = g[pd.to_numeric(g[metric], errors="coerce").notna()]
        base = at_nominal(g, nominal)
        if base.empty:
            continue
        y0 = float(pd.to_numeric(base[metric]).mean())
        for f in factors:
            line = on_line(g, f, nominal)
            x0 = nominal.get(f[2:], 0.0)
            x = line[f].astype(float).to_numpy() - x0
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
                    x0 + float(x.min()),
                    x0 + float(x.max()),
                )
            )
    return out


def joint(df: pd.DataFrame, metric: str) -> tuple[list[Sensitivity], dict[str, float]]:
    """Joint-design sensitivities per cell and the variance each cell leaves unexplained
    by the linear model (1 - R^2) (module docstring)."""
    df = _design(df, random=True) if "sample" in df else df
    factors = _factors(df)
    out: list[Sensitivity] = []
    unexplained: dict[str, float] = {}
    for cell, g in df.groupby("cell"):
        y = pd.to_numeric(g[metric], errors="coerce")
        keep = y.notna()
        x = g.loc[keep, factors].astype(float).to_numpy()
        y = y[keep].to_numpy(dtype=float)
        n, k = x.shape
        if n <= k + 1 or np.ptp(y) <= CONSTANT * max(1.0, float(np.abs(y).max())):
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
                    float(x[:, i].min()),
                    float(x[:, i].max()),
                )
            )
        unexplained[str(cell)] = float(resid @ resid) / float(((y - y.mean()) ** 2).sum())
    return out, unexplained


# --------------------------------------------------------------------------- tables
Label = Callable[[str], str]


def _number(metric: str, value: float) -> str:
    """``value`` in the metric's format (3 significant digits when it has none)."""
    if not math.isfinite(value):
        return "n/a"
    fmt = column(metric).fmt or ".3g"
    return f"{value:+{fmt}}"


def _slope_text(r: Sensitivity) -> str:
    interval = (
        f" [{r.slope_low:.3g}, {r.slope_high:.3g}]"
        if math.isfinite(r.slope_low)
        else " (one value: no interval)"
    )
    return f"{r.slope:.3g}{interval}"


def _by_factor(rows: Sequence[Sensitivity], cell: str) -> dict[str, dict[str, Sensitivity]]:
    out: dict[str, dict[str, Sensitivity]] = {}
    for r in rows:
        if r.cell == cell:
            out.setdefault(r.factor, {})[r.metric] = r
    return out


def one_factor_table(
    rows: Sequence[Sensitivity], cell: str, label: Label, metrics: Sequence[str] = METRICS
) -> Table:
    """Per factor of ``cell``: its swept range and, per metric, the change from the cell's
    nominal trial at the lowest / highest value and the local slope with its 95 % interval
    (``label(factor)`` names a factor with its unit), largest liftoff velocity swing first."""
    table = Table(
        f"oat-{cell}",
        f"{cell}: one factor at a time",
        "Change of each error from this backend's own nominal trial at the factor's lowest / "
        "highest swept value; below it the local slope d(error)/d(factor) through the nominal "
        "point [error unit per factor unit] with its 95 % interval (Student t over the "
        "swept values).",
        ["factor [unit]", "swept values", *(header(m) for m in metrics)],
    )
    lead = metrics[0]
    ranked = sorted(
        _by_factor(rows, cell).items(),
        key=lambda kv: -kv[1][lead].swing if lead in kv[1] else 0.0,
    )
    for factor, per in ranked:
        any_row = next(iter(per.values()))
        cells = [Cell(label(factor), "text"), Cell(f"{any_row.low:g} to {any_row.high:g}")]
        for m in metrics:
            r = per.get(m)
            text = (
                ""
                if r is None
                else f"{_number(m, r.change_low)} / {_number(m, r.change_high)}\n"
                f"slope {_slope_text(r)}"
            )
            cells.append(Cell(text, "num lines"))
        table.rows.append(cells)
    return table


def joint_table(
    rows: Sequence[Sensitivity],
    unexplained: dict[str, dict[str, float]],
    cell: str,
    label: Label,
    metrics: Sequence[str] = METRICS,
) -> Table:
    """Per factor of ``cell`` in the joint random design and per metric: SRC^2 (the share
    of the metric's variance the factor explains linearly) and the slope with its 95 %
    interval; a last row gives 1 - R^2 per metric (``unexplained``: metric -> cell -> it)."""
    table = Table(
        f"joint-{cell}",
        f"{cell}: joint random design",
        "All factors drawn at once (seeded, uniform): per error, SRC² (share of the error's "
        "variance the factor explains linearly) and the regression slope with its 95 % "
        "interval [error unit per factor unit]; the last row is the share no linear term "
        "explains (nonlinearity, interaction).",
        ["factor [unit]", "drawn range", *(header(m) for m in metrics)],
    )
    per_factor = _by_factor(rows, cell)
    for factor, per in sorted(per_factor.items()):
        any_row = next(iter(per.values()))
        cells = [Cell(label(factor), "text"), Cell(f"{any_row.low:.3g} to {any_row.high:.3g}")]
        for m in metrics:
            r = per.get(m)
            text = "" if r is None else f"SRC² {r.index:.2f}\nslope {_slope_text(r)}"
            cells.append(Cell(text, "num lines"))
        table.rows.append(cells)
    if per_factor:
        trials = next(iter(next(iter(per_factor.values())).values())).trials
        rest = [unexplained.get(m, {}).get(cell, math.nan) for m in metrics]
        table.rows.append(
            [
                Cell(f"unexplained (1 − R², {trials} trials)", "text"),
                Cell(""),
                *(Cell(f"{v:.2f}" if math.isfinite(v) else "n/a") for v in rest),
            ]
        )
    return table


# --------------------------------------------------------------------------- figures
def _resolution(metric: str, nominal: Sequence[float]) -> float:
    """The smallest change of ``metric`` worth a bar [stored unit]: one unit of the last
    decimal its column shows (``.1f``: 0.1), else 0.1 % of the largest |nominal| (a
    solver's tolerance on an effort held at its limit must not fill a panel)."""
    c = column(metric)
    decimals = re.fullmatch(r"\.(\d+)f", c.fmt)
    if decimals:
        return 10.0 ** -int(decimals.group(1)) / c.scale
    return 1e-3 * max((abs(v) for v in nominal if math.isfinite(v)), default=1.0)


def tornado_figure(
    rows: Sequence[Sensitivity],
    cell: str,
    path: Path,
    label: Label = str,
    metrics: Sequence[str] = METRICS,
) -> Path | None:
    """One panel per metric: horizontal bars per factor, the metric change from the cell's
    nominal trial at the factor's lowest and highest swept value (one factor at a time),
    the largest swing of the first metric on top. Returns ``path`` or None (no factor)."""
    from reports.plotting import plain, plt, save_figure

    mine = [r for r in rows if r.cell == cell and math.isfinite(r.change_low)]
    shown = [m for m in metrics if any(r.metric == m for r in mine)]
    if not shown:
        return None
    per = _by_factor(mine, cell)
    lead = shown[0]
    order = sorted(per, key=lambda f: per[f][lead].swing if lead in per[f] else -1.0)
    fig, axes = plt.subplots(
        1,
        len(shown),
        figsize=(3.1 * len(shown) + 2.4, 0.32 * len(order) + 1.6),
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    ys = np.arange(len(order))
    for ax, m in zip(axes[0], shown):
        low = [per[f][m].change_low if m in per[f] else 0.0 for f in order]
        high = [per[f][m].change_high if m in per[f] else 0.0 for f in order]
        ax.barh(ys - 0.2, low, height=0.4, color="tab:blue", label="lowest swept value")
        ax.barh(ys + 0.2, high, height=0.4, color="tab:orange", label="highest swept value")
        ax.axvline(0, color="k", lw=0.8)
        lo, hi = ax.get_xlim()
        res = _resolution(m, [per[f][m].nominal for f in order if m in per[f]])
        ax.set_xlim(min(lo, -res), max(hi, res))  # below the shown precision: no bar
        c = column(m)
        ax.set_xlabel(plain(f"Δ {c.label} [{c.unit}]"), fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_yticks(ys, [plain(label(f)) for f in order], fontsize=7)
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.suptitle(plain(f"{cell}: change from its own nominal trial"), fontsize=9)
    return save_figure(fig, path)


def _mean_band(values: pd.Series) -> tuple[float, float]:
    """Mean and the half-width of its 95 % Student-t interval (0 for one value)."""
    v = pd.to_numeric(values, errors="coerce").dropna().to_numpy(dtype=float)
    if not len(v):
        return math.nan, math.nan
    if len(v) < 2:
        return float(v.mean()), 0.0
    half = float(stats.t.ppf(0.975, len(v) - 1)) * float(v.std(ddof=1)) / math.sqrt(len(v))
    return float(v.mean()), half


def _backend(cell: str) -> str:
    """A cell's label without its scenario (``scenario: backend/...``)."""
    return cell.partition(": ")[2] or cell


def _curve(groups: Sequence[tuple[float, pd.DataFrame]], metric: str) -> np.ndarray:
    """Rows (x, mean, half-width of the 95 % interval) of ``metric`` per group."""
    return np.array([(x, *_mean_band(g[metric])) for x, g in groups], dtype=float).reshape(-1, 3)


#: Bins of a factor's random-design draws (equal counts) for its marginal curve, and the
#: fewest draws a bin takes (a bin of two has a t interval 12.7 standard errors wide).
BINS = 6
PER_BIN = 5


def factor_curves(
    df: pd.DataFrame,
    factor: str,
    nominal: dict[str, float],
    path: Path,
    label: Label = str,
    metrics: Sequence[str] = METRICS,
) -> Path | None:
    """Each metric against ``factor`` (``p:`` name), one panel per metric, one colour per
    cell: solid, one factor at a time (the others at nominal, the nominal trial included;
    band: 95 % interval over the trials at a value, e.g. noise seeds); dashed, the random
    design's marginal curve (mean per bin of equal counts, at least :data:`PER_BIN` draws,
    all other factors drawn too; band: 95 % interval of the bin's mean). Returns ``path``
    or None (nothing to draw)."""
    from reports.plotting import legend_below, plain, plt, save_figure

    oat = one_factor_trials(df, nominal)
    rnd = _design(df, random=True)
    lines = {}
    for cell, g in oat.groupby("cell"):
        line = on_line(g, factor, nominal) if factor in g else g.iloc[:0]
        if line[factor].nunique() >= 2:
            lines[cell] = list(line.groupby(factor))
    marginal = {}
    if factor in rnd and rnd[factor].notna().any():
        for cell, g in rnd.groupby("cell"):
            if len(g) < 2 * PER_BIN:
                continue
            bins = pd.qcut(g[factor].astype(float), min(BINS, len(g) // PER_BIN), duplicates="drop")
            groups = g.groupby(bins, observed=True)
            marginal[cell] = [(float(b[factor].mean()), b) for _, b in groups]
    if not lines and not marginal:
        return None
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(3.3 * len(metrics), 3.2), squeeze=False, layout="constrained"
    )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    cells = sorted({*lines, *marginal})
    for ax, m in zip(axes[0], metrics):
        for i, cell in enumerate(cells):
            colour = colours[i % len(colours)]
            for groups, style, name in (
                (lines.get(cell), "-o", f"{_backend(cell)} (one at a time)"),
                (marginal.get(cell), "--", f"{_backend(cell)} (random design)"),
            ):
                if not groups:
                    continue
                xs, mean, half = _curve(groups, m).T
                ax.plot(xs, mean, style, color=colour, ms=3, lw=1.2, label=plain(name))
                ax.fill_between(xs, mean - half, mean + half, color=colour, alpha=0.15, lw=0)
        ax.set_xlabel(plain(label(factor[2:])), fontsize=8)
        ax.set_ylabel(plain(header(m)), fontsize=8)
        ax.tick_params(labelsize=7)
    legend_below(fig, axes[0][0])
    return save_figure(fig, path)
