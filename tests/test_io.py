"""Plans and simulations as data: pickle, the versioned .npz format, and plots."""

import dataclasses
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pdfbench
from pdfbench import models
from pdfbench.control import SimResult, fat_controller, simulate
from pdfbench.control.simulate import SIM_ARRAYS, SIM_FIELDS
from pdfbench.planning import Plan
from pdfbench.planning.io import FORMAT_VERSION, PLAN_FIELDS, SampledTrajectory
from pdfbench.validation import InputError

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: tmp_path is shared by a property's examples: each writes its file afresh.
FIXTURES = [HealthCheck.function_scoped_fixture]


@pytest.fixture(scope="module")
def cp():
    return models.cartpole()


@pytest.fixture(scope="module")
def plans(cp):
    return {
        "beta": pdfbench.plan_beta(cp, 1.0, 3.0),
        "ocp": pdfbench.plan_ocp(cp, 1.0, 3.0),
        "transfer": pdfbench.plan_transfer(cp, (0.1, 0, 0, 0), (0.6, 0, 0, 0), 3.0),
    }


@pytest.fixture(scope="module")
def run(cp, plans):
    ctrl = fat_controller(cp, K=(5, 5, 5, 5))
    return simulate(cp, ctrl, (0, 0, 0, 0), 4.0, reference=plans["beta"], n_out=401)


@pytest.fixture(scope="module")
def failed(cp):
    plan = pdfbench.plan_beta(cp, 1e4, 1.0)
    assert not plan.success and plan.trajectory is None
    return plan


@pytest.fixture(scope="module")
def files(tmp_path_factory, plans, run):
    d = tmp_path_factory.mktemp("io")
    return {"plan": plans["beta"].save(d / "plan.npz"), "sim": run.save(d / "sim.npz")}


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return a == b


def _assert_same_run(a: SimResult, b: SimResult):
    for f in dataclasses.fields(SimResult):
        assert _same(getattr(a, f.name), getattr(b, f.name)), f.name


def _one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg and type(err.value) in (InputError, pdfbench.validation.InputTypeError)
    return msg


# -- pickle ----------------------------------------------------------------------------------


def test_sim_results_pickle(run):
    _assert_same_run(pickle.loads(pickle.dumps(run)), run)


def test_loaded_plans_pickle(files):
    plan = Plan.load(files["plan"])
    back = pickle.loads(pickle.dumps(plan))
    t = np.linspace(0.0, plan.T, 101)
    assert isinstance(back.trajectory, SampledTrajectory)
    assert np.array_equal(back.sample(t)[0], plan.sample(t)[0]) and back.J == plan.J


# -- the .npz format -------------------------------------------------------------------------


def test_the_format_covers_every_field():
    plan_fields = {f.name for f in dataclasses.fields(Plan)} - {"trajectory"}
    assert set(PLAN_FIELDS) == plan_fields
    assert set(SIM_FIELDS) | set(SIM_ARRAYS) == {f.name for f in dataclasses.fields(SimResult)}


@pytest.mark.parametrize("name", ["beta", "ocp", "transfer"])
def test_plans_round_trip(tmp_path, plans, name):
    plan = plans[name]
    assert plan.success, plan.message
    back = Plan.load(plan.save(tmp_path / "p.npz"))
    assert back.summary() == plan.summary()  # every scalar field, bit for bit
    assert np.array_equal(back.x0, plan.x0) and np.array_equal(back.xf, plan.xf)
    assert back.cost == plan.cost and dict(back.params) == dict(plan.params)
    # between the samples: a fine grid, none of whose times is a stored sample
    t = np.linspace(0.0, plan.T, 30001)
    (x0, u0), (x1, u1) = plan.sample(t), back.sample(t)
    assert np.max(np.abs(x1 - x0)) < 1e-12 and np.max(np.abs(u1 - u0)) < 1e-12
    assert np.max(np.abs(back.physical_input(t) - plan.physical_input(t))) < 1e-11
    # the boundary states, and a second generation that does not drift
    assert np.allclose(back.sample([0.0, plan.T])[0], plan.sample([0.0, plan.T])[0], atol=1e-13)
    again = Plan.load(back.save(tmp_path / "q.npz"))
    assert np.max(np.abs(again.sample(t)[0] - x0)) < 1e-12


def test_a_long_plan_round_trips_to_rounding(tmp_path, cp):
    plan = pdfbench.plan_beta(cp, 20 * np.pi, 10.0)
    back = Plan.load(plan.save(tmp_path / "p.npz"))
    t = np.linspace(0.0, 10.0, 100001)
    x0, x1 = plan.sample(t)[0], back.sample(t)[0]
    assert np.max(np.abs(x1 - x0)) < 1e-13 * np.max(np.abs(x0))


def test_the_file_is_what_the_format_says(files, plans):
    with np.load(files["plan"], allow_pickle=False) as f:
        meta = json.loads(str(f["meta"]))
        arrays = {k: f[k] for k in f.files if k != "meta"}
    assert meta["format"] == "pdfbench-plan" and meta["format_version"] == FORMAT_VERSION == 1
    assert meta["pdfbench_version"] == pdfbench.__version__
    assert meta["fields"]["system"] == "cartpole" and meta["fields"]["x0"] == [0, 0, 0, 0]
    m, q = meta["trajectory"]["segments"], meta["trajectory"]["points_per_segment"]
    assert m >= 256 and q == 8 and arrays["x"].shape == (m * q, 4)
    plan = plans["beta"]
    x, u = plan.sample(arrays["t"])
    assert np.array_equal(arrays["x"], x) and np.array_equal(arrays["u"], u)
    assert np.allclose(arrays["tau"], plan.physical_input(arrays["t"]), rtol=0, atol=1e-12)
    assert arrays["edges"][0] == 0 and arrays["edges"][-1] == plan.T


def test_failed_plans_round_trip(tmp_path, failed):
    plan = failed
    back = Plan.load(plan.save(tmp_path / "f.npz"))
    assert back.summary() == plan.summary() and back.trajectory is None
    assert np.isnan(back.J) and np.all(np.isnan(back.residual))
    meta = json.loads(str(np.load(tmp_path / "f.npz")["meta"]))
    assert meta["trajectory"] is None and meta["fields"]["J"] == "NaN"  # strict JSON


def test_simulations_round_trip_bit_for_bit(tmp_path, run, files):
    _assert_same_run(SimResult.load(files["sim"]), run)
    cp = models.cartpole()
    ref = pdfbench.plan_beta(cp, 1.0, 2.0)
    regulation = simulate(cp, None, (0, 0, 0, 0), 2.0, reference=ref, n_out=11)
    assert regulation.dhat.shape == (11, 4, 0)
    _assert_same_run(SimResult.load(regulation.save(tmp_path / "open.npz")), regulation)


def test_a_loaded_plan_is_a_reference(files, cp):
    plan = Plan.load(files["plan"])
    res = simulate(cp, fat_controller(cp, K=(5, 5, 5, 5)), (0, 0, 0, 0), 4.0, reference=plan)
    assert res.success, res.message


def test_save_refuses_an_unwritable_path(tmp_path, plans, run):
    with pytest.raises(InputError) as err:
        plans["beta"].save(tmp_path / "missing" / "p.npz")
    assert "cannot write" in _one_line(err)
    with pytest.raises(InputError):
        run.save(tmp_path / "missing" / "r.npz")
    with pytest.raises(InputError):
        run.save(b"r.npz")
    assert not list(tmp_path.glob(".*tmp"))


def test_save_never_replaces_what_is_not_a_file(tmp_path, plans, run, monkeypatch):
    # a rename onto a pipe or a device (/dev/null) would replace it with a regular file
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    monkeypatch.chdir(tmp_path)
    for obj in (plans["beta"], run):
        with pytest.raises(InputError, match="not a regular file"):
            obj.save(fifo)
        for folder in (".", "/", tmp_path):
            with pytest.raises(InputError, match="names a folder"):
                obj.save(folder)
    assert fifo.is_fifo() and not fifo.is_file()
    # a name at the system's limit: the temporary file beside it has a short name
    long = tmp_path / ("p" * 250 + ".npz")
    plans["beta"].save(long)
    assert long.is_file() and (long.stat().st_mode & 0o777) == 0o666 & ~_umask()
    assert not list(tmp_path.glob(".*tmp"))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# -- refusals --------------------------------------------------------------------------------


def _members(path) -> dict:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _rewrite(path, out, edit=None, **arrays):
    """A copy of ``path`` with its metadata edited by ``edit(dict)`` and some arrays
    replaced (None drops one)."""
    data = _members(path)
    m = json.loads(str(data["meta"]))
    if edit is not None:
        edit(m)
    data["meta"] = np.array(json.dumps(m))
    for k, v in arrays.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    with open(out, "wb") as fh:
        np.savez(fh, **data)
    return out


def _set(path, value):
    def edit(m):
        node = m
        for k in path[:-1]:
            node = node[k]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = value

    return edit


def test_a_newer_format_is_refused(tmp_path, files):
    for kind, cls in (("plan", Plan), ("sim", SimResult)):
        bad = _rewrite(files[kind], tmp_path / f"{kind}.npz", _set(["format_version"], 3))
        with pytest.raises(InputError) as err:
            cls.load(bad)
        assert "written by a newer pdfbench: format version 3 > 1" in _one_line(err)


def test_missing_and_foreign_files_are_refused(tmp_path, files):
    cases = {
        "missing": (tmp_path / "nothing.npz", "no such file"),
        "folder": (tmp_path, "not a file"),
        "text": (tmp_path / "a.npz", "is not a pdfbench-plan file"),
        "npy": (tmp_path / "b.npy", "single .npy array"),
        "object": (tmp_path / "c.npz", "'meta' holds pickled objects"),
        "sim": (files["sim"], "not a pdfbench-plan file (format 'pdfbench-sim')"),
    }
    (tmp_path / "a.npz").write_text("hello")
    np.save(tmp_path / "b.npy", np.zeros(3))
    np.savez(tmp_path / "c.npz", meta=np.array([{"format": "pdfbench-plan"}], dtype=object))
    for name, (path, msg) in cases.items():
        with pytest.raises(InputError) as err:
            Plan.load(path)
        assert msg in _one_line(err), name
    with pytest.raises(InputError) as err:
        SimResult.load(files["plan"])
    assert "not a pdfbench-sim file" in _one_line(err)
    with pytest.raises(InputError):
        Plan.load(42)


BAD_PLANS = {
    "bad version": (_set(["format_version"], "1"), {}, "format_version"),
    "no fields": (_set(["fields"], KeyError), {}, "no 'fields'"),
    "no T": (_set(["fields", "T"], KeyError), {}, "field 'T' is missing"),
    "T a string": (_set(["fields", "T"], "3"), {}, "field 'T'"),
    "T not positive": (_set(["fields", "T"], -3.0), {}, "'T' is not positive"),
    "x0 not finite": (_set(["fields", "x0"], [0, 0, "NaN", 0]), {}, "field 'x0'"),
    "iterations a float": (_set(["fields", "iterations"], 2.0), {}, "'iterations'"),
    "success a number": (_set(["fields", "success"], 1), {}, "'success'"),
    "params": (_set(["fields", "params"], {"l": "long"}), {}, "'params'"),
    "segments": (_set(["trajectory", "segments"], 3), {}, "shape"),
    "nodes": (_set(["trajectory", "nodes"], "legendre"), {}, "trajectory"),
    "no x": (None, {"x": None}, "no 'x' array"),
    "x 1-d": (None, {"x": np.zeros(8)}, "not a 2-d float64"),
    "x ints": (None, {"x": np.zeros((2048, 4), dtype=np.int64)}, "float64"),
    "x short": (None, {"x": np.zeros((2047, 4))}, "shape"),
    "x nan": (None, {"x": np.full((2048, 4), np.nan)}, "non-finite"),
    "t moved": (None, {"t": np.linspace(0, 3, 2048)}, "Chebyshev-Gauss"),
    "edges": (None, {"edges": np.linspace(0, 2, 257)}, "'edges'"),
    "unknown system": (_set(["fields", "system"], "unicycle"), {}, "unknown system 'unicycle'"),
    "unknown parameter": (_set(["fields", "params", "zeta"], 1.0), {}, "zeta"),
    "missing parameter": (_set(["fields", "params", "mp"], KeyError), {}, "params lack mp"),
    "unknown cost": (_set(["fields", "cost"], "bogus"), {}, "not valid: unknown cost 'bogus'"),
    "negative bound": (_set(["fields", "bounds"], {"qb_bound": -1.0}), {}, "qb_bound"),
    "unknown coordinate": (
        _set(["fields", "bounds"], {"position_bounds": {"z": [-1.0, 1.0]}}),
        {},
        "problem is not valid",
    ),
    "shift not xf - x0": (_set(["fields", "shift"], 2.0), {}, "shift is not xf[0] - x0[0]"),
}


@pytest.mark.parametrize("case", sorted(BAD_PLANS))
def test_damaged_plans_are_refused(tmp_path, files, case):
    meta, arrays, msg = BAD_PLANS[case]
    assert _members(files["plan"])["x"].shape == (2048, 4)  # what the cases assume
    bad = _rewrite(files["plan"], tmp_path / "bad.npz", meta, **arrays)
    with pytest.raises(InputError) as err:
        Plan.load(bad)
    assert msg in _one_line(err)


def test_damaged_simulations_are_refused(tmp_path, files):
    cases = {
        "no dhat": (None, {"dhat": None}, "no 'dhat'"),
        "x short": (None, {"x": np.zeros((400, 4))}, "x of the wrong shape"),
        "dhat": (None, {"dhat": np.zeros((401, 3, 1))}, "dhat"),
        "t nan": (None, {"t": np.full(401, np.nan)}, "non-finite"),
        "tol": (_set(["fields", "tol"], None), {}, "'tol'"),
        "bad JSON": (None, {"meta": np.array("{not json")}, "not JSON"),
        "meta numbers": (None, {"meta": np.zeros(3)}, "not one string"),
    }
    for name, (meta, arrays, msg) in cases.items():
        bad = _rewrite(files["sim"], tmp_path / f"{name}.npz", meta, **arrays)
        with pytest.raises(InputError) as err:
            SimResult.load(bad)
        assert msg in _one_line(err), name


def test_an_array_that_lies_about_its_size_is_refused(tmp_path, files):
    # dhat (401, 4, 1) is larger than zipfile's first read, so its CRC is not checked
    # before its header is: the declared size must agree with the member's.
    data = Path(files["sim"]).read_bytes()
    header = b"'shape': (401, 4, 1), }"
    assert data.count(header) == 1
    forged = data.replace(header, b"'shape': (99999, 4, 1)}")  # as long: the offsets hold
    assert len(forged) == len(data)
    (tmp_path / "forged.npz").write_bytes(forged)
    with pytest.raises(InputError) as err:
        SimResult.load(tmp_path / "forged.npz")
    assert "does not hold the array it declares" in _one_line(err)


@settings(max_examples=150, deadline=None, suppress_health_check=FIXTURES)
@given(st.binary(max_size=2048), st.sampled_from([b"", b"PK\x03\x04", b"\x93NUMPY\x01\x00"]))
def test_random_bytes_are_refused_in_one_line(tmp_path, garbage, prefix):
    path = tmp_path / "garbage.npz"
    path.write_bytes(prefix + garbage)
    for cls in (Plan, SimResult):
        with pytest.raises(InputError) as err:
            cls.load(path)
        _one_line(err)


@settings(max_examples=150, deadline=None, suppress_health_check=FIXTURES)
@given(data=st.data())
def test_damaged_bytes_are_refused_or_harmless(tmp_path, files, data):
    blob = bytearray(Path(files["sim"]).read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        blob[data.draw(st.integers(0, len(blob) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(len(blob) // 2, len(blob)))
    path = tmp_path / "damaged.npz"
    path.write_bytes(bytes(blob[:cut]))
    try:
        res = SimResult.load(path)
    except InputError as err:
        assert "\n" not in str(err)
    else:  # the change hit nothing that is read (a timestamp, a comment): the same run
        assert np.array_equal(res.x, np.load(files["sim"])["x"])


# -- plots -----------------------------------------------------------------------------------


def test_import_does_not_load_matplotlib():
    code = "import sys, pdfbench, pdfbench.control; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("name", ["beta", "transfer"])
def test_plan_plot(plans, cp, name):
    plan = plans[name]
    axes = plan.plot()
    try:
        assert isinstance(axes, np.ndarray) and axes.shape == (4,)
        labels = [a.get_ylabel() for a in axes]
        assert labels == ["s [m]", "theta [rad]", "u = d2theta/dt2 [rad/s^2]", "f [N]"]
        assert axes[-1].get_xlabel() == "t [s]"
        t, y = (np.asarray(v) for v in axes[0].lines[0].get_data())
        x, u = plan.sample(t)
        assert t[0] == 0 and t[-1] == plan.T
        assert np.array_equal(y, x[:, 0])
        assert np.array_equal(axes[1].lines[0].get_ydata(), x[:, 2])
        assert np.array_equal(axes[2].lines[0].get_ydata(), u)
        assert np.array_equal(axes[3].lines[0].get_ydata(), plan.physical_input(t))
    finally:
        plt.close(axes[0].figure)


def test_plot_on_given_axes(plans, run, cp):
    fig, grid = plt.subplots(2, 2)
    try:
        axes = plans["ocp"].plot(ax=grid, n=50)
        assert all(a is b for a, b in zip(axes, grid.ravel(), strict=True))
        assert len(grid[0, 0].lines) == 1 and grid[0, 0].lines[0].get_xdata().size == 50
        with pytest.raises(InputError, match="4 matplotlib Axes"):
            plans["ocp"].plot(ax=grid[0])
        with pytest.raises(InputError, match="5 matplotlib Axes"):
            run.plot(ax=list(grid.ravel()))
    finally:
        plt.close(fig)


def test_plot_of_a_failed_plan_is_refused(failed):
    with pytest.raises(InputError, match="no trajectory"):
        failed.plot()


def test_sim_plot(run, cp):
    axes = run.plot(model=cp)
    try:
        assert axes.shape == (5,)
        labels = [a.get_ylabel() for a in axes]
        assert labels == [*cp.state_labels, "f [N]"]
        for j in range(4):
            sim, ref = axes[j].lines
            assert np.array_equal(sim.get_xdata(), run.t)
            assert np.array_equal(sim.get_ydata(), run.x[:, j])
            assert np.array_equal(ref.get_ydata(), run.x_ref[:, j])
        assert np.array_equal(axes[4].lines[0].get_ydata(), run.input)
    finally:
        plt.close(axes[0].figure)
    axes = run.plot()  # no model: names without units
    try:
        assert [a.get_ylabel() for a in axes][:2] == ["q_f", "dq_f/dt"]
    finally:
        plt.close(axes[0].figure)


def test_a_plan_of_another_system_with_a_built_in_name_is_refused(tmp_path):
    # a custom model called "cartpole" (upright: the other sign of gravity) plans and
    # saves; loading rebuilds the built-in cart-pole, whose input differs on the motion
    import casadi as ca

    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    sym = {k: ca.SX.sym(k) for k in ("m", "mp", "l", "g")}
    m, mp, l, g = (sym[k] for k in ("m", "mp", "l", "g"))
    T_kin = (
        0.5 * (m + mp) * dq[0] ** 2
        + mp * l * dq[0] * dq[1] * ca.cos(q[1])
        + 0.5 * mp * l**2 * dq[1] ** 2
    )
    V = mp * g * l * ca.cos(q[1])
    params = dict(models.cartpole().params)
    twin = models.from_lagrangian(
        "cartpole", T_kin, V, q, dq, (1.0, 0.0), params=params, symbols=sym
    )
    plan = pdfbench.plan_beta(twin, 0.5, 3.0)
    assert plan.success, plan.message
    plan.save(tmp_path / "twin.npz")
    with pytest.raises(InputError, match="other dynamics than the plan's"):
        Plan.load(tmp_path / "twin.npz")
    pdfbench.plan_beta(models.cartpole(), 0.5, 3.0).save(tmp_path / "real.npz")
    assert Plan.load(tmp_path / "real.npz").success
