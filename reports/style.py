"""How several trials share one axes and stay readable: a colour per backend, a line style
and marker per trial, a note on curves that coincide, and the hybrid events marked.

Curves that coincide (the same samples within :data:`COINCIDE_RTOL` of the curve's range)
would hide each other; every later one is drawn thinner, dashed, with markers at other
samples, and its legend entry names the trial it coincides with (``= decoupled``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D

from reports.plotting import plain
from reports.trials import Trial, events

__all__ = ["COINCIDE_RTOL", "Style", "coincident", "mark_events", "styles"]

_BACKEND_COLORS = {
    "decoupled": "tab:blue",
    "feedback_linearizing": "tab:orange",
    "traction_qp": "tab:green",
    "mpc": "tab:purple",
    "oracle": "black",
}
_SPARE = ("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:red")
_LINESTYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "v", "D", "x", "P")
#: Two curves coincide when they differ nowhere by more than this fraction of their range.
COINCIDE_RTOL = 1e-3
_EVENT_STYLES = {
    "touchdown": ("-", "touchdown"),
    "switch": ("-.", "template mode switch"),
    "liftoff": (":", "liftoff"),
}


@dataclass(frozen=True)
class Style:
    """Line keywords of one trial on a shared axes, and its legend label."""

    color: str
    linestyle: str
    linewidth: float
    marker: str
    markevery: tuple[int, int]
    label: str

    def kw(self, label: bool = True) -> dict[str, object]:
        """Keywords for ``Axes.plot``."""
        out: dict[str, object] = {
            "color": self.color,
            "ls": self.linestyle,
            "lw": self.linewidth,
            "marker": self.marker,
            "markevery": self.markevery,
            "ms": 3.5,
        }
        if label:
            out["label"] = plain(self.label)
        return out


def _same(y: np.ndarray, other: np.ndarray) -> bool:
    """Whether two curves have the same samples within :data:`COINCIDE_RTOL` of the range."""
    if len(other) != len(y) or not len(y):
        return False
    both = np.isfinite(y) & np.isfinite(other)
    if not both.any() or not np.array_equal(np.isfinite(y), np.isfinite(other)):
        return False
    span = float(np.ptp(y[both])) or 1.0
    return bool(np.max(np.abs(y[both] - other[both])) <= COINCIDE_RTOL * span)


def coincident(curves: Sequence[Sequence[np.ndarray]]) -> list[int | None]:
    """For each trial's curves (one per quantity drawn), the index of the first earlier
    trial whose every curve it coincides with, or None."""
    out: list[int | None] = []
    for i, mine in enumerate(curves):
        match = None
        for k in range(i):
            if out[k] is None and len(mine) == len(curves[k]):
                if all(_same(y, other) for y, other in zip(mine, curves[k])):
                    match = k
                    break
        out.append(match)
    return out


def styles(
    trials: Sequence[Trial], key: Callable[[Trial], Sequence[np.ndarray]] | None = None
) -> list[Style]:
    """One :class:`Style` per trial: colour by backend, line style by the trial's place
    among its backend's trials; with ``key`` (the curves a figure draws of a trial), a trial
    whose curves all coincide with an earlier one's is drawn dashed and thinner with offset
    markers and labelled ``= <that trial>``."""
    same = coincident([key(t) for t in trials]) if key else [None] * len(trials)
    seen: dict[str, int] = {}
    spare = iter(_SPARE * 4)
    colors: dict[str, str] = {}
    out = []
    for i, trial in enumerate(trials):
        b = trial.backend
        colors.setdefault(b, _BACKEND_COLORS.get(b) or next(spare))
        n = seen.get(b, 0)
        seen[b] = n + 1
        k = same[i]
        every = max(len(trial.traj) // 8, 1)
        out.append(
            Style(
                color=colors[b],
                linestyle=_LINESTYLES[(n + (k is not None)) % len(_LINESTYLES)],
                linewidth=2.6 if k is None else 1.3,
                marker=_MARKERS[i % len(_MARKERS)],
                markevery=((i * every) // max(len(trials), 1), every),
                label=trial.label if k is None else f"{trial.label} (= {trials[k].label})",
            )
        )
    return out


def mark_events(
    axes: Sequence[Axes], trials: Sequence[Trial], looks: Sequence[Style]
) -> list[Line2D]:
    """Vertical lines at every trial's touchdowns, template-mode switches and liftoffs: grey
    where several trials share the time (within 1 ms), else in the trial's colour; returns
    legend handles of the event kinds drawn."""
    found: dict[str, dict[float, set[str]]] = {k: {} for k in _EVENT_STYLES}
    for trial, look in zip(trials, looks):
        ev = events(trial)
        for kind, times in (
            ("touchdown", ev.touchdown),
            ("switch", ev.switch),
            ("liftoff", ev.liftoff),
        ):
            for t in times:
                slot = next((s for s in found[kind] if abs(s - t) < 1e-3), t)
                found[kind].setdefault(slot, set()).add(look.color)
    handles = []
    for kind, slots in found.items():
        ls, name = _EVENT_STYLES[kind]
        for t, colors in slots.items():
            shared = len(slots) == 1 or len(colors) > 1
            color = "0.45" if shared else next(iter(colors))
            for ax in axes:
                ax.axvline(t, color=color, ls=ls, lw=0.9, alpha=0.8, zorder=0)
        if slots:
            handles.append(Line2D([], [], color="0.45", ls=ls, lw=0.9, label=name))
    return handles
