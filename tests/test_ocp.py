import math

import casadi as ca
import numpy as np
import pytest

from pdfbench import models, plan_beta, plan_ocp
from pdfbench.paper import TABLE_I, TABLE_II
from pdfbench.planning import refinement_study

PI = math.pi


@pytest.mark.parametrize("k", sorted(TABLE_I))
def test_table_I_ocp_column(cartpole, k):
    plan = plan_ocp(cartpole, k * PI)
    assert plan.success, plan.message
    assert plan.J == pytest.approx(TABLE_I[k][0], rel=2e-4)
    assert plan.q_max is None and plan.planner == "ocp" and plan.n_grid == 8
    assert "collocation" in plan.discretisation


def _optimum(continuous_optimum, model, shift):
    """Continuous optimum: Richardson extrapolation of shooting at N = 200, 400 (O(h^4)),
    i.e. ``converged_cost``, shared through the session's ``continuous_optimum`` fixture."""
    J, ok = continuous_optimum(model, shift)
    assert ok  # both shooting solves succeeded
    return J


@pytest.mark.parametrize(
    "system,kw,table",
    [("cartpole", {}, TABLE_I), ("ballbot", {}, TABLE_II), ("ballbot", {"kc": 5 / 3}, TABLE_II)],
)
def test_optimum_never_costs_more_than_beta(system, kw, table, continuous_optimum):
    model = models.make(system, **kw)
    for k in sorted(table):
        assert _optimum(continuous_optimum, model, k * PI) <= plan_beta(model, k * PI).J


def test_refinement_converges_at_fourth_order(cartpole):
    df = refinement_study(cartpole, 20 * PI, grids=(25, 50, 100, 200), method="shooting")
    assert df["success"].all()
    assert df["order"].iloc[-1] == pytest.approx(4.0, abs=0.1)
    # default grid (N = 100) within 1e-6 of the continuous optimum
    assert abs(df.set_index("N").loc[100, "rel_err"]) < 1e-6
    assert np.all(np.diff(df["J"]) < 0)  # monotone from above


def test_guesses_reach_the_same_optimum(ballbot):
    Js = [plan_ocp(ballbot, 10 * PI, guess=g) for g in ("beta", "linear", "zero")]
    assert all(p.success for p in Js)
    assert Js[1].J == pytest.approx(Js[0].J, rel=1e-9)
    assert Js[2].J == pytest.approx(Js[0].J, rel=1e-9)
    assert "guess: beta" in Js[0].message and "guess: zero" in Js[2].message


def test_bound_is_respected(cartpole):
    bp = plan_beta(cartpole, 8 * PI)
    bound = 0.9 * bp.qb_peak
    plan = plan_ocp(cartpole, 8 * PI, qb_bound=bound)
    assert plan.success, plan.message
    assert np.max(np.abs(plan.trajectory.xs[:, 2])) <= bound * (1 + 1e-8)


def test_infeasible_is_a_result(cartpole):
    plan = plan_ocp(cartpole, 20 * PI, qb_bound=0.1)
    assert not plan.success and "Infeasible" in plan.status
    assert "cannot be reached" in plan.message and "0.1 rad" in plan.message


def test_iteration_limit_is_a_result(cartpole):
    plan = plan_ocp(cartpole, 20 * PI, guess="zero", max_iter=1)
    assert not plan.success and plan.status == "Maximum_Iterations_Exceeded"
    assert "iteration limit" in plan.message


def test_nan_in_model_is_a_result():
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    M = ca.blockcat([[1.0, 0.1], [0.1, 1.0]])
    h = ca.vertcat(ca.sqrt(q[1] - 1.0), 0.0)  # NaN for q_b < 1: at the start already
    model = models.build_model(
        "bad", {}, {}, ("a", "b"), ("m", "rad"), "tau", "N m", q, dq, M, h, (0.0, 1.0)
    )
    plan = plan_ocp(model, 1.0, guess="zero")
    assert not plan.success and plan.status == "Invalid_Number_Detected"
    assert "NaN or inf" in plan.message and math.isnan(plan.residual_norm)


@pytest.mark.parametrize(
    "kw, word",
    [
        ({"N": 1}, "N"),
        ({"substeps": 0}, "substeps"),
        ({"guess": "beta2"}, "guess"),
        ({"tol": -1.0}, "tol"),
    ],
)
def test_bad_options(cartpole, kw, word):
    with pytest.raises(ValueError, match=word):
        plan_ocp(cartpole, 1.0, **kw)


def test_unknown_option(cartpole):
    with pytest.raises(TypeError):
        plan_ocp(cartpole, 1.0, n_intervals=10)


def test_quiet_by_default(cartpole, capfd):
    plan_ocp(cartpole, 2 * PI, N=30)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_coarse_grid_is_refined_until_the_check_passes(ballbot):
    # 196.7 rad in 1.667 s: N = 100 converges, but its states miss the verifier's
    # segment-wise replay of the full model; doubling the grid twice passes it
    coarse = plan_ocp(ballbot, 196.694, 1.667, refine=0, method="shooting")
    assert not coarse.success and coarse.status == "check failed"
    assert "segment-wise simulation of the full model misses" in coarse.message
    fine = plan_ocp(ballbot, 196.694, 1.667, method="shooting")
    assert fine.success and fine.n_grid == 400 and "refined to N = 400" in fine.message
    assert fine.residual_norm <= 1e-6 * 196.694
    with pytest.raises(ValueError, match="refine"):
        plan_ocp(ballbot, 1.0, refine=-1)
