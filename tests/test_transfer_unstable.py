"""plan_transfer on open-loop-unstable systems: verified segment-wise, not by one replay."""

import numpy as np

from pdfbench import Problem
from pdfbench.models import make
from pdfbench.planning import plan_transfer, run_planner
from pdfbench.planning.verifier import check_plan


def test_a_transfer_on_the_inverted_cartpole_is_verified_by_the_one_verifier():
    m = make("inverted_cartpole")
    x0, xf = np.zeros(4), np.array([1.0, 0.0, 0.0, 0.0])
    p = plan_transfer(m, x0, xf, 10.0)
    assert p.success and "verified segment-wise" in p.message
    assert "open-loop replay" in p.message  # the divergence is reported, not a verdict
    found = check_plan(Problem(m, 10.0, x0=x0, xf=xf), p)  # the verifier, independently
    assert found.ok and np.max(np.abs(p.residual)) <= 1e-6
    assert run_planner("transfer", m, 1.0, 10.0).success  # the registered planner too


def test_a_transfer_the_verifier_refuses_keeps_its_failure():
    m = make("inverted_cartpole")
    p = plan_transfer(m, np.zeros(4), (1.0, 0.0, 0.0, 0.0), 10.0, check_tol=1e-15, refine=0)
    assert not p.success and p.status == "check failed"
    assert "the segment-wise simulation of the full model misses the plan's states" in p.message
