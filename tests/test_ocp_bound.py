"""plan_ocp's qb_bound holds between the nodes, not only at them (issue 19)."""

import math

import numpy as np
import pytest

from pdfbench.models import make
from pdfbench.planning import plan_ocp
from pdfbench.planning.verifier import BOUND_SLACK


@pytest.mark.parametrize("method", ["collocation", "shooting"])
def test_the_bound_holds_on_a_dense_grid_where_it_is_active(method):
    m, qb = make("cartpole"), 0.4  # 20 pi in 10 s needs |theta| near 0.4: the bound binds
    p = plan_ocp(m, 20 * math.pi, 10.0, qb_bound=qb, method=method)
    x, _ = p.sample(np.linspace(0.0, 10.0, 40001))  # 10x denser than the planner's check
    peak = float(np.max(np.abs(x[:, 2])))
    assert p.success
    assert peak <= qb * (1.0 + BOUND_SLACK)
    assert peak >= 0.999 * qb  # active: the plan does not buy safety with a slack bound
    assert p.qb_peak == pytest.approx(peak, rel=1e-6)
