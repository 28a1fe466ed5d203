"""What every report figure shares: the :class:`Figure` record and its file name, the Agg
backend, safe labels, one legend under the panels and an atomic save."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure as MplFigure

from common.files import write_atomic_with

__all__ = ["Figure", "figure_path", "legend_below", "plain", "plt", "save_figure"]

#: Dots per inch of every saved figure.
DPI = 110


@dataclass(frozen=True)
class Figure:
    """One figure of the report.

    Attributes
    ----------
    key : str
        What it is (``fig4``, ``snapshots``, ``contact``, ...); unique within its scenario
        together with ``variant``.
    caption : str
        Caption shown under it (says what is drawn and, for timing, what was timed).
    path : Path
        The PNG (or GIF) file.
    scenario : str or None
        Its scenario; None for a figure across scenarios.
    variant : str
        The template variant it is restricted to ("" when it shows all).
    media : str
        ``all``, ``screen`` (an animation) or ``print`` (the animation's frame strip).
    """

    key: str
    caption: str
    path: Path
    scenario: str | None = None
    variant: str = ""
    media: str = "all"


def figure_path(out: Path, scenario: str | None, key: str, suffix: str = ".png") -> Path:
    """``figures/<scenario>__<key>.png`` (or ``<key>.png`` across scenarios)."""
    stem = f"{scenario}__{key}" if scenario else key
    return out / f"{stem.replace('/', '_')}{suffix}"


def plain(text: object) -> str:
    """``text`` for a matplotlib label, never parsed as mathtext (a ``$`` stays a ``$``)."""
    return str(text).replace("$", r"\$")


def legend_below(fig: MplFigure, ax: Axes, extra: Sequence[Artist] = ()) -> None:
    """One legend under the panels of ``fig`` (made with ``layout="constrained"``): the
    labelled lines of ``ax`` and ``extra`` handles (e.g. the event kinds)."""
    handles, labels = ax.get_legend_handles_labels()
    handles = [*handles, *extra]
    labels = [*labels, *(str(h.get_label()) for h in extra)]
    if handles:
        fig.legend(
            handles, labels, loc="outside lower center", ncol=min(len(handles), 3), fontsize=8
        )


def save_figure(fig: MplFigure, path: Path) -> Path:
    """Lay out (unless the figure has its own layout engine), save atomically as PNG and
    close ``fig``; returns ``path``."""
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    try:
        write_atomic_with(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    finally:
        plt.close(fig)
    return path
