"""The planning core: Problem, the Method protocol, solve(), the one verifier, one Plan."""

import dataclasses
import math
import pickle

import casadi as ca
import numpy as np
import pytest

import pdfbench
from pdfbench import (
    Collocation,
    HermiteSimpson,
    Problem,
    ShapeBasis,
    models,
    solve,
)
from pdfbench.control import fat_controller, simulate
from pdfbench.validation import InputError, InputTypeError

SYSTEMS = ["cartpole", "ballbot", "hoop_pendulum", "segway", "inverted_cartpole", "upright_ballbot"]


def _sampled_cost(plan, n=20001):
    t = np.linspace(0.0, plan.T, n)
    _, u = plan.sample(t)
    return 0.5 * float(np.trapezoid(u**2, t))


@pytest.fixture(scope="module")
def cp():
    return models.cartpole()


@pytest.fixture(scope="module")
def sine_cubed():
    # A shape in no pdfbench module: sin(pi s)^2 vanishes with its slope at both ends, and
    # sin(2 pi s) makes it odd about s = 1/2, so the fiber ends at rest (condition 19).
    return ShapeBasis(lambda s: ca.sin(np.pi * s) ** 2 * ca.sin(2 * np.pi * s), "sine3")


@pytest.mark.parametrize("name", ["cartpole", "ballbot"])
@pytest.mark.parametrize("shift", [2 * np.pi, 20 * np.pi])
def test_a_new_shape_plans_verified_with_a_correct_cost_above_the_optimum(name, shift, sine_cubed):
    m = models.make(name)
    plan = solve(Problem(m, 10.0, shift=shift), sine_cubed)
    assert plan.success, plan.message
    assert plan.planner == "sine3" and np.all(plan.xf == (shift, 0, 0, 0))
    assert plan.J == pytest.approx(_sampled_cost(plan), rel=1e-6)
    opt = solve(Problem(m, 10.0, shift=shift), Collocation())
    assert opt.success and plan.J >= opt.J


def test_the_beta_shape_on_the_core_equals_plan_beta(cp):
    beta = ShapeBasis(lambda s: 25 * 5**0.5 * s**2 * (s - 1) ** 2 * (2 * s - 1), "beta-shape")
    for shift in (1.0, 20 * np.pi):
        core = solve(Problem(cp, 10.0, shift=shift), beta)
        ref = pdfbench.plan_beta(cp, shift, 10.0)
        assert core.success and ref.success
        assert core.q_max == pytest.approx(ref.q_max, rel=1e-10)
        assert core.J == pytest.approx(ref.J, rel=1e-10)


@pytest.mark.parametrize("name", SYSTEMS)
def test_transfer_and_rest_to_rest_agree_on_every_system(name):
    m = models.make(name)
    s = 4 * np.pi
    a = solve(Problem(m, 10.0, shift=s), Collocation())
    b = solve(Problem(m, 10.0, x0=np.zeros(4), xf=(s, 0, 0, 0), cost="effort"), HermiteSimpson())
    assert a.success, a.message
    assert b.success, b.message
    assert abs(b.J / a.J - 1) <= 1e-6


@pytest.mark.parametrize("name", ["inverted_cartpole", "upright_ballbot"])
@pytest.mark.parametrize("T", [2.0, 10.0])
def test_transfer_is_verified_on_the_open_loop_unstable_systems(name, T):
    m = models.make(name)
    plan = solve(Problem(m, T, x0=np.zeros(4), xf=(1.0, 0, 0, 0)), HermiteSimpson())
    assert plan.success, plan.message
    assert plan.residual_norm <= 1e-6 * 1.0


def test_simulate_tracks_a_transfer_plan_to_its_own_final_state(cp):
    plan = pdfbench.plan_transfer(cp, (0.2, 0, 0, 0), (0.7, 0, 0, 0), 3.0)
    assert plan.success and plan.xf[0] == 0.7 and plan.x0[0] == 0.2
    ctrl = fat_controller(cp, K=(5, 5, 5, 5))
    res = simulate(cp, ctrl, (0.2, 0, 0, 0), 10.0, reference=plan)
    assert res.success
    assert np.max(np.abs(res.x[-1] - plan.xf)) <= 1e-3


@pytest.mark.fast
@pytest.mark.parametrize(("shift", "q_max"), [(0.5, 1.3915), (1.0, 1.4423), (-1.5, -1.4729)])
def test_plan_beta_finds_the_root_on_the_other_side(cp, shift, q_max):
    # The printed cart-pole with T = 0.6669566 s: q_f(T; q_max) is not monotone, and these
    # shifts were refused ("largest shift reachable ... 0.381772 m").
    plan = pdfbench.plan_beta(cp, shift, 0.6669566)
    assert plan.success, plan.message
    assert plan.q_max == pytest.approx(q_max, abs=1e-4)
    assert abs(plan.q_max) <= pdfbench.planning.working_limit(cp, None)[0]


def test_a_plugin_that_ignores_qb_bound_fails(cp):
    def careless(model, shift, T, *, qb_bound=None, verbose=False):
        return pdfbench.plan_beta(model, shift, T)  # qb_bound ignored

    pdfbench.register_planner("careless-core", careless, replace=True)
    free = pdfbench.run_planner("careless-core", cp, 3.0, 6.0)
    assert free.success and free.qb_peak > 0.02
    bounded = pdfbench.run_planner("careless-core", cp, 3.0, 6.0, qb_bound=0.02)
    assert not bounded.success and "qb_bound" in bounded.message


def test_bounds_hold_between_the_nodes(cp):
    plan = solve(Problem(cp, 10.0, shift=20 * np.pi, qb_bound=0.4), Collocation())
    assert plan.success, plan.message
    t = np.linspace(0.0, plan.T, 50001)
    x, _ = plan.sample(t)
    assert np.max(np.abs(x[:, 2])) <= 0.4 * (1 + 1e-9)


@pytest.mark.parametrize("planner", ["beta", "ocp", "transfer"])
def test_plans_pickle(cp, planner):
    if planner == "transfer":
        plan = pdfbench.plan_transfer(cp, (0.1, 0, 0, 0), (0.6, 0, 0, 0), 3.0)
    else:
        plan = pdfbench.run_planner(planner, cp, 1.0, 3.0)
    back = pickle.loads(pickle.dumps(plan))
    assert back.success == plan.success and back.J == plan.J
    assert np.array_equal(back.xf, plan.xf) and dict(back.params) == dict(plan.params)
    t = np.linspace(0, 3.0, 7)
    assert np.allclose(back.sample(t)[0], plan.sample(t)[0], rtol=0, atol=1e-14)


@pytest.mark.fast
def test_problem_validates_once(cp):
    with pytest.raises(InputError, match="not both"):
        Problem(cp, 1.0, shift=1.0, xf=(1, 0, 0, 0))
    with pytest.raises(InputError, match="give shift"):
        Problem(cp, 1.0)
    with pytest.raises(InputTypeError, match="pair"):
        Problem(cp, 1.0, shift=1.0, input_bounds={-1, 1})
    with pytest.raises(InputTypeError, match="pair"):
        Problem(cp, 1.0, shift=1.0, input_bounds={"lo": -1, "hi": 1})
    with pytest.raises(InputError, match="cost"):
        Problem(cp, 1.0, shift=1.0, cost="time")
    with pytest.raises(InputError, match="qb_bound"):
        Problem(cp, 1.0, x0=(0, 0, 0.5, 0), xf=(1, 0, 0, 0), qb_bound=0.1)
    with pytest.raises(InputError, match="T"):
        Problem(cp, -1.0, shift=1.0)
    p = Problem(cp, 2.0, shift=1.0)
    assert p.rest_to_rest and p.shift == 1.0 and pickle.loads(pickle.dumps(p)).shift == 1.0
    with pytest.raises(AttributeError):
        p.T = 3.0


@pytest.mark.fast
def test_unsupported_problems_are_refused_in_one_line(cp, sine_cubed):
    plan = solve(Problem(cp, 2.0, x0=(0.1, 0, 0, 0), xf=(1, 0, 0, 0)), sine_cubed)
    assert not plan.success and plan.status == "unsupported"
    assert "rest-to-rest" in plan.message and "\n" not in plan.message
    plan = solve(Problem(cp, 2.0, shift=1.0, cost="input"), Collocation())
    assert plan.status == "unsupported"


class _Raises:
    name = "raises"

    def supports(self, problem):
        return None

    def solve(self, problem):
        raise RuntimeError("boom\nsecond line")


class _Liar:
    """Claims the Beta plan's cost but moves along a straight line."""

    name = "liar"

    def supports(self, problem):
        return None

    def solve(self, problem):
        beta = pdfbench.plan_beta(problem.model, problem.shift, problem.T)

        class Line:
            model = problem.model

            def sample(self, t):
                t = np.asarray(t, dtype=float)
                x = np.zeros((t.size, 4))
                x[:, 0] = problem.shift * t / problem.T
                return x, np.zeros(t.size)

        return pdfbench.planning.candidate(problem, "liar", Line(), beta.J)


@pytest.mark.fast
def test_a_method_that_raises_or_lies_gives_a_failed_plan(cp):
    plan = solve(Problem(cp, 2.0, shift=1.0), _Raises())
    assert not plan.success and plan.message == "raises raised RuntimeError: boom"
    plan = solve(Problem(cp, 2.0, shift=1.0), _Liar())
    assert not plan.success and plan.status == "check failed"
    with pytest.raises(InputTypeError):
        solve(Problem(cp, 2.0, shift=1.0), object())


@pytest.mark.fast
def test_shape_basis_refuses_a_shape_that_does_not_rest():
    with pytest.raises(InputError, match="vanish"):
        ShapeBasis(lambda s: s * (1 - s))
    with pytest.raises(InputError, match="zero"):
        ShapeBasis(lambda s: 0 * s)


@pytest.mark.fast
@pytest.mark.parametrize("k", [1, 2])
def test_a_shape_even_about_the_middle_fails_condition_19_at_once(cp, k):
    # sin(pi s)^2 is even about s = 1/2: its root reaches the shift with the fiber moving
    # (by 3.77 m/s here, measured), which no finer quadrature mends; so no refinement runs.
    odd = lambda s: ca.sin(np.pi * s) ** 2 * (1 - 2 * s)  # noqa: E731
    hump = [lambda s: ca.sin(np.pi * s) ** 2]
    if k == 2:  # an odd shape beside it: the effort's minimum still uses the even one
        hump.insert(0, odd)
    plan = solve(Problem(cp, 10.0, shift=6 * np.pi), ShapeBasis(hump, "hump"))
    assert not plan.success and plan.status == "symmetry (19) fails"
    assert "condition (19)" in plan.message and "refined" not in plan.message
    v = float(plan.message.split("moving at ")[1].split()[0])
    assert v > 1e-6 * 6 * np.pi
    # the odd shape alone rests, and the same test passes it
    assert solve(Problem(cp, 10.0, shift=6 * np.pi), ShapeBasis(odd, "odd")).success


@pytest.mark.fast
def test_the_verifier_catches_a_wrong_final_state(cp):
    plan = pdfbench.plan_beta(cp, 1.0, 3.0)
    wrong = pdfbench.verify(Problem(cp, 3.0, shift=1.1), plan)
    assert not wrong.success and "claims xf" in wrong.message  # its record says shift 1.0
    # a plan relabelled to the problem's shift still ends where its motion does
    relabelled = dataclasses.replace(plan, shift=1.1, xf=np.array([1.1, 0.0, 0.0, 0.0]))
    wrong = pdfbench.verify(Problem(cp, 3.0, shift=1.1), relabelled)
    assert not wrong.success and "x0 to xf" in wrong.message
    assert math.isfinite(pdfbench.verify(Problem(cp, 3.0, shift=1.0), plan).residual_norm)
