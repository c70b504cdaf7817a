import math

import casadi as ca
import numpy as np
import pytest

from pdfbench import models, plan_beta, plan_ocp
from pdfbench.control import fat_controller, simulate
from pdfbench.planning import compare_remedies, min_duration, plan_segments
from tests.helpers import ballbot_twin, cartpole_twin

PI = math.pi
RNG = np.random.default_rng(7)


def _same(a, b):
    for _ in range(25):
        x, u = RNG.uniform(-1.2, 1.2, 4), RNG.uniform(-2, 2)
        assert np.allclose(a.rhs(x, u).full(), b.rhs(x, u).full(), rtol=1e-12, atol=1e-12)
        assert float(a.physical_input(x, u)) == pytest.approx(
            float(b.physical_input(x, u)), rel=1e-12, abs=1e-12
        )


def test_cartpole_from_lagrangian_matches_eqs_43_44():
    lm = cartpole_twin()
    cp = models.cartpole()
    _same(lm, cp)
    assert lm.qb_singular == pytest.approx(cp.qb_singular)
    assert plan_beta(lm, 20 * PI).J == pytest.approx(plan_beta(cp, 20 * PI).J, rel=1e-12)


def test_ballbot_from_lagrangian_matches_eqs_45_46():
    """Symmetric M, torque between hoop and body (B = (-1, 1)): eq. (45) is the sum."""
    _same(ballbot_twin(), models.ballbot())


def test_new_systems_plan_and_control():
    for name, K, x0, bound in (
        ("hoop_pendulum", (1, 5, 5, 5), (PI, 0, 0, 0), 1e-3),
        ("segway", (1, 5, 5, 5), (10, 0, 0, 0), 5e-4),
    ):
        m = models.make(name)
        for k in (2, 20):
            b, o = plan_beta(m, k * PI), plan_ocp(m, k * PI)  # the default plan itself
            assert b.success and o.success, (b.message, o.message)
            assert o.J <= b.J
        c = fat_controller(m, K, t_scale=15.0)
        assert c.stable_linearisation
        r = simulate(m, c, x0, 15.0)
        assert r.success and r.final_norm < bound  # measured 5.6e-4 and 2.5e-4


def test_segway_singular_angle():
    # coefficient of phi'' in the unactuated sum: (mw + mb) R^2 + Jw + mb R l cos(theta)
    m = models.segway()
    p = m.params
    c0 = (p["mw"] + p["mb"]) * p["R"] ** 2 + 0.5 * p["mw"] * p["R"] ** 2
    assert m.qb_singular == pytest.approx(math.acos(-c0 / (p["mb"] * p["R"] * p["l"])), rel=1e-9)


def test_not_pdf_is_rejected():
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T = 0.5 * dq[0] ** 2 + 0.5 * dq[1] ** 2 + 0.3 * ca.cos(q[1]) * dq[0] * dq[1]
    V = 2.0 * q[0] ** 2 + ca.cos(q[1])  # a spring on the fiber: q_f'' depends on q_f
    with pytest.raises(ValueError, match="not partially differentially flat"):
        models.from_lagrangian("spring", T, V, q, dq, (0.0, 1.0))


def test_symmetry_19_failure_is_reported():
    """q_f'' = -(theta + 0.5 theta^2): PDF, but not odd about T/2, so q_f'(T) != 0."""
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T = 0.5 * dq[0] ** 2 + 0.5 * dq[1] ** 2
    V = q[0] * (q[1] + 0.5 * q[1] ** 2)
    m = models.from_lagrangian("lopsided", T, V, q, dq, (0.0, 1.0))
    p = plan_beta(m, 2.0)
    assert not p.success and "symmetry condition (19)" in p.message


def test_bad_lagrangians():
    q, dq, z = ca.SX.sym("q", 2), ca.SX.sym("dq", 2), ca.SX.sym("z")
    with pytest.raises(ValueError, match="other than q, dq"):
        models.from_lagrangian("x", 0.5 * dq[0] ** 2 * z, 0 * q[0], q, dq, (0.0, 1.0))
    with pytest.raises(ValueError, match="singular"):
        models.from_lagrangian("x", 0.5 * (dq[0] + dq[1]) ** 2, ca.cos(q[1]), q, dq, (0.0, 1.0))


def test_min_duration(cartpole):
    Tmin, plan = min_duration(cartpole, 20 * PI, qb_bound=0.3)
    assert plan.success and plan.qb_peak <= 0.3 * (1 + 1e-9)
    assert plan_beta(cartpole, 20 * PI, Tmin * 0.999, qb_bound=0.3).status == "no root"
    assert 10.0 < Tmin < 20.0


def test_segments(cartpole):
    p = plan_segments(cartpole, 20 * PI, 10.0, 2, qb_bound=0.3)
    assert p.success and p.T == 20.0 and p.qb_peak <= 0.3
    x, u = p.sample(np.array([0.0, 10.0, 20.0]))
    assert np.allclose(x[:, 0], [0.0, 10 * PI, 20 * PI], atol=1e-6)
    one = plan_beta(cartpole, 10 * PI, 10.0)
    assert p.J == pytest.approx(2 * one.J, rel=1e-9)


def test_compare_remedies_with_ocp(cartpole):
    df = compare_remedies(cartpole, 20 * PI, 10.0, qb_bound=0.3).set_index("remedy")
    assert not df.loc["single Beta shape", "success"]
    assert df.loc["longer T (smallest feasible)", "success"]
    # within the same T, k oscillations need a larger amplitude: not a remedy here
    assert not df.loc["k oscillations within T", "success"]
    # the optimum under the same bound and duration never costs more than a feasible remedy
    ok = df[df["success"].astype(bool)]
    assert (ok["J_ocp"] <= ok["J"] * (1 + 1e-6)).all()
    # the OCP reaches 20pi within |theta| <= 0.3 in T = 10 s, which the Beta shape cannot
    assert np.isfinite(df.loc["single Beta shape", "J_ocp"])


def test_min_duration_unreachable_is_a_result_not_an_exception(cartpole):
    """Not reachable within T_max is a numerical result: NaN and the failed plan (issue 22)."""
    Tmin, plan = min_duration(cartpole, 20 * PI, qb_bound=0.3, T_max=4.0)
    assert math.isnan(Tmin)
    assert not plan.success and plan.status == "no root" and plan.T == 4.0
    assert plan.message.startswith("shift 62.8319 is not reachable within the bound even in T = 4")


def _energies():
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T = 0.5 * (2 * dq[0] ** 2 + dq[1] ** 2 + 2 * ca.cos(q[1]) * dq[0] * dq[1])
    return T, -9.81 * ca.cos(q[1]), q, dq


_BAD_LAGRANGIAN_ARGS = {
    "list q": (lambda T, V, q, dq: (("x", T, V, [q[0], q[1]], dq, (1.0, 0.0)), {}), TypeError),
    "swapped q, dq": (lambda T, V, q, dq: (("x", T, V, dq, q, (1.0, 0.0)), {}), ValueError),
    "q = 2 q": (lambda T, V, q, dq: (("x", T, V, 2 * q, dq, (1.0, 0.0)), {}), ValueError),
    "q is dq": (lambda T, V, q, dq: (("x", T, V, q, q, (1.0, 0.0)), {}), ValueError),
    "B a string": (lambda T, V, q, dq: (("x", T, V, q, dq, "ab"), {}), TypeError),
    "B complex": (lambda T, V, q, dq: (("x", T, V, q, dq, (1, 1j)), {}), TypeError),
    "name a path": (lambda T, V, q, dq: (("../x", T, V, q, dq, (1.0, 0.0)), {}), ValueError),
    "name None": (lambda T, V, q, dq: ((None, T, V, q, dq, (1.0, 0.0)), {}), TypeError),
    "one coord": (
        lambda T, V, q, dq: (("x", T, V, q, dq, (1.0, 0.0)), {"coords": ("a",)}),
        ValueError,
    ),
    "duplicate coords": (
        lambda T, V, q, dq: (("x", T, V, q, dq, (1.0, 0.0)), {"coords": ("a", "a")}),
        ValueError,
    ),
    "param a word": (
        lambda T, V, q, dq: (("x", T, V, q, dq, (1.0, 0.0)), {"params": {"m": "heavy"}}),
        TypeError,
    ),
    "param past float": (
        lambda T, V, q, dq: (("x", T, V, q, dq, (1.0, 0.0)), {"params": {"m": 10**400}}),
        ValueError,
    ),
    "factory 5": (
        lambda T, V, q, dq: (("x", T, V, q, dq, (1.0, 0.0)), {"factory": 5}),
        TypeError,
    ),
}


@pytest.mark.parametrize("case", sorted(_BAD_LAGRANGIAN_ARGS))
def test_from_lagrangian_refuses_bad_arguments_in_one_line(case):
    """Each case of issue 22: InputError (InputTypeError for a wrong type), one line,
    before any CasADi error or a model that fails later."""
    from pdfbench.validation import InputError, InputTypeError

    make_args, kind = _BAD_LAGRANGIAN_ARGS[case]
    args, kwargs = make_args(*_energies())
    with pytest.raises(InputError) as info:
        models.from_lagrangian(*args, **kwargs)
    assert isinstance(info.value, kind)
    assert isinstance(info.value, InputTypeError) == (kind is TypeError)
    assert "\n" not in str(info.value)
