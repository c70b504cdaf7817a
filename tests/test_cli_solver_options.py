"""pdfbench plan --solver-option NAME=VALUE (issue 23): IPOPT options passed through."""

import json

import pytest

from pdfbench import cli

PLAN = ["plan", "--system", "cartpole", "--shift", "1", "--json"]


def _cli(capsys, *args) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _refused(result, *words) -> str:
    code, out, err = result
    assert code == 2, (code, out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pdfbench: error: "), err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(
    ("text", "value"),
    [("3", 3), ("-2", -2), ("1e-8", 1e-8), ("0.5", 0.5), ("adaptive", "adaptive"), ("1x", "1x")],
)
def test_value_is_int_then_float_then_text(text, value):
    got = cli._option_value(text)
    assert got == value and type(got) is type(value)


@pytest.mark.parametrize("planner", ["ocp", "transfer"])
def test_options_reach_ipopt(capsys, planner):
    code, out, err = _cli(
        capsys, *PLAN, "--planner", planner, "--solver-option", "max_iter=1",
        "--solver-option", "tol=1e-14",
    )  # fmt: skip
    assert code == 1, err  # one iteration cannot converge to 1e-14: a failed result
    plan = json.loads(out)
    assert plan["status"] == "Maximum_Iterations_Exceeded" and plan["iterations"] <= 1
    assert "IPOPT options: max_iter=1, tol=1e-14" in plan["message"]
    code, out, err = _cli(capsys, *PLAN, "--planner", planner, "--solver-option", "tol=1e-9")
    assert code == 0, err
    assert json.loads(out)["success"]


@pytest.mark.parametrize(
    ("option", "words"),
    [
        ("no_such_option=1", ["--solver-option", "no_such_option"]),
        ("max_iter=abc", ["--solver-option", "max_iter"]),
        ("max_iter", ["NAME=VALUE"]),
        ("=3", ["NAME=VALUE"]),
        ("max_iter=", ["NAME=VALUE"]),
        ("tol=nan", ["NaN"]),
    ],
    ids=["unknown", "wrong-type", "no-value", "no-name", "empty-value", "nan"],
)
def test_bad_option_is_one_line_exit_2(capsys, option, words):
    _refused(_cli(capsys, *PLAN, "--planner", "ocp", "--solver-option", option), *words)


def test_option_twice_and_planners_without_ipopt_are_refused(capsys):
    twice = ["--solver-option", "max_iter=3", "--solver-option", "max_iter=4"]
    _refused(_cli(capsys, *PLAN, "--planner", "ocp", *twice), "max_iter", "twice")
    line = _refused(_cli(capsys, *PLAN, "--solver-option", "max_iter=3"), "'beta'")
    assert "ocp" in line and "transfer" in line
