import json
import math
import subprocess
import sys

import pytest

from pdfbench.cli import STUDY_NAMES
from pdfbench.parsing import parse_shift
from pdfbench.studies import STUDIES
from tests.helpers import run_all

EXE = [sys.executable, "-m", "pdfbench"]  # the code under test, not a pdfbench on PATH


def run(*args, cwd=None):
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.mark.parametrize(
    "text, value",
    [
        ("6pi", 6 * math.pi),
        ("2.5pi", 2.5 * math.pi),
        ("-pi", -math.pi),
        ("pi", math.pi),
        ("3.5", 3.5),
        ("1e-3", 1e-3),
        ("-4pi", -4 * math.pi),
        ("0", 0.0),
    ],
)
def test_parse_shift(text, value):
    assert parse_shift(text) == pytest.approx(value)


@pytest.mark.parametrize("text", ["nan", "inf", "pipi", "6 p", "", "abc", "1e999"])
def test_parse_shift_rejects(text):
    with pytest.raises(ValueError):
        parse_shift(text)


def test_plan_json_end_to_end():
    r = run("plan", "--system", "cartpole", "--planner", "beta", "--shift", "6pi", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in (
        "system",
        "planner",
        "shift",
        "T",
        "params",
        "success",
        "message",
        "J",
        "q_max",
        "solve_time_s",
        "residual",
        "t",
        "x",
        "u",
    ):
        assert key in out
    assert out["success"] and out["shift"] == pytest.approx(6 * math.pi)
    assert len(out["t"]) >= 201 and len(out["x"]) == len(out["t"]) and len(out["x"][0]) == 4
    assert out["J"] == pytest.approx(0.0184816, rel=2e-4)
    assert out["x"][-1][0] == pytest.approx(6 * math.pi, rel=1e-8)


def test_plan_text_and_params():
    r = run(
        "plan",
        "--system",
        "ballbot",
        "--shift",
        "2pi",
        "--param",
        "kc=1.6666666666667",
        "--T",
        "10",
    )
    assert r.returncode == 0, r.stderr
    assert "success" in r.stdout and "q_max" in r.stdout
    # The --param took effect: the J printed is the kc = 5/3 model's, not the default's.
    import pdfbench
    from pdfbench import models

    J = float(r.stdout.split("J = ")[1].split()[0])
    want = pdfbench.plan_beta(models.ballbot(kc=1.6666666666667), 2 * math.pi).J
    other = pdfbench.plan_beta(models.ballbot(), 2 * math.pi).J
    assert J == pytest.approx(want, rel=1e-8) and abs(J / other - 1) > 0.1


@pytest.mark.parametrize(
    "args, word",
    [
        (["--system", "segway2", "--shift", "1"], "invalid choice"),
        (["--system", "cartpole", "--shift", "nan"], "shift"),
        (["--system", "cartpole", "--shift", "1", "--T", "0"], "--T"),
        (["--system", "cartpole", "--shift", "1", "--T", "-3"], "--T"),
        (["--system", "cartpole", "--shift", "1", "--param", "mass=2"], "unknown parameter"),
        (["--system", "cartpole", "--shift", "1", "--param", "l=0"], "'l'"),
        (["--system", "cartpole", "--shift", "1", "--param", "l"], "NAME=VALUE"),
        (["--system", "cartpole", "--shift", "1", "--param", "l=nan"], "--param 'l': cannot read"),
        (["--system", "cartpole", "--shift", "1e308", "--planner", "ocp", "--json"], "shift"),
        (["--system", "cartpole", "--shift", "1", "--T", "1e200", "--json"], "T must be"),
        (["--system", "cartpole", "--shift", "\u0663"], "cannot read"),
        (["--system", "cartpole", "--shift", "1", "--planner", "magic"], "invalid choice"),
        (["--system", "cartpole", "--shift", "1", "--bogus"], "unrecognized"),
    ],
)
def test_bad_input_exit_2_one_line(args, word):
    r = run("plan", *args)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr and word in lines[0]


@pytest.mark.parametrize("t_end", ["1e-9", "2e9"])
def test_control_names_the_t_end_it_was_given(t_end):
    # it named the controller's t_scale, an option the user never gave
    r = run("control", "--system", "cartpole", "--t-end", t_end)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "--t-end must be in" in lines[0]


@pytest.mark.parametrize(
    "args, word",
    [
        (["--shift", "1000"], "not reachable"),
        (["--shift", "20pi", "--qb-bound", "0.3"], "largest shift"),
    ],
)
def test_unreachable_shift_is_a_result_exit_1_with_json(args, word):
    # (A parameter past the double-precision range, mp=1e308, is refused as input: exit 2,
    # tests/test_cli_contract.py.)
    r = run("plan", "--system", "cartpole", "--json", *args)
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert not out["success"] and word in out["message"] and out["J"] is None
    assert r.stderr == ""


def test_failed_plan_exits_1():
    # 20pi within |theta| <= 0.1 rad in 10 s: IPOPT proves it infeasible; a result, exit 1
    r = run(
        "plan",
        "--system",
        "cartpole",
        "--planner",
        "ocp",
        "--shift",
        "20pi",
        "--qb-bound",
        "0.1",
        "--json",
    )
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert not out["success"] and "Infeasible" in out["status"]


@pytest.mark.parametrize("shift", ["-3pi", "-2.5", "-pi", "-.5pi"])
def test_negative_shift_as_separate_argument(shift):
    # after an on/off flag too: --json used to swallow the --shift that followed it
    r = run("plan", "--system", "ballbot", "--json", "--shift", shift)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["shift"] == pytest.approx(parse_shift(shift))


def test_negative_vector_and_range_arguments(tmp_path):
    r, c = run_all(
        ("sweep", "--system", "cartpole", "--shifts", "-2pi:2pi:3", "--planners", "beta",
         "--no-progress"),
        ("control", "--system", "cartpole", "--json", "--x0", "-1,0,0,0", "--t-end", "15"),
        timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = c
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["x0"][0] == -1.0


def test_verbose_json_log_on_stderr():
    r = run(
        "plan", "--system", "cartpole", "--shift=-3pi", "--planner", "ocp", "--json", "--verbose"
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["success"]  # stdout holds the JSON object only
    assert "Ipopt" in r.stderr


@pytest.mark.parametrize(
    "planner, option",
    [("ocp", "print_level=5"), ("transfer", "sb=no"), ("transfer", "print_level=4")],
)
def test_a_solver_log_asked_for_by_option_goes_to_stderr_not_into_json(planner, option):
    # the user's options go over pdfbench's print_level=0, sb=yes: the log (or the banner)
    # they ask for must still leave stdout to the one JSON object
    r = run(
        "plan", "--system", "cartpole", "--shift", "2pi", "--planner", planner, "--json",
        "--solver-option", option,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["success"]
    assert "ipopt" in r.stderr.lower()  # the banner, or the log


def test_a_planner_printing_on_stdout_leaves_a_sweeps_json_alone(tmp_path):
    (tmp_path / "myp.py").write_text(
        "from pdfbench import plan_beta\n\n\n"
        "def loud(model, shift, T, *, qb_bound=None, verbose=False):\n"
        "    print('LOUD ON STDOUT')\n"
        "    return plan_beta(model, shift, T, qb_bound=qb_bound)\n"
    )
    r = run("sweep", "--system", "cartpole", "--shifts", "1:2:2", "--planners", "myp.py:loud",
            "--workers", "1", "--json", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["success"] and "LOUD ON STDOUT" in r.stderr


def test_version():
    from pdfbench import __version__

    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"pdfbench {__version__}"


def test_reproduce_help_names_every_study():
    assert STUDY_NAMES == tuple(STUDIES)
