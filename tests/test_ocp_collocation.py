"""The default OCP (Gauss-Legendre collocation): accuracy against the continuous optimum,
convergence order, one solver per sweep, bounds on the physical input."""

import math

import numpy as np
import pytest

import pdfbench
from pdfbench import models, plan_beta, plan_ocp
from pdfbench.cache import _CACHE
from pdfbench.planning import ocp as ocp_mod
from pdfbench.planning import refinement_study
from pdfbench.planning.ocp import a_posteriori_error, collocation_tables, plan_ocp_sweep

PI = math.pi


@pytest.mark.parametrize("system", ["cartpole", "ballbot", "inverted_cartpole", "upright_ballbot"])
@pytest.mark.parametrize("k", [2, 20])
def test_default_plan_reaches_the_continuous_optimum(system, k, continuous_optimum):
    """Issue 12 target 3: J within 1e-9 of the optimum, so J_ocp <= J_beta for the plan."""
    model = models.make(system)
    plan = plan_ocp(model, k * PI)
    assert plan.success, plan.message
    J_star, ok = continuous_optimum(model, k * PI)  # converged_cost: Richardson of shooting
    assert ok
    assert abs(plan.J / J_star - 1) < 1e-9
    assert plan.J <= plan_beta(model, k * PI).J
    assert "collocation" in plan.discretisation and plan.n_grid == 8
    # the adjoint-weighted estimate of J's error agrees that it is below 1e-9
    assert abs(a_posteriori_error(plan)) < 1e-9


@pytest.mark.parametrize("system", ["cartpole", "upright_ballbot"])
def test_plan_never_costs_more_than_beta_at_any_table_shift(system):
    model = models.make(system)
    for k in range(2, 21, 2):
        plan = plan_ocp(model, k * PI)
        assert plan.success and plan.J <= plan_beta(model, k * PI).J, k


def test_collocation_tables_are_exact():
    for d in (3, 5, 7):
        tb = collocation_tables(d)
        assert tb.weights.sum() == pytest.approx(1.0, abs=1e-15)
        # the state basis differentiates sigma^m exactly, m <= d
        pts = np.r_[0.0, tb.tau]
        for m in range(d + 1):
            assert np.allclose(tb.Dx @ pts**m, m * tb.tau ** max(m - 1, 0) * (m > 0), atol=1e-12)
        assert np.allclose(tb.end @ pts**d, 1.0, atol=1e-13)


def test_collocation_converges_at_high_order(cartpole, continuous_optimum):
    """J's error falls by more than 2^6 per halving of h at degree 5 (asymptotically 2^10:
    order 2d; shooting's first-order hold gives 2^4)."""
    J_star, _ = continuous_optimum(cartpole, 20 * PI)
    df = refinement_study(cartpole, 20 * PI, grids=(4, 8, 16), method="collocation", degree=5)
    err = (df["J"] / J_star - 1).abs().to_numpy()
    assert df["success"].iloc[1:].all()
    assert err[0] / err[1] > 2**6
    assert err[2] < 1e-10
    # the a-posteriori estimate tracks the error where it is above the check's floor
    est = df["est_rel_err"].abs().to_numpy()
    assert est[0] == pytest.approx(err[0], rel=0.3)


def test_sample_is_the_collocation_polynomial(cartpole):
    plan = plan_ocp(cartpole, 6 * PI)
    tr = plan.trajectory
    N, d = tr.uc.shape
    h = plan.T / N
    tb = collocation_tables(d)
    tc = (np.arange(N)[:, None] + tb.tau[None, :]).ravel() * h
    x, u = plan.sample(tc)
    assert np.allclose(u, tr.uc.ravel(), atol=1e-12)
    assert np.allclose(x, tr.xc.reshape(-1, 4), atol=1e-10)
    xm, _ = plan.sample(np.linspace(0, plan.T, N + 1))
    assert np.allclose(xm, tr.xs, atol=1e-9)
    tt = np.linspace(0, plan.T, 4001)
    _, u = plan.sample(tt)
    assert 0.5 * np.trapezoid(u**2, tt) == pytest.approx(plan.J, rel=1e-5)


def test_sweep_reuses_one_solver(cartpole):
    shifts = np.linspace(0.0, 20 * PI, 11)
    plan_ocp(cartpole, 1.0)  # the solver and the checker are built (and cached) here
    built = len(_CACHE[cartpole])
    solver = ocp_mod._colloc_solver(cartpole, 8, 7, 1e-10, 1000, False)
    for warm in (False, True):
        plans = plan_ocp_sweep(cartpole, shifts, warm_start=warm)
        assert all(p.success for p in plans) and len(_CACHE[cartpole]) == built
        single = [plan_ocp(cartpole, s) for s in shifts]
        for a, b in zip(plans, single, strict=True):
            assert a.J == pytest.approx(b.J, rel=1e-9, abs=1e-15)
    assert "previous solution" in plans[1].message
    # T is a parameter of the same solver too
    assert plan_ocp(cartpole, 4 * PI, T=7.0).success and len(_CACHE[cartpole]) == built
    assert ocp_mod._colloc_solver(cartpole, 8, 7, 1e-10, 1000, False) is solver
    with pytest.raises(ValueError, match="collocation"):
        plan_ocp_sweep(cartpole, shifts, method="shooting")


def test_active_qb_bound_is_solved_by_shooting(cartpole):
    bound = 0.9 * plan_beta(cartpole, 8 * PI).qb_peak
    plan = plan_ocp(cartpole, 8 * PI, qb_bound=bound)
    assert plan.success and "multiple shooting" in plan.message
    assert np.max(np.abs(plan.trajectory.xs[:, 2])) <= bound * (1 + 1e-8)


def _tau(plan, n=4001):
    return plan.physical_input(np.linspace(0, plan.T, n))


@pytest.mark.parametrize("system", ["cartpole", "upright_ballbot"])
def test_active_input_bound(system):
    model = models.make(system)
    free = plan_ocp(model, 8 * PI)
    peak = np.max(np.abs(_tau(free)))
    lo, hi = -0.8 * peak, 0.7 * peak
    plan = plan_ocp(model, 8 * PI, input_bounds=(lo, hi))
    assert plan.success, plan.message
    assert plan.J > free.J  # the bound costs something: it is active
    # the bound holds between the nodes too (moved inward where the hold bulged past it),
    # and it is active: the planned input comes within 1 % of it
    tau = _tau(plan, 20001)
    assert tau.max() <= hi * (1 + 1e-9) and tau.min() >= lo * (1 + 1e-9)
    assert tau.max() >= hi * (1 - 1e-2) or tau.min() <= lo * (1 - 1e-2)
    # a loose bound changes nothing
    loose = plan_ocp(model, 8 * PI, input_bounds=(-10 * peak, 10 * peak))
    assert loose.success and loose.J == pytest.approx(
        plan_ocp(model, 8 * PI, method="shooting").J, rel=1e-8
    )


def test_infeasible_input_bound_is_a_result(cartpole):
    plan = plan_ocp(cartpole, 8 * PI, input_bounds=(-0.001, 0.001))
    assert not plan.success
    assert plan.status in ("Infeasible_Problem_Detected", "Restoration_Failed")
    assert "input bound -0.001 <= f <= 0.001 N" in plan.message


def test_one_sided_input_bound(cartpole):
    free = plan_ocp(cartpole, 4 * PI)
    hi = 0.8 * np.max(_tau(free))
    plan = plan_ocp(cartpole, 4 * PI, input_bounds=(-math.inf, hi))
    assert plan.success and plan.J > free.J


@pytest.mark.parametrize(
    "bounds, word",
    [
        ((1.0, -1.0), "lo < hi"),
        ((0.0, 0.0), "lo < hi"),
        ((1.0, 2.0), "contain 0"),
        ((-1.0, 2.0, 3.0), "pair"),
        ("ab", "pair"),
        (5.0, "pair"),
        ((math.nan, 1.0), "NaN"),
        (("a", 1.0), "real number"),
    ],
)
def test_bad_input_bounds(cartpole, bounds, word):
    with pytest.raises(ValueError, match=word):
        plan_ocp(cartpole, 1.0, input_bounds=bounds)


def test_input_bounds_need_shooting(cartpole):
    with pytest.raises(ValueError, match="shooting"):
        plan_ocp(cartpole, 1.0, input_bounds=(-1, 1), method="collocation")


@pytest.mark.parametrize(
    "kw, word",
    [({"method": "spectral"}, "method"), ({"degree": 0}, "degree"), ({"refine": 9}, "refine")],
)
def test_bad_collocation_options(cartpole, kw, word):
    with pytest.raises(ValueError, match=word):
        plan_ocp(cartpole, 1.0, **kw)


def test_the_estimate_refuses_an_unknown_integrator(cartpole):
    with pytest.raises(ValueError, match="check"):
        a_posteriori_error(plan_ocp(cartpole, 1.0), "dopri")


def test_a_previous_plan_warm_starts_the_solver(cartpole):
    cold = plan_ocp(cartpole, 6 * math.pi)
    warm = plan_ocp(cartpole, 6.1 * math.pi, guess=cold)
    ref = plan_ocp(cartpole, 6.1 * math.pi)
    assert warm.success and "previous solution" in warm.message
    assert warm.J == pytest.approx(ref.J, rel=1e-12)
    shooting = plan_ocp(cartpole, 6 * math.pi, method="shooting")  # not a collocation plan
    assert "previous solution" not in plan_ocp(cartpole, 6.1 * math.pi, guess=shooting).message
    with pytest.raises(TypeError, match="guess must be a name or a Plan, got int"):
        plan_ocp(cartpole, 6 * math.pi, guess=3)


def test_collocation_refuses_input_bounds_in_one_line(cartpole):
    problem = pdfbench.Problem(cartpole, 10.0, shift=PI, input_bounds=(-0.3, 0.3))
    plan = pdfbench.solve(problem, pdfbench.Collocation())
    assert not plan.success and plan.status == "unsupported"
    assert "takes no input_bounds" in plan.message and "\n" not in plan.message


def test_an_input_bound_free_on_both_sides_is_no_bound(cartpole):
    plan = plan_ocp(cartpole, 1.0, input_bounds=(-math.inf, math.inf))
    assert plan.success and plan.J == pytest.approx(plan_ocp(cartpole, 1.0, method="shooting").J)


def test_the_shooting_hand_over_is_refined_too(cartpole):
    # |q_b| reaches its working limit in this fast motion: collocation hands the problem to
    # multiple shooting, whose N = 100 plan misses the tight check; the retry doubles the
    # shooting grid (it used to re-solve the same N = 100 problem every time)
    plan = plan_ocp(cartpole, PI, 1.0, check_tol=1e-7)
    assert plan.success, plan.message
    assert "multiple shooting" in plan.discretisation and plan.n_grid == 200


def test_a_failed_solve_keeps_its_last_iterate(cartpole):
    plan = plan_ocp(cartpole, PI, 2.0, max_iter=1)
    assert not plan.success and plan.status == "Maximum_Iterations_Exceeded"
    assert plan.trajectory is not None and math.isfinite(plan.J)


def test_the_estimate_refuses_a_non_plan():
    with pytest.raises(TypeError, match="Plan"):
        a_posteriori_error("x")
