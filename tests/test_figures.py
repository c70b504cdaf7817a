"""Figures are drawn from records: the data behind them is checked, and so is what is drawn."""

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from pdfbench.harness.records import load
from pdfbench.paper import TABLE_I, TABLE_II
from pdfbench.reports import figures
from pdfbench.reports.figures import SURFACE_FIGS, _base_motions, planning_figures

RESULTS = Path(__file__).resolve().parents[1] / "results"


@pytest.fixture(scope="module")
def planning():
    return load(RESULTS, "planning")


def test_surface_records_are_rest_to_rest(planning):
    """Every surface of Figs. 4/5/8/9 starts at rest at 0 and ends at rest at the shift."""
    s = planning["surfaces"]
    for (_, _, shift), d in s.groupby(["tag", "planner", "shift"]):
        d = d.sort_values("t")
        assert d["q_f"].iloc[0] == pytest.approx(0.0, abs=1e-9)
        assert d["q_f"].iloc[-1] == pytest.approx(shift, abs=1e-5 * max(1.0, shift))
        assert abs(d["q_b"].iloc[0]) < 1e-9 and abs(d["q_b"].iloc[-1]) < 1e-6


def test_beta_and_ocp_surfaces_agree_as_the_paper_says(planning):
    s = planning["surfaces"]
    for tag, d in s.groupby("tag"):
        b = d[d["planner"] == "beta"].sort_values(["shift", "t"])["q_b"].to_numpy()
        o = d[d["planner"] == "ocp"].sort_values(["shift", "t"])["q_b"].to_numpy()
        assert np.max(np.abs(b - o)) < 0.1, tag


def test_sweep_records_cover_the_grid(planning):
    cfg = planning.config
    for name, df in planning.frames.items():
        if not name.startswith("sweep_"):
            continue
        for _, d in df.groupby("planner"):
            assert len(d) == cfg["n_shifts"] and d["success"].all()
            assert d["shift"].max() == pytest.approx(cfg["shift_max_pi"] * math.pi)


#: Fiber coordinate and unit of each system, as the paper names them (base: theta [rad]).
FIBER = {"cartpole": ("s", "m"), "inverted_cartpole": ("s", "m")}
PAPER = {"cartpole": TABLE_I, "ballbot": TABLE_II}


@pytest.fixture(scope="module")
def drawn(planning, tmp_path_factory):
    """Every planning figure, drawn from the records but not written: {file name: figure},
    and the (axes, X, Y, Z) of every surface, as passed to plot_surface."""
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d import Axes3D

    figs, surfaces = {}, []
    plot_surface = Axes3D.plot_surface

    def keep(ax, X, Y, Z, **kw):
        surfaces.append((ax, np.asarray(X), np.asarray(Y), np.asarray(Z)))
        return plot_surface(ax, X, Y, Z, **kw)

    def save(fig, path, *axes):
        figs[Path(path).name] = fig
        return path

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Axes3D, "plot_surface", keep)
        mp.setattr(figures, "save", save)
        paths = planning_figures(planning, tmp_path_factory.mktemp("figures"))
    assert [p.name for p in paths] == list(figs)
    yield figs, surfaces
    for fig in figs.values():
        plt.close(fig)


def _lines(ax):
    return {line.get_label(): line for line in ax.lines}


@pytest.mark.fast
def test_surface_figures_draw_the_records_named_as_the_paper(planning, drawn):
    figs, surfaces = drawn
    groups = planning["surfaces"].groupby(["tag", "system", "variant", "planner"])
    assert sum(n.startswith(("fig", "surfaces_")) for n in figs) == groups.ngroups == 16
    for (tag, system, variant, planner), d in groups:
        n = SURFACE_FIGS.get((system, planner))
        fig = figs[f"fig{n}_{tag}_{planner}.png" if n else f"surfaces_{tag}_{planner}.png"]
        title = fig._suptitle.get_text()
        head = f"Fig. {n}: " if n else ""
        assert title.startswith(f"{head}{system} ({variant}), ") and title.endswith("T = 10 s")
        assert ("Beta function" if planner == "beta" else "minimum-effort OCP") in title
        fiber, unit = FIBER.get(system, ("phi", "rad"))
        shifts, t = np.sort(d["shift"].unique()), np.sort(d["t"].unique())
        assert len(fig.axes) == 2
        for ax, col, z_label in zip(
            fig.axes, ("q_f", "q_b"), (f"{fiber} [{unit}]", "theta [rad]"), strict=True
        ):
            assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == (
                "t [s]",
                f"desired shift [pi {unit}]",
                z_label,
            )
            [(_, X, Y, Z)] = [s for s in surfaces if s[0] is ax]
            want = d.sort_values(["shift", "t"])[col].to_numpy().reshape(shifts.size, t.size)
            np.testing.assert_array_equal(Z, want)
            np.testing.assert_array_equal(X, np.tile(t, (shifts.size, 1)))
            np.testing.assert_allclose(Y[:, 0], shifts / math.pi, rtol=1e-15)


@pytest.mark.fast
def test_cost_figure_draws_the_sweeps_and_the_printed_rows(planning, drawn):
    fig = drawn[0]["cost_vs_shift.png"]
    sweeps = {k[len("sweep_") :]: v for k, v in planning.frames.items() if k.startswith("sweep_")}
    top, bottom = fig.axes[: len(sweeps)], fig.axes[len(sweeps) :]
    assert len(bottom) == len(sweeps) == 8
    for ax, gx, (tag, df) in zip(top, bottom, sweeps.items(), strict=True):
        system = df["system"].iloc[0]
        unit = FIBER.get(system, ("phi", "rad"))[1]
        assert ax.get_title() == tag and gx.get_xlabel() == f"desired shift [pi {unit}]"
        lines, J = _lines(ax), {}
        for planner, label in (("beta", "Beta function"), ("ocp", "minimum-effort OCP")):
            d = df[(df["planner"] == planner) & df["success"]]
            np.testing.assert_allclose(lines[label].get_xdata(), d["shift"] / math.pi, rtol=1e-15)
            np.testing.assert_array_equal(lines[label].get_ydata(), d["J"])
            J[planner] = d.set_index("shift")["J"]
        table = PAPER.get(system)
        assert ("paper, OCP" in lines) == ("paper, Beta" in lines) == (table is not None)
        if table is not None:
            ks = sorted(table)
            for label, j in (("paper, OCP", 0), ("paper, Beta", 1)):
                np.testing.assert_array_equal(lines[label].get_xdata(), ks)
                np.testing.assert_array_equal(lines[label].get_ydata(), [table[k][j] for k in ks])
        # the gap panel: J_beta / J_ocp - 1 where both planners solved a nonzero shift
        both = J["beta"].index.intersection(J["ocp"].index)
        both = both[both > 0]
        gap = _lines(gx)["ours: J_beta / J_ocp - 1"]
        np.testing.assert_allclose(gap.get_xdata(), both / math.pi, rtol=1e-15)
        want = J["beta"][both].to_numpy() / J["ocp"][both].to_numpy() - 1
        # a ratio here, a difference over J_ocp there: equal to rounding of a gap of order 1
        np.testing.assert_allclose(gap.get_ydata(), want, rtol=0, atol=1e-15)
        assert gx.get_yscale() == "symlog"


@pytest.mark.fast
def test_runtime_and_base_motion_figures_draw_the_records(planning, drawn):
    figs = drawn[0]
    [ax] = figs["runtime_vs_shift.png"].axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == (
        "desired shift [pi fiber units]",
        "median solve time [ms]",
    )
    lines = _lines(ax)
    for name, df in planning.frames.items():
        if not name.startswith("sweep_"):
            continue
        for planner, label in (("beta", "Beta function"), ("ocp", "minimum-effort OCP")):
            d = df[(df["planner"] == planner) & df["success"]]
            line = lines[f"{name[len('sweep_') :]}: {label}"]
            np.testing.assert_allclose(line.get_ydata(), d["solve_time_s"] * 1e3, rtol=1e-15)
    s = planning["surfaces"]
    top = s["shift"].max()
    assert top == pytest.approx(20 * math.pi)
    panels = figs["base_motions_20pi.png"].axes
    assert [a.get_title() for a in panels] == [f"{tag}, shift 20pi" for tag in s["tag"].unique()]
    for a in panels:
        tag = a.get_title().split(",")[0]
        assert (a.get_xlabel(), a.get_ylabel()) == ("t [s]", "q_b [rad]")
        lines = _lines(a)
        for planner, label in (("beta", "Beta function"), ("ocp", "minimum-effort OCP")):
            e = s[(s["tag"] == tag) & (s["shift"] == top) & (s["planner"] == planner)]
            np.testing.assert_array_equal(lines[label].get_xdata(), e["t"])
            np.testing.assert_array_equal(lines[label].get_ydata(), e["q_b"])


def _pixels(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path)


@pytest.mark.fast
def test_written_png_shows_the_data_and_changes_with_it(planning, tmp_path):
    """The written PNG: its size, not blank, both planners' colours, the same bytes for the
    same records and other pixels when a record changes."""
    s = planning["surfaces"]
    one = s[s["tag"] == "cartpole"]
    a = _base_motions(one, tmp_path / "a.png")
    b = _base_motions(one.copy(), tmp_path / "b.png")
    bent = one.copy()
    bent.loc[bent["planner"] == "beta", "q_b"] *= 0.5
    c = _base_motions(bent, tmp_path / "c.png")
    img = _pixels(a)
    assert img.shape[:2] == (round(3.6 * 110), round(4.2 * 110))  # figsize x dpi
    rgb = img[..., :3]
    assert (rgb.min(axis=2) < 0.9).mean() > 0.01  # more than a frame of ink
    for colour in ("tab:blue", "tab:red"):  # beta solid blue, OCP dashed red
        want = np.array(to_rgb(colour))
        assert (np.abs(rgb - want).max(axis=2) < 0.02).sum() > 100, colour
    assert a.read_bytes() == b.read_bytes()
    assert not np.array_equal(img, _pixels(c))


def test_report_draws_every_committed_figure(tmp_path):
    res = tmp_path / "results"
    shutil.copytree(RESULTS, res)
    shutil.rmtree(res / "figures")
    r = subprocess.run(
        [sys.executable, "-m", "pdfbench", "report", "--out", str(res)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    drawn = sorted(p.name for p in (res / "figures").iterdir())
    assert drawn == sorted(p.name for p in (RESULTS / "figures").iterdir())
    # and draws them as committed: the same records give the same picture (byte-identical
    # on the machine that drew them). Another platform's text rendering may move a few edge
    # pixels; a changed curve moves more (a flipped gap curve: 3 % of cost_vs_shift.png).
    for name in drawn:
        new, old = _pixels(res / "figures" / name), _pixels(RESULTS / "figures" / name)
        assert new.shape == old.shape, name
        moved = (np.abs(new - old).max(axis=-1) > 0.1).mean()
        assert moved <= 0.005, f"{name}: {moved:.2%} of the pixels differ from the committed"


@pytest.mark.slow
def test_figures_command_end_to_end(tmp_path):
    """`pdfbench figures` recomputes the planning study and draws from its records."""
    r = subprocess.run(
        [sys.executable, "-m", "pdfbench", "figures", "--out", str(tmp_path), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert r.returncode == 0, r.stderr
    assert load(tmp_path, "planning").frames.keys() == load(RESULTS, "planning").frames.keys()
    assert (tmp_path / "figures" / "fig4_cartpole_beta.png").exists()


def test_plotting_does_not_import_matplotlib_at_import_time():
    code = "import sys, pdfbench, pdfbench.reports.figures; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "False"
