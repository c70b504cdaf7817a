"""The Beta planner's root search is one CasADi Function, compiled or evaluated by CasADi."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pdfbench import models
from pdfbench.planning import beta, native, rootfind
from pdfbench.planning.limits import working_limit

pytestmark = pytest.mark.fast

SYSTEMS = ("cartpole", "upright_ballbot")


def _fast(name: str):
    model = models.make(name)
    fast = beta.fast_path(model)
    if isinstance(fast, str):
        pytest.skip(fast)
    return model, fast


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(SYSTEMS),
    shift=st.floats(-80.0, 80.0, allow_nan=False),
    T=st.sampled_from([0.6669566, 2.0, 10.0]),
    m=st.sampled_from(native.TABLE_SIZES),
)
def test_the_compiled_search_is_the_casadi_function_bit_for_bit(name, shift, T, m):
    model, fast = _fast(name)
    qlim = working_limit(model, None)[0]
    g = (np.linspace(0.0, 1.0, 257) * qlim * (1.0 - 1e-9))[:m]
    vals, ders = fast.scan(np.concatenate([-g[:0:-1], g]), T)
    packed = rootfind.table_of(g, vals, ders).packed
    reference = [float(v) for v in beta.root_function(model, 32, m)(shift, T, packed)]
    with fast.lock:
        fast.x[0], fast.x[1] = shift, T
        fast.root(packed)()
        compiled = list(fast.root_out)
    assert compiled == reference or all(
        a == b or (math.isnan(a) and math.isnan(b))
        for a, b in zip(compiled, reference, strict=True)
    )


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_flags_say_what_the_planner_does(name):
    model = models.make(name)
    qlim, _ = working_limit(model, None)
    tab = beta.response_table(model, 32, 10.0, qlim)
    root = beta.root_function(model, 32, tab.g.size)
    flag, q, it, _, _ = (float(v) for v in root(0.0, 10.0, tab.packed))
    assert (flag, q, it) == (0.0, 0.0, 0.0)
    flag, q, it, _, _ = (float(v) for v in root(1e6, 10.0, tab.packed))
    assert flag == 2.0  # beyond the table's reach on both sides
    flag, q, it, _, _ = (float(v) for v in root(3.0, 10.0, tab.packed))
    assert flag == 0.0 and it >= 1
    qf = float(beta.residual_function(model, 32)(q, 10.0)[0])
    assert abs(qf - 3.0) <= 1e-11 * 3.0


def test_numpy_scalars_take_the_compiled_path(monkeypatch):
    model, _ = _fast("cartpole")
    want = beta.plan_beta(model, 3.0, 10.0)

    def reference(*args, **kwargs):
        raise AssertionError("the reference path ran")

    monkeypatch.setattr(beta, "_attempt", reference)
    got = beta.plan_beta(model, np.float64(3.0), np.float64(10.0), check_tol=np.float64(1e-6))
    assert got.success and got.q_max == want.q_max and type(got.shift) is float
    np.testing.assert_array_equal(got.residual, want.residual)
