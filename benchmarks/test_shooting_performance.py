"""plan_shooting's speed at known accuracy (issue 19): at most 20 ms, |J/J* - 1| <= 1e-9.

Cases: the cart-pole and the ballbot at T = 10 s over the paper's table shifts 2pi..20pi.
The solver is built before the clock (``warmup_rounds``: plan_shooting's cache); the wall
time pytest-benchmark measures is the whole ``plan_shooting`` call (Beta guess, IPOPT, the
exact peak of |q_b|, the plan). Every case records, beside it: ``J``, ``dev`` (J relative
to the continuous optimum J* of ``converged_cost``, the Richardson limit of RK4 shooting at
N = 200 and 400), ``dev_collocation`` (J relative to the default ``plan_ocp``),
``iterations``, ``nlp_eval_s`` (time in the NLP's function evaluations, from IPOPT's
statistics) and ``median_s``. The targets (``TARGET_S``, ``TARGET_DEV``, also in
``pdfbench.studies.bench.CONFIG``) are judged in results/performance.md from the records,
met or missed, not asserted here: a loaded machine must not lose the measurement.
"""

import math

import numpy as np
import pytest

from pdfbench import models, plan_ocp
from pdfbench.planning import shooting as shooting_mod
from pdfbench.planning.ocp import converged_cost
from pdfbench.planning.shooting import plan_shooting

SYSTEMS = {"cartpole": models.cartpole(), "ballbot": models.ballbot()}
SHIFTS = list(range(2, 21, 2))  # multiples of pi: the paper's tables
CASES = [(s, k) for s in SYSTEMS for k in SHIFTS]
TARGET_S = 0.020
TARGET_DEV = 1e-9
_REF: dict = {}


def _ref(system, k):
    if (system, k) not in _REF:
        J, ok = converged_cost(SYSTEMS[system], k * math.pi)
        assert ok
        _REF[system, k] = J
    return _REF[system, k]


def _solver_seconds(m) -> float:
    """Time in NLP function evaluations of the last solve (the NLP the table cases use)."""
    solver = shooting_mod._solver(m, 8, 7, 16, "free", 1e-10, 200, False)
    st = solver.stats()
    keys = [k for k in st if k.startswith("t_wall_nlp")]
    return float(sum(st[k] for k in keys)) if keys else math.nan


@pytest.mark.parametrize("system,k", CASES)
def test_shooting(benchmark, system, k):
    benchmark.group = f"shooting-{system}"
    benchmark.extra_info.update(system=system, shift_pi=k, case="plan_shooting")
    m = SYSTEMS[system]
    p = benchmark.pedantic(plan_shooting, (m, k * math.pi), rounds=25, warmup_rounds=2)
    assert p.success, p.message
    dev = p.J / _ref(system, k) - 1.0
    o = plan_ocp(m, k * math.pi)
    median = float(np.median(benchmark.stats.stats.data))
    benchmark.extra_info.update(
        J=p.J,
        dev=dev,
        dev_collocation=p.J / o.J - 1.0,
        iterations=p.iterations,
        solve_time_s=p.solve_time_s,
        nlp_eval_s=_solver_seconds(m),
        median_s=median,
    )


@pytest.mark.parametrize("system,k", [(s, k) for s in SYSTEMS for k in (2, 10, 20)])
def test_collocation_side_by_side(benchmark, system, k):
    """The default plan_ocp (collocation + its own check) on the same cases, for scale."""
    benchmark.group = f"shooting-{system}"
    benchmark.extra_info.update(system=system, shift_pi=k, case="plan_ocp")
    m = SYSTEMS[system]
    p = benchmark.pedantic(plan_ocp, (m, k * math.pi), rounds=15, warmup_rounds=2)
    assert p.success
    benchmark.extra_info.update(J=p.J, dev=p.J / _ref(system, k) - 1.0, iterations=p.iterations)
