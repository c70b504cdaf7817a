"""Physical meaning of the models' forces, simulation verdicts, root finding and checks."""

import math

import numpy as np
import pytest

from pdfbench import models
from tests.helpers import ballbot_twin, cartpole_twin

RNG = np.random.default_rng(2026)


def _hoop_pendulum_lagrange(q, dq, M=1.0, R=0.3, mp=0.5, l=0.2, g=9.81):
    """M(q), h(q, q') of the hoop-pendulum's Lagrange equations, derived by hand."""
    Mm = np.diag([M * R**2, 4 / 3 * mp * l**2])
    h = np.array([0.0, mp * g * l * math.sin(q[1])])
    return Mm, h


def _segway_lagrange(q, dq, mw=1.0, R=0.1, mb=10.0, l=0.3, g=9.81):
    """M(q), h(q, q') of the segway's Lagrange equations, derived by hand."""
    c, s = math.cos(q[1]), math.sin(q[1])
    Mm = np.array(
        [[(mw + mb) * R**2 + 0.5 * mw * R**2, mb * R * l * c], [mb * R * l * c, 4 / 3 * mb * l**2]]
    )
    h = np.array([-mb * R * l * s * dq[1] ** 2, -mb * g * l * s])
    return Mm, h


def _twin_forward(twin):
    """q'' of the Lagrangian twin: a casadi model or a hand-derived (M, h) in numpy."""
    if isinstance(twin, models.PDFModel):
        return lambda q, dq, tau, d: twin.forward(q, dq, tau, d).full().ravel()

    fn, B = twin

    def fwd(q, dq, tau, d):
        Mm, h = fn(q, dq)
        return np.linalg.solve(Mm, np.asarray(B) * tau + np.asarray(d) - h)

    return fwd


TWINS = {
    "cartpole": lambda: cartpole_twin(),
    "ballbot": lambda: ballbot_twin(),
    "hoop_pendulum": lambda: (_hoop_pendulum_lagrange, (-1.0, 1.0)),
    "segway": lambda: (_segway_lagrange, (-1.0, 1.0)),
}


@pytest.mark.parametrize("system", sorted(TWINS))
def test_forward_with_external_force_matches_lagrangian_twin(system):
    """d in forward(q, q', tau, d) is the generalised force in the Lagrangian coordinates.

    Before the fix the ballbot added d to its summed row (45) as if it were the hoop
    equation, so a force on theta went missing from it: at q = (0, 0.3), q' = 0, tau = 0,
    d = (0, 0.035) it gave q'' = (-3.632, -8.684) against the twin's (-3.339, -8.543).
    """
    m = models.make(system)
    twin = _twin_forward(TWINS[system]())
    for d in ((0.0, 0.035), (0.035, 0.0), (-0.2, 0.7)):
        for _ in range(6):
            q, dq = RNG.uniform(-1.0, 1.0, 2), RNG.uniform(-1.0, 1.0, 2)
            tau = RNG.uniform(-1.0, 1.0)
            got = m.forward(q, dq, tau, d).full().ravel()
            assert np.allclose(got, twin(q, dq, tau, d), rtol=1e-11, atol=1e-12), (q, dq, d)


def test_ballbot_force_map_is_documented():
    m = models.ballbot()
    assert m.B == (0.0, 1.0)  # the printed eq. (45)-(46): torque cancels in the sum
    assert m.B_orig == (-1.0, 1.0) and m.E == ((1.0, 1.0), (0.0, 1.0))
    # a force on (phi, theta) equal to the input map is the input itself
    q, dq = [0.2, -0.4], [0.3, 0.1]
    assert np.allclose(
        m.forward(q, dq, 0.3, [-0.5, 0.5]).full(), m.forward(q, dq, 0.8, [0, 0]).full()
    )


def test_bad_row_combination():
    import casadi as ca

    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    args = ("toy", {}, {}, ("a", "b"), ("m", "rad"), "tau", "N m", q, dq, ca.DM.eye(2))
    with pytest.raises(ValueError, match="row combination E"):
        models.build_model(*args, ca.vertcat(0, ca.sin(q[1])), (0.0, 1.0), E=((1, 1), (1, 1)))


def test_simulate_friction_and_disturbance_are_lagrangian_forces():
    """The plant of simulate is the Lagrangian twin under B_orig (tau + disturbance) - b q'."""
    from scipy.integrate import solve_ivp

    from pdfbench import plan_beta
    from pdfbench.control import simulate

    bb = models.ballbot()
    plan = plan_beta(bb, 2 * math.pi, 4.0)
    fr, dist = np.array([0.05, 0.08]), 0.1
    r = simulate(bb, None, (0,) * 4, 5.0, reference=plan, friction=fr, disturbance=dist)
    grid = np.linspace(0.0, plan.T, 4001)  # the feedforward simulate interpolates
    taus = plan.physical_input(grid)
    twin = ballbot_twin()

    def rhs(t, x):
        tau = np.interp(t, grid, taus) if t <= plan.T else 0.0
        q, dq = x[[0, 2]], x[[1, 3]]
        ddq = twin.forward(q, dq, tau + dist, -fr * dq).full().ravel()
        return [dq[0], ddq[0], dq[1], ddq[1]]

    sol = solve_ivp(rhs, (0, 5.0), np.zeros(4), method="DOP853", rtol=1e-10, atol=1e-12)
    assert r.t[-1] == 5.0  # integrated to the end (open loop with friction need not converge)
    assert np.allclose(r.final_state, sol.y[:, -1], atol=1e-6)


@pytest.fixture(scope="module")
def ballbot_runs():
    from pdfbench.control import fat_controller, simulate

    bb = models.ballbot()
    x0, K = (2 * math.pi, 0, 0, 0), (1, 25, 5, 5)
    runs = {N: simulate(bb, fat_controller(bb, K, N=N), x0, 10.0) for N in (1, 2, 3)}
    runs["pinv"] = simulate(bb, fat_controller(bb, K, gstar="pinv", t_scale=10.0), x0, 10.0)
    runs["fig10"] = simulate(bb, fat_controller(bb, K, t_scale=10.0), x0, 10.0)
    return runs


def test_diverging_and_stalled_loops_are_not_successes(ballbot_runs):
    """t^i basis, N = 1..3 (ends 53-77 rad off) and the pseudo-inverse design (6.28, q_f is
    not controlled) integrate to t_end but do not converge."""
    for key in (1, 2, 3, "pinv"):
        r = ballbot_runs[key]
        assert r.t[-1] == 10.0 and r.final_norm > 6.0, key
        assert not r.success and not r.converged, key
        assert "did not converge" in r.message and "misses its target by" in r.message
        assert list(r.tol) == [0.01] * 4  # an absolute tolerance per state
    r = ballbot_runs["fig10"]  # Fig. 10 ends at 7.3e-3
    assert r.success and r.converged and bool(np.all(np.abs(r.final_error) <= r.tol))
    assert r.summary()["converged"] and r.summary()["tol"] == list(r.tol)


def test_tolerance_is_applied_as_documented(cartpole):
    from pdfbench.control import fat_controller, simulate

    c = fat_controller(cartpole, (5, 5, 5, 5), t_scale=15.0)
    r = simulate(cartpole, c, (2, 0, 0, 0), 15.0)  # Fig. 6, ends at 2.5e-6
    assert r.success and list(r.tol) == [0.01] * 4  # 0.01 per state, in the states' units
    tight = simulate(cartpole, c, (2, 0, 0, 0), 15.0, tol=1e-7)
    assert list(tight.tol) == [1e-7] * 4 and not tight.success and not tight.converged
    per_state = (1e-3, 2e-3, 3e-3, 4e-3)
    assert tuple(simulate(cartpole, c, (2, 0, 0, 0), 15.0, tol=per_state).tol) == per_state
    for bad in (-1.0, (0.0, 0.0), float("nan"), "0.1", (1, 2, 3), True):
        with pytest.raises(ValueError, match="tol"):
            simulate(cartpole, c, (2, 0, 0, 0), 1.0, tol=bad)


# --- Beta planner: the reach it quotes, bracketed roots, honest messages ------------------

import re  # noqa: E402

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from pdfbench import plan_beta, plan_ocp  # noqa: E402

_REACH = re.compile(r"largest shift reachable with this T is (\S+) ")
_MODELS = {}  # one model per system, so its compiled functions are reused across examples


def _quoted_reach(m, T, qb_bound, sign):
    p = plan_beta(m, sign * 1e12, T, qb_bound=qb_bound)
    assert not p.success and p.status == "no root", p.message
    return float(_REACH.search(p.message).group(1))


@settings(max_examples=40, derandomize=True, deadline=None)
@given(
    system=st.sampled_from(["cartpole", "ballbot"]),
    T=st.floats(0.3, 30.0),
    qb_bound=st.one_of(st.none(), st.floats(0.05, 3.0)),
    sign=st.sampled_from([1.0, -1.0]),
)
def test_quoted_reach_is_what_the_planner_reaches(system, T, qb_bound, sign):
    """Before: 14 of 80 cases quoted a reach the planner refused (a 256-node figure against a
    32-node table), e.g. 253.24 m at T = 6.1527 s where 253.1 m is refused."""
    m = _MODELS.setdefault(system, models.make(system))
    reach = _quoted_reach(m, T, qb_bound, sign)
    assert reach * sign > 0
    below = plan_beta(m, 0.999 * reach, T, qb_bound=qb_bound)
    assert below.success, below.message
    above = plan_beta(m, 1.001 * reach, T, qb_bound=qb_bound)
    assert not above.success and "not reachable" in above.message
    # the quoted figure is rounded towards zero, so it is itself reachable
    assert plan_beta(m, reach, T, qb_bound=qb_bound).status == "converged"


def test_issue_reach_cases(cartpole):
    T = 6.1526796410939895
    p = plan_beta(cartpole, 253.1, T)
    assert not p.success and "reachable with this T is 252.98 m" in p.message  # was 253.24
    assert plan_beta(cartpole, 252.98, T).success
    p = plan_beta(cartpole, 24000.0, 10.0, qb_bound=2.0)
    assert "reachable with this T is 3688.27 m" in p.message  # was 24471.5, 4000 refused
    assert plan_beta(cartpole, 3688.27, 10.0, qb_bound=2.0).success
    assert not plan_beta(cartpole, 4000.0, 10.0, qb_bound=2.0).success


def test_bracketed_root_is_found_for_a_huge_pendulum():
    """l = 1e9: q_f(T; q) brackets every shift, but |r| cannot get below 1e-11 in double
    precision; before, Newton stalled and 'did not converge' (shift 1 and 10 failed)."""
    m = models.cartpole(l=1e9)
    for shift in (0.1, 0.5, 1.0, 2.0, 3.0, math.pi, 10.0):
        p = plan_beta(m, shift)
        assert p.success, (shift, p.message)
        assert abs(p.residual[0]) <= 1e-6 * max(1.0, shift)


_HUGE = {}


@settings(max_examples=25, derandomize=True, deadline=None)
@given(log_l=st.floats(-1.0, 9.0), shift=st.floats(0.05, 5.0))
def test_root_finder_never_misses_a_bracketed_root(log_l, shift):
    m = _HUGE.setdefault(round(log_l, 1), models.cartpole(l=10.0 ** round(log_l, 1)))
    p = plan_beta(m, shift, verify=False)
    assert p.status == "converged" or "not reachable" in p.message, p.message
    if p.status == "converged":
        from pdfbench.planning.beta import residual_function

        qfT = float(residual_function(m, p.n_grid)(p.q_max, p.T)[0])
        assert abs(qfT - shift) <= 1e-9 * max(1.0, shift)  # at the quadrature's rounding


def test_range_and_rounding_are_named_as_such(cartpole):
    """Before: T = 1e308 and mp = 1e308 said 'the model gives no fiber motion'; T = 1e-9
    blamed the symmetry condition (19), which the cart-pole satisfies. T outside
    [1e-6, 1e6] s is now refused as input; inside it, range and rounding are named."""
    for T in (1e308, 1e-9):
        with pytest.raises(ValueError, match="T must be in"):
            plan_beta(cartpole, 1.0, T)
    # A parameter past the double-precision range of the model's products is refused
    # up front, naming it, instead of planning into overflow (issue 22).
    with pytest.raises(ValueError, match="mp.*outside"):
        cartpole.with_params(mp=1e308)
    p = plan_beta(cartpole.with_params(mp=1e12, l=1e-12), 1.0, 10.0)
    assert "no fiber motion" not in p.message
    p = plan_beta(cartpole, math.pi, 1e-6, nodes=256)  # 256, then 1024 nodes: quicker
    assert not p.success and "too fast to represent (rounding)" in p.message, p.message
    assert "(19)" not in p.message
    assert plan_beta(cartpole, math.pi, 1e-5).success  # still representable


# --- the OCP's independent check for any T -------------------------------------------------


def _dop853_final_state(m, us, T):
    """x(T) under the first-order-hold input, by scipy's DOP853 in normalised time with
    tolerances scaled to each state (velocities as d/ds, the base by T^2 max|u|)."""
    from scipy.integrate import solve_ivp

    N = us.size - 1
    nodes = np.linspace(0.0, 1.0, N + 1)
    Sb = T**2 * np.max(np.abs(us))
    scale = np.array([1.0, 1.0 / T, Sb, Sb / T])

    def rhs(s, z):
        return T * m.rhs(z * scale, np.interp(s, nodes, us)).full().ravel() / scale

    z = np.zeros(4)
    for k in range(N):  # one call per interval: the kinks of u restart the integrator
        sol = solve_ivp(rhs, nodes[k : k + 2], z, method="DOP853", rtol=1e-13, atol=1e-15)
        z = sol.y[:, -1]
    return z * scale


@pytest.mark.parametrize("T", [10.0, 1e3, 1e4])
def test_ocp_check_error_is_small_for_any_T(cartpole, T):
    """Before: plan_ocp(cartpole(), 1.0, T=1e3 / 1e4) failed, the CVODES check ending 2.2e-5
    and 5e-3 off (absolute tolerances fixed while the base moves by 1e-7 rad or less)."""
    from pdfbench.planning.check import PiecewiseLinearInput, check_final_state

    p = plan_ocp(cartpole, 1.0, T=T, refine=0, method="shooting")
    assert p.success and p.n_grid == 100, p.message
    us = p.trajectory.us
    xT, _, _ = check_final_state(cartpole, PiecewiseLinearInput(100), us, T, "cvodes", 100)
    ref = _dop853_final_state(cartpole, us, T)
    # the check's own error is far below check_tol = 1e-6: measured 1.9e-9, 1.9e-9, 3.1e-9
    # (before: 1.5e-8, 3.3e-5, 4.7e-3)
    assert np.max(np.abs(xT - ref)) <= 1e-8, (xT, ref)
