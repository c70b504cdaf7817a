"""A Method registers as a planner: run_planner solves and verifies through solve()."""

import pytest

from pdfbench import Problem, solve
from pdfbench.models import make
from pdfbench.planning import PLANNERS, ShapeBasis, register_planner, run_planner
from pdfbench.planning.registry import _ENTRIES, planner_code

pytestmark = pytest.mark.fast


def _bump(s):
    return s**3 * (1 - s) ** 3 * (2 * s - 1)  # odd about t = T/2, as rest needs; not shipped


def _other(s):
    return s**2 * (1 - s) ** 2 * (2 * s - 1)


@pytest.fixture
def registered():
    names = []

    def reg(name, fn, **kw):
        register_planner(name, fn, **kw)
        names.append(name)

    yield reg
    for n in names:
        _ENTRIES.pop(n, None)


def test_a_registered_shape_basis_plans_verified_under_its_name(registered):
    registered("bump", ShapeBasis(_bump, "bump-shape"))
    m = make("cartpole")
    plan = run_planner("bump", m, 1.0, 10.0)
    direct = solve(Problem(m, 10.0, shift=1.0), ShapeBasis(_bump, "bump-shape"))
    assert plan.success and "verified" in plan.message
    assert plan.planner == "bump"
    assert plan.J == direct.J and plan.q_max == direct.q_max
    assert "bump" in PLANNERS


def test_a_registered_method_keeps_qb_bound(registered):
    registered("bump", ShapeBasis(_bump))
    m = make("cartpole")
    free = run_planner("bump", m, 6.0, 10.0)
    bound = free.qb_peak / 2  # the base angle this shift needs is out of reach
    plan = run_planner("bump", m, 6.0, 10.0, qb_bound=bound)
    assert free.success and not plan.success and "not reachable" in plan.message


def test_the_case_key_code_of_a_method_follows_its_configuration(registered):
    registered("a1", ShapeBasis(_bump, "x"))
    registered("a2", ShapeBasis(_bump, "x"))
    registered("b", ShapeBasis(_other, "x"))
    registered("c", ShapeBasis(_bump, "x", nodes=32))
    assert planner_code("a1") == planner_code("a2")
    assert len({planner_code(n) for n in ("a1", "b", "c")}) == 3
