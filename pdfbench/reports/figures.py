"""Figures (PNG), drawn from records only. matplotlib is imported on first use."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..harness.records import RecordSet
from ..models import labels
from ..paper import PAPER_TABLES
from .pareto import front

__all__ = ["SURFACE_FIGS", "planning_figures", "control_figures", "bench_figures", "save"]

#: Paper figure numbers of the motion surfaces: (system, planner) -> figure.
SURFACE_FIGS = {
    ("cartpole", "beta"): 4,
    ("cartpole", "ocp"): 5,
    ("ballbot", "beta"): 8,
    ("ballbot", "ocp"): 9,
}
COLORS = {"beta": "tab:blue", "ocp": "tab:red"}
LABELS = {"beta": "Beta function", "ocp": "minimum-effort OCP"}
_DPI = 110


#: Marker size and opacity of a scatter of many cases (thousands of points stay legible).
SCATTER = {"s": 4, "alpha": 0.4}

#: Panels per row of a many-system figure: three stay readable at page width.
_PANELS_PER_ROW = 3


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path, *axes) -> Path:
    """Grid and legend on ``axes``, tight layout, write the PNG, free the figure.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : Path
        Destination PNG.
    *axes : matplotlib.axes.Axes
        Axes that get a grid and a legend.

    Returns
    -------
    Path
        ``path``.
    """
    plt = _plt()
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    # Fixed metadata: the same records give the same bytes.
    fig.savefig(path, dpi=_DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def _surface(d: pd.DataFrame, system: str, variant: str, planner: str, T: float, path: Path):
    plt = _plt()
    lab = labels(system)
    shifts = np.sort(d["shift"].unique())
    t = np.sort(d["t"].unique())
    tt, ss = np.meshgrid(t, shifts / math.pi)
    fig = plt.figure(figsize=(11, 4.6))
    (qf, qb), (uf, ub) = lab.coords, lab.coord_units
    for j, (col, name, unit) in enumerate((("q_f", qf, uf), ("q_b", qb, ub))):
        Z = d.pivot(index="shift", columns="t", values=col).loc[shifts, t].to_numpy()
        ax = fig.add_subplot(1, 2, j + 1, projection="3d")
        ax.plot_surface(
            tt,
            ss,
            Z,
            color=COLORS.get(planner, "tab:green"),
            alpha=0.8,
            linewidth=0.2,
            edgecolor="k",
            rstride=2,
            cstride=5,
        )
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"desired shift [pi {uf}]")
        ax.set_zlabel(f"{name} [{unit}]")
        ax.set_title(f"{name}(t)")
    n = SURFACE_FIGS.get((system, planner))
    head = f"Fig. {n}: " if n else ""
    fig.suptitle(f"{head}{system} ({variant}), {LABELS.get(planner, planner)} planner, T = {T:g} s")
    return save(fig, path)


def _cost_and_gap(sweeps: dict[str, pd.DataFrame], path: Path) -> Path:
    """J versus shift (with the printed points) and, below, the Beta/optimum gap."""
    plt = _plt()
    n = len(sweeps)
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 7.2), squeeze=False)
    for i, (tag, df) in enumerate(sweeps.items()):
        system = df["system"].iloc[0]
        ax, gx = axes[0, i], axes[1, i]
        ok = df[df["success"].astype(bool)]
        for planner, d in ok.groupby("planner"):
            ax.plot(
                d["shift"] / math.pi,
                d["J"],
                color=COLORS.get(planner, "k"),
                ls="-" if planner == "beta" else "--",
                label=f"{LABELS.get(planner, planner)}",
            )
        # The printed rows belong on every panel of the paper's system: the as-printed
        # variant and the corrected ones that the reproduction report compares with them.
        tab = PAPER_TABLES.get(system)
        if tab is not None:
            ks = np.array(sorted(tab))
            ax.plot(
                ks, [tab[k][0] for k in ks], "s", mfc="none", color="tab:red", label="paper, OCP"
            )
            ax.plot(ks, [tab[k][1] for k in ks], "x", color="tab:blue", label="paper, Beta")
        b = ok[ok["planner"] == "beta"].set_index("shift")["J"]
        o = ok[ok["planner"] == "ocp"].set_index("shift")["J"]
        both = b.index.intersection(o.index)
        both = both[both > 0]
        # Signed gap on a symmetric log scale: below zero the OCP's own grid error (default
        # N) exceeds the true Beta/optimum gap, and that must stay visible.
        gx.plot(
            both / math.pi,
            (b[both] - o[both]) / o[both],
            "o-",
            ms=3,
            color="k",
            label="ours: J_beta / J_ocp - 1",
        )
        if tab is not None:
            ks = np.array(sorted(tab))
            gx.plot(
                ks,
                [tab[k][1] / tab[k][0] - 1 for k in ks],
                "x",
                color="tab:purple",
                label="paper's printed rows",
            )
        gx.axhline(0.0, color="gray", lw=0.8)
        gx.set_yscale("symlog", linthresh=1e-10)
        unit, base = labels(system).coord_units
        ax.set_title(tag)
        ax.set_ylabel(f"J = 1/2 int u^2 dt [{base}^2/s^3]")  # u: the base acceleration
        gx.set_xlabel(f"desired shift [pi {unit}]")
        gx.set_ylabel("relative gap, Beta over OCP")
    save(fig, path, *axes.ravel())
    return path


def _runtime(sweeps: dict[str, pd.DataFrame], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    styles = ["-", "--", ":", "-."]
    for i, (tag, df) in enumerate(sweeps.items()):
        for planner, d in df[df["success"].astype(bool)].groupby("planner"):
            ax.semilogy(
                d["shift"] / math.pi,
                d["solve_time_s"] * 1e3,
                color=COLORS.get(planner, "k"),
                ls=styles[i % len(styles)],
                label=f"{tag}: {LABELS.get(planner, planner)}",
            )
    ax.set_xlabel("desired shift [pi fiber units]")
    ax.set_ylabel("median solve time [ms]")
    return save(fig, path, ax)


def _base_motions(surf: pd.DataFrame, path: Path) -> Path:
    """Both planners' base motions at the largest shift, one panel per model variant."""
    plt = _plt()
    tags = list(dict.fromkeys(surf["tag"]))
    fig, axes = plt.subplots(1, len(tags), figsize=(4.2 * len(tags), 3.6), squeeze=False)
    top = surf["shift"].max()
    for ax, tag in zip(axes[0], tags, strict=True):
        d = surf[(surf["tag"] == tag) & (surf["shift"] == top)]
        for planner, e in d.groupby("planner"):
            ax.plot(
                e["t"],
                e["q_b"],
                color=COLORS.get(planner, "k"),
                ls="-" if planner == "beta" else "--",
                label=LABELS.get(planner, planner),
            )
        ax.set_title(f"{tag}, shift {top / math.pi:.0f}pi")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("q_b [rad]")
    return save(fig, path, *axes[0])


def planning_figures(records: RecordSet, out: str | os.PathLike) -> list[Path]:
    """Figs. 4, 5, 8, 9 (and the other systems' surfaces), J and gap, runtime, base motions.

    Parameters
    ----------
    records : RecordSet
        The ``planning`` records.
    out : path
        Figure folder.

    Returns
    -------
    list of Path
        The PNGs written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    T = float(records.config["T"])
    surf = records["surfaces"]
    paths = []
    for (tag, system, variant, planner), d in surf.groupby(
        ["tag", "system", "variant", "planner"], sort=False
    ):
        n = SURFACE_FIGS.get((system, planner))
        name = f"fig{n}_{tag}_{planner}.png" if n else f"surfaces_{tag}_{planner}.png"
        paths.append(_surface(d, system, variant, planner, T, out / name))
    sweeps = {k[len("sweep_") :]: v for k, v in records.frames.items() if k.startswith("sweep_")}
    paths.append(_cost_and_gap(sweeps, out / "cost_vs_shift.png"))
    paths.append(_runtime(sweeps, out / "runtime_vs_shift.png"))
    paths.append(_base_motions(surf, out / "base_motions_20pi.png"))
    return paths


def _closed_loop(d: pd.DataFrame, system: str, title: str, paper_style: str, path: Path) -> Path:
    plt = _plt()
    lab = labels(system)
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    if paper_style == "Fig. 6":  # paper: cart solid, pendulum dashed
        styles = [("-", "tab:blue"), ("-", "tab:orange"), ("--", "tab:green"), ("--", "tab:red")]
    else:  # paper: hoop red solid, body blue solid
        styles = [("-", "tab:red"), ("-", "salmon"), ("-", "tab:blue"), ("-", "lightsteelblue")]
    for j, (col, (ls, c)) in enumerate(zip(("q_f", "dq_f", "q_b", "dq_b"), styles, strict=True)):
        ax.plot(d["t"], d[col], ls=ls, color=c, label=f"x{j + 1}: {lab.state_labels[j]}")
    ax.plot(d["t"], d["input"], "k--", lw=1, label=f"{lab.input_name} [{lab.input_unit}]")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("state / input")
    ax.set_title(title)
    return save(fig, path, ax)


def control_figures(records: RecordSet, out: str | os.PathLike) -> list[Path]:
    """Figs. 6 and 10, the other systems' closed loops, and the tracking figures.

    Parameters
    ----------
    records : RecordSet
        The ``control`` records.
    out : path
        Figure folder.

    Returns
    -------
    list of Path
        The PNGs written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    traj = records["control_figs_traj"]
    files = records["control_figs"].set_index("figure")["file"]
    cases = records.config["figures"]
    for (label, system), d in traj.groupby(["figure", "system"], sort=False):
        K = tuple(cases[label]["K"])
        title = f"{label}: {system} under FAT control, K = diag{K}"
        style = "Fig. 6" if "cartpole" in system else ""
        paths.append(_closed_loop(d, system, title, style, out / f"{files[label]}.png"))
    plt = _plt()
    tr = records["control_tracking_traj"]
    T = float(records.config["tracking_T"])
    for system, d in tr.groupby("system", sort=False):
        lab = labels(system)
        fig, axes = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
        ref = d[d["method"] == "FAT tracking"]
        axes[0].plot(ref["t"], ref["q_f_ref"], "k:", label="plan")
        axes[1].plot(ref["t"], ref["q_b_ref"], "k:", label="plan")
        for (name, e), c in zip(
            d.groupby("method", sort=False), ("tab:gray", "tab:blue", "tab:orange"), strict=False
        ):
            axes[0].plot(e["t"], e["q_f"], color=c, label=name)
            axes[1].plot(e["t"], e["q_b"], color=c, label=name)
        axes[0].set_ylabel(lab.state_labels[0])
        axes[1].set_ylabel(lab.state_labels[2])
        axes[1].set_xlabel("t [s]")
        axes[0].set_title(f"{system}: tracking a Beta plan on a mismatched plant")
        for a in axes:
            a.axvline(T, color="k", lw=0.5)
        paths.append(save(fig, out / f"tracking_{system}.png", *axes))
    return paths


def bench_figures(records: RecordSet, out: str | os.PathLike) -> list[Path]:
    """OCP runtime versus grid size, from the benchmark records.

    Parameters
    ----------
    records : RecordSet
        The ``bench`` records.
    out : path
        Figure folder.

    Returns
    -------
    list of Path
        The PNGs written (none if the benchmark has no scaling cases).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    b = records["bench"]
    scal = b[b["case"] == "ocp_N"].sort_values("N")
    if scal.empty:
        return []
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.loglog(scal["N"], scal["median_s"] * 1e3, "o-", color="tab:red", label="plan_ocp")
    ax.set_xlabel("shooting intervals N")
    ax.set_ylabel("median time [ms]")
    ax.set_title("OCP runtime versus grid size")
    return [save(fig, out / "ocp_scaling.png", ax)]


_GAP_FLOOR = 1e-12  # |gap| below this is drawn at the floor (log axis)


def pareto_figures(records: RecordSet, out: str | os.PathLike) -> list[Path]:
    """Runtime against |gap to the optimum|, one panel per system, the front drawn.

    Parameters
    ----------
    records : RecordSet
        The ``pareto`` records.
    out : path
        Figure folder.

    Returns
    -------
    list of Path
        ``[out/pareto.png]``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p, cfg = records["pareto"], records.config
    systems = list(dict.fromkeys(p["system"]))
    plt = _plt()
    cols = min(len(systems), _PANELS_PER_ROW)
    rows = -(-len(systems) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False)
    for ax, system in zip(axes.ravel(), systems, strict=False):
        d = p[p["system"] == system]
        gap = np.maximum(d["gap"].abs().to_numpy(), _GAP_FLOOR)
        t = d["median_s"].to_numpy() * 1e3
        on = front(d).to_numpy()
        order = np.argsort(t[on])
        ax.loglog(t[on][order], gap[on][order], "-", color="0.7", zorder=1, label="front")
        ax.scatter(t, gap, zorder=2, c=["tab:blue" if s else "tab:red" for s in d["success"]])
        for name, x, y in zip(d["planner"], t, gap, strict=True):
            ax.annotate(name, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
        ref = t[(d["planner"] == cfg["reference"]).to_numpy()]
        if ref.size:
            ax.axvline(
                ref[0] / cfg["speedup_target"], ls="--", color="C3", lw=0.8,
                label=f"{cfg['speedup_target']:g}x faster than {cfg['reference']}",
            )  # fmt: skip
        ax.axhline(cfg["gap_target"], ls=":", color="k", lw=0.8, label="gap target")
        ax.set_title(f"{system}, {cfg['shift_pi']:g}pi, T = {cfg['T']:g} s")
        ax.set_xlabel("median solve time [ms]")
        ax.set_ylabel(f"|J / J* - 1| (floor {_GAP_FLOOR:g})")
    for ax in axes.ravel()[len(systems) :]:
        ax.set_visible(False)
    return [save(fig, out / "pareto.png", *axes.ravel()[: len(systems)])]
