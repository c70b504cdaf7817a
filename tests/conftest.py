"""Shared fixtures, and the fast tier (``python -m pytest -m fast``).

The fast tier is a developer's loop, under a minute on two cores: whole modules that run
in seconds (``FAST_MODULES``) plus single tests marked ``@pytest.mark.fast`` elsewhere.
It never replaces the default run, which CI executes in full.
"""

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


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in FAST_MODULES:
            item.add_marker(pytest.mark.fast)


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
