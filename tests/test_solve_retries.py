"""solve()'s retries: what the method's refined(plan, check) is given, and the inward move."""

import dataclasses

import numpy as np
import pytest

from pdfbench import Problem, solve
from pdfbench.models import make
from pdfbench.planning import HermiteSimpson, ShapeBasis, check_plan, plan_transfer
from pdfbench.planning.verifier import Check
from pdfbench.validation import InputError

pytestmark = pytest.mark.fast


def _beta_like(s):
    return s**2 * (1 - s) ** 2 * (2 * s - 1)


@dataclasses.dataclass(frozen=True)
class _Scaled:
    """A ShapeBasis whose claimed J is off by ``factor`` until refined ``fixes`` times."""

    fixes: int
    name: str = "scaled"

    def supports(self, problem):
        return None

    def solve(self, problem):
        plan = ShapeBasis(_beta_like, self.name).solve(problem)
        return dataclasses.replace(plan, J=plan.J * (1.5 if self.fixes else 1.0))


class _Recording(_Scaled):
    def refined(self, plan, check):
        return dataclasses.replace(self, fixes=self.fixes - 1)


class _OldStyle(_Scaled):
    calls = []

    def refined(self):  # the protocol before plans and checks were passed
        _OldStyle.calls.append(self.fixes)
        return dataclasses.replace(self, fixes=self.fixes - 1)


@pytest.fixture(scope="module")
def problem():
    return Problem(make("cartpole"), 10.0, shift=1.0)


def test_refined_gets_the_failed_plan_and_what_the_check_found(problem, monkeypatch):
    got = []
    orig = _Recording.refined

    def spy(self, plan, check):
        got.append((plan, check))
        return orig(self, plan, check)

    monkeypatch.setattr(_Recording, "refined", spy)
    plan = solve(problem, _Recording(fixes=2))
    assert plan.success
    assert len(got) == 2
    for failed, check in got:
        assert not failed.success and isinstance(check, Check) and not check.ok
        assert "its cost J" in check.why and not check.bounds_only


def test_a_refined_without_arguments_is_still_called(problem):
    _OldStyle.calls.clear()
    assert solve(problem, _OldStyle(fixes=1)).success
    assert _OldStyle.calls == [1]


def test_retries_bound_the_attempts(problem):
    plan = solve(problem, _Recording(fixes=3), retries=2)
    assert not plan.success and "its cost J" in plan.message
    assert solve(problem, _Recording(fixes=3), retries=3).success
    assert not solve(problem, _Recording(fixes=1), retries=0).success


@pytest.mark.parametrize("bad", [-1, 9, 1.5, True])
def test_retries_out_of_range_are_refused(problem, bad):
    with pytest.raises((InputError, TypeError), match="retries"):
        solve(problem, _Recording(fixes=0), retries=bad)


def _bounded_check(excess_scale):
    """A transfer candidate and its check, its input bound placed just inside its peak."""
    m = make("cartpole")
    free = plan_transfer(m, np.zeros(4), [1.0, 0, 0, 0], 2.0, N=200, refine=0)
    lim = free.input_peak * (1 - excess_scale)
    pr = Problem(m, 2.0, x0=np.zeros(4), xf=[1.0, 0, 0, 0], input_bounds=(-lim, lim))
    return pr, free, check_plan(pr, free)


def test_bounds_only_says_a_bound_is_all_that_fails():
    pr, plan, found = _bounded_check(1e-3)
    assert found.excess and found.bounds_only and "exceeds input_bounds" in found.why
    wrong = dataclasses.replace(plan, J=2 * plan.J)
    found2 = check_plan(pr, wrong)
    assert found2.excess and not found2.bounds_only


def test_hermite_simpson_bisects_while_an_excess_halves_then_leaves_it_to_solve():
    _, plan, found = _bounded_check(1e-3)
    hs = HermiteSimpson(N=50)
    finer = hs.refined(plan, found)
    assert finer.N == 100 and finer.guess is plan
    assert finer.excess_before == max(found.excess.values())
    shrunk = dataclasses.replace(found, excess={"input_bounds": 0.4 * finer.excess_before})
    assert finer.refined(plan, shrunk).N == 200
    stuck = dataclasses.replace(found, excess={"input_bounds": 0.9 * finer.excess_before})
    assert finer.refined(plan, stuck) is None  # solve moves the bound inward instead


@dataclasses.dataclass(frozen=True)
class _Bulging:
    """A ShapeBasis that ignores the problem's bound on |q_b|: its plans exceed any bound."""

    name: str = "bulging"

    def supports(self, problem):
        return None

    def solve(self, problem):
        free = Problem(problem.model, problem.T, shift=problem.shift)
        return dataclasses.replace(ShapeBasis(_beta_like, self.name).solve(free), bounds={})


def test_an_inward_move_that_leaves_no_valid_problem_ends_the_retries(problem):
    # the plan's |q_b| is far beyond the bound: moving the bound in by twice the excess
    # would make it negative, which is no problem to solve; the failed check is the result
    peak = solve(problem, ShapeBasis(_beta_like, "free")).qb_peak
    bounded = Problem(problem.model, problem.T, shift=problem.shift, qb_bound=0.2 * peak)
    plan = solve(bounded, _Bulging())
    assert not plan.success and plan.status == "check failed"
    assert "exceeds qb_bound" in plan.message and "moved inward" not in plan.message


def test_check_time_sums_over_the_attempts(problem):
    plan = solve(problem, _Recording(fixes=2))
    one = solve(problem, _Recording(fixes=0))
    assert plan.success and plan.check_time_s > one.check_time_s


class _Fixed:
    """Returns one given candidate for every problem (its refinements change nothing)."""

    name = "fixed"

    def __init__(self, plan):
        self.plan = plan

    def supports(self, problem):
        return None

    def solve(self, problem):
        _Fixed.calls += 1
        return self.plan

    def refined(self, plan, check):
        return None


@pytest.mark.parametrize(
    "J_factor, retries, solves",
    [
        (1.0, 0, 1),  # retries=0: the problem given, solved once, no inward move
        (1.0, 1, 3),  # a bound only: moved inward once in the retries, once more after them
        (1.0, 2, 4),
        (2.0, 1, 2),  # a bound and a wrong J: no attempt past the retries
    ],
)
def test_the_extra_attempt_is_for_a_bound_only_and_needs_a_retry(J_factor, retries, solves):
    pr, free, _ = _bounded_check(1e-3)
    _Fixed.calls = 0
    plan = solve(pr, _Fixed(dataclasses.replace(free, J=free.J * J_factor)), retries=retries)
    assert not plan.success and _Fixed.calls == solves
