"""Stick figures of the robot from a trajectory file: snapshot strips and an animation.

A robot is drawn from the trajectory's own columns: the torso as a bar through the CoM
``(px, pz)`` along the body axis ``(cos phi, sin phi)`` (half length: the farthest hip's
body-frame offset, or 0.4 leg lengths for a hip at the CoM; a drawing choice), each leg from
``hip{j}`` to ``toe{j}``, the virtual leg from the stance toes' centroid to the virtual CoM
``r`` (blue) and the ground force on each stance toe (red arrow, one scale per strip).

Snapshot strips follow the paper's Figs. 3, 4 and 6: frames evenly spaced in time from
touchdown to liftoff, placed left to right in time order; inside a frame x is measured from
the stance toe at touchdown and drawn to scale, so the body's own travel (right to left in
the leaps) shows within each frame. The animation is an animated GIF of the same drawings
over the whole trial, one row per backend on one clock; the PDF gets its frame strip.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.lines import Line2D

from common.files import write_atomic_with
from reports.plotting import Figure, figure_path, plain, plt, save_figure
from reports.results import Results
from reports.style import styles
from reports.trials import Trial, best_rows, contact, events, legs, trials

__all__ = ["ANIMATION_FRAMES", "animation", "snapshots"]

#: Snapshots per strip and frames of the animation (its GIF plays at FRAME_MS per frame).
SNAPSHOTS, ANIMATION_FRAMES, FRAME_MS = 7, 48, 90
_VIRTUAL, _FORCE = "tab:blue", "tab:red"


@dataclass(frozen=True)
class _Geometry:
    """What one trial's drawing needs: its legs, torso half length, x datum, force scale."""

    legs: tuple[int, ...]
    half: float
    datum: float
    force_scale: float  # m per N: the stance's 90th-percentile force is half a leg long

    @classmethod
    def of(cls, traj: pd.DataFrame) -> _Geometry:
        js = tuple(j for j in legs(traj) if {f"hip{j}_x", f"toe{j}_x"} <= set(traj.columns))
        c, s = np.cos(traj["phi"]), np.sin(traj["phi"])
        offsets, lengths = [0.0], []
        for j in js:
            dx, dz = traj[f"hip{j}_x"] - traj["px"], traj[f"hip{j}_z"] - traj["pz"]
            offsets.append(float(np.nanmax(np.abs(c * dx + s * dz))))
            leg_dx = traj[f"toe{j}_x"] - traj[f"hip{j}_x"]
            lengths.append(
                float(np.nanmedian(np.hypot(leg_dx, traj[f"toe{j}_z"] - traj[f"hip{j}_z"])))
            )
        leg = float(np.median(lengths)) if lengths else 0.3
        half = max(offsets) if max(offsets) > 1e-3 else 0.4 * leg
        down = np.any([contact(traj, j) for j in js], axis=0) if js else np.zeros(1, bool)
        first = int(np.argmax(down)) if down.any() else 0
        toes = [traj[f"toe{j}_x"].iloc[first] for j in js if contact(traj, j)[first]] or [
            traj["px"].iloc[first]
        ]
        forces = np.concatenate(
            [np.hypot(traj[f"f{j}_x"], traj[f"f{j}_z"])[contact(traj, j)] for j in js] or [[]]
        )
        forces = forces[np.isfinite(forces)]
        typical = float(np.percentile(forces, 90)) if forces.size else 0.0
        return cls(js, half, float(np.mean(toes)), 0.5 * leg / typical if typical > 0 else 0.0)


class _Robot:
    """The artists of one drawn robot on an axes (module docstring), moved by
    :meth:`show` to any sample of its trajectory (x from the datum, plus ``shift``)."""

    def __init__(self, ax: Axes, traj: pd.DataFrame, geo: _Geometry, color: str) -> None:
        self.traj, self.geo = traj, geo
        self.on = {j: contact(traj, j) for j in geo.legs}
        self.torso = ax.plot([], [], color=color, lw=5, solid_capstyle="round")[0]
        self.com = ax.plot([], [], "o", color="white", ms=3, mec="k", mew=0.8)[0]
        self.legs = {j: ax.plot([], [], "k-", lw=1.6)[0] for j in geo.legs}
        self.ground = {j: ax.plot([], [], color="0.5", lw=2.5)[0] for j in geo.legs}
        self.force = {j: ax.plot([], [], color=_FORCE, lw=1.3)[0] for j in geo.legs}
        self.tip = {j: ax.plot([], [], "o", color=_FORCE, ms=2.5)[0] for j in geo.legs}
        self.virtual = ax.plot([], [], color=_VIRTUAL, lw=1.2, marker="o", ms=3, markevery=[1])[0]

    def artists(self) -> list[Line2D]:
        """Every line of the drawing."""
        groups = (self.legs, self.ground, self.force, self.tip)
        return [self.torso, self.com, self.virtual, *(a for g in groups for a in g.values())]

    def show(self, i: int, shift: float = 0.0) -> None:
        """Draw sample ``i``."""
        row, geo = self.traj.iloc[i], self.geo
        dx = shift - geo.datum
        c, s = math.cos(row["phi"]), math.sin(row["phi"])
        px, pz = row["px"] + dx, row["pz"]
        self.torso.set_data(
            [px - geo.half * c, px + geo.half * c], [pz - geo.half * s, pz + geo.half * s]
        )
        self.com.set_data([px], [pz])
        stance = [j for j in geo.legs if self.on[j][i]]
        for j in geo.legs:
            tx, tz = row[f"toe{j}_x"] + dx, row[f"toe{j}_z"]
            self.legs[j].set_data([row[f"hip{j}_x"] + dx, tx], [row[f"hip{j}_z"], tz])
            down = j in stance
            self.ground[j].set_data(([tx - 0.04, tx + 0.04], [tz, tz]) if down else ([], []))
            fx, fz = row[f"f{j}_x"] * geo.force_scale, row[f"f{j}_z"] * geo.force_scale
            show = down and geo.force_scale > 0 and np.isfinite(fx + fz)
            self.force[j].set_data(([tx, tx + fx], [tz, tz + fz]) if show else ([], []))
            self.tip[j].set_data(([tx + fx], [tz + fz]) if show else ([], []))
        r = (row.get("rx", np.nan), row.get("rz", np.nan))
        if stance and np.isfinite(r[0]) and np.isfinite(r[1]):
            cx = float(np.mean([row[f"toe{j}_x"] for j in stance])) + dx
            cz = float(np.mean([row[f"toe{j}_z"] for j in stance]))
            self.virtual.set_data([cx, cx + r[0]], [cz, cz + r[1]])
        else:
            self.virtual.set_data([], [])


def _points(traj: pd.DataFrame, axis: str) -> list[pd.Series]:
    """The CoM, hip and toe coordinates along ``axis`` (``x`` or ``z``)."""
    names = [c for c in traj.columns if c[:3] in ("hip", "toe") and c.endswith(f"_{axis}")]
    return [traj[f"p{axis}"], *(traj[c] for c in names)]


def _extent(traj: pd.DataFrame, geo: _Geometry, rows: Sequence[int] | None = None):
    """(x min, x max, z min, z max) of the drawn robot over ``rows`` (all when None), x from
    the datum [m]."""
    pick = (lambda v: v.iloc[list(rows)]) if rows is not None else (lambda v: v)
    xs = [pick(v) for v in _points(traj, "x")]
    zs = [pick(v) for v in _points(traj, "z")]
    return (
        min(float(v.min()) for v in xs) - geo.datum - geo.half,
        max(float(v.max()) for v in xs) - geo.datum + geo.half,
        min(float(v.min()) for v in zs) - 0.03,
        max(float(v.max()) for v in zs) + geo.half,
    )


def _stance_window(trial: Trial) -> tuple[float, float]:
    """Touchdown to liftoff of the first stance (the whole trial when it has none)."""
    t = trial.traj["t"]
    ev = events(trial)
    start = ev.touchdown[0] if ev.touchdown else float(t.iloc[0])
    ends = [e for e in ev.liftoff if e > start]
    return start, ends[0] if ends else float(t.iloc[-1])


def _nearest(traj: pd.DataFrame, times: Sequence[float] | np.ndarray) -> list[int]:
    """The sample index nearest to each of ``times``."""
    t = traj["t"].to_numpy(float)
    return [int(np.argmin(np.abs(t - x))) for x in times]


def _strip(trs: list[Trial], whole: bool, title: str) -> plt.Figure:
    """One row per trial: frames evenly spaced in time, left to right (module docstring);
    each row as tall as the robot drawn to scale needs."""
    looks = styles(trs)
    rows = []
    for trial in trs:
        traj, geo = trial.traj, _Geometry.of(trial.traj)
        t = traj["t"]
        start, end = (float(t.iloc[0]), float(t.iloc[-1])) if whole else _stance_window(trial)
        idx = _nearest(traj, np.linspace(start, end, SNAPSHOTS))
        lo, hi, bottom, top = _extent(traj, geo, idx)
        rows.append((trial, geo, idx, lo, hi, bottom, top))
    width = 13.0
    heights = [
        width * (top - bottom) / (SNAPSHOTS * (hi - lo + 0.08)) + 0.6
        for _, _, _, lo, hi, bottom, top in rows
    ]
    fig, axes = plt.subplots(
        len(trs),
        1,
        figsize=(width, sum(heights) + 0.9),
        squeeze=False,
        layout="constrained",
        gridspec_kw={"height_ratios": heights},
    )
    for ax, (trial, geo, idx, lo, hi, bottom, top), look in zip(axes[:, 0], rows, looks):
        spacing = hi - lo + 0.08
        for k, i in enumerate(idx):
            _Robot(ax, trial.traj, geo, look.color).show(i, k * spacing)
        t = trial.traj["t"]
        ax.set_xticks(
            [k * spacing for k in range(len(idx))], [f"t = {t.iloc[i]:.3f} s" for i in idx]
        )
        ax.set(xlim=(lo - 0.02, (len(idx) - 1) * spacing + hi + 0.02), ylim=(bottom, top))
        ax.set_aspect("equal")
        ax.set_ylabel("z [m]")
        ax.set_title(plain(trial.label), loc="left", fontsize=9, color=look.color)
        ax.tick_params(axis="x", labelsize=8)
        ax.set_xlabel(
            "frames left to right in time (tick: frame time, at the frame's x = 0); "
            "within a frame x − x(stance toe at touchdown), to scale [m]",
            fontsize=8,
        )
    fig.suptitle(plain(title), fontsize=10)
    return fig


def snapshots(results: Results, scenario: str, out: Path) -> list[Figure]:
    """Snapshot strips (touchdown to liftoff) of each backend's best trial of ``scenario``."""
    trs = trials(results, best_rows(results, scenario))
    if not trs:
        return []
    fig = _strip(trs, whole=False, title=f"{scenario}: snapshots from touchdown to liftoff")
    return [
        Figure(
            "snapshots",
            "Snapshots of each backend's best trial (headline rows), evenly spaced from "
            "touchdown to liftoff and laid out left to right in time (as the paper's Figs. "
            "3, 4 and 6): torso (bar), legs (black), virtual leg r (blue), ground force on "
            "each stance toe (red, to one scale per row).",
            save_figure(fig, figure_path(out, scenario, "snapshots")),
            scenario,
        )
    ]


def _gif(trs: list[Trial], path: Path) -> tuple[Path, float]:
    """The animated GIF of ``trs`` on one clock; returns (path, slow-motion factor)."""
    from PIL import Image

    looks = styles(trs)
    start = min(float(tr.traj["t"].iloc[0]) for tr in trs)
    end = max(float(tr.traj["t"].iloc[-1]) for tr in trs)
    clock = np.linspace(start, end, ANIMATION_FRAMES)
    geos = [_Geometry.of(tr.traj) for tr in trs]
    bounds = [_extent(tr.traj, geo) for tr, geo in zip(trs, geos)]
    fig, axes = plt.subplots(
        1, len(trs), figsize=(3.4 * len(trs) + 0.4, 3.6), squeeze=False, layout="constrained"
    )
    robots = []
    for ax, tr, geo, look, (lo, hi, bottom, top) in zip(axes[0], trs, geos, looks, bounds):
        robots.append(_Robot(ax, tr.traj, geo, look.color))
        ax.set(xlim=(lo, hi), ylim=(bottom, top), ylabel="z [m]")
        ax.set_aspect("equal")
        ax.set_xlabel("x − x(toe at touchdown) [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(plain(tr.label), loc="left", fontsize=8, color=look.color)
    clock_text = fig.suptitle("t = 0.000 s", fontsize=9)
    moving = [clock_text, *(a for robot in robots for a in robot.artists())]
    for artist in moving:  # drawn per frame over a background drawn once (blitting)
        artist.set_animated(True)
    canvas = FigureCanvasAgg(fig)  # pixels to copy, whatever backend pyplot runs
    canvas.draw()
    fig.set_layout_engine("none")
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for now in clock:
        canvas.restore_region(background)
        for robot, tr in zip(robots, trs):
            t = tr.traj["t"].to_numpy(float)
            robot.show(max(int(np.searchsorted(t, now, side="right")) - 1, 0))
        clock_text.set_text(f"t = {now:.3f} s")
        for artist in moving:
            fig.draw_artist(artist)
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    plt.close(fig)
    w, h = frames[0].size
    sample = Image.new("RGB", (3 * w, h))  # one palette from the start, middle and end
    for k, f in enumerate((frames[0], frames[len(frames) // 2], frames[-1])):
        sample.paste(f, (k * w, 0))
    palette = sample.quantize(colors=64)
    images = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]

    def write(tmp: Path) -> None:
        images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=FRAME_MS, loop=0
        )

    step = (end - start) / max(ANIMATION_FRAMES - 1, 1)
    return write_atomic_with(path, write), (FRAME_MS / 1000) / step if step > 0 else 1.0


def animation(results: Results, scenario: str, out: Path) -> list[Figure]:
    """An animated GIF of each backend's best trial of ``scenario`` on one clock (screen)
    and its frame strip over the whole trial (print)."""
    trs = trials(results, best_rows(results, scenario))
    if not trs:
        return []
    gif, slow = _gif(trs, figure_path(out, scenario, "animation", ".gif"))
    strip = _strip(trs, whole=True, title=f"{scenario}: frames of the whole trial")
    return [
        Figure(
            "animation",
            f"Animation of each backend's best trial on one clock ({ANIMATION_FRAMES} frames "
            f"from the trajectory files, {slow:.0f}x slower than real time; a trial that "
            "ended, e.g. at its liftoff, holds its last pose). Drawing as in the snapshots.",
            gif,
            scenario,
            media="screen",
        ),
        Figure(
            "animation_frames",
            "Frames of the animation (the whole of each backend's best trial, evenly spaced "
            "in time, left to right).",
            save_figure(strip, figure_path(out, scenario, "animation_frames")),
            scenario,
            media="print",
        ),
    ]
