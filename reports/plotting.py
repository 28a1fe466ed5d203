"""What every report figure shares: the Agg backend, safe labels and an atomic save."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from common.files import write_atomic_with

__all__ = ["legend_below", "plain", "plt", "save_figure"]

#: Dots per inch of every saved figure.
DPI = 110


def plain(text: object) -> str:
    """``text`` for a matplotlib label, never parsed as mathtext (a ``$`` stays a ``$``)."""
    return str(text).replace("$", r"\$")


def legend_below(fig: Figure, ax: Axes, extra: Sequence[Artist] = ()) -> None:
    """One legend under the panels of ``fig`` (made with ``layout="constrained"``): the
    labelled lines of ``ax`` and ``extra`` handles (e.g. the event kinds)."""
    handles, labels = ax.get_legend_handles_labels()
    handles = [*handles, *extra]
    labels = [*labels, *(str(h.get_label()) for h in extra)]
    if handles:
        fig.legend(
            handles, labels, loc="outside lower center", ncol=min(len(handles), 3), fontsize=8
        )


def save_figure(fig: Figure, path: Path) -> Path:
    """Lay out (unless the figure has its own layout engine), save atomically as PNG and
    close ``fig``; returns ``path``."""
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    try:
        write_atomic_with(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    finally:
        plt.close(fig)
    return path
