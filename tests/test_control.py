import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pdfbench import models, plan_beta
from pdfbench.control import fat_controller, simulate
from pdfbench.studies.control import FIG_CASES
from pdfbench.validation import InputError, InputTypeError
from tests.helpers import run


@pytest.fixture(scope="module")
def figs():
    out = {}
    for n, (system, K, x0, t_end) in FIG_CASES.items():
        m = models.make(system)
        c = fat_controller(m, K, t_scale=t_end)
        out[n] = (m, c, simulate(m, c, x0, t_end))
    return out


def test_fig6_converges(figs):
    _, c, r = figs[6]
    assert r.success and c.stable_linearisation
    assert r.final_norm < 1e-5  # measured 2.5e-6 at t = 15 s
    assert r.dhat_peak < 5.0  # bounded (measured 2.07)
    assert abs(r.x[0, 0] - 2.0) < 1e-12


def test_fig10_converges(figs):
    _, c, r = figs[10]
    assert r.success and c.stable_linearisation
    assert r.final_norm < 1e-2  # measured 7.3e-3 at t = 10 s
    assert r.dhat_peak < 15.0  # measured 9.6


def test_lqr_design_is_optimal_and_pinv_design_is_unstable(cartpole, ballbot):
    """(A2): G* K must be the LQR gain. Checked by a route the code does not take: the
    closed loop's cost matrix from a Lyapunov equation must reproduce the gain,
    K_lqr = R^-1 B^T P. (A5) with W = I is unstable on both printed systems (results:
    an eigenvalue with real part 0.117 on the cart-pole, 1.07 on the ballbot)."""
    from scipy.linalg import solve_continuous_lyapunov

    from pdfbench.control import DEFAULT_Q, DEFAULT_R

    for m, K in ((cartpole, (5, 5, 5, 5)), (ballbot, (1, 25, 5, 5))):
        c = fat_controller(m, K)
        A, B = m.linearization()
        Kl = c.G_star @ c.K
        Acl = A - B @ Kl
        Q = np.diag(DEFAULT_Q)
        P = solve_continuous_lyapunov(Acl.T, -(Q + DEFAULT_R * Kl.T @ Kl))
        np.testing.assert_allclose(Kl, B.T @ P / DEFAULT_R, rtol=1e-8, atol=1e-10)
        assert np.all(np.linalg.eigvals(Acl).real < 0) and c.stable_linearisation
        p = fat_controller(m, K, gstar="pinv")
        assert np.max(p.eigs.real) > 0.05 and not p.stable_linearisation


def test_fixed_law_agrees_with_scipy(cartpole):
    """Adaptation off: u = -G* K x; integrate x' = f + G u independently with scipy."""
    c = fat_controller(cartpole, (5, 5, 5, 5), gamma=0.0)
    r = simulate(cartpole, c, (2, 0, 0.1, 0), 6.0)
    gain = (c.G_star @ c.K).ravel()

    def rhs(t, x):
        return cartpole.rhs(x, -gain @ x).full().ravel()

    sol = solve_ivp(rhs, (0, 6.0), [2, 0, 0.1, 0], method="DOP853", rtol=1e-11, atol=1e-12)
    assert np.allclose(r.final_state, sol.y[:, -1], atol=1e-7)


@pytest.mark.parametrize("system", ["cartpole", "ballbot"])
def test_adaptation_removes_constant_disturbance_offset(system):
    _, K, x0, t_end = next(v for v in FIG_CASES.values() if v[0] == system)
    m = models.make(system)
    dist = {"cartpole": 0.5, "ballbot": 0.1}[system]
    # Adaptation removes the offset, within the absolute tolerance (0.01 per state) by twice
    # the figure's horizon (the cart-pole is still 0.018 m off at 15 s); the fixed law keeps
    # it (cart-pole 0.30 m), so it does not converge however long it runs.
    on = simulate(m, fat_controller(m, K, t_scale=t_end), x0, 2 * t_end, disturbance=dist)
    off = simulate(m, fat_controller(m, K, gamma=0.0), x0, 2 * t_end, disturbance=dist)
    assert on.success and on.converged
    assert off.t[-1] == 2 * t_end and not off.converged
    assert on.final_norm < 0.1 * off.final_norm


def test_tracking_beats_open_loop_on_mismatched_plant(ballbot):
    plan = plan_beta(ballbot, 6 * math.pi)
    plant = ballbot.with_params(mp=1.3)
    kw = dict(plant=plant, reference=plan, friction=(0.05, 0.05), disturbance=0.1)
    ol = simulate(ballbot, None, (0, 0, 0, 0), 15.0, **kw)
    fat = simulate(
        ballbot, fat_controller(ballbot, (1, 25, 5, 5), t_scale=15.0), (0,) * 4, 15.0, **kw
    )
    # open loop on the wrong plant integrates to the end but misses the target by 42 rad
    assert not ol.success and not ol.converged and ol.t[-1] == 15.0
    assert "did not converge" in ol.message
    assert fat.success and fat.converged
    assert fat.final_norm < 0.01 * ol.final_norm
    assert np.allclose(fat.x_ref[-1], [6 * math.pi, 0, 0, 0])


def test_nominal_tracking_follows_plan(cartpole):
    plan = plan_beta(cartpole, 4 * math.pi)
    r = simulate(cartpole, fat_controller(cartpole, (5, 5, 5, 5)), (0,) * 4, 10.0, reference=plan)
    # nominal plant, exact feedforward: the error stays at integration level
    assert np.max(r.peak_state) < 1e-4


def test_robust_term_sgn_chatters_and_boundary_layer_smooths(cartpole):
    d = (0.05,) * 4
    sgn = simulate(cartpole, fat_controller(cartpole, (5, 5, 5, 5), delta=d), (2, 0, 0, 0), 15.0)
    sat = simulate(
        cartpole,
        fat_controller(cartpole, (5, 5, 5, 5), delta=d, boundary_layer=0.01),
        (2, 0, 0, 0),
        15.0,
    )
    tv = [np.sum(np.abs(np.diff(r.input))) for r in (sgn, sat)]
    # Both integrate to the end; the sgn law's chatter keeps it 0.014 m off, just outside
    # the 0.01 per-state tolerance, which the boundary layer narrows.
    assert sgn.t[-1] == 15.0 and sat.t[-1] == 15.0 and not sgn.converged
    assert tv[0] > 2 * tv[1]
    assert sat.final_norm < sgn.final_norm


@pytest.mark.parametrize("basis", ["poly", "npoly", "chebyshev", "fourier"])
def test_bases_are_the_documented_functions_and_are_used(cartpole, basis):
    """psi_i(t) against numpy's own polynomials, and the update law (30) integrated:
    dhat(t) = gamma int e psi^T dt, so basis functions that differ give different dhat."""
    import casadi as ca
    from numpy.polynomial import chebyshev

    ts = 5.0
    c = fat_controller(cartpole, (5, 5, 5, 5), basis=basis, N=2, t_scale=ts)
    t = ca.SX.sym("t")
    psi = ca.Function("psi", [t], [c.psi(t)])
    for tt in (0.0, 1.3, 4.9):
        got = psi(tt).full().ravel()
        ref = {
            "poly": [1.0, tt, tt**2],
            "npoly": [1.0, tt / ts, (tt / ts) ** 2],
            "chebyshev": [chebyshev.chebval(2 * tt / ts - 1, np.eye(3)[i]) for i in range(3)],
            "fourier": [1.0, math.cos(math.pi * tt / ts), math.cos(2 * math.pi * tt / ts)],
        }[basis]
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    r = simulate(cartpole, c, (2, 0, 0, 0), ts, n_out=201)
    assert r.dhat.shape == (201, 4, 3) and r.success
    # The higher basis functions are excited: their adaptive weights move away from zero.
    assert np.all(np.max(np.abs(r.dhat[:, :, 1:]), axis=0) > 1e-6)


@pytest.mark.parametrize(
    "kw, word",
    [
        ({"K": (1, 2, 3)}, "K"),
        ({"K": (1, 2, 3, -4)}, "K"),
        ({"basis": "wavelet"}, "basis"),
        ({"N": -1}, "N"),
        ({"gamma": -1.0}, "gamma"),
        ({"gstar": "magic"}, "G\\*"),
        ({"delta": (1, 1)}, "delta"),
        ({"boundary_layer": 0.0}, "boundary_layer"),
    ],
)
def test_controller_bad_input(cartpole, kw, word):
    kw = {"K": (5, 5, 5, 5), **kw}
    K = kw.pop("K")
    with pytest.raises(ValueError, match=word):
        fat_controller(cartpole, K, **kw)


def test_simulate_bad_input(cartpole):
    c = fat_controller(cartpole)
    for kw, word in [
        ({"x0": (1, 2)}, "x0"),
        ({"t_end": -1.0}, "t_end"),
        ({"friction": (-1, 0)}, "friction"),
        ({"method": "euler"}, "method"),
    ]:
        args = {"x0": (2, 0, 0, 0), "t_end": 1.0, **kw}
        with pytest.raises(ValueError, match=word):
            simulate(cartpole, c, args.pop("x0"), args.pop("t_end"), **args)
    with pytest.raises(ValueError, match="reference"):
        simulate(cartpole, None, (0,) * 4, 1.0)


def test_cli_control_json():
    r = run("control", "--system", "cartpole", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for k in ("success", "message", "t_end", "final_state", "final_norm", "peak_input"):
        assert k in out
    assert out["converged"] and out["t_end"] == 15.0 and out["final_norm"] < 1e-5


def test_cli_control_tracking_and_divergence():
    r = run(
        "control",
        "--system",
        "ballbot",
        "--track-shift",
        "6pi",
        "--plant-param",
        "mp=1.3",
        "--disturbance",
        "0.1",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["final_norm"] < 0.01
    # the unbounded t^i basis with N = 3 destabilises the ballbot: reported, exit 1
    r = run("control", "--system", "ballbot", "--N", "3", "--t-end", "10")
    assert r.returncode == 1 and "NOT converged" in r.stdout


def test_control_tracks_the_plan_of_the_planner_it_is_given():
    # found by a new user: only a Beta plan could be tracked from the command line
    r = run("control", "--system", "cartpole", "--track-shift", "2pi", "--track-planner", "ocp",
            "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["tracking_planner"] == "ocp" and out["converged"]
    assert out["final_state"][0] == pytest.approx(2 * math.pi, abs=0.01)
    text = run("control", "--system", "cartpole", "--track-shift", "2pi").stdout
    assert "tracking the beta plan of shift 6.28319" in text
    assert "converged: converged" not in text
    bad = run("control", "--system", "cartpole", "--track-planner", "ocp")
    assert bad.returncode == 2 and "needs --track-shift" in bad.stderr


@pytest.mark.parametrize(
    "args, word",
    [
        (["--x0", "1,2"], "--x0"),
        (["--basis", "foo"], "basis"),
        (["--t-end", "0"], "--t-end"),
        (["--plant-param", "q=1"], "unknown"),
    ],
)
def test_cli_control_bad_input(args, word):
    r = run("control", "--system", "ballbot", *args)
    assert r.returncode == 2 and word in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_cli_control_untrackable_shift_is_a_result():
    """An unreachable shift is a planning result: exit 1 and one JSON object with the reason."""
    r = run("control", "--system", "ballbot", "--track-shift", "1000", "--json")
    out = json.loads(r.stdout)
    assert r.returncode == 1 and not out["success"] and "not reachable" in out["message"]


@pytest.mark.fast
@pytest.mark.parametrize(
    ("tol", "error", "text"),
    [
        (True, InputTypeError, "real numbers"),
        ("0.1", InputTypeError, "sequence of numbers"),
        ([0.1, 0.2], InputError, "got 2 numbers"),
        (-1.0, InputError, "positive"),
        (float("nan"), InputError, "finite"),
    ],
)
def test_simulate_tol_is_checked_with_the_error_contract(tol, error, text):
    m = models.cartpole()
    with pytest.raises(error, match=text):
        simulate(m, fat_controller(m), x0=[0.1, 0, 0, 0], t_end=1.0, tol=tol)


@pytest.mark.fast
def test_simulate_takes_four_tolerances_as_an_array():
    m = models.cartpole()
    tol = np.array([1e-2, 1e-2, 1e-2, 2e-2])
    r = simulate(m, fat_controller(m), x0=[0.1, 0, 0, 0], t_end=1.0, tol=tol)
    assert np.array_equal(r.tol, tol) and not r.tol.flags.writeable
    with pytest.raises(InputTypeError, match="system's name"):
        models.make(5)
