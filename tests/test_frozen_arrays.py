"""Results are frozen values, their arrays included, before and after pickling (found in
review: a plan's residual and xf, and a simulation's arrays, could be written to)."""

import dataclasses
import pickle

import numpy as np
import pytest

from pdfbench import models, plan_beta, plan_ocp, plan_transfer
from pdfbench.control import fat_controller, simulate

pytestmark = pytest.mark.fast


def _arrays(obj) -> dict:
    return {k: v for k, v in vars(obj).items() if isinstance(v, np.ndarray)}


def _all_read_only(obj) -> None:
    found = _arrays(obj)
    assert found
    for name, a in found.items():
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 123.0
        assert not a.flags.writeable, name


@pytest.mark.parametrize("verify", [True, False])
def test_plan_arrays_are_read_only_and_stay_so_when_pickled(verify):
    m = models.cartpole()
    for plan in (plan_beta(m, 1.0, verify=verify), plan_ocp(m, 1.0)):
        assert {"residual", "x0", "xf"} <= set(_arrays(plan))
        _all_read_only(plan)
        _all_read_only(pickle.loads(pickle.dumps(plan)))


def test_a_plans_trajectory_arrays_are_read_only_too():
    # found in review: trajectory.x[:] = 123 changed what the plan samples
    m = models.cartpole()
    for plan in (plan_ocp(m, 1.0), plan_transfer(m, np.zeros(4), [1.0, 0, 0, 0], 3.0)):
        _all_read_only(plan.trajectory)
        _all_read_only(pickle.loads(pickle.dumps(plan)).trajectory)
    # what the collocation trajectory derives on first use, and samples from, too
    plan = plan_ocp(m, 1.0)
    plan.sample(np.array([0.5]))
    for a in plan.trajectory._coefficients:
        with pytest.raises(ValueError, match="read-only"):
            a.flat[0] = 1.0


def test_a_result_copies_an_array_it_is_given_writable_or_a_view():
    p = plan_beta(models.cartpole(), 1.0)
    mine = np.array([1.0, 0.0, 0.0, 0.0])
    q = dataclasses.replace(p, xf=mine)
    mine[0] = 5.0  # the caller's own array stays theirs and writable
    assert q.xf[0] == 1.0 and not q.xf.flags.writeable
    view = mine[:]
    view.flags.writeable = False  # read-only, but its base is the caller's and writable
    q = dataclasses.replace(p, xf=view)
    mine[0] = 7.0
    assert q.xf[0] == 5.0
    m = models.cartpole()
    r = simulate(m, fat_controller(m, (5.0, 5.0, 5.0, 5.0)), np.zeros(4), 0.5)
    u = np.array(r.u)
    s = dataclasses.replace(r, u=u)
    assert u.flags.writeable and not s.u.flags.writeable  # theirs stays writable


def test_simulation_arrays_are_read_only_and_stay_so_when_pickled_or_loaded(tmp_path):
    m = models.cartpole()
    r = simulate(m, fat_controller(m, (5.0, 5.0, 5.0, 5.0)), np.zeros(4), 1.0,
                 reference=plan_beta(m, 0.5, 1.0))  # fmt: skip
    _all_read_only(r)
    _all_read_only(pickle.loads(pickle.dumps(r)))
    _all_read_only(type(r).load(r.save(tmp_path / "r.npz")))


def test_a_batch_and_a_controller_are_frozen_values_too():
    from pdfbench import plan_beta_batch

    m = models.cartpole()
    batch, ctrl = plan_beta_batch(m, [1.0, 2.0], 10.0), fat_controller(m)
    for obj, names in ((batch, ("success", "shift", "q_max", "J", "residual")),
                       (ctrl, ("K", "G_star", "eigs", "W"))):  # fmt: skip
        for back in (obj, pickle.loads(pickle.dumps(obj))):
            for name in names:
                with pytest.raises(ValueError, match="read-only"):
                    getattr(back, name)[0] = 0
