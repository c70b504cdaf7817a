"""An OCP plan's sampled motion is a motion of the model under its sampled input.

Replaces ``test_ocp.py::test_sample_replays_the_discretisation`` (issue 19), which compared
``plan.sample`` at the nodes with the plan's own node states and between them with the
interpolation the sampler itself uses (for shooting, the same RK4 the plan was made with).
Here the full model (6) is integrated by scipy's DOP853 at tight tolerances under
``plan.sample``'s input, one mesh interval at a time (the input is smooth inside an
interval only), and compared with what the plan states.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pdfbench import plan_ocp

PI = math.pi
SHIFT = 6 * PI


def _replay(model, plan, tt):
    """x(tt) of model.rhs under plan.sample's u, by DOP853 restarted at every mesh node."""

    def rhs(t, x):
        _, u = plan.sample(np.array([t]))
        return model.rhs(x, u[0]).full().ravel()

    N = plan.n_grid
    edges = np.linspace(0.0, plan.T, N + 1)
    x, out = np.zeros(4), np.empty((tt.size, 4))
    for k in range(N):
        a, b = edges[k], edges[k + 1]
        sol = solve_ivp(rhs, (a, b), x, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
        assert sol.success, sol.message
        sel = (tt >= a) & ((tt < b) | (k == N - 1))
        out[sel] = sol.sol(tt[sel]).T
        x = sol.y[:, -1]
    return out


def _effort(plan, points=8):
    """1/2 int u^2 dt of plan.sample's u by Gauss-Legendre on every mesh interval (exact for
    an input polynomial of degree < points in each interval)."""
    g, w = np.polynomial.legendre.leggauss(points)
    h = plan.T / plan.n_grid
    t = (np.arange(plan.n_grid)[:, None] + 0.5 * (g + 1.0)[None, :]).ravel() * h
    _, u = plan.sample(t)
    return 0.5 * h * np.sum(np.tile(0.5 * w, plan.n_grid) * u**2)


@pytest.mark.fast
@pytest.mark.parametrize(
    "kw", [{"method": "shooting", "N": 50}, {"method": "collocation"}], ids=lambda k: k["method"]
)
def test_sampled_plan_is_a_motion_of_the_model_under_its_input(cartpole, kw):
    plan = plan_ocp(cartpole, SHIFT, **kw)
    assert plan.success, plan.message
    tol = 1e-6 * max(1.0, SHIFT)  # check_tol: what a successful plan states it reaches
    tt = np.linspace(0.0, plan.T, 777)
    x_ivp = _replay(cartpole, plan, tt)
    x, _ = plan.sample(tt)
    # the sampled states are the model's motion under the sampled input, everywhere
    assert np.max(np.abs(x - x_ivp)) <= tol
    # ... and end at rest at the target, as the plan's success says
    miss = np.max(np.abs(x_ivp[-1] - [SHIFT, 0.0, 0.0, 0.0]))
    assert miss <= tol
    # the plan's own residual is what an independent integrator finds: its check decides at
    # tol, so its own error must be well below it (observed: 1e-9 of 1.9e-5)
    assert abs(miss - plan.residual_norm) <= 0.1 * tol
    # J is the cost of the sampled input (exact quadrature; the plan says J is exact)
    assert _effort(plan) == pytest.approx(plan.J, rel=1e-10)
