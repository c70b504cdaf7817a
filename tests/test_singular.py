"""qb_singular: the first zero of c_f, checked against plain CasADi calls, in threads too."""

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from pdfbench.models import make

pytestmark = pytest.mark.fast


def _sign_change_bracket(model, lo, hi):
    """Sign of c_f just below and at the claimed zero, by the model's own function."""
    f = model.fiber_coeff
    return float(f(lo)), float(f(hi))


@pytest.mark.parametrize("name", ["cartpole", "segway", "inverted_cartpole"])
def test_qb_singular_is_where_the_coefficient_changes_sign(name):
    m = make(name)
    for k in range(5):
        mm = m.with_params(**{p: v * (1.0 + 0.07 * k) for p, v in m.params.items()})
        z = mm.qb_singular
        assert z is not None and 0.0 < z <= math.pi
        below = np.nextafter(z, 0.0)
        c0 = float(mm.fiber_coeff(0.0))
        changed = 0
        for side in (1.0, -1.0):
            a, b = _sign_change_bracket(mm, side * below, side * z)
            # the sign is that of q_b = 0 up to the zero, and not at it on one side at least
            if np.sign(b) != np.sign(c0):
                assert np.sign(a) == np.sign(c0)
                changed += 1
        assert changed
        grid = np.linspace(0.0, np.nextafter(z, 0.0), 2001)
        vals = np.array([float(mm.fiber_coeff(q)) for q in np.r_[grid, -grid]])
        assert np.all(np.sign(vals) == np.sign(c0))


def test_qb_singular_is_none_without_a_zero_and_same_in_threads():
    assert make("ballbot").qb_singular is None
    m = make("cartpole")
    sets = [m.with_params(l=m.params["l"] * (1.0 + 0.01 * i)) for i in range(16)]
    serial = [s.with_params().qb_singular for s in sets]
    fresh = [s.with_params(l=s.params["l"]) for s in sets]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda s: s.qb_singular, fresh))
    assert threaded == serial


def _zero_next_to_equilibrium_models():
    import casadi as ca

    from pdfbench.models import from_lagrangian

    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    s = {k: ca.SX.sym(k) for k in "ab"}
    kin = 2.5 * dq[0] ** 2 + (s["b"] * ca.cos(q[1]) + s["a"] * ca.sin(q[1])) * dq[0] * dq[1]
    kin += 1.5 * dq[1] ** 2
    m = from_lagrangian(
        "tilted", kin, -9.81 * ca.cos(q[1]), q, dq, (1.0, 0.0), params={"a": 1.0, "b": 1.0},
        symbols=s,
    )  # fmt: skip
    yield from (m.with_params(a=1e12, b=b) for b in (1e-12, 3e-12, 1e-6))
    # a ballbot whose zero is 1e-7 rad from the equilibrium
    yield make("ballbot").with_params(l=(8 / 3 + 1) * 0.2 / math.cos(1e-7))


def test_a_zero_in_the_first_grid_interval_is_found_to_adjacent_doubles():
    # The bisection from the first grid interval [0, pi/4000] needs more halvings than
    # one call makes when the zero is tiny (1e-24 here): the result must still be the
    # first double past the sign change, not a point 40x beyond it.
    for mm in _zero_next_to_equilibrium_models():
        z = mm.qb_singular
        assert z is not None and 0.0 < z < 1e-6
        c0 = float(mm.fiber_coeff(0.0))
        below = np.nextafter(z, 0.0)
        assert any(np.sign(float(mm.fiber_coeff(side * z))) != np.sign(c0) for side in (1, -1))
        assert all(np.sign(float(mm.fiber_coeff(side * below))) == np.sign(c0) for side in (1, -1))
