"""plan_shooting (issue 19): multiple shooting with polynomial u and exact PDF interval maps.

Accuracy against the Richardson-extrapolated optimum and against collocation, the exact
trajectory, bounds between the nodes, failures as results, bad input. No timing here
(see benchmarks/test_shooting_performance.py).
"""

import math
import pickle

import numpy as np
import pytest
from numpydoc.validate import validate

import pdfbench
from pdfbench import models
from pdfbench.planning.ocp import plan_ocp
from pdfbench.planning.shooting import ShootingTrajectory, plan_shooting, shooting_tables
from pdfbench.validation import InputError

SIX = ("cartpole", "ballbot", "hoop_pendulum", "segway", "inverted_cartpole", "upright_ballbot")


def _ref(continuous_optimum, model, k):
    """converged_cost is a few seconds per shift: computed once per session per (system,
    shift) by the ``continuous_optimum`` fixture (conftest.py)."""
    J, ok = continuous_optimum(model, k * math.pi)
    assert ok
    return J


class _Local:
    """A method wrapping plan_shooting, for pdfbench.solve's independent check."""

    name = "ocp"

    def supports(self, problem):
        return None

    def solve(self, problem):
        return plan_shooting(
            problem.model, problem.shift, problem.T, qb_bound=problem.qb_bound,
            input_bounds=problem.input_bounds,
        )  # fmt: skip


@pytest.mark.parametrize(
    "system,k",
    [
        ("cartpole", 2),
        ("cartpole", 20),
        # converged_cost builds two large shooting solvers per model (~10 s): the ballbot's
        # table shifts are measured in the benchmark, and checked against collocation below.
        pytest.param("ballbot", 10, marks=pytest.mark.slow),
    ],
)
def test_cost_matches_continuous_optimum(system, k, request, continuous_optimum):
    m = request.getfixturevalue(system)
    p = plan_shooting(m, k * math.pi)
    assert p.success and p.status == "Solve_Succeeded" and p.iterations > 0
    assert abs(p.J / _ref(continuous_optimum, m, k) - 1.0) <= 1e-9


@pytest.mark.parametrize("system", SIX)
def test_cost_matches_collocation_on_six_systems(system):
    m = getattr(models, system)()
    p, o = plan_shooting(m, 4 * math.pi), plan_ocp(m, 4 * math.pi)
    assert p.success and o.success
    assert abs(p.J / o.J - 1.0) <= 1e-9


def test_verified_by_solve_and_exact_trajectory(cartpole):
    problem = pdfbench.Problem(cartpole, 10.0, shift=20 * math.pi)
    plan = pdfbench.solve(problem, _Local())
    assert plan.success, plan.message
    assert plan.planner == "ocp" and plan.n_grid == 8 and plan.q_max is None
    tr = plan.trajectory
    assert isinstance(tr, ShootingTrajectory)
    x, u = tr.sample(np.array([0.0, 10.0]))
    np.testing.assert_allclose(x[0], np.zeros(4), atol=1e-15)
    np.testing.assert_allclose(x[1], [20 * math.pi, 0, 0, 0], atol=1e-9)
    # The pieces join: the end of interval k (t_k from below) is the start of k + 1.
    tk = np.arange(1, 8) * 10.0 / 8
    below, _ = tr.sample(tk * (1 - 1e-15))
    np.testing.assert_allclose(below, tr.xs[1:-1], rtol=1e-9, atol=1e-9)
    # J is the exact integral of the sampled u^2.
    t = np.linspace(0.0, 10.0, 20001)
    _, u = tr.sample(t)
    J = 0.5 * np.sum((u[:-1] ** 2 + u[1:] ** 2) / 2) * (t[1] - t[0])
    assert abs(J / plan.J - 1.0) < 1e-7


def test_plan_pickles(ballbot):
    p = plan_shooting(ballbot, 6 * math.pi)
    q = pickle.loads(pickle.dumps(p))
    t = np.linspace(0.0, 10.0, 33)
    np.testing.assert_allclose(q.sample(t)[0], p.sample(t)[0], rtol=0, atol=1e-15)
    assert q.J == p.J
    np.testing.assert_allclose(p.trajectory.breakpoints, np.linspace(0.0, 10.0, 9))


def test_qb_bound_holds_between_nodes(cartpole):
    qb = 0.4
    p = plan_shooting(cartpole, 20 * math.pi, qb_bound=qb)
    assert p.success, p.message
    x, _ = p.sample(np.linspace(0.0, 10.0, 40001))
    dense = float(np.max(np.abs(x[:, 2])))
    assert dense <= qb  # the bound is active and holds everywhere, not just at nodes
    assert dense > qb * (1 - 1e-3)
    assert p.qb_peak == pytest.approx(dense, abs=1e-9)  # the exact peak
    assert p.J > plan_shooting(cartpole, 20 * math.pi).J
    problem = pdfbench.Problem(cartpole, 10.0, shift=20 * math.pi, qb_bound=qb)
    v = pdfbench.solve(problem, _Local())
    assert v.success, v.message


def test_input_bound_holds_between_nodes(cartpole):
    ib = (-8.0, 8.0)  # the unbounded optimum needs 9.7 N
    p = plan_shooting(cartpole, 20 * math.pi, input_bounds=ib)
    assert p.success, p.message
    t = np.linspace(0.0, 10.0, 8001)
    x, u = p.sample(t)
    tau = cartpole.physical_input.map(t.size)(x.T, u[None]).full().ravel()
    assert ib[0] <= tau.min() and tau.max() <= ib[1]
    assert tau.max() > 7.9


def test_infeasible_input_bound_is_a_failed_plan(cartpole):
    p = plan_shooting(cartpole, 20 * math.pi, input_bounds=(-2.0, 2.0))
    assert not p.success and p.trajectory is None and math.isnan(p.J)
    assert p.status in ("Infeasible_Problem_Detected", "Restoration_Failed")
    assert "\n" not in p.message and "-2 <= f <= 2 N" in p.message


def test_iteration_limit_is_a_failed_plan(cartpole):
    p = plan_shooting(cartpole, 20 * math.pi, max_iter=1)
    assert not p.success and p.status == "Maximum_Iterations_Exceeded"
    assert p.iterations == 1 and "\n" not in p.message


@pytest.mark.parametrize(
    "kwargs",
    [
        {"shift": math.nan},
        {"T": -1.0},
        {"N": 0},
        {"N": 2.0},
        {"degree": -1},
        {"nodes": 1},
        {"tol": 0.0},
        {"max_iter": 0},
        {"verbose": "yes"},
        {"qb_bound": -0.1},
        {"input_bounds": (1.0, 2.0)},
        {"input_bounds": (2.0, -2.0)},
        {"input_bounds": 3.0},
    ],
)
def test_bad_input_raises(cartpole, kwargs):
    args = {"shift": 1.0, **kwargs}
    with pytest.raises(InputError):
        plan_shooting(cartpole, **args)


def test_bad_model_raises():
    with pytest.raises(InputError):
        plan_shooting("cartpole", 1.0)


def test_tables_are_exact():
    tb = shooting_tables(7, 16)
    # Discrete orthogonality of the nodes: V^T W V = diag(1 / (2 j + 1)).
    np.testing.assert_allclose(tb.V.T @ np.diag(tb.w) @ tb.V, np.diag(tb.gram), atol=1e-14)
    # int_0^1 P_j = delta_j0 and int_0^1 (1 - s) P_j(s) ds, by the quadrature itself.
    np.testing.assert_allclose(tb.e1, np.eye(8)[0], atol=1e-15)
    np.testing.assert_allclose(tb.e2, (tb.w * (1 - tb.tau)) @ tb.V, atol=1e-15)
    # The node integration matrix integrates polynomials of degree < nodes exactly.
    f = tb.tau**5
    np.testing.assert_allclose(tb.Q1 @ f, tb.tau**6 / 6, atol=1e-15)
    np.testing.assert_allclose(tb.Q2 @ f, tb.tau**7 / 42, atol=1e-15)


@pytest.mark.parametrize(
    "obj",
    ["plan_shooting", "shooting_tables", "ShootingTrajectory.sample", "ShootingTrajectory.base"],
)
def test_numpydoc_complete(obj):
    res = validate(f"pdfbench.planning.shooting.{obj}")
    codes = {"GL08", "SS01", "PR01", "PR02", "RT01"}
    assert [e for e in res["errors"] if e[0] in codes] == []
