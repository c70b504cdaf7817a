"""Animations of plans: the system drawn to scale, moving along its plan.

Every system is drawn from a *geometry function* ``fn(model, x) -> {part: points}`` that
maps one state ``x = (q_f, q_f', q_b, q_b')`` to named polylines in metres. They live with
the models (``pdfbench.models.drawing``): ``pdfbench.models.GEOMETRY`` holds one per
built-in system, keyed by the model's name, and a system of your own
(:func:`pdfbench.models.from_lagrangian`) is drawn by passing ``geometry=`` or by
:func:`pdfbench.models.register_geometry` (re-exported here as :func:`register_geometry`,
its old home). :func:`animate_plans` writes a GIF (through Pillow, no external program),
an MP4 (where ffmpeg is on the PATH) or, with ``still=t``, one PNG frame; :class:`Scene`
is the figure both use, one panel per plan side by side, with the time and the physical
input shown.

matplotlib is imported on first use.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..models.drawing import Geometry, find_geometry, geometry, register_geometry
from ..planning.plan import Plan
from ..validation import (
    InputError,
    InputTypeError,
    integer,
    output_folder,
    real,
    replaceable_file,
    temporary_beside,
)

__all__ = [
    "Scene",
    "animate_plans",
    "register_geometry",
    "mp4_available",
]

COLORS = {"beta": "tab:blue", "ocp": "tab:red"}


def _check_plans(plans) -> list:
    if isinstance(plans, Plan):
        plans = [plans]
    if not isinstance(plans, Sequence) or not plans:
        raise InputTypeError("plans must be a Plan or a non-empty sequence of Plans")
    for i, p in enumerate(plans):
        if not isinstance(p, Plan):
            raise InputTypeError(f"plans[{i}] must be a Plan, got {type(p).__name__}")
        if p.trajectory is None:
            raise InputError(f"the {p.planner} plan has no trajectory to draw: {p.message}")
    if len(plans) > 4:
        raise InputError(f"at most 4 plans side by side, got {len(plans)}")
    return list(plans)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_STYLE = {
    "ground": dict(color="0.55", lw=1.0),
    "cart": dict(color="0.2", lw=1.8),
    "wheel": dict(color="0.2", lw=1.8),
    "spoke": dict(color="0.35", lw=1.2),
}


class Scene:
    """One figure drawing plans side by side; :meth:`update` moves it to a time.

    Each plan gets a panel, drawn to scale (equal axes, metres) and titled with its
    planner; below, the physical input of every plan against time with a cursor. Every
    drawn part is a ``matplotlib.lines.Line2D`` whose gid is ``"<planner>/<part>"`` (e.g.
    ``"beta/pole"``), so its drawn coordinates can be read back with ``get_data()``. When
    the motion is much wider than the system, the view follows it and the floor carries
    tick marks every ``spacing`` metres.

    Parameters
    ----------
    plans : Plan or sequence of Plan
        Plans with trajectories (at most 4), e.g. the Beta plan and the OCP's.
    geometry : callable, optional
        ``fn(model, x) -> {part: points}``; default ``pdfbench.models.GEOMETRY[model.name]``.
    times : array_like, optional
        Frame times [s] used to size the view; default 121 points over the longest plan.
    dpi : int, default 80
        Resolution of the figure.

    Attributes
    ----------
    plans : list of Plan
        The plans drawn.
    figure : matplotlib.figure.Figure
        The figure.
    lines : dict of str to matplotlib.lines.Line2D
        Drawn parts by gid.
    T : float
        Duration of the longest plan [s].
    """

    def __init__(self, plans, geometry: Geometry | None = None, times=None, dpi: int = 80):
        self.plans = _check_plans(plans)
        self.T = max(p.T for p in self.plans)
        dpi = integer(dpi, "dpi", 20, 600)
        models = [p.trajectory.model for p in self.plans]
        self._fns = [find_geometry(m.name, geometry) for m in models]
        self._models = models
        tt = np.linspace(0.0, self.T, 121) if times is None else np.asarray(times, float)
        plt = _plt()
        n = len(self.plans)
        self.figure = fig = plt.figure(figsize=(3.6 * n + 0.4, 4.6), dpi=dpi)
        grid = fig.add_gridspec(2, n, height_ratios=(3.2, 1.0), hspace=0.45)
        self.lines: dict[str, object] = {}
        self._axes, self._texts, self._views = [], [], []
        labels = self._labels()
        strip = fig.add_subplot(grid[1, :])
        for i, (plan, label) in enumerate(zip(self.plans, labels, strict=True)):
            ax = fig.add_subplot(grid[0, i])
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]", fontsize=8)
            ax.tick_params(labelsize=7)
            if i == 0:
                ax.set_ylabel("y [m]", fontsize=8)
            color = COLORS.get(plan.planner, f"C{i}")
            note = "" if plan.success else " (FAILED)"
            ax.set_title(f"{plan.system}, {plan.planner}{note}: J = {plan.J:.4g}", fontsize=9)
            self._views.append(self._view(i, tt))
            first = self._parts(i, 0.0)
            for name, pts in first.items():
                style = _STYLE.get(name, dict(color=color, lw=2.6))
                if name == "ground":
                    (ln,) = ax.plot(*self._ground(i, pts).T, zorder=0, **style)
                elif len(pts) == 1:
                    (ln,) = ax.plot(*pts.T, "o", ms=4, color=style["color"], zorder=3)
                else:
                    (ln,) = ax.plot(*pts.T, solid_capstyle="round", zorder=2, **style)
                ln.set_gid(f"{label}/{name}")
                self.lines[f"{label}/{name}"] = ln
            self._texts.append(
                ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=8)
            )
            self._axes.append(ax)
            t = np.linspace(0.0, plan.T, 241)
            strip.plot(t, plan.physical_input(t), color=color, lw=1.2, label=label)
        model = models[0]
        strip.set_xlabel("t [s]", fontsize=8)
        strip.set_ylabel(f"{model.input_name} [{model.input_unit}]", fontsize=8)
        strip.tick_params(labelsize=7)
        strip.grid(alpha=0.3)
        if n > 1:
            strip.legend(fontsize=7, loc="upper right")
        self._cursor = strip.axvline(0.0, color="0.3", lw=0.8)
        self._strip = strip
        self.update(0.0)

    def _labels(self) -> list[str]:
        names = [p.planner for p in self.plans]
        return [n if names.count(n) == 1 else f"{n}{i}" for i, n in enumerate(names)]

    def _state(self, i: int, t: float) -> tuple[np.ndarray, float]:
        plan = self.plans[i]
        tc = min(max(float(t), 0.0), plan.T)
        x, _ = plan.sample(np.array([tc]))
        return x[0], float(plan.physical_input(np.array([tc]))[0])

    def _parts(self, i: int, t: float) -> dict[str, np.ndarray]:
        return geometry(self._models[i], self._state(i, t)[0], self._fns[i])

    def _view(self, i: int, times: np.ndarray) -> dict:
        """Limits of panel i: fixed if the whole motion fits, else following the system."""
        lo, hi, centres = np.full(2, np.inf), np.full(2, -np.inf), []
        size = 0.0
        for t in times:
            body = [p for n, p in self._parts(i, t).items() if n != "ground"]
            pts = np.vstack(body)
            a, b = pts.min(axis=0), pts.max(axis=0)
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
            size = max(size, float(np.max(b - a)))
            centres.append(0.5 * (a + b))
        size = max(size, 1e-3)
        pad = 0.15 * size
        follow = (hi[0] - lo[0]) > 2.5 * size
        width = 1.6 * size if follow else hi[0] - lo[0] + 2 * pad
        half = 0.5 * max(width, hi[1] - lo[1] + 2 * pad)
        spacing = float(10 ** math.floor(math.log10(size / 2)))
        return dict(
            follow=follow,
            lo=lo - pad,
            hi=hi + pad,
            half=half,
            ymid=0.5 * (lo[1] + hi[1]),
            spacing=spacing,
            span=(lo[0] - 2 * size, hi[0] + 2 * size),
        )

    def _ground(self, i: int, pts: np.ndarray) -> np.ndarray:
        """The floor across the whole motion, with ticks every ``spacing`` metres."""
        v = self._views[i]
        y = float(pts[0, 1])
        a, b = v["span"]
        ticks = np.arange(math.floor(a / v["spacing"]), math.ceil(b / v["spacing"]) + 1)
        h = 0.25 * v["spacing"]
        seg = [(a, y)]
        for k in ticks * v["spacing"]:
            seg += [(k, y), (k - h, y - h), (k, y)]
        seg.append((b, y))
        return np.array(seg)

    def update(self, t: float) -> list:
        """Move every panel to time ``t``.

        Parameters
        ----------
        t : float
            Time [s]; a plan shorter than ``t`` rests at its final state.

        Returns
        -------
        list of matplotlib.artist.Artist
            The artists changed.
        """
        t = float(t)
        changed = []
        for i, (ax, label) in enumerate(zip(self._axes, self._labels(), strict=True)):
            x, f = self._state(i, t)
            parts = geometry(self._models[i], x, self._fns[i])
            for name, pts in parts.items():
                ln = self.lines.get(f"{label}/{name}")
                if ln is None or name == "ground":
                    continue
                ln.set_data(pts[:, 0], pts[:, 1])
                changed.append(ln)
            v = self._views[i]
            if v["follow"]:
                cx = float(np.mean(np.vstack([p for n, p in parts.items() if n != "ground"])[:, 0]))
                ax.set_xlim(cx - v["half"], cx + v["half"])
            else:
                cx = 0.5 * (v["lo"][0] + v["hi"][0])
                ax.set_xlim(cx - v["half"], cx + v["half"])
            ax.set_ylim(v["ymid"] - v["half"], v["ymid"] + v["half"])
            m = self._models[i]
            if abs(f) < 1e-9 * max(1.0, abs(self.plans[i].input_peak)):
                f = 0.0  # rounding noise at rest, not an input
            self._texts[i].set_text(
                f"t = {t:5.2f} s\n{m.input_name} = {f:+.3g} {m.input_unit}\n"
                f"{m.coords[0]} = {x[0]:.3g} {m.coord_units[0]}"
            )
            changed.append(self._texts[i])
        self._cursor.set_xdata([t, t])
        changed.append(self._cursor)
        return changed

    def close(self) -> None:
        """Free the figure."""
        _plt().close(self.figure)


def mp4_available() -> bool:
    """Whether MP4 files can be written (ffmpeg found by matplotlib).

    Returns
    -------
    bool
        True if matplotlib's ffmpeg writer is available.
    """
    from matplotlib import animation

    return bool(animation.FFMpegWriter.isAvailable())


def _writer(path: Path, fps: int):
    from matplotlib import animation

    suffix = path.suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if not mp4_available():
        raise InputError(f"{path.name}: MP4 needs ffmpeg on the PATH (not found); write a .gif")
    return animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])


def animate_plans(
    plans,
    path,
    *,
    geometry: Geometry | None = None,
    fps: int = 12,
    frames: int | None = None,
    dpi: int = 80,
    still: float | None = None,
) -> Path:
    """Animate plans side by side and write a GIF, an MP4 or one still PNG frame.

    Parameters
    ----------
    plans : Plan or sequence of Plan
        Plans with trajectories (at most 4), e.g. ``[beta_plan, ocp_plan]``.
    path : str or os.PathLike
        Output file: ``.gif`` (Pillow), ``.mp4`` (needs ffmpeg) or, with ``still``, ``.png``.
    geometry : callable, optional
        ``fn(model, x) -> {part: points}`` for a system not in ``pdfbench.models.GEOMETRY``.
    fps : int, default 12
        Frames per second of the file (1..60).
    frames : int, optional
        Number of frames (2..2000); default one per ``1/fps`` s of the longest plan, so
        that the file plays in real time (at most 600).
    dpi : int, default 80
        Resolution (20..600).
    still : float, optional
        Write only the frame at this time [s] (a PNG).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        A plan without a trajectory, an unknown system drawing, a bad suffix, MP4 without
        ffmpeg, a time outside the plans, or bad numbers (InputTypeError for bad types).
    """
    if not isinstance(path, (str, os.PathLike)) or isinstance(path, bytes):
        raise InputTypeError(f"path must be a file path, got {type(path).__name__}")
    out = Path(path)
    suffixes = (".png",) if still is not None else (".gif", ".mp4")
    if out.suffix.lower() not in suffixes:
        raise InputError(f"path must end in {' or '.join(suffixes)}, got {str(out)!r}")
    output_folder(out.parent if str(out.parent) else ".", "path's folder")
    replaceable_file(out)
    plans = _check_plans(plans)
    T = max(p.T for p in plans)
    fps = integer(fps, "fps", 1, 60)
    if frames is None:
        n = min(int(round(T * fps)) + 1, 600)
    else:
        n = integer(frames, "frames", 2, 2000)
    times = np.linspace(0.0, T, n)
    if still is not None:
        ts = real(still, "still")
        if not 0.0 <= ts <= T:
            raise InputError(f"still must lie in [0, {T:g}] s, got {ts:g}")
        times = np.union1d(times[:: max(1, n // 60)], [ts])
    scene = Scene(plans, geometry, times=times, dpi=dpi)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        tmp = temporary_beside(out, suffix=f".tmp{out.suffix}")
        if still is not None:
            scene.update(ts)
            scene.figure.savefig(tmp, dpi=scene.figure.dpi)
        else:
            writer = _writer(out, fps)
            # the writer's own loop: FuncAnimation would draw every frame twice
            with writer.saving(scene.figure, tmp, dpi=scene.figure.dpi):
                for t in times:
                    scene.update(t)
                    writer.grab_frame()
        os.replace(tmp, out)
    finally:
        scene.close()
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return out
