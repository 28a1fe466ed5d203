"""What every report figure shares: the Agg backend, safe labels and an atomic save."""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from common.files import write_atomic_with

__all__ = ["plain", "plt", "save_figure"]

#: Dots per inch of every saved figure.
DPI = 110


def plain(text: object) -> str:
    """``text`` for a matplotlib label, never parsed as mathtext (a ``$`` stays a ``$``)."""
    return str(text).replace("$", r"\$")


def save_figure(fig: Figure, path: Path) -> Path:
    """Lay out, save atomically as PNG and close ``fig``; returns ``path``."""
    with warnings.catch_warnings():  # axes with a colorbar: tight_layout does its best
        warnings.simplefilter("ignore", UserWarning)
        fig.tight_layout()
    try:
        write_atomic_with(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    finally:
        plt.close(fig)
    return path
