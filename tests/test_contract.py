"""The error contract of every entry point (issue 11, section 2), as property-based tests.

CLI: exit 0 success; 1 a computed result that failed; 2 bad input with exactly one line
``pdfbench: error: ...`` on stderr and nothing on stdout; never a traceback; with
``--json``, every run that reaches planning prints exactly one JSON object (non-finite
numbers as null). API: bad arguments raise InputError (a ValueError), or InputTypeError
(also a TypeError) for a wrong type, with a one-line message; nothing else escapes.

Most CLI examples run ``pdfbench.cli.main`` in-process; a handful run the real command
(``python -m pdfbench``) in a subprocess.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

from pdfbench import models
from pdfbench.cli import main
from pdfbench.control import fat_controller, simulate
from pdfbench.parsing import parse_shift
from pdfbench.planning import (
    compare_remedies,
    min_duration,
    plan_beta,
    plan_beta_batch,
    plan_ocp,
    plan_segments,
)
from pdfbench.validation import (
    InputError,
    InputTypeError,
    boolean,
    bounded,
    integer,
    non_negative,
    optional_positive,
    output_folder,
    positive,
    real,
    vector,
)

EXE = [sys.executable, "-m", "pdfbench"]

FAST = settings(
    max_examples=50,
    derandomize=True,
    database=None,  # derandomized: nothing to replay, nothing written
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

CARTPOLE = models.cartpole()
BALLBOT = models.ballbot()
GOOD_PLAN = plan_beta(CARTPOLE, 6 * math.pi)

#: Values of every kind: numbers from the whole float range (NaN and infinities too), ints
#: beyond it, bools, None, strings, containers, numpy scalars and arrays, odd objects.
WILD = st.one_of(
    st.floats(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.booleans(),
    st.none(),
    st.text(max_size=6),
    st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=5),
    st.sampled_from(
        [
            np.float32(0.3),
            np.float64(2.5),
            np.int64(3),
            np.float64(np.nan),
            np.bool_(True),
            np.zeros((2, 2)),
            np.array(0.5),
            object(),
            {"a": 1},
            b"1",
            1 + 2j,
            [[1.0, 2.0], [3.0]],
            "1e-6",
        ]
    ),
)


def _one_line(e: BaseException) -> None:
    msg = str(e)
    assert msg.strip() and "\n" not in msg, repr(msg)


def api(fn, *args, **kwargs):
    """Call ``fn``: its result, or the InputError it raised (any other exception fails)."""
    try:
        return fn(*args, **kwargs)
    except InputError as e:
        assert isinstance(e, ValueError)
        _one_line(e)
        return e


# --------------------------------------------------------------------------- validation


@FAST
@given(value=WILD)
def test_scalar_checks_return_or_raise_input_error(value):
    out = api(real, value, "x")
    assert isinstance(out, InputError) or (type(out) is float and math.isfinite(out))
    out = api(positive, value, "x")
    assert isinstance(out, InputError) or (type(out) is float and 0 < out < math.inf)
    out = api(non_negative, value, "x")
    assert isinstance(out, InputError) or (type(out) is float and 0 <= out < math.inf)
    out = api(bounded, value, "x", -1.0, 1.0)
    assert isinstance(out, InputError) or (type(out) is float and -1 <= out <= 1)
    out = api(optional_positive, value, "x")
    assert isinstance(out, InputError) or out is None or out > 0
    out = api(integer, value, "x", 0, 10)
    assert isinstance(out, InputError) or (type(out) is int and 0 <= out <= 10)
    out = api(boolean, value, "x")
    assert isinstance(out, InputError) or type(out) is bool
    if value is None or isinstance(value, (str, bytes, list, dict, complex, bool, np.ndarray)):
        with pytest.raises(TypeError):  # a wrong type is also a TypeError
            real(value, "x")


@FAST
@given(value=WILD, n=st.sampled_from([None, 2, 4]))
def test_vector_returns_finite_floats_or_raises(value, n):
    out = api(vector, value, "v", n)
    if not isinstance(out, InputError):
        assert out.dtype == float and out.ndim == 1 and np.all(np.isfinite(out))
        assert out.size == n if n is not None else out.size >= 1


def test_input_type_error_is_both():
    e = InputTypeError("x")
    assert isinstance(e, TypeError) and isinstance(e, ValueError) and isinstance(e, InputError)


def test_output_folder(tmp_path, monkeypatch):
    assert output_folder(tmp_path) == tmp_path
    assert output_folder(str(tmp_path / "a" / "b")) == tmp_path / "a" / "b"  # creatable
    assert not (tmp_path / "a").exists()  # nothing is created
    f = tmp_path / "file.csv"
    f.write_text("x")
    for bad, word in ((f, "not a folder"), (f / "sub", "is a file"), ("", "folder path")):
        with pytest.raises(InputError, match=word) as e:
            output_folder(bad, "--out")
        _one_line(e.value)
    with pytest.raises(InputTypeError):
        output_folder(None)
    monkeypatch.setattr(os, "access", lambda *a, **k: False)  # as for a non-root user
    with pytest.raises(InputError, match="permission denied"):
        output_folder(tmp_path)
    with pytest.raises(InputError, match="cannot be created"):
        output_folder(tmp_path / "new")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes anyway")
def test_output_folder_unwritable(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(InputError, match="permission denied"):
            output_folder(ro / "figures")
    finally:
        ro.chmod(0o700)


# --------------------------------------------------------------------------- planners

SHIFTS = st.one_of(st.floats(), st.floats(-700, 700), WILD)
DURATIONS = st.one_of(st.floats(), st.floats(1e-6, 1e3), WILD)


@FAST
@given(
    model=st.one_of(st.sampled_from([CARTPOLE, BALLBOT]), st.sampled_from([None, "cartpole", 3])),
    shift=SHIFTS,
    T=DURATIONS,
    qb_bound=st.one_of(st.none(), st.floats(0.01, 3.0), WILD),
    check_tol=st.one_of(st.just(1e-6), WILD),
    nodes=st.one_of(st.just(32), st.sampled_from([7, 1025, 10**5, 32.0, True, "32", None])),
    verify=st.one_of(st.booleans(), st.sampled_from([0, 1, "no", None, np.bool_(False)])),
)
def test_plan_beta_any_arguments(model, shift, T, qb_bound, check_tol, nodes, verify):
    out = api(
        plan_beta,
        model,
        shift,
        T,
        qb_bound=qb_bound,
        check_tol=check_tol,
        nodes=nodes,
        verify=verify,
    )
    if not isinstance(out, InputError):
        assert isinstance(out.success, bool) and out.message and "\n" not in out.message
        assert out.success == (out.trajectory is not None) or not out.success
        json.dumps(out.summary(), allow_nan=False)  # summary() is JSON-ready


@pytest.mark.parametrize(
    "args, kwargs",
    [
        ((None, 1.0), {}),
        (("cartpole", 1.0), {}),
        ((CARTPOLE, "1"), {}),
        ((CARTPOLE, 1.0, None), {}),
        ((CARTPOLE, 1.0), {"check_tol": "1e-6"}),
        ((CARTPOLE, 1.0), {"qb_bound": "0.3"}),
        ((CARTPOLE, 1.0), {"nodes": 32.0}),
        ((CARTPOLE, 1.0), {"verify": "yes"}),
    ],
)
def test_plan_beta_wrong_types_raise_type_error(args, kwargs):
    with pytest.raises(InputTypeError) as e:
        plan_beta(*args, **kwargs)
    assert isinstance(e.value, TypeError) and isinstance(e.value, ValueError)
    _one_line(e.value)


def test_numpy_scalars_accepted_everywhere():
    p = plan_beta(CARTPOLE, np.float32(3.0), np.int64(10), qb_bound=np.float32(0.3))
    assert p.success
    q = plan_ocp(CARTPOLE, np.float64(1.0), np.float32(5.0), N=np.int32(40), qb_bound=np.float64(1))
    assert q.success
    fat_controller(CARTPOLE, np.float32([5, 5, 5, 5]), N=np.int64(1), gamma=np.float32(0.5))


def test_huge_duration_is_refused_not_overflowed():
    for fn in (plan_beta, plan_ocp):
        with pytest.raises(InputError, match="T must be"):
            fn(CARTPOLE, 1.0, 1e200)


BAD_OCP = {
    "shift": [math.nan, 1e308, "6pi"],
    "T": [0.0, -1.0, 1e200, True],
    "N": [1, 10**6, 100.0, "100"],
    "substeps": [0, 65, None],
    "guess": ["magic", 3, None],
    "qb_bound": [0.0, -1.0, math.inf, "0.3"],
    "tol": [0.0, -1.0, "1e-8"],
    "max_iter": [0, 10**9, 1.5],
    "verbose": ["yes", 1, None],
    "check_tol": [-1.0, math.nan],
    "refine": [-1, 9, 0.5],
}


@FAST
@given(data=st.data())
def test_plan_ocp_refuses_bad_arguments_before_solving(data):
    key = data.draw(st.sampled_from(sorted(BAD_OCP)))
    kw = {"shift": 1.0, "T": 10.0, key: data.draw(st.sampled_from(BAD_OCP[key]))}
    shift, T = kw.pop("shift"), kw.pop("T")
    with pytest.raises(InputError) as e:
        plan_ocp(CARTPOLE, shift, T, **kw)
    _one_line(e.value)


def test_plan_ocp_grid_size_is_bounded():
    with pytest.raises(InputError, match="N must"):
        plan_ocp(CARTPOLE, 1.0, N=100_000)  # collocation: at most 25000 intervals
    with pytest.raises(InputError, match="N must"):
        plan_ocp(CARTPOLE, 1.0, N=200_000, method="shooting")


@FAST
@given(
    shifts=st.one_of(WILD, st.lists(st.floats(-50, 50), min_size=1, max_size=6)),
    T=st.one_of(st.just(10.0), WILD),
    nodes=st.sampled_from([32, 7, 10**5, 32.0, "32"]),
)
def test_plan_beta_batch_any_arguments(shifts, T, nodes):
    out = api(plan_beta_batch, CARTPOLE, shifts, T, nodes=nodes)
    if not isinstance(out, InputError):
        assert out.success.shape == out.shift.shape and len(out.message) == out.shift.size


@FAST
@given(t=st.one_of(WILD, st.lists(st.floats(0, GOOD_PLAN.T), max_size=4)), n=WILD)
def test_plan_methods_any_arguments(t, n):
    for method in (GOOD_PLAN.sample, GOOD_PLAN.physical_input, GOOD_PLAN.to_frame):
        api(method, t)
    out = api(GOOD_PLAN.to_frame, n=n)
    if not isinstance(out, InputError):
        assert len(out) == int(n)


def test_plan_methods_named_cases():
    for call in (
        lambda: GOOD_PLAN.sample([]),
        lambda: GOOD_PLAN.to_frame(n=0),
        lambda: GOOD_PLAN.sample([[0.0, 1.0]]),
        lambda: GOOD_PLAN.sample([-1.0]),
        lambda: plan_beta(CARTPOLE, 1000.0).sample([0.0]),  # a plan without trajectory
    ):
        with pytest.raises(InputError) as e:
            call()
        _one_line(e.value)
    with pytest.raises(InputTypeError):
        GOOD_PLAN.sample("abc")


@pytest.mark.parametrize(
    "call",
    [
        lambda: min_duration(CARTPOLE, 1.0, T_max=-1.0),
        lambda: min_duration("cartpole", 1.0),
        lambda: min_duration(CARTPOLE, math.nan),
        lambda: min_duration(CARTPOLE, 1.0, rtol=0.0),
        lambda: plan_segments(CARTPOLE, 1.0, 5.0, 0),
        lambda: plan_segments(CARTPOLE, 1.0, 5.0, 2.0),
        lambda: plan_segments(CARTPOLE, 1.0, 5.0, 2, qb_bound="x"),
        lambda: compare_remedies(CARTPOLE, 1.0, k_max=1),
        lambda: compare_remedies(CARTPOLE, "1"),
        lambda: compare_remedies(None, 1.0),
    ],
)
def test_remedies_refuse_bad_arguments(call):
    with pytest.raises(InputError) as e:
        call()
    _one_line(e.value)


# --------------------------------------------------------------------------- control


@FAST
@given(
    K=st.one_of(st.just((5.0, 5.0, 5.0, 5.0)), WILD, st.just(np.eye(4) * 3), st.just(-np.eye(4))),
    gstar=st.one_of(st.sampled_from(["lqr", "pinv"]), WILD),
    basis=st.one_of(st.sampled_from(["poly", "fourier"]), WILD),
    N=st.one_of(st.integers(0, 3), WILD),
    gamma=st.one_of(st.floats(0, 10), WILD),
    delta=st.one_of(st.none(), st.just((0.1,) * 4), WILD),
    boundary_layer=st.one_of(st.none(), st.floats(1e-3, 1), WILD),
    R=st.one_of(st.just(0.1), WILD),
)
def test_fat_controller_any_arguments(K, gstar, basis, N, gamma, delta, boundary_layer, R):
    out = api(
        fat_controller,
        CARTPOLE,
        K,
        gstar=gstar,
        basis=basis,
        N=N,
        gamma=gamma,
        delta=delta,
        boundary_layer=boundary_layer,
        R=R,
    )
    if not isinstance(out, InputError):
        assert out.eigs.shape == (4,) and out.K.shape == (4, 4)


CTRL = fat_controller(CARTPOLE)
BAD_SIM = {
    "model": [None, "cartpole"],
    "controller": ["lqr", 3, CARTPOLE],
    "x0": [np.zeros((2, 2)), (0.0, 0.0, 0.0), (math.nan, 0, 0, 0), "0,0,0,0", None, (1e200,) * 4],
    "t_end": [True, 0.0, -1.0, math.inf, "15", None],
    "plant": ["cartpole", 1.0],
    "friction": [(0.0,), (-1.0, 0.0), None, "0,0"],
    "disturbance": [None, math.nan, "0", [0.0]],
    "reference": [plan_beta(BALLBOT, 1.0), plan_beta(CARTPOLE, 1000.0), "plan", 1.0],
    "n_out": [1, 1.5, True, 10**8],
    "method": ["euler", None],
    "rtol": [-1.0, 0.0, math.nan, "1e-8", 2.0],
    "atol": [-1.0, None],
}


@FAST
@given(data=st.data())
def test_simulate_refuses_bad_arguments_before_integrating(data):
    key = data.draw(st.sampled_from(sorted(BAD_SIM)))
    kw = {"model": CARTPOLE, "controller": CTRL, "x0": (0.1, 0, 0, 0), "t_end": 1.0}
    kw[key] = data.draw(st.sampled_from(BAD_SIM[key]))
    args = [kw.pop(k) for k in ("model", "controller", "x0", "t_end")]
    with pytest.raises(InputError) as e:
        simulate(*args, **kw)
    _one_line(e.value)


def test_simulate_named_cases():
    with pytest.raises(InputTypeError):
        simulate(CARTPOLE, CTRL, (0.1, 0, 0, 0), 1.0, disturbance=None)
    with pytest.raises(InputError, match="ballbot"):  # a ballbot plan cannot be the reference
        simulate(CARTPOLE, CTRL, (0, 0, 0, 0), 1.0, reference=plan_beta(BALLBOT, 1.0))


# --------------------------------------------------------------------------- CLI

ANY_NUMBER_TEXT = st.one_of(
    st.floats().map(repr),
    st.floats(-1e7, 1e7).map(lambda x: f"{x:.3g}"),
    st.sampled_from(
        ["-3pi", "-.5pi", "pi", "-pi", "6 pi", "1e999", "1e-400", "\u0663", "1_000", "0x10"]
    ),
    st.sampled_from(["", " ", "-", "--", "--json", "nan", "-inf", "2e12", "1e200", "0", "-0"]),
    st.text(max_size=5),
)


def mostly(good, bad=ANY_NUMBER_TEXT, odds=6):
    """``good`` ``odds - 1`` times in ``odds``, ``bad`` otherwise."""
    return st.sampled_from(range(odds)).flatmap(lambda i: bad if i == 0 else good)


def sometimes(odds):
    """True one time in ``odds``."""
    return st.sampled_from(range(odds)).map(lambda i: i == 0)


SHIFT_TEXT = mostly(
    st.one_of(
        st.floats(-800, 800).map(lambda x: f"{x:g}"),
        st.floats(-30, 30).map(lambda x: f"{x:.3g}pi"),
    )
)
DURATION_TEXT = mostly(st.floats(0.3, 60).map(lambda x: f"{x:.4g}"))
BOUND_TEXT = mostly(st.floats(0.02, 3.2).map(lambda x: f"{x:.3g}"))
INT_TEXT = mostly(
    st.integers(201, 3000).map(str),
    st.one_of(st.integers(-10, 10**7).map(str), st.sampled_from(["1e3", "\u0662\u0660\u0661"])),
)
SYSTEM_TEXT = mostly(
    st.sampled_from(["cartpole", "ballbot"]), st.sampled_from(["segway2", "", "CARTPOLE"])
)
PARAM_TEXT = mostly(
    st.tuples(st.sampled_from(["l", "mp", "m", "g"]), st.floats(0.05, 5).map(str)).map("=".join),
    st.one_of(
        st.sampled_from(["mp=1e308", "mass=2", "l=0", "l", "=1", "l=-1", "l=nan", "kc=2"]),
        st.tuples(st.sampled_from(["l", "mp", "kc", "x"]), ANY_NUMBER_TEXT).map("=".join),
    ),
)


def _pairs(draw, options):
    """Option tokens in a random order, each as ``--opt value`` or ``--opt=value``."""
    chosen = draw(st.permutations(options))
    argv = []
    for opt, val in chosen:
        if val is None:
            argv.append(opt)
        elif draw(st.booleans()) and draw(st.booleans()):
            argv.append(f"{opt}={val}")
        else:
            argv += [opt, val]
    return argv


@st.composite
def plan_argv(draw):
    opts = [("--system", draw(SYSTEM_TEXT)), ("--shift", draw(SHIFT_TEXT))]
    for opt, strat in (
        ("--T", DURATION_TEXT),
        ("--qb-bound", BOUND_TEXT),
        ("--points", INT_TEXT),
        ("--param", PARAM_TEXT),
        ("--planner", mostly(st.just("beta"), st.just("magic"))),
    ):
        if draw(st.booleans()):
            opts.append((opt, draw(strat)))
    for flag in ("--json", "--verbose"):
        if draw(st.booleans()):
            opts.append((flag, None))
    if draw(sometimes(20)):
        opts.append(("--bogus", None))
    return ["plan", *_pairs(draw, opts)]


def check_contract(rc, out, err, argv):
    """The CLI contract for one finished run."""
    if currently_in_test_context():
        event(f"exit {rc}")  # shown by --hypothesis-show-statistics
    assert rc in (0, 1, 2), (argv, rc, err)
    if rc == 0 and any(a in ("-h", "--help") for a in argv):
        return None  # a value that is argparse's help option prints the help
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if rc == 2:
        assert out == "", (argv, out)
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("pdfbench: error: "), (argv, err)
        return None
    if "--verbose" not in argv:
        assert err == "", (argv, err)  # solver dumps and warnings silenced
    if "--json" in argv:
        assert len(out.splitlines()) == 1, (argv, out[:200])

        def no_constant(c):
            raise AssertionError(f"non-finite number {c} in the JSON of {argv}")

        obj = json.loads(out, parse_constant=no_constant)
        ok = obj["converged"] if argv[0] == "control" else obj["success"]  # what sets the exit
        assert isinstance(obj, dict) and ok == (rc == 0), (argv, obj.get("message"))
        return obj
    assert out.strip()
    return None


def run_main(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@settings(FAST, max_examples=60)
@given(argv=plan_argv())
def test_cli_plan_contract(capsys, argv):
    rc, out, err = run_main(capsys, argv)
    obj = check_contract(rc, out, err, argv)
    if obj is not None and obj["success"]:
        assert len(obj["t"]) == len(obj["x"]) >= 201


@FAST
@given(
    value=st.one_of(
        st.floats(-1e12, -1e-300),
        st.floats(-30, -0.01).map(lambda x: f"{x:.4g}pi"),
        st.just("-.5pi"),
        st.just("-pi"),
    ),
    before=st.sampled_from([[], ["--json"], ["--verbose"], ["--json", "--verbose"]]),
)
def test_cli_negative_value_after_a_flag(capsys, value, before):
    text = value if isinstance(value, str) else repr(value)
    argv = ["plan", "--system", "ballbot", *before, "--shift", text]
    rc, out, err = run_main(capsys, argv)
    assert "expected one argument" not in err
    check_contract(rc, out, err, argv)
    if "--json" in before:
        assert json.loads(out)["shift"] == pytest.approx(parse_shift(text))


@st.composite
def control_argv(draw):
    opts = [("--system", draw(SYSTEM_TEXT))]
    small = st.floats(-2, 2).map(lambda x: f"{x:.3g}")
    vec = mostly(
        st.lists(small, min_size=4, max_size=4).map(",".join),
        st.one_of(
            st.lists(ANY_NUMBER_TEXT, min_size=1, max_size=5).map(",".join),
            st.sampled_from(["1e200,0,0,0", "0,0,0", "-5,5,5,5"]),
        ),
    )
    gains = mostly(
        st.lists(st.floats(0.5, 20).map(lambda x: f"{x:.3g}"), min_size=4, max_size=4).map(
            ",".join
        ),
        vec,
    )
    for opt, strat in (
        ("--x0", vec),
        ("--K", gains),
        ("--t-end", mostly(st.sampled_from(["1", "0.5", "2"]))),
        ("--N", mostly(st.sampled_from(["0", "1", "2"]), INT_TEXT)),
        ("--gamma", mostly(st.sampled_from(["0", "0.5", "2"]))),
        ("--basis", mostly(st.sampled_from(["poly", "fourier"]), st.just("wavelet"))),
        ("--delta", mostly(st.sampled_from(["0.1", "0.5"]))),
        ("--friction", mostly(st.just("0.1,0.1"), st.sampled_from(["-1,0", "1", "nan,0"]))),
        ("--disturbance", mostly(small)),
        ("--T", st.sampled_from(["5", "2"])),
        ("--tol", mostly(st.just("10"))),
        ("--track-shift", st.sampled_from(["2pi", "-pi", "1000", "nan"])),
        ("--param", PARAM_TEXT),
        ("--plant-param", PARAM_TEXT),
    ):
        if draw(sometimes(4)):
            opts.append((opt, draw(strat)))
    if not any(o == "--t-end" for o, _ in opts):
        opts.append(("--t-end", "1"))  # keep simulations short
    for flag in ("--json", "--verbose"):
        if draw(st.booleans()):
            opts.append((flag, None))
    return ["control", *_pairs(draw, opts)]


@settings(FAST, max_examples=40)
@given(argv=control_argv())
def test_cli_control_contract(capsys, argv):
    rc, out, err = run_main(capsys, argv)
    check_contract(rc, out, err, argv)


@pytest.mark.parametrize(
    "argv, word",
    [
        (["control", "--system", "cartpole", "--T", "5"], "--track-shift"),
        (["plan", "--system", "cartpole", "--shift", "\u0663"], "cannot read"),
        (["plan", "--system", "cartpole", "--shift", "1", "--points", "10**9"], "--points"),
        (["plan", "--system", "cartpole", "--shift", "1", "--param", "mass=2"], "unknown"),
        (["sweep", "--system", "cartpole", "--shifts", "0:1:2", "--param", "x=1"], "unknown"),
        (["plan"], "required"),
        ([], "required"),
    ],
)
def test_cli_bad_input_in_process(capsys, argv, word):
    rc, out, err = run_main(capsys, argv)
    assert rc == 2 and word in err
    check_contract(rc, out, err, argv)


def test_cli_ocp_failure_and_verbose_in_process(capsys):
    argv = ["plan", "--system", "cartpole", "--planner", "ocp", "--shift", "20pi"]
    rc, out, err = run_main(capsys, [*argv, "--qb-bound", "0.1", "--json"])
    obj = check_contract(rc, out, err, argv + ["--json"])
    assert rc == 1 and "Infeasible" in obj["status"]
    rc, out, err = run_main(
        capsys,
        ["plan", "--system", "cartpole", "--planner", "ocp"]
        + [
            "--shift=-3pi",
            "--json",
            "--verbose",
        ],
    )
    assert rc == 0 and json.loads(out)["success"] and "Ipopt" in err


def test_cli_untrackable_shift_is_a_result(capsys):
    argv = ["control", "--system", "ballbot", "--track-shift", "1000", "--json"]
    rc, out, err = run_main(capsys, argv)
    obj = check_contract(rc, out, err, argv)
    assert rc == 1 and "not reachable" in obj["message"] and obj["converged"] is False


def test_cli_version_and_help(capsys):
    from pdfbench import __version__

    rc, out, _ = run_main(capsys, ["--version"])
    assert rc == 0 and out.strip() == f"pdfbench {__version__}"
    rc, out, _ = run_main(capsys, ["--help"])
    assert rc == 0 and "``" not in out and "plan" in out
    for cmd in ("plan", "control"):
        rc, out, _ = run_main(capsys, [cmd, "--help"])
        assert rc == 0 and "``" not in out


def test_internal_error_is_one_line_exit_1(capsys, monkeypatch):
    import pdfbench.cli as cli

    def boom(*a, **k):
        raise ValueError("an internal numpy complaint")

    monkeypatch.setattr(cli, "run_planner", boom)
    argv = ["plan", "--system", "cartpole", "--shift", "1", "--json"]
    rc, out, err = run_main(capsys, argv)
    assert rc == 1 and err.count("\n") == 1 and "internal error" in err  # not "bad input"
    assert json.loads(out)["success"] is False  # --json: still one object


@pytest.mark.parametrize(
    "argv, rc_expected",
    [
        (["plan", "--system", "cartpole", "--shift", "1e308", "--planner", "ocp", "--json"], 2),
        (["plan", "--system", "cartpole", "--shift", "1", "--param", "mp=1e308", "--json"], 2),
        (["control", "--system", "cartpole", "--x0", "1e200,0,0,0", "--json"], 2),
        (["control", "--system", "cartpole", "--json", "--x0", "-1,0,0,0", "--t-end", "2"], 1),
        (["plan", "--system", "cartpole", "--planner", "ocp", "--shift", "-3pi", "--json"], 0),
    ],
)
def test_cli_subprocess(argv, rc_expected):
    r = subprocess.run([*EXE, *argv], capture_output=True, text=True, timeout=120)
    assert r.returncode == rc_expected, r.stderr
    check_contract(r.returncode, r.stdout, r.stderr, argv)


def test_solver_output_routes_c_and_python_streams():
    code = """
import ctypes, os, sys, warnings
from pdfbench.cli import solver_output
libc = ctypes.CDLL(None)
with solver_output(False):  # hidden: C-level and Python-level stderr, warnings
    os.write(2, b"fd2 dump\\n")
    libc.fputs(b"stdio dump\\n", ctypes.c_void_p.in_dll(libc, "stderr"))
    print("python dump", file=sys.stderr)
    warnings.warn("noise")
with solver_output(True):  # logs: C-level and Python-level stdout go to stderr
    os.write(1, b"fd1 log\\n")
    libc.printf(b"stdio log\\n")
    print("python log")
print("{}")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "{}\n"
    assert sorted(r.stderr.splitlines()) == ["fd1 log", "python log", "stdio log"]
