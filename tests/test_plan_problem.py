"""A plan knows the problem it solved: model, T, x0, xf, cost and every bound it was given."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from pdfbench import models
from pdfbench.planning import (
    Collocation,
    Plan,
    Problem,
    plan_beta,
    plan_ocp,
    plan_transfer,
    solve,
)
from pdfbench.planning.shooting import plan_shooting

pytestmark = pytest.mark.fast


@pytest.fixture(scope="module")
def cartpole():
    return models.make("cartpole")


def _same(a: Problem, b: Problem) -> None:
    assert a.model.name == b.model.name and dict(a.model.params) == dict(b.model.params)
    assert a.T == b.T and a.cost == b.cost
    np.testing.assert_array_equal(a.x0, b.x0)
    np.testing.assert_array_equal(a.xf, b.xf)
    assert dict(a.bounds) == dict(b.bounds)


@pytest.mark.parametrize("qb_bound", [None, 0.5])
def test_every_planner_keeps_the_problem_it_was_given(cartpole, qb_bound):
    asked = Problem(cartpole, 10.0, shift=2.0, qb_bound=qb_bound)
    for plan in (
        plan_beta(cartpole, 2.0, 10.0, qb_bound=qb_bound),
        plan_beta(cartpole, 2.0, 10.0, qb_bound=qb_bound, verify=False),
        plan_ocp(cartpole, 2.0, 10.0, qb_bound=qb_bound),
        plan_shooting(cartpole, 2.0, 10.0, qb_bound=qb_bound),
        solve(asked, Collocation()),
    ):
        assert plan.success, plan.message
        _same(plan.problem, asked)


def test_a_transfer_keeps_its_states_cost_and_bounds(cartpole):
    x0, xf = [0.1, 0.0, 0.0, 0.0], [0.6, 0.0, 0.0, 0.0]
    kw = dict(cost="input", input_bounds=(-5.0, 5.0), position_bounds={"s": (-1.0, 1.0)})
    plan = plan_transfer(cartpole, x0, xf, 5.0, **kw)
    assert plan.success, plan.message
    _same(plan.problem, Problem(cartpole, 5.0, x0=x0, xf=xf, **kw))


def test_a_failed_plan_keeps_its_problem_too(cartpole):
    plan = plan_beta(cartpole, 1e3, 1.0, qb_bound=0.3)
    assert not plan.success and plan.trajectory is None
    _same(plan.problem, Problem(cartpole, 1.0, shift=1e3, qb_bound=0.3))


def test_the_bounds_survive_pickle_and_the_plan_file(cartpole, tmp_path):
    plan = plan_ocp(cartpole, 2.0, 10.0, qb_bound=0.5)
    for back in (pickle.loads(pickle.dumps(plan)), Plan.load(plan.save(tmp_path / "p.npz"))):
        assert dict(back.bounds) == {"qb_bound": 0.5}
        _same(back.problem, plan.problem)


def test_a_plan_file_from_before_bounds_loads_with_none(cartpole, tmp_path):
    path = plan_beta(cartpole, 2.0, 10.0, qb_bound=0.5).save(tmp_path / "p.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays.pop("meta")))
    assert meta["fields"]["bounds"] == {"qb_bound": 0.5}
    del meta["fields"]["bounds"]
    old = tmp_path / "old.npz"
    np.savez(old, meta=np.array(json.dumps(meta)), **arrays)
    loaded = Plan.load(old)
    assert dict(loaded.bounds) == {} and loaded.problem.qb_bound is None
