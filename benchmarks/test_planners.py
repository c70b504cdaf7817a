"""Latency of one plan, Beta and OCP side by side (pytest-benchmark; not a timed test)."""

import math

import pytest

from pdfbench import models, plan_beta, plan_ocp

SYSTEMS = {"cartpole": models.cartpole(), "ballbot": models.ballbot()}
SHIFTS = [2, 10, 20]


@pytest.mark.parametrize("system", SYSTEMS)
@pytest.mark.parametrize("k", SHIFTS)
def test_beta_verified(benchmark, system, k):
    benchmark.group = f"{system}-{k}pi"
    plan = benchmark(plan_beta, SYSTEMS[system], k * math.pi)
    assert plan.success
    benchmark.extra_info["J"] = plan.J


@pytest.mark.parametrize("system", SYSTEMS)
@pytest.mark.parametrize("k", SHIFTS)
def test_beta_unverified(benchmark, system, k):
    benchmark.group = f"{system}-{k}pi"
    plan = benchmark(plan_beta, SYSTEMS[system], k * math.pi, verify=False)
    assert plan.success
    benchmark.extra_info["J"] = plan.J


@pytest.mark.parametrize("system", SYSTEMS)
@pytest.mark.parametrize("k", SHIFTS)
def test_ocp(benchmark, system, k):
    benchmark.group = f"{system}-{k}pi"
    plan = benchmark.pedantic(plan_ocp, (SYSTEMS[system], k * math.pi), rounds=5, warmup_rounds=1)
    assert plan.success
    benchmark.extra_info["J"] = plan.J
