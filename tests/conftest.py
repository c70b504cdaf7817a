"""Shared fixtures, and the fast tier (``python -m pytest -m fast``).

The fast tier is a developer's loop, under a minute on two cores: whole modules that run
in seconds (``FAST_MODULES``) plus single tests marked ``@pytest.mark.fast`` elsewhere.
It never replaces the default run, which CI executes in full.
"""

import math
import multiprocessing as mp
import os

import numpy as np
import pytest

from pdfbench import models

#: Test modules that run in seconds in full: every test in them is in the fast tier.
FAST_MODULES = {
    "test_docstrings.py",
    "test_engine.py",
    "test_layers.py",
    "test_render_verdicts.py",
    "test_verdicts.py",
    "test_models.py",
}


#: The longest tests (5 to 60 s each on two cores): kept out of the default run so that
#: it stays under ten minutes, and run by ``nox -s slow`` (``pytest -m slow``): end-to-end
#: runs (docs build, CLI interruptions, plugin installs, figure regeneration) and
#: the heaviest systems and shifts of properties the default run checks on lighter ones.
#: The ``report --verify`` recomputation and every tutorial stay in the default run: CI
#: must run them.
SLOW_TESTS = {
    "test_transfer.py::test_effort_cost_matches_the_rest_to_rest_ocp",
    "test_transfer.py::test_sweep_tabulates_beta_peak_against_the_bounded_optimum",
    "test_transfer.py::test_switch_aligned_mesh_restores_the_order",
    "test_pipeline.py::test_reproduce_stale_recomputes_nothing_when_current",
    "test_pipeline.py::test_a_docstring_comment_or_format_edit_stales_nothing",
    "test_ocp_collocation.py::test_default_plan_reaches_the_continuous_optimum[2-upright_ballbot]",
    "test_ocp_collocation.py::test_default_plan_reaches_the_continuous_optimum[2-inverted_cartpole]",
    "test_ocp_collocation.py::test_active_input_bound[upright_ballbot]",
    "test_plugins.py::test_installed_system_and_planner_appear_in_the_tables",
    "test_plugins.py::test_installed_planner_sweeps_beside_the_builtins",
    "test_figures.py::test_report_draws_every_committed_figure",
    "test_ocp.py::test_optimum_never_costs_more_than_beta[ballbot-kw1-table1]",
    "test_ocp.py::test_optimum_never_costs_more_than_beta[ballbot-kw2-table2]",
    "test_ocp.py::test_quiet_by_default",
    "test_ocp.py::test_coarse_grid_is_refined_until_the_check_passes",
    "test_docs.py::test_docs_build_without_warnings",
    "test_physics.py::test_simulate_friction_and_disturbance_are_lagrangian_forces",
    "test_space.py::test_ctrl_c_on_local_processes_then_resume",
    "test_isolation.py::test_study_keeps_every_row_past_a_crash_and_a_hang",
    "test_contract.py::test_numpy_scalars_accepted_everywhere",
    "test_pareto.py::test_the_study_times_registered_planners_against_the_reference",
    "test_sweep.py::test_cli_sweep_on_local_processes_interrupted_then_resumed",
    "test_lagrangian.py::test_compare_remedies_with_ocp",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in FAST_MODULES:
            item.add_marker(pytest.mark.fast)
        if f"{item.path.name}::{item.name}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True)
def _restore_registries():
    """Undo every planner or system a test registers, so no test sees another's.

    A test that registers a crashing planner must not leave it for a later test that runs
    every registered planner in-process (CI segfaulted on exactly that).
    """
    from pdfbench import plugins
    from pdfbench.planning import registry

    saved = [
        (obj, obj.copy())
        for obj in (
            registry._ENTRIES,
            registry._LOADED,
            registry._DONE,
            registry._BROKEN,
            plugins._SYSTEMS,
        )
    ]
    yield
    for obj, copy in saved:
        obj.clear()
        obj.update(copy)


@pytest.fixture(scope="session")
def cartpole():
    return models.cartpole()


@pytest.fixture(scope="session")
def ballbot():
    return models.ballbot()


#: The Richardson references (``converged_cost``) the default run compares against, in the
#: order it needs them: each costs seconds of solving, and the first of a system tens of
#: seconds of building its two shooting NLPs (N = 200 and 400). When a selected test uses
#: ``continuous_optimum``, one background process at the lowest priority computes them with
#: the same function while the tests before them run, on the core the serial run leaves idle.
PREFETCH = [
    *(("cartpole", k * math.pi, 10.0) for k in range(2, 21, 2)),  # test_ocp: Table I
    ("ballbot", 2 * math.pi, 10.0),  # test_ocp_collocation
    ("ballbot", 20 * math.pi, 10.0),
    ("inverted_cartpole", 20 * math.pi, 10.0),
    ("upright_ballbot", 20 * math.pi, 10.0),
]

_PREFETCHED: dict = {}
_POOL: list = []


def _key(model, shift, T):
    return (model.name, tuple(np.asarray(model.pvec).ravel().tolist()), float(shift), float(T))


def pytest_collection_finish(session):
    if os.environ.get("PDFBENCH_TEST_NO_PREFETCH"):
        return
    if not any("continuous_optimum" in getattr(i, "fixturenames", ()) for i in session.items):
        return
    from concurrent.futures import ProcessPoolExecutor

    from tests.helpers import converged_cost_of

    pool = ProcessPoolExecutor(
        max_workers=1, mp_context=mp.get_context("spawn"), initializer=os.nice, initargs=(19,)
    )
    _POOL.append(pool)
    for system, shift, T in PREFETCH:
        key = _key(models.make(system), shift, T)
        _PREFETCHED[key] = pool.submit(converged_cost_of, system, shift, T)


def pytest_sessionfinish(session):
    for pool in _POOL:
        if not all(f.done() for f in _PREFETCHED.values()):
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()  # a reference no test asked for is not waited for
        pool.shutdown(wait=False)
    _POOL.clear()
    _PREFETCHED.clear()


@pytest.fixture(scope="session")
def continuous_optimum():
    """``converged_cost(model, shift, T)``, computed once per session per (system, parameter
    values, shift, T): the Richardson reference is deterministic, and several test modules
    compare against the same one (the cart-pole at 20 pi), each solve being seconds. A
    reference in :data:`PREFETCH` comes from the background process (the same function on
    the same model), any other is computed here."""
    from pdfbench.planning.ocp import converged_cost

    memo: dict = {}

    def get(model, shift, T=10.0):
        key = _key(model, shift, T)
        if key not in memo:
            future = _PREFETCHED.pop(key, None)
            try:
                if future is None or not (future.running() or future.done()):
                    raise LookupError(key)  # not prefetched, or not started yet
                memo[key] = future.result(timeout=900)
            except Exception:  # computed here, also if the background process failed
                memo[key] = converged_cost(model, shift, T)
        return memo[key]

    return get
