"""A Beta plan that fails its check says why by its status: CHECK_FAILED or SYMMETRY_FAILED."""

import math

import casadi as ca
import pytest

from pdfbench import models
from pdfbench.planning import plan_beta
from pdfbench.planning.status import CHECK_FAILED, STATUSES, SYMMETRY_FAILED

pytestmark = pytest.mark.fast


def test_a_system_that_violates_condition_19_fails_by_status_and_is_not_retried():
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T = 0.5 * dq[0] ** 2 + 0.5 * dq[1] ** 2
    V = q[0] * (q[1] + 0.5 * q[1] ** 2)  # q_f'' = -(theta + theta^2 / 2): not odd about T/2
    m = models.from_lagrangian("lopsided", T, V, q, dq, (0.0, 1.0))
    p = plan_beta(m, 2.0)
    assert not p.success and p.status == SYMMETRY_FAILED
    assert "symmetry condition (19)" in p.message and p.n_grid == 32  # no finer retry
    assert SYMMETRY_FAILED in STATUSES


def test_a_check_that_fails_on_a_good_system_is_check_failed_after_the_retries():
    m = models.make("cartpole")
    p = plan_beta(m, 6 * math.pi, 10.0, nodes=8, check_tol=1e-14)
    assert not p.success and p.status == CHECK_FAILED and p.n_grid == 1024
