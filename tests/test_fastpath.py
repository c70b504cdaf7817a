"""The Beta planner's compiled fast path against its reference CasADi path.

Every system of models.SYSTEMS is planned twice: by a model whose fast path is the compiled
C driver and by a twin built with PDFBENCH_NO_COMPILE=1 (the reference path). The two must
give the same plan: the same verdict and message, q_max and J to 1e-12 relative (they are
bit-for-bit equal on this machine: the same operations in the same order, no fused
multiply-adds), the same iterations, the check's residual and peaks to 1e-12 of the
tolerance. Also: the fallbacks (no compiler, a failing compiler), the cache reused by a
fresh process, two processes compiling at once, and the batch against single plans.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pdfbench import models, plan_beta, plan_beta_batch
from pdfbench.planning import beta, native

PI = math.pi
ROOT = Path(__file__).resolve().parents[1]
REL = 1e-12  # q_max, J
FIELDS = ("success", "message", "status", "iterations", "n_grid", "discretisation", "planner")


def _twins(factory):
    """(fast, reference): the same model built twice, the second without the fast path."""
    fast = factory()
    if isinstance(beta.fast_path(fast), str):
        pytest.skip(f"no compiled fast path here: {beta.fast_path(fast)}")
    old = os.environ.get("PDFBENCH_NO_COMPILE")
    os.environ["PDFBENCH_NO_COMPILE"] = "1"
    try:
        ref = factory()
        assert beta.fast_backend(ref) == "casadi: PDFBENCH_NO_COMPILE is set"
    finally:
        if old is None:
            del os.environ["PDFBENCH_NO_COMPILE"]
        else:
            os.environ["PDFBENCH_NO_COMPILE"] = old
    return fast, ref


@pytest.fixture(scope="module")
def twins():
    return {name: _twins(f) for name, f in models.SYSTEMS.items()}


def assert_same(a, b, tol_scale=1.0):
    for f in FIELDS:
        assert getattr(a, f) == getattr(b, f), (f, getattr(a, f), getattr(b, f))
    for f in ("J", "q_max", "shift", "T"):
        x, y = getattr(a, f), getattr(b, f)
        assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=REL, abs=1e-300), f
    # the check's own numbers: to 1e-12 of its tolerance
    tol = 1e-12 * tol_scale * max(1.0, abs(a.shift))
    np.testing.assert_allclose(a.residual, b.residual, rtol=0, atol=tol)
    for f in ("qb_peak", "input_peak"):
        x, y = getattr(a, f), getattr(b, f)
        assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-12), f


SHIFTS = [0.0, 0.3, -0.3, 2 * PI, -6 * PI, 13.7, 20 * PI, -20 * PI, 1e4]


@pytest.mark.parametrize("system", list(models.SYSTEMS))
def test_fast_path_equals_reference_on_every_system(twins, system):
    fast, ref = twins[system]
    assert beta.fast_backend(fast).startswith("compiled: ")
    reach = beta.largest_reachable_shift(ref)
    for s in [*SHIFTS, 0.999 * reach, -0.5 * reach]:
        for verify in (True, False):
            a, b = plan_beta(fast, s, verify=verify), plan_beta(ref, s, verify=verify)
            assert_same(a, b)
    # options the driver is not generated for, and a bound: the same answer either way
    for kw in ({"qb_bound": 0.2}, {"nodes": 64}, {"check_steps": 500}, {"T": 4.0}):
        assert_same(plan_beta(fast, 6 * PI, **kw), plan_beta(ref, 6 * PI, **kw))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    system=st.sampled_from(["cartpole", "ballbot", "inverted_cartpole", "segway"]),
    shift=st.floats(-30 * PI, 30 * PI, allow_nan=False),
    T=st.sampled_from([3.0, 10.0, 17.5]),
    verify=st.booleans(),
)
def test_fast_path_equals_reference_on_many_shifts(twins, system, shift, T, verify):
    fast, ref = twins[system]
    assert_same(plan_beta(fast, shift, T, verify=verify), plan_beta(ref, shift, T, verify=verify))


def test_fast_plan_is_a_complete_plan(twins):
    fast, ref = twins["cartpole"]
    p = plan_beta(fast, 6 * PI)
    assert set(p.__dict__) == beta._PLAN_FIELDS  # exactly Plan's fields, as Plan(...) sets them
    q = dataclasses.replace(p)
    assert repr(q) == repr(p)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.J = 0.0
    t = np.linspace(0, 10, 11)
    np.testing.assert_array_equal(p.sample(t)[0], plan_beta(ref, 6 * PI).sample(t)[0])
    assert p.solve_time_s >= 0.0 and p.check_time_s > 0.0


def test_batch_equals_single_plans(twins):
    for system in ("cartpole", "upright_ballbot"):
        fast, ref = twins[system]
        rng = np.random.default_rng(1)
        shifts = np.concatenate([[0.0, 1e4, -1e4], rng.uniform(-25 * PI, 25 * PI, 300)])
        for verify in (True, False):
            b = plan_beta_batch(fast, shifts, verify=verify)
            for i, s in enumerate(shifts):
                p = plan_beta(ref, float(s), verify=verify)
                assert b.success[i] == p.success
                if p.success or not math.isnan(p.q_max):
                    assert b.q_max[i] == pytest.approx(p.q_max, rel=REL)
                    assert b.J[i] == pytest.approx(p.J, rel=REL)
                else:
                    assert math.isnan(b.q_max[i]) and b.message[i] == p.message
                if verify:
                    np.testing.assert_allclose(b.residual[i], p.residual, rtol=0, atol=1e-12)
        # the large-batch path (two threads) gives the same entries as the small one
        big = np.tile(shifts, 10)
        bb = plan_beta_batch(fast, big, verify=True)
        np.testing.assert_array_equal(bb.q_max, np.tile(b.q_max, 10))
        np.testing.assert_array_equal(
            bb.success, np.tile(plan_beta_batch(fast, shifts, verify=True).success, 10)
        )


def _run(code: str, env: dict) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "PYTHONPATH": str(ROOT), **env},
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


PROBE = """
import json, math, time
t0 = time.perf_counter()
from pdfbench import models, plan_beta
from pdfbench.planning import beta
m = models.cartpole()
t1 = time.perf_counter()
p = plan_beta(m, 6 * math.pi)
t2 = time.perf_counter()
f = beta.fast_path(m)
print(json.dumps({"backend": beta.fast_backend(m), "now": getattr(f, "compiled_now", None),
                  "first_plan_s": t2 - t1, "q_max": p.q_max, "J": p.J, "ok": p.success}))
"""


def test_cache_is_reused_by_a_fresh_process(tmp_path):
    env = {"PDFBENCH_CACHE_DIR": str(tmp_path / "cache")}
    first, second = _run(PROBE, env), _run(PROBE, env)
    if first["backend"].startswith("casadi"):
        pytest.skip(first["backend"])
    assert first["now"] is True and second["now"] is False
    assert first["backend"] == second["backend"]
    assert (first["q_max"], first["J"], first["ok"]) == (second["q_max"], second["J"], True)
    libs = list((tmp_path / "cache").glob("beta-*.so"))
    assert len(libs) == 1 and not list((tmp_path / "cache").glob(".build-*"))


def test_two_processes_compiling_at_once_both_load(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PDFBENCH_CACHE_DIR": str(tmp_path)}
    procs = [
        subprocess.Popen([sys.executable, "-c", PROBE], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [json.loads(p.communicate(timeout=300)[0].strip().splitlines()[-1]) for p in procs]
    assert all(o["ok"] for o in outs) and outs[0]["q_max"] == outs[1]["q_max"]
    assert len(list(tmp_path.glob("beta-*.so"))) == 1


def test_no_compiler_falls_back_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("PDFBENCH_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, gcc or clang on it
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.delenv("PDFBENCH_CC", raising=False)
    monkeypatch.delenv("PDFBENCH_NO_COMPILE", raising=False)
    m = models.cartpole()
    assert native.compiler() == (None, "no C compiler found (set PDFBENCH_CC or CC)")
    assert beta.fast_backend(m) == "casadi: no C compiler found (set PDFBENCH_CC or CC)"
    p = plan_beta(m, 6 * PI)
    assert p.success and p.message.startswith("converged; rest-to-rest verified")
    assert not list(tmp_path.glob("beta-*"))


def test_failing_compiler_warns_and_falls_back(tmp_path, monkeypatch):
    monkeypatch.setenv("PDFBENCH_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("PDFBENCH_CC", "false")  # exits 1
    monkeypatch.delenv("PDFBENCH_NO_COMPILE", raising=False)
    m = models.ballbot()
    with pytest.warns(RuntimeWarning, match="compilation of the fast path failed"):
        why = beta.fast_backend(m)
    assert why.startswith("casadi: compilation of the fast path failed")
    assert plan_beta(m, 2 * PI).success
    assert not list(tmp_path.glob("beta-*.so")) and not list(tmp_path.glob(".build-*"))


def test_no_compile_variable_values(monkeypatch):
    for v in ("1", "yes"):
        monkeypatch.setenv("PDFBENCH_NO_COMPILE", v)
        assert native.compiler() == (None, "PDFBENCH_NO_COMPILE is set")
    for v in ("0", ""):
        monkeypatch.setenv("PDFBENCH_NO_COMPILE", v)
        assert native.compiler()[1] != "PDFBENCH_NO_COMPILE is set"


def test_clear_drops_the_fast_path_lookup():
    from pdfbench.cache import clear

    m = models.cartpole()
    plan_beta(m, 2 * PI)
    assert m in beta._FAST
    clear()
    assert m not in beta._FAST
    assert plan_beta(m, 2 * PI).success and m in beta._FAST


def test_threads_share_a_model_safely(twins):
    from concurrent.futures import ThreadPoolExecutor

    fast, ref = twins["ballbot"]
    shifts = np.linspace(-20 * PI, 20 * PI, 400)
    with ThreadPoolExecutor(4) as ex:
        got = list(ex.map(lambda s: plan_beta(fast, float(s)), shifts))
    for p, s in zip(got, shifts, strict=True):
        q = plan_beta(fast, float(s))
        assert (p.q_max, p.J, p.shift) == (q.q_max, q.J, q.shift)
        np.testing.assert_array_equal(p.residual, q.residual)


def test_a_batch_entry_planned_again_after_its_check_costs_its_final_q_max(twins):
    # On the reference path, an entry whose check misses is planned again by plan_beta
    # (finer quadrature): its J must be that plan's, not the first q_max's (found in
    # review: 62 of 192 batches differed from the compiled path in J alone).
    from pdfbench.planning.shape import beta_cost

    _, ref = twins["cartpole"]
    s = 333.09474181830404
    b = plan_beta_batch(ref, [s], 10.0, verify=True)
    p = plan_beta(ref, s, 10.0)
    assert b.q_max[0] == p.q_max
    assert b.J[0] == p.J == beta_cost(p.q_max, 10.0)
