"""Bounded transfers that fail only by a bound between their nodes after the last mesh
bisection get one attempt more with the bound moved inward (found in review: each of these
failed its own check, 3e-8 to 4e-3 past its bound)."""

import numpy as np
import pytest

from pdfbench.models import make
from pdfbench.planning import check_plan, plan_transfer


@pytest.mark.parametrize(
    "case",
    [
        # found in review: each failed its between-node check after the last bisection
        dict(x0=np.zeros(4), xf=[1.0, 0, 0, 0], T=3.0, input_bounds=(-1.2, 1.2)),
        dict(x0=np.zeros(4), xf=[1.0, 0, 0, 0], T=3.0, input_bounds=(-0.95, 0.95)),
        dict(
            x0=np.zeros(4), xf=[20 * np.pi, 0, 0, 0], T=10.0, position_bounds={"theta": (-0.3, 0.3)}
        ),
    ],
)
def test_a_bounded_transfer_past_its_refinements_gets_its_bound_moved_inward(case):
    m = make("cartpole")
    plan = plan_transfer(m, case.pop("x0"), case.pop("xf"), case.pop("T"), **case)
    assert plan.success, plan.message
    assert "bounds moved inward" in plan.message and "N = 800" in plan.message
    pr = plan.problem
    found = check_plan(pr, plan)  # the verifier's own verdict, bounds on its dense grid
    assert found.ok and not found.excess
