"""The speed claims, measured side by side in one run (`nox -s bench`).

Every case records the J it reached (extra_info), so speed is compared at known accuracy;
benchmarks/summarize.py turns the JSON into records and renders results/performance.md.
"""

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from competitors import python_control_ocp, solve_bvp_beta

import pdfbench
from pdfbench import models, plan_beta, plan_beta_batch, plan_ocp
from pdfbench.cache import clear
from pdfbench.planning.beta import _fast_table, fast_backend, fast_path, residual_function

SYSTEMS = {"cartpole": models.cartpole(), "ballbot": models.ballbot()}
SHIFTS = [2, 10, 20]
CASES = [(s, k) for s in SYSTEMS for k in SHIFTS]


def _tag(benchmark, system, k, case):
    benchmark.group = f"{system}-{k}pi"
    benchmark.extra_info.update(system=system, shift_pi=k, case=case)


@pytest.mark.parametrize("system,k", CASES)
def test_beta(benchmark, system, k):
    _tag(benchmark, system, k, "beta")
    p = benchmark(plan_beta, SYSTEMS[system], k * math.pi)
    assert p.success
    benchmark.extra_info["J"] = p.J


@pytest.mark.parametrize("system,k", CASES)
def test_beta_unverified(benchmark, system, k):
    _tag(benchmark, system, k, "beta_unverified")
    p = benchmark(plan_beta, SYSTEMS[system], k * math.pi, verify=False)
    assert p.success
    benchmark.extra_info["J"] = p.J


@pytest.mark.parametrize("system,k", CASES)
def test_solve_bvp(benchmark, system, k):
    _tag(benchmark, system, k, "solve_bvp")
    J, ok, info = benchmark.pedantic(
        solve_bvp_beta, (SYSTEMS[system], k * math.pi), rounds=5, warmup_rounds=1
    )
    benchmark.extra_info.update(J=J, success=ok, **info)


#: python-control's shooting method takes 45-90 s per case here and never converged in any
#: earlier run: it is measured on the smallest shift only, collocation on every case.
PC_CASES = [(s, k, "collocation") for s, k in CASES] + [
    (s, min(SHIFTS), "shooting") for s in SYSTEMS
]


@pytest.mark.parametrize("system,k,method", PC_CASES)
def test_python_control(benchmark, system, k, method):
    _tag(benchmark, system, k, f"python-control {method}")
    rounds = 1 if method == "shooting" else 3
    J, ok, info = benchmark.pedantic(
        python_control_ocp, (SYSTEMS[system], k * math.pi), kwargs={"method": method}, rounds=rounds
    )
    benchmark.extra_info.update(J=J, success=ok, **info)


@pytest.mark.parametrize("system,k", CASES)
def test_cost_floor(benchmark, system, k):
    """One evaluation of the compiled residual: the least any q_max solver must do."""
    _tag(benchmark, system, k, "residual_eval")
    fn = residual_function(SYSTEMS[system], 32)
    q = plan_beta(SYSTEMS[system], k * math.pi).q_max
    benchmark(fn, q, 10.0)


SHIFTS_10K = np.linspace(0.0, 20 * math.pi, 10000)


@pytest.mark.parametrize("system", SYSTEMS)
def test_batch_10000(benchmark, system):
    benchmark.group = f"batch-{system}"
    benchmark.extra_info.update(system=system, case="batch", n=SHIFTS_10K.size)
    b = benchmark.pedantic(
        plan_beta_batch, (SYSTEMS[system], SHIFTS_10K), rounds=5, warmup_rounds=1
    )
    assert b.success.all()


@pytest.mark.parametrize("system", SYSTEMS)
def test_loop_10000(benchmark, system):
    """The same 10,000 plans as a Python loop of plan_beta(verify=False)."""
    benchmark.group = f"batch-{system}"
    benchmark.extra_info.update(system=system, case="loop", n=SHIFTS_10K.size)
    m = SYSTEMS[system]

    def loop():
        return [plan_beta(m, s, verify=False) for s in SHIFTS_10K]

    out = benchmark.pedantic(loop, rounds=2, warmup_rounds=0)
    assert all(p.success for p in out)


@pytest.mark.parametrize("N", [25, 50, 100, 200, 400])
def test_ocp_scaling(benchmark, N):
    benchmark.group = "ocp-scaling"
    benchmark.extra_info.update(system="cartpole", case="ocp_N", N=N, shift_pi=20)
    p = benchmark.pedantic(
        plan_ocp,
        (SYSTEMS["cartpole"], 20 * math.pi),
        kwargs={"N": N, "method": "shooting"},  # the shooting grid: the collocation default
        rounds=3,  # is N = 8 (benchmarks/test_ocp_performance.py)
        warmup_rounds=1,
    )
    benchmark.extra_info["J"] = p.J


# --- issue 12, targets 1, 2 and 5: the Beta planner's compiled fast path ------------------

#: Every system, for the Beta cases (the OCP and the peers run on the two paper systems).
MORE_SYSTEMS = {n: f() for n, f in models.SYSTEMS.items() if n not in SYSTEMS}
ALL_SYSTEMS = {**SYSTEMS, **MORE_SYSTEMS}
MORE_CASES = [(s, k) for s in MORE_SYSTEMS for k in SHIFTS]
#: About 10 MB of doubles: an operation on it evicts the caches before each timed plan.
BIG = np.random.default_rng(0).standard_normal(10_000_000 // 8)


@pytest.mark.parametrize("system,k", MORE_CASES)
def test_beta_more_systems(benchmark, system, k):
    _tag(benchmark, system, k, "beta")
    p = benchmark(plan_beta, MORE_SYSTEMS[system], k * math.pi)
    assert p.success
    benchmark.extra_info["J"] = p.J


@pytest.mark.parametrize("system,k", MORE_CASES)
def test_beta_unverified_more_systems(benchmark, system, k):
    _tag(benchmark, system, k, "beta_unverified")
    p = benchmark(plan_beta, MORE_SYSTEMS[system], k * math.pi, verify=False)
    assert p.success
    benchmark.extra_info["J"] = p.J


@pytest.mark.parametrize("system", ALL_SYSTEMS)
def test_beta_after_numpy(benchmark, system):
    """Each timed plan follows a 10 MB numpy operation (caches cold)."""
    _tag(benchmark, system, max(SHIFTS), "beta_after_numpy")
    m, s = ALL_SYSTEMS[system], max(SHIFTS) * math.pi
    plan_beta(m, s)

    def setup():
        np.multiply(BIG, 1.0000001, out=BIG)

    p = benchmark.pedantic(plan_beta, (m, s), setup=setup, rounds=400, warmup_rounds=5)
    assert p.success
    benchmark.extra_info["J"] = p.J


@pytest.mark.parametrize("system", SYSTEMS)
def test_beta_after_ocp(benchmark, system):
    """Each timed plan follows an OCP solve of the same problem."""
    _tag(benchmark, system, max(SHIFTS), "beta_after_ocp")
    m, s = SYSTEMS[system], max(SHIFTS) * math.pi
    plan_beta(m, s)

    def setup():
        plan_ocp(m, s)

    p = benchmark.pedantic(plan_beta, (m, s), setup=setup, rounds=25, warmup_rounds=1)
    assert p.success
    benchmark.extra_info["J"] = p.J


def _casadi_twin(system):
    """The system built with PDFBENCH_NO_COMPILE=1: plan_beta's reference CasADi path."""
    old = os.environ.get("PDFBENCH_NO_COMPILE")
    os.environ["PDFBENCH_NO_COMPILE"] = "1"
    try:
        m = models.SYSTEMS[system]()
        assert fast_backend(m).startswith("casadi")
    finally:
        if old is None:
            del os.environ["PDFBENCH_NO_COMPILE"]
        else:
            os.environ["PDFBENCH_NO_COMPILE"] = old
    return m


@pytest.mark.parametrize("system,k", CASES)
def test_beta_casadi(benchmark, system, k):
    """The same verified plan on the reference CasADi path (no compiled code), same run."""
    _tag(benchmark, system, k, "beta_casadi")
    m = _casadi_twin(system)
    p = benchmark(plan_beta, m, k * math.pi)
    assert p.success and p.J == plan_beta(SYSTEMS[system], k * math.pi).J
    benchmark.extra_info["J"] = p.J


def _generated(fast, shift: float, verify: bool):
    """The generated functions' calls alone (root search, then the check), no Plan built."""
    root = _fast_table(fast, 10.0, fast.limit[0])[0]

    def run() -> float:
        fast.x[0], fast.x[1], fast.x[2] = shift, 10.0, 1e-6
        root()
        if verify:
            fast.x[3] = fast.root_out[1]
            fast.verdict()
            return fast.root_out[0] + (1.0 - fast.verdict_out[0])
        return fast.root_out[0]

    return run


@pytest.mark.parametrize("system,k", CASES)
def test_driver(benchmark, system, k):
    """The compiled functions alone (bracket, Newton, check), no Plan built: what the
    verified plan costs without Python."""
    _tag(benchmark, system, k, "driver")
    m = SYSTEMS[system]
    p = plan_beta(m, k * math.pi)
    fast = fast_path(m)
    if isinstance(fast, str):
        pytest.skip(fast)
    # the system's functions take the model's parameter vector (one library per system)
    assert benchmark(_generated(fast, k * math.pi, True)) == 0.0
    benchmark.extra_info["J"] = p.J


@pytest.mark.parametrize("system", SYSTEMS)
def test_driver_unverified(benchmark, system):
    _tag(benchmark, system, max(SHIFTS), "driver_unverified")
    m = SYSTEMS[system]
    plan_beta(m, max(SHIFTS) * math.pi)
    fast = fast_path(m)
    if isinstance(fast, str):
        pytest.skip(fast)
    assert benchmark(_generated(fast, max(SHIFTS) * math.pi, False)) == 0.0


SHIFTS_100K = np.linspace(-20 * math.pi, 20 * math.pi, 100_000)


@pytest.mark.parametrize("system", SYSTEMS)
@pytest.mark.parametrize("verify", [True, False])
def test_batch_100000(benchmark, system, verify):
    case = "batch_verified" if verify else "batch_unverified"
    benchmark.group = f"batch100k-{system}"
    benchmark.extra_info.update(system=system, case=case, n=SHIFTS_100K.size)
    b = benchmark.pedantic(
        plan_beta_batch,
        (SYSTEMS[system], SHIFTS_100K),
        kwargs={"verify": verify},
        rounds=3,
        warmup_rounds=1,
    )
    assert b.success.all()
    # the same results as single plans, on a sample
    for i in range(0, SHIFTS_100K.size, 9973):
        p = plan_beta(SYSTEMS[system], float(SHIFTS_100K[i]), verify=verify)
        assert p.q_max == b.q_max[i] and p.J == b.J[i] and p.success == b.success[i]


@pytest.mark.parametrize("system", SYSTEMS)
def test_first_plan(benchmark, system):
    """The first plan of a fresh model in this process, its compiled library already in the
    user cache: generating the source to find it, loading it, the response table, the plan.
    The model is built in the untimed setup."""
    benchmark.group = "first-plan"
    benchmark.extra_info.update(system=system, case="first_plan")
    plan_beta(models.SYSTEMS[system](), 6 * math.pi)  # fills the user cache if empty

    def setup():
        clear()
        return (models.SYSTEMS[system](), 6 * math.pi), {}

    p = benchmark.pedantic(plan_beta, setup=setup, rounds=7)
    assert p.success
    benchmark.extra_info["backend"] = fast_backend(SYSTEMS[system])


CLI = [sys.executable, "-m", "pdfbench", "plan", "--system", "cartpole", "--shift", "6pi"]


@pytest.fixture(scope="module")
def bytecode(tmp_path_factory):
    """Two private bytecode folders (``PYTHONPYCACHEPREFIX``): ``cached`` holds every module
    the command imports, as an installed Python and ``pip install .`` leave them; ``sources``
    the same without pdfbench's own, which a fresh process then compiles from source (an
    editable install where ``PYTHONDONTWRITEBYTECODE`` is set)."""
    root = tmp_path_factory.mktemp("bytecode")
    cached, sources = root / "cached", root / "sources"
    env = {**os.environ, "PYTHONPYCACHEPREFIX": str(cached)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    subprocess.run(CLI, check=True, capture_output=True, env=env)  # fills both caches
    shutil.copytree(cached, sources)
    package = Path(pdfbench.__file__).resolve().parent
    shutil.rmtree(sources / package.relative_to(package.anchor))
    return cached, sources


def _fresh_process(benchmark, case, prefix):
    benchmark.group = "cold-start"
    benchmark.extra_info.update(system="cartpole", case=case)
    env = {**os.environ, "PYTHONPYCACHEPREFIX": str(prefix), "PYTHONDONTWRITEBYTECODE": "1"}
    benchmark.pedantic(
        subprocess.run, (CLI,), {"check": True, "capture_output": True, "env": env}, rounds=7
    )


def test_cold_cli(benchmark, bytecode):
    """`pdfbench plan --system cartpole --shift 6pi` as a fresh process (user cache filled),
    its bytecode compiled, as an install leaves it."""
    _fresh_process(benchmark, "cold_cli", bytecode[0])


def test_cold_cli_sources(benchmark, bytecode):
    """The same fresh process compiling pdfbench's own sources as it imports them."""
    _fresh_process(benchmark, "cold_cli_sources", bytecode[1])
