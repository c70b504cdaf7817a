"""``solver_options``: user IPOPT options on every IPOPT entry point (issue 23, task 1).

Each entry point must pass the options to IPOPT over pdfbench's defaults, refuse a name or
value IPOPT refuses (one line naming it, before any solve), refuse a non-mapping or an
unhashable value by type, and keep solvers with different options apart in the cache.
"""

import dataclasses
import pickle

import numpy as np
import pytest

from pdfbench.planning import (
    Collocation,
    HermiteSimpson,
    MultipleShooting,
    Problem,
    solve,
)
from pdfbench.planning import ocp as ocp_mod
from pdfbench.planning.ocp import ipopt_options, plan_ocp
from pdfbench.planning.shooting import plan_shooting
from pdfbench.planning.transfer import plan_transfer, transfer_planner
from pdfbench.validation import InputError, InputTypeError

SHIFT, T = 0.5, 10.0


def _ocp(m, **kw):
    return plan_ocp(m, SHIFT, T, guess="zero", refine=0, **kw)


def _ocp_shooting(m, **kw):
    return plan_ocp(m, SHIFT, T, method="shooting", N=20, refine=0, **kw)


def _shooting(m, **kw):
    return plan_shooting(m, SHIFT, T, N=4, **kw)


def _transfer(m, **kw):
    return plan_transfer(m, np.zeros(4), [SHIFT, 0.0, 0.0, 0.0], T, N=20, refine=0, **kw)


def _transfer_planner(m, **kw):
    return transfer_planner(m, SHIFT, T, N=20, **kw)


def _method(cls, **fixed):
    def run(m, solver_options=None):
        return solve(Problem(m, T, shift=SHIFT), cls(**fixed, solver_options=solver_options))

    run.__name__ = cls.__name__
    return run


ENTRY_POINTS = [
    _ocp,
    _ocp_shooting,
    _shooting,
    _transfer,
    _transfer_planner,
    _method(Collocation),
    _method(MultipleShooting, N=4),
    _method(HermiteSimpson, N=20),
]
IDS = [f.__name__.lstrip("_") for f in ENTRY_POINTS]


@pytest.mark.parametrize("plan", ENTRY_POINTS, ids=IDS)
def test_max_iter_reaches_ipopt(cartpole, plan):
    """max_iter=3 bounds the iterations; max_iter=0 stops IPOPT before its first step."""
    p = plan(cartpole, solver_options={"max_iter": 3})
    assert p.iterations <= 3
    p = plan(cartpole, solver_options={"max_iter": 0})
    assert not p.success
    assert p.status == "Maximum_Iterations_Exceeded"
    assert p.iterations == 0


@pytest.mark.parametrize("plan", ENTRY_POINTS, ids=IDS)
def test_tol_option_solves(cartpole, plan):
    """A valid option leaves a solvable problem solved (and does not poison the cache)."""
    p = plan(cartpole, solver_options={"tol": 1e-10})
    assert p.status in ("Solve_Succeeded", "check failed")  # HermiteSimpson N=20: coarse
    assert p.iterations > 0


@pytest.mark.parametrize("plan", ENTRY_POINTS, ids=IDS)
def test_unknown_option_is_refused_in_one_line(cartpole, plan):
    with pytest.raises(InputError) as err:
        plan(cartpole, solver_options={"no_such_option": 1})
    text = str(err.value)
    assert "\n" not in text
    assert "no_such_option" in text
    assert text.startswith("solver_options")


@pytest.mark.parametrize("plan", ENTRY_POINTS, ids=IDS)
def test_non_mapping_is_a_type_error(cartpole, plan):
    with pytest.raises(InputTypeError, match="solver_options must be a mapping"):
        plan(cartpole, solver_options=[("max_iter", 3)])


@pytest.mark.parametrize(
    "options, kind, words",
    [
        ({"tol": -1.0}, InputError, "tol"),  # IPOPT's own range check
        ({"mu_strategy": "bogus"}, InputError, "mu_strategy"),
        ({"max_iter": "many"}, InputError, "max_iter"),  # CasADi's type check
        ({"tol": [1e-8]}, InputTypeError, "tol"),  # not a hashable scalar
        ({"tol": float("nan")}, InputError, "NaN"),
        ({3: 1}, InputTypeError, "names"),
        ({"max_iter": 2, "no_such_option": 1}, InputError, "no_such_option"),
    ],
)
def test_bad_options(options, kind, words):
    with pytest.raises(kind) as err:
        ipopt_options(options)
    assert "\n" not in str(err.value)
    assert words in str(err.value)


def test_options_are_sorted_pairs_of_scalars():
    out = ipopt_options({"tol": 1e-9, "max_iter": np.int64(5), "mu_strategy": "monotone"})
    assert out == (("max_iter", 5), ("mu_strategy", "monotone"), ("tol", 1e-9))
    assert type(out[0][1]) is int
    hash(out)
    assert ipopt_options(None) == () == ipopt_options({})


def test_user_value_wins_over_defaults():
    opts = ocp_mod._opts(1e-10, 1000, False, (("mu_strategy", "monotone"), ("tol", 1e-6)))
    assert opts["ipopt"]["mu_strategy"] == "monotone"
    assert opts["ipopt"]["tol"] == 1e-6
    assert opts["ipopt"]["linear_solver"] == "mumps"  # the other defaults stay


def test_options_are_part_of_the_cache_key(cartpole):
    plain = ocp_mod._colloc_solver(cartpole, 8, 7, 1e-10, 1000, False)
    capped = ocp_mod._colloc_solver(cartpole, 8, 7, 1e-10, 1000, False, (("max_iter", 0),))
    assert capped is not plain
    assert ocp_mod._colloc_solver(cartpole, 8, 7, 1e-10, 1000, False, ()) is plain
    assert plan_ocp(cartpole, SHIFT, T, solver_options={"max_iter": 0}).status == (
        "Maximum_Iterations_Exceeded"
    )
    assert plan_ocp(cartpole, SHIFT, T).success  # the default solver is untouched


def test_plan_message_records_the_options(cartpole):
    p = plan_ocp(cartpole, SHIFT, T, solver_options={"max_iter": 0})
    assert p.message.endswith("IPOPT options: max_iter=0")
    assert "IPOPT options" not in plan_ocp(cartpole, SHIFT, T).message


def test_methods_store_checked_hashable_options():
    m = Collocation(solver_options={"tol": 1e-9, "max_iter": 50})
    assert tuple(m.solver_options) == (("max_iter", 50), ("tol", 1e-9))
    hash(m)
    finer = m.refined()
    assert finer.solver_options == m.solver_options and finer.N == 16
    assert pickle.loads(pickle.dumps(m)) == m
    assert dataclasses.replace(m, degree=5).solver_options == m.solver_options
    with pytest.raises(InputError, match="no_such_option"):
        MultipleShooting(solver_options={"no_such_option": 1})
    with pytest.raises(InputTypeError):
        HermiteSimpson(solver_options=(("max_iter", 3),))
