"""plan_transfer accepts every duration of T_RANGE, as the other planners do, and an
extreme duration gives a plan (verified or failed with a status), never an exception."""

import math

import numpy as np
import pytest

from pdfbench import plan_transfer
from pdfbench.planning.limits import T_RANGE
from pdfbench.validation import InputError

X0 = [0.0, 0.0, 0.0, 0.0]
XF = [0.1, 0.0, 0.0, 0.0]


@pytest.mark.fast
@pytest.mark.parametrize("T", T_RANGE)
def test_extreme_durations_give_a_plan(cartpole, T):
    p = plan_transfer(cartpole, X0, XF, T, N=20)
    assert p.T == T and p.planner == "transfer"
    assert isinstance(p.status, str) and p.status and p.message
    if p.success:  # verified: the simulation of the full model reaches xf
        assert np.max(np.abs(p.residual)) <= 1e-6 * max(1.0, 0.1)
    else:
        assert p.status != "Solve_Succeeded" or "misses xf" in p.message


@pytest.mark.fast
@pytest.mark.parametrize("T", [T_RANGE[0] / 2, T_RANGE[1] * 2, 0.0, -1.0, math.inf, math.nan])
def test_durations_outside_the_range_are_refused(cartpole, T):
    with pytest.raises(InputError, match="T"):
        plan_transfer(cartpole, X0, XF, T, N=20)
