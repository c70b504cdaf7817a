"""Parametric models (issue 20): parameters are inputs of one shared System per definition.

A model from ``with_params`` (or a factory call) binds values to the system its
definition built once; these tests check that this binding plans exactly as a model with
the same values baked into freshly derived expressions, that no per-parameter code or
library is created, and that bad values are refused.
"""

import math
import pickle

import casadi as ca
import numpy as np
import pytest

import pdfbench
from pdfbench import cache, models
from pdfbench.planning import beta, native
from pdfbench.studies.parametric import baked

pytestmark = pytest.mark.fast

#: One changed parameter per built-in system (a length: it moves the plan everywhere).
CHANGES = {
    "cartpole": {"l": 0.23},
    "ballbot": {"l": 0.41, "R": 0.17},
    "hoop_pendulum": {"l": 0.27},
    "segway": {"l": 0.36},
    "inverted_cartpole": {"l": 0.23},
    "upright_ballbot": {"l": 0.41},
}


def _lagrangian_system():
    """A hoop-pendulum-like system from from_lagrangian with symbolic parameters."""
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    sym = {k: ca.SX.sym(k) for k in ("J", "m", "l")}
    T_kin = 0.5 * sym["J"] * dq[0] ** 2 + 0.5 * sym["m"] * sym["l"] ** 2 * dq[1] ** 2
    V = -sym["m"] * 9.81 * sym["l"] * ca.cos(q[1])
    return models.from_lagrangian(
        "lagr", T_kin, V, q, dq, (-1.0, 1.0), params={"J": 0.1, "m": 0.5, "l": 0.2}, symbols=sym
    )


def _same_plan(a, b):
    assert a.success and b.success, (a.message, b.message)
    assert a.J == pytest.approx(b.J, rel=1e-12, abs=0)
    assert a.q_max == pytest.approx(b.q_max, rel=1e-12, abs=0)


@pytest.mark.parametrize("name", list(CHANGES))
def test_with_params_plans_like_a_freshly_derived_model(name):
    m = models.make(name).with_params(**CHANGES[name])
    assert m.system is models.make(name).system  # shared, not rebuilt
    fresh = baked(m)
    assert fresh.system is not m.system and fresh.system.param_names == ()
    for shift in (0.7, -3 * math.pi):
        _same_plan(pdfbench.plan_beta(m, shift, 8.0), pdfbench.plan_beta(fresh, shift, 8.0))
    x, u = np.array([0.1, -0.2, 0.3, 0.4]), 0.7
    np.testing.assert_allclose(m.rhs(x, u).full(), fresh.rhs(x, u).full(), rtol=1e-14)
    assert m.qb_singular == fresh.qb_singular


def test_from_lagrangian_symbols_make_with_params_cheap_and_exact():
    m = _lagrangian_system()
    m2 = m.with_params(l=0.3)  # no factory needed: the parameters are inputs
    assert m2.system is m.system and dict(m2.params) == {"J": 0.1, "m": 0.5, "l": 0.3}
    _same_plan(pdfbench.plan_beta(m2, 2.0, 6.0), pdfbench.plan_beta(baked(m2), 2.0, 6.0))


def test_ocp_on_with_params_matches_a_freshly_derived_model():
    m = models.cartpole(l=0.17)
    a, b = pdfbench.plan_ocp(m, 4 * math.pi), pdfbench.plan_ocp(baked(m), 4 * math.pi)
    assert a.success and b.success
    assert a.J == pytest.approx(b.J, rel=1e-9, abs=0)


def test_no_library_per_parameter_set(tmp_path, monkeypatch):
    monkeypatch.setenv("PDFBENCH_CACHE_DIR", str(tmp_path))
    cache.clear()
    base = models.cartpole()
    if isinstance(beta.fast_path(base), str):
        pytest.skip(beta.fast_path(base))
    plans = [pdfbench.plan_beta(base.with_params(l=0.05 + 0.01 * k), 6.0, 10.0) for k in range(12)]
    assert all(p.success for p in plans)
    assert len({p.J for p in plans}) == 12  # each plan used its own parameters
    assert len(list(tmp_path.glob("beta-*.so"))) == 1
    paths = {beta.fast_path(base.with_params(mp=v)).path for v in (0.5, 2.0)}
    assert paths == {beta.fast_path(base).path}


def test_native_source_is_the_same_for_every_parameter_set():
    a, b = models.ballbot(), models.ballbot(m=3.0, kc=5.0 / 3.0)
    ra = beta.residual_function(a, native.FAST_NODES)
    rb = beta.residual_function(b, native.FAST_NODES)
    assert ra.fn is rb.fn
    assert native.source(a, ra) == native.source(b, rb)
    assert native.identity(a, ra) == native.identity(b, rb)


def test_parameter_values_are_inputs_not_constants():
    m = models.cartpole(l=0.2)
    x = np.array([0, 0, 0.3, 0])
    assert float(m.rhs(x, 1.0)[1]) != float(models.cartpole(l=0.3).rhs(x, 1.0)[1])
    assert m.system.param_names == ("m", "mp", "l", "g")
    np.testing.assert_array_equal(np.asarray(m.pvec).ravel(), [1.0, 1.0, 0.2, 9.8])


def test_pickled_model_shares_the_system():
    m = models.segway(mb=12.0)
    back = pickle.loads(pickle.dumps(m))
    assert back.system is m.system and dict(back.params) == dict(m.params)


@pytest.mark.parametrize(
    "bad,match",
    [
        ({"l": -0.1}, "positive"),
        ({"l": 0.0}, "positive"),
        ({"mp": math.nan}, "positive"),
        ({"g": math.inf}, "positive"),
        ({"zz": 1.0}, "unknown parameter"),
    ],
)
def test_bad_values_are_refused_in_one_line(bad, match):
    with pytest.raises(ValueError, match=match) as e:
        models.cartpole().with_params(**bad)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match=match):
        rename = {"mp": "m", "g": "J"}  # the same kind of value on the other system
        _lagrangian_system().with_params(**{rename.get(k, k): v for k, v in bad.items()})


def test_a_dropped_parameter_set_is_freed_without_the_cyclic_collector():
    # A study worker drops the models it no longer keeps; their compiled-call work
    # arrays must go with them by reference counting, or memory grows until a full
    # collection (the space_random workers grew 172 -> 206 MB before this held).
    import gc
    import weakref

    base = models.make("ballbot")
    pdfbench.plan_beta(base, 1.0, 5.0)  # the system's library loaded
    gc.collect()
    gc.disable()
    try:
        model = base.with_params(l=0.31)
        plan = pdfbench.plan_beta(model, 1.0, 5.0)
        assert plan.success
        fast = beta.fast_path(model)
        assert not isinstance(fast, str)
        gone = [weakref.ref(model), weakref.ref(fast)]
        gone += [weakref.ref(c) for c in (fast.verdict,)]
        del model, plan, fast
        assert [r() for r in gone] == [None] * len(gone)
    finally:
        gc.enable()


def test_the_singular_angle_of_a_new_set_survives_the_eviction_of_mapped_functions():
    # the system keeps at most _MAPS_KEPT mapped functions, evicting the oldest one at a
    # time; after every single eviction a new parameter set must still find its angle
    from pdfbench.models import core

    base = models.make("cartpole")
    assert base.qb_singular == pytest.approx(math.pi / 2)
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [2 * x])
    for n in range(2, core._MAPS_KEPT + 4):
        base.system.mapped(f, n)
        assert base.with_params(l=0.3 + n * 1e-3).qb_singular == base.qb_singular


def test_parameter_sets_of_one_system_share_its_calls_without_mixing_them():
    # Every parameter set of a system runs the same bound calls, each pointing them at its
    # own parameters and tables first: interleaved plans, and plans in threads, must be
    # the plans each set gives alone, all from the compiled calls (None: handed back).
    from concurrent.futures import ThreadPoolExecutor

    base = models.make("cartpole")
    sets = [base.with_params(l=0.2 + 0.05 * i, mp=0.1 + 0.02 * i) for i in range(8)]
    cases = [(m, s) for m in sets for s in (0.7, -1.3, 2.9)]

    def fast(case):
        return beta._fast_call(case[0], case[1], 4.0, None, True, 1e-6)

    alone = [pdfbench.plan_beta(m, s, 4.0) for m, s in cases]
    assert len({beta.fast_path(m).lib.verdict_call.call for m in sets}) == 1
    interleaved = [fast(c) for c in cases[::-1]][::-1]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(fast, cases * 4))
    for got in (
        interleaved,
        *(threaded[k : k + len(cases)] for k in range(0, 4 * len(cases), len(cases))),
    ):
        for a, b in zip(alone, got, strict=True):
            assert a.success and b is not None and b.success
            assert (a.q_max, a.J, a.params) == (b.q_max, b.J, b.params)
            assert np.array_equal(a.residual, b.residual)
    assert len({p.q_max for p in alone}) == len(cases)


@pytest.mark.fast
def test_with_params_through_a_factory_is_checked():
    # a model rebuilt by its factory must be this system at the values asked for
    import dataclasses

    from pdfbench.validation import InputError

    base = models.cartpole()

    def dropping(**params):  # ignores the overrides
        return base

    def another(**params):
        return models.ballbot()

    def honest(**params):
        return models.cartpole(**params)

    m = dataclasses.replace(base, factory=dropping)
    with pytest.raises(InputError, match="unknown parameter 'MP' for 'cartpole'"):
        m.with_params(MP=2.0)
    with pytest.raises(InputError, match="gave mp = 1.0, not the 2.0 asked for"):
        m.with_params(mp=2.0)
    with pytest.raises(InputError, match="returned 'ballbot', not 'cartpole'"):
        dataclasses.replace(base, factory=another).with_params(mp=2.0)
    assert dataclasses.replace(base, factory=honest).with_params(mp=2.0).params["mp"] == 2.0


@pytest.mark.fast
def test_from_lagrangian_refuses_symbols_that_are_not_independent_in_one_line():
    from pdfbench.validation import InputError

    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    sym = {k: ca.SX.sym(k) for k in ("J", "m", "l")}
    T_kin = 0.5 * sym["J"] * dq[0] ** 2 + 0.5 * sym["m"] * sym["l"] ** 2 * dq[1] ** 2
    V = -sym["m"] * 9.81 * sym["l"] * ca.cos(q[1])
    params = {"J": 0.1, "m": 0.5, "l": 0.2}

    def build(symbols):
        return models.from_lagrangian(
            "lagr", T_kin, V, q, dq, (-1.0, 1.0), params=params, symbols=symbols
        )

    cases = [
        ({**sym, "J": q[0]}, "symbols['J'] is the same symbol as q"),
        ({**sym, "l": sym["m"]}, "symbols['l'] is the same symbol as symbols['m']"),
        ({**sym, "m": ca.SX.sym("m")}, "symbols other than q, dq: m (a second symbol named 'm'?)"),
    ]
    for symbols, text in cases:
        with pytest.raises(InputError) as e:
            build(symbols)
        assert text in str(e.value) and "\n" not in str(e.value)
    assert build(sym).params == params
