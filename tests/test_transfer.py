"""plan_transfer: any boundary states on the full dynamics, with actuator and track limits."""

import math

import numpy as np
import pytest

from pdfbench import plan_beta, plan_ocp, plan_transfer
from pdfbench.planning import (
    input_fit,
    input_fit_table,
    switch_mesh,
    transfer_refinement,
    with_input_limit,
)
from pdfbench.planning.transfer import TransferTrajectory
from pdfbench.planning.verifier import BOUND_SLACK
from pdfbench.studies.known_answers import kelly_cartpole, slider_on_cart
from pdfbench.validation import InputError, InputTypeError

X0 = [0.0, 0.0, 0.0, 0.0]
XF = [1.0, 0.0, math.pi, 0.0]  # Kelly's swing-up: cart moves 1 m, pendulum from down to up
LIMITS = dict(cost="input", input_bounds=(-20.0, 20.0), position_bounds={"s": (-2.0, 2.0)})
#: dymos' published int f^2 dt of this problem and the tolerance its test states.
PUBLISHED, PUBLISHED_RTOL = 58.83924863, 1e-3


@pytest.fixture(scope="module")
def kelly():
    return kelly_cartpole()


@pytest.fixture(scope="module")
def swingup(kelly):
    return plan_transfer(kelly, X0, XF, 2.0, **LIMITS)


@pytest.fixture(scope="module")
def refined(kelly):
    return transfer_refinement(kelly, X0, XF, 2.0, grids=(200, 400, 800), **LIMITS)


def test_swingup_is_verified_and_matches_the_published_cost(swingup):
    assert swingup.success, swingup.message
    assert swingup.planner == "transfer" and swingup.shift == pytest.approx(1.0)
    assert swingup.residual_norm <= 1e-6 * math.pi
    assert 2 * swingup.J == pytest.approx(PUBLISHED, rel=PUBLISHED_RTOL)
    assert "verified segment-wise on the full dynamics" in swingup.message


def test_swingup_agrees_with_its_refined_estimate(swingup, refined):
    last = refined.iloc[-1]
    assert last["order"] == pytest.approx(4.0, abs=0.1)
    assert abs(swingup.J / last["J_extrapolated"] - 1) <= 1e-6


def test_swingup_crosses_the_pfl_singularity(kelly, swingup):
    """cos(theta) changes sign on the way up: form (6) is singular there, forward is not."""
    assert kelly.qb_singular == pytest.approx(math.pi / 2)
    t = np.linspace(0.0, 2.0, 2001)
    x, u = swingup.sample(t)
    c = np.cos(x[:, 2])
    assert c[0] > 0 > c[-1] and np.all(np.isfinite(u))
    crossing = int(np.argmax(c < 0))
    assert 0 < crossing < t.size - 1
    assert swingup.qb_peak > kelly.qb_singular
    # the physical input the Plan reports is the planned tau(t), also near the crossing
    traj = swingup.trajectory
    assert isinstance(traj, TransferTrajectory)
    near = t[max(crossing - 5, 0) : crossing + 5]
    assert np.allclose(swingup.physical_input(near), traj.input(near), rtol=1e-6, atol=1e-6)
    frame = swingup.to_frame(n=11)
    assert list(frame.columns) == ["t", "q_f", "dq_f", "q_b", "dq_b", "u", "input"]


def test_active_input_bound(kelly, swingup):
    p = plan_transfer(kelly, X0, XF, 2.0, **{**LIMITS, "input_bounds": (-12.0, 12.0)})
    assert p.success, p.message
    assert "active: f lower bound -11.9" in p.message  # the limit, moved inward:
    assert "bounds moved inward by twice their excess between nodes" in p.message
    assert p.bounds["input_bounds"] == (-12.0, 12.0)  # the plan keeps its problem's bound
    assert p.J > swingup.J  # a tighter limit cannot cost less
    # the piecewise-quadratic input bulges past a limit it touches at a corner; the plan
    # holds it on the verifier's dense grid, between the collocation points too
    assert p.input_peak <= 12.0 * (1 + BOUND_SLACK)
    tr = p.trajectory
    assert np.min(np.concatenate([tr.tau, tr.tau_m])) >= -12.0


def test_infeasible_input_limit_names_the_bound(kelly):
    p = plan_transfer(kelly, X0, XF, 2.0, **{**LIMITS, "input_bounds": (-3.0, 3.0)}, refine=0)
    assert not p.success
    assert "infeasible" in p.message and "input bound f in [-3, 3] N" in p.message


def test_boundary_state_outside_a_position_bound_is_refused(kelly):
    # the Problem's own rule: a boundary state outside a bound is a bad problem, not a plan
    with pytest.raises(InputError, match=r"^xf has s = 2.5, outside position_bounds\['s'\]"):
        plan_transfer(kelly, X0, [2.5, 0, math.pi, 0], 2.0, **LIMITS)


def test_input_at_ends_outside_the_input_bound_is_infeasible(kelly):
    p = plan_transfer(kelly, X0, XF, 2.0, input_bounds=(-20.0, 20.0), input_at_ends=(25.0, None))
    assert not p.success and p.status == "Infeasible_Boundary"
    assert "input bound f in [-20, 20] N (input_at_ends asks 25)" in p.message
    assert math.isnan(p.J) and p.trajectory is None


def test_active_position_bound_bryson_denham():
    """Bryson-Denham on the block's coordinate: J = 4/(9 l) = 4 for l = 1/9 (exact)."""
    m = slider_on_cart()
    p = plan_transfer(
        m,
        [0.0, -0.5, 0.0, 1.0],
        [0.0, 0.5, 0.0, -1.0],
        1.0,
        cost="input",
        position_bounds={"y": (-math.inf, 1 / 9)},
        N=48,
    )
    assert p.success, p.message
    assert p.J == pytest.approx(4.0, rel=1e-8)
    assert "active: y upper bound" in p.message


def test_block_move_is_exact():
    p = plan_transfer(slider_on_cart(), X0, [-0.5, 0.0, 1.0, 0.0], 1.0, cost="input", N=10)
    assert p.success and p.J == pytest.approx(6.0, rel=1e-10)  # 1/2 int (6 - 12 t)^2 dt


def test_effort_cost_matches_the_rest_to_rest_ocp(cartpole):
    """On the paper's problem (rest to rest, cost on q_b'') the transfer planner is the OCP."""
    shift, T = 2.0, 10.0
    ocp = plan_ocp(cartpole, shift, T, N=200)
    tr = plan_transfer(cartpole, [0, 0, 0, 0], [shift, 0, 0, 0], T, cost="effort", N=200)
    assert ocp.success and tr.success, tr.message
    assert tr.J == pytest.approx(ocp.J, rel=1e-6)


def test_input_at_ends(kelly):
    p = plan_transfer(kelly, X0, XF, 2.0, **LIMITS, input_at_ends=(None, 0.0), N=200, refine=3)
    assert p.success, p.message
    assert p.trajectory.tau[-1] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    "kw,err,text",
    [
        (dict(x0=[0, 0, 0]), InputError, "x0 must hold 4 numbers"),
        (dict(cost="force"), InputError, "cost"),
        (dict(input_bounds=(5, -5)), InputError, "lo < hi"),
        (dict(input_bounds="20"), InputTypeError, "input_bounds"),
        (dict(position_bounds={"x": (-1, 1)}), InputError, "coordinates: s, theta"),
        (dict(position_bounds=[("s", (-1, 1))]), InputTypeError, "mapping"),
        (dict(N=1), InputError, "N"),
        (dict(mesh=[0, 0.7, 0.5, 1]), InputError, "mesh"),
        (dict(T=-1.0), InputError, "T"),
    ],
)
def test_bad_input_is_one_line(kelly, kw, err, text):
    args = dict(model=kelly, x0=X0, xf=XF, T=2.0)
    args.update(kw)
    with pytest.raises(err) as e:
        plan_transfer(**args)
    assert text in str(e.value) and "\n" not in str(e.value)


def test_a_misspelt_option_is_refused(kelly):
    with pytest.raises(TypeError):
        plan_transfer(kelly, X0, XF, 2.0, input_bound=(-1, 1))


def test_beta_peak_input_against_a_limit(cartpole):
    p = plan_beta(cartpole, 2.0, 10.0)
    fit = input_fit(p, 100.0)
    assert fit.fits and fit.peak == pytest.approx(p.input_peak, rel=1e-2)
    tight = input_fit(p, fit.peak / 2)
    assert not tight.fits and tight.margin < 0 and tight.utilisation == pytest.approx(2.0)
    q = plan_beta(cartpole, 4.0, 10.0)
    lim = (-fit.peak * 1.01, fit.peak * 1.01)
    table = input_fit_table([p, q], lim)
    assert list(table["fits"]) == [True, input_fit(q, lim).fits]
    assert table["peak"].iloc[1] > fit.peak  # a longer shift in the same time pushes harder
    swept = with_input_limit(table.rename(columns={"peak": "input_peak"}), fit.peak * 1.5)
    assert swept["input_fits"].iloc[0] and "input_margin" in swept
    with pytest.raises(InputError):
        input_fit(p, -1.0)


def test_study_models_are_built_from_lagrangians():
    assert slider_on_cart().qb_singular is None  # the cart never stops the block pushing it
    assert kelly_cartpole().coords == ("s", "theta")


def _cli(*args):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "pdfbench", "plan", "--system", "cartpole", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_cli_transfer_json_is_one_clean_object():
    import json

    r = _cli(
        "--planner", "transfer", "--x0", "0,0,0,0", "--xf", "1,0,0,0", "--T", "3",
        "--cost", "input", "--input-bound", "-5:5", "--position-bound", "s=-0.1:1.2",
        "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["success"] and out["planner"] == "transfer" and out["cost"] == "input"
    assert out["x0"] == [0, 0, 0, 0] and out["xf"] == [1, 0, 0, 0]
    assert len(out["t"]) == 201 and max(abs(v) for v in out["input"]) <= 5 * (1 + 1e-2)


@pytest.mark.parametrize(
    "args,text",
    [
        (["--planner", "transfer", "--x0", "0,0,0,0"], "--x0 and --xf go together"),
        (["--planner", "beta", "--x0", "0,0,0,0", "--xf", "1,0,0,0"], "needs --planner transfer"),
        (["--planner", "transfer", "--shift", "1", "--position-bound", "q=0:1"], "coordinates"),
        (["--planner", "transfer", "--shift", "1", "--input-bound", "5"], "LO:HI"),
        (["--planner", "beta"], "--shift is required"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(args, text):
    r = _cli(*args)
    assert r.returncode == 2 and text in r.stderr and r.stderr.count("\n") == 1


def test_switch_aligned_mesh_restores_the_order(kelly):
    """A binding motor limit kinks the input; nodes on the switches give back order ~4."""
    kw = {**LIMITS, "input_bounds": (-12.0, 12.0)}
    aligned = transfer_refinement(kelly, X0, XF, 2.0, (200, 400, 800), align_switches=3, **kw)
    assert aligned["order"].iloc[-1] > 3.5
    p = plan_transfer(kelly, X0, XF, 2.0, N=200, refine=0, **kw)
    nodes = switch_mesh(p, (-12.0, 12.0))
    assert nodes[0] == 0 and nodes[-1] == 1 and nodes.size == 201
    assert np.any(np.abs(nodes * 2.0 - 0.781) < 2e-3)  # a node at the arc's start


def test_sweep_tabulates_beta_peak_against_the_bounded_optimum(cartpole):
    """Per shift: the Beta plan's peak force, the limit, and the bounded optimum's cost."""
    import functools

    from pdfbench import register_planner
    from pdfbench.harness.sweep import sweep
    from pdfbench.planning import registry, transfer_planner

    name = "transfer_1n_test"
    fn = functools.partial(transfer_planner, cost="input", input_limit=1.0)
    register_planner(name, fn, self_checked=True, replace=True)
    try:
        df = sweep(
            cartpole, [1.0, 2.0], T=5.0, planners=("beta", name), repeat={"beta": 1, name: 1},
            progress=False,
        )  # fmt: skip
    finally:
        registry._ENTRIES.pop(name, None)  # leave the registry as the other tests expect
    df = with_input_limit(df, 1.0).set_index(["planner", "shift"])
    assert bool(df.loc[("beta", 1.0), "input_fits"]) and not df.loc[("beta", 2.0), "input_fits"]
    assert df.loc[(name, 2.0), "success"] and df.loc[(name, 2.0), "input_peak"] <= 1.0 + 1e-2
