"""Animations: the drawn bodies are where the plan's state puts them.

Positions are read back from the matplotlib artists the animation draws (``get_data()``)
and compared with positions computed here, independently, from x(t) and the parameters.
"""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import pdfbench
from pdfbench import models
from pdfbench.models import GEOMETRY
from pdfbench.reports.animate import Scene, animate_plans
from pdfbench.validation import InputError, InputTypeError
from tests.helpers import run

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "pdfbench-rollingpendulum" / "src" / "pdfbench_rollingpendulum"
EXAMPLE = EXAMPLE / "rolling_pendulum.py"
TIMES = (0.0, 1.3, 2.5, 3.7, 5.0)


def _example():
    spec = importlib.util.spec_from_file_location("rolling_pendulum_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def plans():
    out = {
        name: pdfbench.plan_beta(models.make(name), 2 * np.pi, T=5.0)
        for name in GEOMETRY
        if name in models.SYSTEMS
    }
    out["rolling_pendulum"] = pdfbench.plan_beta(_example().rolling_pendulum(), 2 * np.pi, T=5.0)
    for p in out.values():
        assert p.success, p.message
    return out


def _drawn(scene, t):
    scene.update(t)
    lines = {ln.get_gid(): ln for ax in scene.figure.axes for ln in ax.lines if ln.get_gid()}
    return {k: np.column_stack(ln.get_data()) for k, ln in lines.items()}


def _unit(a):
    return np.array([math.sin(a), math.cos(a)])


def _expected(system, x, p):
    """Independent positions: {part: (first point, last point)} and rolling-wheel facts."""
    qf, qb = x[0], x[2]
    if system in ("cartpole", "inverted_cartpole"):
        up = 1.0 if system == "inverted_cartpole" else -1.0  # the pole stands or hangs
        pivot = np.array([qf, 0.0])
        return {"pivot": pivot, "tip": pivot + up * 2 * p["l"] * _unit(qb), "centre": pivot}
    if system == "hoop_pendulum":
        o = np.zeros(2)
        tip = 2 * p["l"] * np.array([math.sin(qb), -math.cos(qb)])
        return {
            "pivot": o,
            "tip": tip,
            "centre": o,
            "rim": p["R"] * np.array([math.sin(qf), -math.cos(qf)]),
        }
    c = np.array([p["R"] * qf, p["R"]])  # rolling without slipping: axle at R phi
    sign = 1.0 if system in ("segway", "upright_ballbot") else -1.0  # above, or hanging
    rim = c - p["R"] * _unit(qf)  # the rim point that touched the floor at phi = 0
    return {"pivot": c, "tip": c + sign * 2 * p["l"] * _unit(qb), "centre": c, "rim": rim}


@pytest.mark.parametrize(
    "system", [*(g for g in GEOMETRY if g in models.SYSTEMS), "rolling_pendulum"]
)
def test_drawn_geometry_matches_the_state(plans, system):
    plan = plans[system]
    p = plan.params
    scene = Scene(plan, dpi=30)
    try:
        for t in TIMES:
            d = _drawn(scene, t)
            x = plan.sample(np.array([t]))[0][0]
            e = _expected(system, x, p)
            cart = system in ("cartpole", "inverted_cartpole")
            pole = d["beta/pole"] if cart else d["beta/body"]
            np.testing.assert_allclose(pole[0], e["pivot"], atol=1e-12)
            np.testing.assert_allclose(pole[-1], e["tip"], atol=1e-12)
            assert np.hypot(*(pole[-1] - pole[0])) == pytest.approx(2 * p["l"], rel=1e-12)
            if cart:
                corners = d["beta/cart"][:4]
                np.testing.assert_allclose(corners.mean(axis=0), e["centre"], atol=1e-12)
                continue
            wheel = d["beta/wheel"]
            np.testing.assert_allclose(
                np.hypot(*(wheel - e["centre"]).T), p["R"], rtol=1e-12
            )  # a circle of radius R about the axle
            np.testing.assert_allclose(d["beta/spoke"][-1], e["rim"], atol=1e-12)
            if system != "hoop_pendulum":  # it touches the floor where it rolled to
                assert wheel[:, 1].min() == pytest.approx(0.0, abs=1e-3 * p["R"])
                np.testing.assert_allclose(wheel[:-1, 0].mean(), p["R"] * x[0], atol=1e-12)
    finally:
        scene.close()


def test_time_and_input_are_shown(plans):
    plan = plans["cartpole"]
    scene = Scene(plan, dpi=30)
    try:
        scene.update(1.3)
        text = scene.figure.axes[1].texts[0].get_text()
        f = plan.physical_input(np.array([1.3]))[0]
        assert "t =  1.30 s" in text and f"f = {f:+.3g} N" in text
    finally:
        scene.close()


def test_side_by_side_gif_and_still(tmp_path, plans):
    beta = plans["segway"]
    ocp = pdfbench.plan_ocp(beta.trajectory.model, beta.shift, T=beta.T)
    gif = animate_plans([beta, ocp], tmp_path / "s.gif", frames=4, dpi=30)
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 4
        assert im.size[0] > im.size[1]  # two panels side by side
    png = pdfbench.animate([beta, ocp], tmp_path / "s.png", still=2.0, dpi=30)
    with Image.open(png) as im:
        assert im.format == "PNG"


def test_bad_input_is_one_line(tmp_path, plans):
    plan = plans["rolling_pendulum"]
    GEOMETRY.pop("rolling_pendulum")  # as if the example file had not registered it
    try:
        with pytest.raises(InputError, match="no drawing for the system 'rolling_pendulum'"):
            animate_plans(plan, tmp_path / "r.gif", frames=2)
    finally:
        _example()
    with pytest.raises(InputError, match="must end in"):
        animate_plans(plan, tmp_path / "r.txt")
    with pytest.raises(InputError, match="still must lie"):
        animate_plans(plan, tmp_path / "r.png", still=99.0)
    with pytest.raises(InputTypeError):
        animate_plans("cartpole", tmp_path / "r.gif")
    assert not list(tmp_path.iterdir())


def test_cli_writes_a_gif_for_the_readme_system(tmp_path):
    out = tmp_path / "rp.gif"
    r = run(
        "animate",
        "--system",
        f"{EXAMPLE}:rolling_pendulum",
        "--shift",
        "pi",
        "--T",
        "4",
        "--frames",
        "3",
        "--dpi",
        "30",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"wrote {out}"
    with Image.open(out) as im:
        assert im.n_frames == 3


@pytest.mark.parametrize(
    "args, message",
    [
        (["--system", "nope", "--shift", "1"], "invalid choice: 'nope'"),
        (["--system", "cartpole", "--shift", "1", "--out", "a.txt"], "--out must end in"),
        (["--system", "cartpole", "--shift", "1", "--planner", "x"], "unknown planner 'x'"),
        (["--system", "cartpole", "--shift", "1", "--still", "11"], "--still must lie"),
        (["--system", "no_such_file.py:f", "--shift", "1"], "no file"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(args, message):
    r = run("animate", *args)
    assert r.returncode == 2
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and message in r.stderr
