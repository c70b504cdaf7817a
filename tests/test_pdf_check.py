"""The PDF condition (2) is proven, not sampled, wherever sampling could miss (issue 22)."""

import casadi as ca
import pytest

from pdfbench import models
from pdfbench.validation import InputError


def _cartpole_with(extra_V):
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    m, mp, l, g = 1.0, 1.0, 0.1, 9.8
    T = (
        0.5 * (m + mp) * dq[0] ** 2
        - mp * l * ca.cos(q[1]) * dq[0] * dq[1]
        + 0.5 * (4 / 3 * mp * l**2) * dq[1] ** 2
    )
    V = -mp * g * l * ca.cos(q[1]) + extra_V(q, dq)
    return models.from_lagrangian("probe", T, V, q, dq, (1.0, 0.0))


@pytest.mark.fast
@pytest.mark.parametrize(
    "extra",
    [
        lambda q, dq: ca.if_else(q[0] > 5, (q[0] - 5) * ca.cos(q[1]), 0),  # only past 5 m
        lambda q, dq: ca.fmax(q[0], 5) * ca.cos(q[1]),
        lambda q, dq: ca.floor(q[0] / 10) * ca.cos(q[1]),  # zero derivative, still there
    ],
    ids=["if_else", "fmax", "floor"],
)
def test_a_hidden_fiber_dependence_is_refused(extra):
    with pytest.raises(InputError, match="cannot be proven"):
        _cartpole_with(extra)


@pytest.mark.fast
def test_a_smooth_fiber_dependence_is_still_found_and_the_builtins_pass():
    with pytest.raises(InputError, match="not partially differentially flat"):
        _cartpole_with(lambda q, dq: 0.1 * q[0] * ca.cos(q[1]))
    # non-smooth terms that do not touch the fiber state are fine
    _cartpole_with(lambda q, dq: 0.01 * ca.fabs(ca.sin(q[1])) ** 3)
    for name in models.SYSTEMS:
        models.make(name)
