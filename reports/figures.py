"""Report figures (matplotlib, Agg): analogs of Figs. 3, 4 and 6, step-time CDF, problem size."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from reports.plotting import plain, plt, save_figure
from reports.results import Results

__all__ = ["make_figures"]

_COLORS = {
    "decoupled": "tab:blue",
    "feedback_linearizing": "tab:orange",
    "traction_qp": "tab:green",
    "mpc": "tab:purple",
}


def _label(row: pd.Series) -> str:
    return plain(" / ".join(p for p in (row["backend"], row["solver"], row["variant"]) if p))


def _ran(results: Results, scenario: str) -> pd.DataFrame:
    df = results.summary
    return df[(df["scenario"] == scenario) & (df["status"] == "ok")]


def _stance(traj: pd.DataFrame) -> pd.DataFrame:
    cols = [c for c in traj.columns if c.startswith("contact_") and c != "contact_mode"]
    return traj[traj[cols].any(axis=1)] if cols else traj


def fig3(results: Results, out: Path) -> Path | None:
    """Hopper: pitch; virtual CoM vs physical CoM vs SLIP (relative to the toe); alpha."""
    rows = _ran(results, "hopper_slip")
    if rows.empty:
        return None
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
    slip_drawn = False
    for _, row in rows.iterrows():
        traj = results.trajectory(row["scenario"], row["backend"], row["solver"], row["variant"])
        if traj is None:
            continue
        color = _COLORS.get(row["backend"], "k")
        ax[0].plot(traj["t"], traj["phi"], color=color, label=_label(row))
        st = _stance(traj)
        ax[1].plot(st["rx"], st["rz"], color=color, label=f"virtual CoM, {_label(row)}")
        ax[1].plot(
            st["px"] - st["toe0_x"],
            st["pz"] - st["toe0_z"],
            color=color,
            ls=":",
            label=f"physical CoM, {_label(row)}",
        )
        if not slip_drawn and "slip_x" in traj:
            ax[1].plot(traj["slip_x"], traj["slip_z"], "m--", label="SLIP (26)")
            slip_drawn = True
        alpha = st["rx"] * st["rvz"] - st["rz"] * st["rvx"]
        ax[2].plot(st["t"], alpha, color=color)
    targets = pd.to_numeric(rows["pitch_target"], errors="coerce").dropna()
    if len(targets):
        ax[0].axhline(targets.iloc[0], color="grey", ls="--")
    ax[0].set(xlabel="t [s]", ylabel="phi [rad]", title="pitch")
    ax[1].set(xlabel="x rel. toe [m]", ylabel="z rel. toe [m]", title="CoM traces")
    ax[1].set_aspect("equal", "datalim")
    ax[2].set(xlabel="t [s]", ylabel="alpha [m^2/s]", title="angular momentum (31)")
    ax[0].legend(fontsize=7)
    ax[1].legend(fontsize=6)
    return save_figure(fig, out / "fig3_hopper.png")


def fig4(results: Results, out: Path, variant: str) -> Path | None:
    """Leap: template states per backend overlaid (rho, rdot_x, rdot_z, chi_p, alpha, phi)."""
    rows = _ran(results, "monoped_leap")
    rows = rows[rows["variant"] == variant]
    if rows.empty:
        return None
    fig, ax = plt.subplots(2, 3, figsize=(12, 6))
    ax = ax.ravel()
    for _, row in rows.iterrows():
        traj = results.trajectory(row["scenario"], row["backend"], row["solver"], row["variant"])
        if traj is None:
            continue
        color = _COLORS.get(row["backend"], "k")
        st = _stance(traj)
        kw = {
            "color": color,
            "label": _label(row),
            "ls": "-" if row["solver"] in ("", "daqp") else "--",
        }
        ax[0].plot(st["t"], np.hypot(st["rx"], st["rz"]), **kw)
        ax[1].plot(traj["t"], traj["vx"], **kw)
        ax[2].plot(traj["t"], traj["vz"], **kw)
        if "chi" in st:
            ax[3].plot(st["t"], st["chi"], **kw)
        ax[4].plot(st["t"], st["rx"] * st["rvz"] - st["rz"] * st["rvx"], **kw)
        ax[5].plot(traj["t"], traj["phi"], **kw)
    target = rows.iloc[0]
    ax[1].axhline(target["target_vx"], color="grey", ls="--")
    ax[2].axhline(target["target_vz"], color="grey", ls="--")
    ax[5].axhline(target["pitch_target"], color="grey", ls="--")
    titles = [
        "virtual leg length rho [m]",
        "xdot [m/s]",
        "zdot [m/s]",
        "chi_p (30)",
        "alpha (31) [m^2/s]",
        "phi [rad]",
    ]
    for a, title in zip(ax, titles):
        a.set(title=title, xlabel="t [s]")
    ax[0].legend(fontsize=6)
    return save_figure(fig, out / f"fig4_leap_{variant}.png")


def fig4_snapshots(results: Results, out: Path) -> Path | None:
    """Snapshots of the monoped with the virtual leg (decoupled, improved variant), when the
    summary has that trial as run (a trajectory file alone is not a result)."""
    rows = _ran(results, "monoped_leap")
    if rows[(rows["backend"] == "decoupled") & (rows["variant"] == "improved")].empty:
        return None
    traj = results.trajectory("monoped_leap", "decoupled", "", "improved")
    if traj is None:
        return None
    st = _stance(traj)
    if st.empty:
        return None
    fig, ax = plt.subplots(figsize=(10, 3.2))
    for i in np.linspace(0, len(st) - 1, 7).astype(int):
        s = st.iloc[i]
        c, sn = math.cos(s["phi"]), math.sin(s["phi"])
        half = 0.18
        ax.plot(
            [s["px"] - half * c, s["px"] + half * c],
            [s["pz"] - half * sn, s["pz"] + half * sn],
            "k-",
            lw=4,
        )
        ax.plot([s["hip0_x"], s["toe0_x"]], [s["hip0_z"], s["toe0_z"]], "k-", lw=1.5)
        ax.plot(
            [s["toe0_x"], s["toe0_x"] + s["rx"]], [s["toe0_z"], s["toe0_z"] + s["rz"]], "b-", lw=1.2
        )
    ax.axhline(0, color="grey", lw=0.8)
    ax.set_aspect("equal")
    ax.set(
        title="monoped leap, decoupled + improved template: body, leg (black), virtual leg (blue)",
        xlabel="x [m]",
        ylabel="z [m]",
    )
    return save_figure(fig, out / "fig4_snapshots.png")


def fig6(results: Results, out: Path) -> Path | None:
    """Biped: pitch and CoM velocity per case and backend."""
    rows = _ran(results, "biped_leap")
    if rows.empty:
        return None
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
    for _, row in rows.iterrows():
        traj = results.trajectory(row["scenario"], row["backend"], row["solver"], row["variant"])
        if traj is None:
            continue
        kw = {
            "color": _COLORS.get(row["backend"], "k"),
            "label": _label(row),
            "ls": "-" if row["variant"] == "unlevel" else "--",
        }
        ax[0].plot(traj["t"], traj["phi"], **kw)
        ax[1].plot(traj["t"], traj["vx"], **kw)
        ax[2].plot(traj["t"], traj["vz"], **kw)
    first = rows.iloc[0]
    ax[1].axhline(first["target_vx"], color="grey", ls=":")
    ax[2].axhline(first["target_vz"], color="grey", ls=":")
    for a, title in zip(ax, ["phi [rad]", "xdot [m/s]", "zdot [m/s]"]):
        a.set(title=title, xlabel="t [s]")
    ax[0].legend(fontsize=6)
    return save_figure(fig, out / "fig6_biped.png")


def step_time_cdf(results: Results, out: Path) -> Path | None:
    """Per backend / solver CDF of the controller time per step (log axis)."""
    df = results.summary[results.summary["status"] == "ok"]
    fig, ax = plt.subplots(figsize=(7, 4))
    drawn = False
    for (backend, solver), group in df.groupby(["backend", "solver"]):
        times = []
        for _, row in group.iterrows():
            traj = results.trajectory(row["scenario"], backend, solver, row["variant"])
            if traj is not None:
                times.append(traj["step_time_us"].to_numpy())
        if not times:
            continue
        t = np.sort(np.concatenate(times))
        ax.plot(
            t,
            np.arange(1, len(t) + 1) / len(t),
            color=_COLORS.get(backend, "k"),
            ls="-" if solver in ("", "daqp") else "--",
            label=plain(" / ".join(p for p in (backend, solver) if p)),
        )
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.axvline(1000, color="red", ls=":", label="1 ms deadline")
    ax.set_xscale("log")
    ax.set(
        xlabel="controller time per step [us]",
        ylabel="fraction of steps",
        title="step-time CDF (all scenarios)",
    )
    ax.legend(fontsize=7)
    return save_figure(fig, out / "step_time_cdf.png")


def problem_size(results: Results, out: Path) -> Path | None:
    """Nonzeros per backend problem, with the paper's 11 and ~70000 marked."""
    df = results.summary[(results.summary["status"] == "ok")].dropna(subset=["qp_nnz"])
    if df.empty:
        return None
    labels, values = [], []
    for (scenario, backend), g in df.groupby(["scenario", "backend"]):
        labels.append(f"{backend}\n{scenario}")
        values.append(float(g["qp_nnz"].iloc[0]))
    mpc = results.claims.get("mpc_paper_form")
    if mpc:
        labels.append("mpc paper form\nmonoped_leap")
        values.append(float(mpc["nnz_H"]))
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.bar(range(len(values)), values, color="tab:gray")
    ax.set_xticks(range(len(values)), labels, fontsize=7)
    ax.set_yscale("log")
    ax.axhline(11, color="tab:green", ls="--", label="paper: QP, 11")
    ax.axhline(70000, color="tab:purple", ls="--", label="paper: MPC, ~70000")
    ax.set(ylabel="nonzeros", title="problem size")
    ax.legend(fontsize=7)
    return save_figure(fig, out / "problem_size.png")


def make_figures(results: Results, out: Path) -> list[tuple[str, Path]]:
    """Write every figure that the results allow; returns (caption, path) pairs."""
    out.mkdir(parents=True, exist_ok=True)
    made = [
        (
            "Fig. 3 analog: anchored Raibert hopper (virtual CoM solid, physical dotted, SLIP "
            "dashed)",
            fig3(results, out),
        ),
    ]
    for variant in ("paper", "improved"):
        made.append(
            (
                f"Fig. 4 analog: monoped leap, {variant} template controller, backends "
                "overlaid (dashed: other solvers)",
                fig4(results, out, variant),
            )
        )
    made.append(("Fig. 4 snapshots", fig4_snapshots(results, out)))
    made.append(
        (
            "Fig. 6 analog: biped leap (solid: unlevel pitch, dashed: uneven footing)",
            fig6(results, out),
        )
    )
    made.append(("Controller time per step, CDF", step_time_cdf(results, out)))
    made.append(("Problem size (nonzeros, log scale)", problem_size(results, out)))
    return [(caption, path) for caption, path in made if path is not None]
