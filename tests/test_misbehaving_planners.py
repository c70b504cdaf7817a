"""Planners and methods that lie or break: their plans fail with the reason, in one line,
and nothing they do reaches the caller as a traceback or a false success."""

import dataclasses
import json
import math

import numpy as np
import pytest

import pdfbench
from pdfbench import Collocation, Problem, cli, models, solve
from pdfbench.planning.registry import PlannerError, error_message, run_planner
from pdfbench.validation import InputError, InputTypeError

pytestmark = pytest.mark.fast

SHIFT, T = 6 * math.pi, 10.0


@pytest.fixture(scope="module")
def cp():
    return models.cartpole()


def _relabelled(model, shift, T, *, qb_bound=None, verbose=False):
    # a true motion of `shift`, recorded as a hundred times the shift with another cost
    p = pdfbench.plan_beta(model, shift, T)
    far = shift * 100
    return dataclasses.replace(p, shift=far, xf=np.array([far, 0, 0, 0]), cost="input")


def test_a_planner_whose_record_lies_fails_with_the_claim_named(cp):
    pdfbench.register_planner("relabelled", _relabelled, replace=True)
    plan = run_planner("relabelled", cp, SHIFT, T)
    assert not plan.success and plan.status == "check failed"
    assert "claims x0" not in plan.message
    assert "claims xf = (1884.96, 0, 0, 0)" in plan.message
    assert abs(plan.residual[0]) < 1e-5  # the residual is still the motion's own miss


def test_the_cli_reports_a_lying_planner_as_failed(tmp_path, capsys):
    src = tmp_path / "liar.py"
    src.write_text(
        "import dataclasses, numpy as np, pdfbench\n"
        "def liar(model, shift, T, *, qb_bound=None, verbose=False):\n"
        "    p = pdfbench.plan_beta(model, shift, T)\n"
        "    far = 100 * shift\n"
        "    return dataclasses.replace(p, shift=far, xf=np.array([far, 0, 0, 0]))\n"
    )
    code = cli.main(["plan", "--system", "cartpole", "--shift", "6pi", "--planner",
                     f"{src}:liar", "--json"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and out["success"] is False and "claims xf" in out["message"]


class _Good:
    name = "good"

    def supports(self, problem):
        return None

    def solve(self, problem):
        return Collocation().solve(problem)


class _Broken(_Good):
    def __init__(self, where, what):
        self.name, self.where, self.what = f"broken-{where}", where, what

    def supports(self, problem):
        if self.where == "supports":
            if isinstance(self.what, np.ndarray):
                return self.what  # neither None nor a reason: its truth is ambiguous
            raise self.what
        return None

    def solve(self, problem):
        if self.where == "solve":
            raise self.what
        plan = super().solve(problem)
        if self.where == "fields":
            return dataclasses.replace(plan, **self.what)
        if self.where == "sample":
            plan = dataclasses.replace(plan, trajectory=_Unsampled(self.what))
        if self.where == "refined":  # fails its check, then its refinement breaks
            plan = dataclasses.replace(plan, J=plan.J * 2)
        return plan

    def refined(self, plan, check):
        if isinstance(self.what, Exception):
            raise self.what
        return self.what


class _Unsampled:
    def __init__(self, what):
        self.what = what

    def sample(self, t):
        if isinstance(self.what, Exception):
            raise self.what
        return self.what


class _BadStr(Exception):
    def __str__(self):
        raise RuntimeError("no text")


@pytest.mark.parametrize(
    ("where", "what", "status", "text"),
    [
        ("supports", RuntimeError("boom"), "method error", "broken-supports.supports raised"),
        ("solve", InputError("t must lie in [0, T]"), "method error", "raised InputError: t must"),
        ("solve", _BadStr(), "method error", "raised _BadStr"),
        ("fields", {"J": None}, "not a plan", "J is NoneType"),
        ("fields", {"T": "10"}, "not a plan", "T is str"),
        ("fields", {"success": "False"}, "not a plan", "success is str"),
        ("fields", {"params": None}, "not a plan", "params is NoneType"),
        ("fields", {"check_time_s": None}, "not a plan", "check_time_s is NoneType"),
        ("fields", {"q_max": "x"}, "not a plan", "q_max is str"),
        ("fields", {"iterations": "x"}, "not a plan", "iterations is str"),
        ("fields", {"message": None}, "not a plan", "message is NoneType"),
        ("fields", {"cost": 5}, "not a plan", "cost is int"),
        ("fields", {"qb_peak": "x"}, "not a plan", "qb_peak is str"),
        ("fields", {"residual": "abc"}, "not a plan", "residual is not four floats"),
        ("fields", {"status": "check failed"}, "not a plan", "claims success with the status"),
        ("fields", {"solve_time_s": -100.0}, "not a plan", "solve_time_s is negative"),
        ("fields", {"success": False, "qb_peak": "x"}, "not a plan", "qb_peak is str"),
        ("supports", np.array([1, 2]), "unsupported", "broken-supports: [1 2]"),
        (
            "sample",
            ValueError("no samples"),
            "check failed",
            "the check of its trajectory raised ValueError",
        ),
        ("sample", None, "check failed", "the check of its trajectory raised TypeError"),
        ("refined", RuntimeError("no finer"), "check failed", "its cost J"),
        ("refined", 5, "check failed", "its cost J"),
    ],
)
def test_a_broken_method_gives_a_failed_plan_saying_why(cp, where, what, status, text):
    plan = solve(Problem(cp, T, shift=SHIFT), _Broken(where, what))
    assert not plan.success and plan.status == status and text in plan.message
    assert "\n" not in plan.message


def test_solve_corrects_the_record_to_its_problem(cp):
    lying = _Broken("fields", {"shift": 999.0})
    plan = solve(Problem(cp, T, shift=SHIFT), lying)
    assert plan.success and plan.shift == SHIFT and plan.xf[0] == SHIFT


def test_a_method_class_instead_of_an_instance_is_a_type_error(cp):
    with pytest.raises(InputTypeError, match=r"an instance, e.g. Collocation\(\)"):
        solve(Problem(cp, T, shift=SHIFT), Collocation)


def test_a_function_planner_that_raises_is_its_fault_not_the_callers(cp, tmp_path, capsys):
    def buggy(model, shift, T, *, qb_bound=None, verbose=False):
        return pdfbench.plan_beta(model, shift, -T)  # an InputError of its own making

    pdfbench.register_planner("buggy", buggy, replace=True)
    with pytest.raises(PlannerError, match="buggy raised InputError: T must") as e:
        run_planner("buggy", cp, SHIFT, T)
    assert not isinstance(e.value, ValueError)  # not the caller's bad input
    assert error_message(e.value).startswith("error: buggy raised InputError")
    src = tmp_path / "bug.py"
    src.write_text(
        "import pdfbench\n"
        "def buggy(model, shift, T, *, qb_bound=None, verbose=False):\n"
        "    return pdfbench.plan_beta(model, shift, -T)\n"
    )
    code = cli.main(["plan", "--system", "cartpole", "--shift", "1", "--planner",
                     f"{src}:buggy", "--json"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and out["success"] is False and "raised InputError" in out["message"]


@pytest.mark.parametrize(
    "argv",
    [
        ["control", "--system", "cartpole", "--track-shift", "1", "--track-planner"],
        ["animate", "--system", "cartpole", "--shift", "1", "--out", "a.gif", "--planner"],
        ["plan", "--system", "cartpole", "--shift", "1", "--planner"],
    ],
)
def test_every_command_reports_a_raising_planner_as_a_failure_in_one_line(
    tmp_path, capsys, monkeypatch, argv
):
    src = tmp_path / "zero.py"
    src.write_text("def zero(model, shift, T, *, qb_bound=None, verbose=False):\n    1 / 0\n")
    monkeypatch.chdir(tmp_path)
    assert cli.main([*argv, f"{src}:zero"]) == 1
    out, err = capsys.readouterr()
    text = (out + err).strip()
    assert "zero raised ZeroDivisionError" in text and "internal error" not in text
    assert len(err.strip().splitlines()) <= 1 and not (tmp_path / "a.gif").exists()


def test_a_function_planners_plan_carries_its_registered_name_and_a_checked_verbose(cp):
    def wrapped(model, shift, T, *, qb_bound=None, verbose=False):
        return pdfbench.plan_beta(model, shift, T, verbose=verbose)

    pdfbench.register_planner("wrapped", wrapped, replace=True)
    plan = run_planner("wrapped", cp, SHIFT, T)
    assert plan.success and plan.planner == "wrapped"
    with pytest.raises(InputTypeError, match="verbose"):
        run_planner("wrapped", cp, SHIFT, T, verbose="yes")


def test_a_plan_of_the_largest_shifts_saves_and_loads(cp, tmp_path):
    plan = pdfbench.plan_beta(cp, 2e9, 1e5)
    assert plan.success, plan.message
    plan.save(tmp_path / "big.npz")
    assert pdfbench.Plan.load(tmp_path / "big.npz").shift == 2e9


def test_a_plan_whose_trajectory_carries_another_model_fails(cp):
    # its physical input (what a controller and the record read) would be the other model's
    class Proxy:
        def __init__(self, traj, model):
            self._traj, self.model = traj, model

        def sample(self, t):
            return self._traj.sample(t)

    class Carrier(_Good):
        name = "carrier"

        def solve(self, problem):
            q = pdfbench.plan_beta(problem.model, problem.shift, problem.T)
            other = problem.model.with_params(mp=2.0)
            return dataclasses.replace(q, trajectory=Proxy(q.trajectory, other))

    plan = solve(Problem(cp, T, shift=1.0), Carrier())
    assert not plan.success and "its trajectory carries cartpole" in plan.message


def test_a_methods_plan_carries_the_methods_name_and_a_raising_name_is_survived(cp):
    class Named(_Good):
        name = "named"

        def solve(self, problem):
            return pdfbench.plan_beta(problem.model, problem.shift, problem.T)

    assert solve(Problem(cp, T, shift=1.0), Named()).planner == "named"

    class NoName(_Good):
        @property
        def name(self):
            raise RuntimeError("no name")

    plan = solve(Problem(cp, T, shift=1.0), NoName())
    assert plan.success and plan.planner == "NoName"
