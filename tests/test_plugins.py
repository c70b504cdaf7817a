"""Plugins: the example package installed for real, and the registration API in-process."""

import dataclasses
import importlib.metadata
import importlib.util
import json
import math
import os
import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import pdfbench
from pdfbench import models
from pdfbench.planning import Plan, plan_beta, run_planner
from pdfbench.validation import InputError
from tests.helpers import EXE

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "pdfbench-polyplanner"
EXAMPLE_SYSTEM = ROOT / "examples" / "pdfbench-rollingpendulum"
SHIFT = 20 * math.pi


def _can_build_here() -> bool:
    """The test environment's setuptools can build a wheel (>= 70.1, or with ``wheel``)."""
    try:
        version = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return False
    major, minor = (int(x) for x in version.split(".")[:2])
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The example package pip-installed into a fresh folder (entry points and all)."""
    target = tmp_path_factory.mktemp("site")
    build = tmp_path_factory.mktemp("build")
    env = dict(os.environ, TMPDIR=str(build))
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps"]
    if _can_build_here():
        cmd.append("--no-build-isolation")  # fast, offline: the venv's own setuptools
    out = subprocess.run(
        [*cmd, "--target", str(target), str(EXAMPLE), str(EXAMPLE_SYSTEM)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert list(target.glob("pdfbench_polyplanner-*.dist-info/entry_points.txt"))
    assert list(target.glob("pdfbench_rollingpendulum-*.dist-info/entry_points.txt"))
    return target


def cli(site, *args, timeout=300):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    return subprocess.run(
        [*EXE, *args], capture_output=True, text=True, env=env, timeout=timeout, cwd=ROOT
    )


@pytest.fixture(scope="module")
def optimum(cartpole, continuous_optimum):
    return continuous_optimum(cartpole, SHIFT, 10.0)


def test_installed_planner_plans_through_cli(site, cartpole, optimum):
    args = ("plan", "--system", "cartpole", "--shift", "20pi", "--planner", "poly3", "--json")
    out = cli(site, *args)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["planner"] == "poly3" and res["success"], res["message"]
    assert "verified" in res["message"]
    J_beta = plan_beta(cartpole, SHIFT, 10.0).J
    J_star, ok = optimum
    assert ok
    assert res["J"] <= J_beta * (1 + 1e-12)  # more freedom cannot cost more
    assert res["J"] >= J_star * (1 - 1e-6)  # ... nor beat the optimum
    assert res["J"] < J_beta * (1 - 1e-4)  # and the extra modes do help (beta: +3.8e-4)
    assert max(abs(r) for r in res["residual"]) <= 1e-6 * SHIFT


def test_installed_planner_sweeps_beside_the_builtins(site, tmp_path):
    out = cli(
        site,
        *("sweep", "--system", "cartpole", "--shifts", "0:20pi:3"),
        *("--planners", "beta,ocp,poly3", "--repeat", "1", "--no-progress"),
        *("--out", str(tmp_path)),
    )
    assert out.returncode == 0, out.stderr + out.stdout
    (only,) = tmp_path.glob("sweep_cartpole_*.csv")  # named by the sweep's configuration
    df = pd.read_csv(only)
    assert set(df["planner"]) == {"beta", "ocp", "poly3"}
    assert df["success"].astype(bool).all()
    J = df.pivot(index="shift", columns="planner", values="J")
    big = J.index > 1.0
    assert (J.loc[big, "poly3"] <= J.loc[big, "beta"] * (1 + 1e-12)).all()
    # the OCP on its default grid is within its discretisation error of the optimum
    assert (J.loc[big, "poly3"] >= J.loc[big, "ocp"] * (1 - 1e-3)).all()


def test_unknown_planner_lists_installed_ones(site):
    out = cli(site, "plan", "--system", "cartpole", "--shift", "1", "--planner", "nope")
    assert out.returncode == 2
    assert "poly3" in out.stderr and "beta" in out.stderr


def test_broken_plugin_warns_in_one_line(site, tmp_path):
    dist = tmp_path / "broken_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[pdfbench.planners]\nbroken = no_such_module_xyz:plan\n"
        "[pdfbench.systems]\nghost = no_such_module_xyz:ghost\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(site), str(ROOT)]))
    # A broken plugin that is never used says nothing ...
    args = ["plan", "--system", "cartpole", "--shift", "1", "--planner", "poly2"]
    out = subprocess.run([*EXE, *args], capture_output=True, text=True, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert not [ln for ln in out.stderr.splitlines() if "warning" in ln], out.stderr
    # ... and one line where it is asked for by name.
    args = ["plan", "--system", "cartpole", "--shift", "1", "--planner", "broken"]
    out = subprocess.run([*EXE, *args], capture_output=True, text=True, env=env, cwd=ROOT)
    warnings = [ln for ln in out.stderr.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "'broken'" in warnings[0], out.stderr
    assert "broken-plugin" in warnings[0]
    assert "Traceback" not in out.stderr


def test_installed_system_is_found_by_the_cli(site, tmp_path):
    (tmp_path / "tiny_systems.py").write_text(
        "from pdfbench import models\n\n\ndef short_cartpole(**params):\n"
        "    return models.cartpole(**{'l': 0.2, **params})\n"
    )
    dist = tmp_path / "tiny_systems-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: tiny-systems\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[pdfbench.systems]\nshort-cartpole = tiny_systems:short_cartpole\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(site), str(ROOT)]))
    args = ["plan", "--system", "short-cartpole", "--shift", "2pi", "--planner", "poly2"]
    out = subprocess.run([*EXE, *args, "--json"], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["success"] and res["params"]["l"] == 0.2 and res["planner"] == "poly2"


# -- in-process: the registration API ---------------------------------------------------


def _shifted_beta(model, shift, T, *, qb_bound=None, verbose=False):
    """A dishonest planner: plans half the shift and claims the whole one."""
    p = plan_beta(model, shift / 2, T, qb_bound=qb_bound)
    return dataclasses.replace(p, planner="half", shift=shift)


def _cheap_beta(model, shift, T, *, qb_bound=None, verbose=False):
    """A dishonest planner: reports half the cost."""
    p = plan_beta(model, shift, T, qb_bound=qb_bound)
    return dataclasses.replace(p, planner="cheap", J=p.J / 2)


def _honest_beta(model, shift, T, *, qb_bound=None, verbose=False, note="x"):
    return dataclasses.replace(plan_beta(model, shift, T, qb_bound=qb_bound), planner="honest")


def test_register_refuses_clash_noncallable_and_bad_signature():
    with pytest.raises(InputError, match="already registered"):
        pdfbench.register_planner("beta", _honest_beta)
    with pytest.raises(InputError, match="callable"):
        pdfbench.register_planner("nothing", 42)
    with pytest.raises(InputError, match=r"qb_bound, verbose"):
        pdfbench.register_planner("twoargs", lambda model, shift: None)
    with pytest.raises(InputError, match=r"qb_bound, verbose"):
        pdfbench.register_planner("nokw", lambda model, shift, T: None)
    with pytest.raises(InputError, match="name"):
        pdfbench.register_planner("Bad Name", _honest_beta)
    assert "nothing" not in pdfbench.PLANNERS and "twoargs" not in pdfbench.PLANNERS


def test_registered_planner_is_verified_independently(cartpole):
    pdfbench.register_planner("honest", _honest_beta, replace=True)
    pdfbench.register_planner("half", _shifted_beta, replace=True)
    pdfbench.register_planner("cheap", _cheap_beta, replace=True)
    good = run_planner("honest", cartpole, 6 * math.pi, 10.0)
    assert good.success and good.residual_norm < 1e-5
    assert "honest" in pdfbench.PLANNERS
    half = run_planner("half", cartpole, 6 * math.pi, 10.0)
    assert not half.success and "claims xf = (9.42478, 0, 0, 0)" in half.message
    assert abs(half.residual[0] + 3 * math.pi) < 1e-3  # the residual is the real miss
    cheap = run_planner("cheap", cartpole, 6 * math.pi, 10.0)
    assert not cheap.success and "cost" in cheap.message


def test_planner_returning_no_plan_fails_cleanly(cartpole):
    pdfbench.register_planner("junk", lambda m, s, T, *, qb_bound=None, verbose=False: 3.0)
    p = run_planner("junk", cartpole, 1.0, 10.0)
    assert isinstance(p, Plan) and not p.success and "not a pdfbench Plan" in p.message


def test_sweep_options_come_from_the_plugin_signature():
    from pdfbench.harness.sweep import planner_options

    pdfbench.register_planner("honest", _honest_beta, replace=True)
    assert planner_options("honest") == {"note": "x", "qb_bound": None}


def test_verify_plan_passes_the_builtin_plans(cartpole):
    for p in (plan_beta(cartpole, SHIFT, 10.0), pdfbench.plan_ocp(cartpole, 6 * math.pi, 10.0)):
        assert p.success
        v = pdfbench.verify_plan(cartpole, p, tol=1e-3)
        assert v.success, v.message
        assert v.residual_norm <= 1e-6 * max(1.0, abs(p.shift))


def test_register_system_reaches_make():
    pdfbench.register_system("cartpole-short", partial(models.cartpole, l=0.2), replace=True)
    m = models.make("cartpole-short")
    assert m.params["l"] == 0.2
    assert "cartpole-short" in pdfbench.SYSTEMS
    with pytest.raises(InputError, match="already registered"):
        pdfbench.register_system("cartpole", models.cartpole, replace=True)
    with pytest.raises(InputError, match="callable"):
        pdfbench.register_system("nope", "cartpole")
    with pytest.raises(InputError, match="unknown system"):
        models.make("no-such-system")


def test_poly1_is_the_beta_planner(cartpole):
    sys.path.insert(0, str(EXAMPLE / "src"))
    try:
        from pdfbench_polyplanner import plan_poly
    finally:
        sys.path.remove(str(EXAMPLE / "src"))
    b = plan_beta(cartpole, SHIFT, 10.0)
    p = plan_poly(cartpole, SHIFT, 10.0, k=1)
    assert p.success and p.planner == "poly1"
    assert p.J == pytest.approx(b.J, rel=1e-12) and p.q_max == pytest.approx(b.q_max, rel=1e-10)
    x, _ = p.sample(np.array([0.0, 10.0]))
    assert np.allclose(x[-1], [SHIFT, 0, 0, 0], atol=1e-6 * SHIFT)


def test_installed_system_and_planner_appear_in_the_tables(site, tmp_path):
    """Both example packages, installed: the plugin system gets its table, the plugin
    planner its columns beside the two, with no change to pdfbench."""
    out = cli(
        site,
        *("tables", "--system", "rolling_pendulum", "--planners", "beta,ocp,poly2"),
        *("--out", str(tmp_path), "--no-progress", "--json"),
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    df = pd.read_csv(tmp_path / "records" / "table_rolling_pendulum.csv")
    assert df["success"].all() and df["success_poly2"].all()
    # poly2 optimises over a family that contains the Beta shape: never costlier
    assert (df["J_poly2"] <= df["J_beta"] * (1 + 1e-12)).all()
    assert (df["gap_poly2"] <= df["gap"] + 1e-12).all()
    report = (tmp_path / "table_rolling_pendulum.md").read_text()
    assert "# rolling_pendulum: both planners" in report
    assert "### Other planners: poly2" in report
    manifest = json.loads((tmp_path / "manifest.json").read_text())["tables"]["config"]
    assert manifest["extra_planners"] == ["poly2"] and "poly2" in manifest["planner_defaults"]


def test_tables_refuse_planners_not_led_by_the_two(site, tmp_path):
    out = cli(site, "tables", "--planners", "poly2,ocp", "--out", str(tmp_path))
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "--planners must include beta and ocp" in out.stderr
    out = cli(site, "tables", "--planners", "beta,ocp,polly", "--out", str(tmp_path))
    assert out.returncode == 2 and "unknown planner 'polly'" in out.stderr


def test_a_self_checked_planner_returning_no_plan_fails_cleanly_on_any_arguments(cartpole):
    # run_planner validates nothing for a self-checked planner: whatever it was given, a
    # non-Plan is a failed Plan, not an error raised after the planner ran.
    def junk(m, s, T, *, qb_bound=None, verbose=False):
        return None

    pdfbench.register_planner("junk_checked", junk, self_checked=True, replace=True)
    for shift, qb in ((1.0, None), (math.nan, None), (1.0, -1.0)):
        p = run_planner("junk_checked", cartpole, shift, 10.0, qb_bound=qb)
        assert isinstance(p, Plan) and not p.success and p.status == "not a plan"
        assert "not a pdfbench Plan" in p.message


def test_a_self_checked_planner_returning_no_plan_with_arguments_that_are_no_numbers(cartpole):
    # what is not a number (or not a model) is the caller's error, said as Problem says it
    pdfbench.register_planner(
        "junk_checked2", lambda m, s, T, *, qb_bound=None, verbose=False: None,
        self_checked=True, replace=True,
    )  # fmt: skip
    bad = [
        ((cartpole, "abc", 10.0), {}),
        ((cartpole, None, 10.0), {}),
        ((cartpole, 1.0, 10.0), {"qb_bound": "big"}),
        (("cartpole", 1.0, 10.0), {}),
    ]
    for args, kw in bad:
        with pytest.raises(InputError):
            run_planner("junk_checked2", *args, **kw)
