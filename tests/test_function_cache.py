"""The in-process function cache is bounded: least recently used entries are evicted over
all models, a dead model's entries are forgotten, and an evicted entry is rebuilt."""

import gc

import pytest

from pdfbench import cache

pytestmark = pytest.mark.fast


class Owner:
    """Any weakly referenceable object can own entries."""


CALLS: list[int] = []


def _build(owner, n):
    CALLS.append(n)
    return [n]


@pytest.fixture(autouse=True)
def _empty():
    cache.clear()
    CALLS.clear()
    yield
    cache.clear()


def test_least_recently_used_entries_are_evicted(monkeypatch):
    monkeypatch.setenv("PDFBENCH_FUNCTIONS_MAX", "3")
    a, b = Owner(), Owner()
    first = cache.compiled(a, _build, 1)
    cache.compiled(b, _build, 2)
    cache.compiled(a, _build, 3)
    assert cache.compiled(a, _build, 1) is first  # a hit makes 1 the most recent
    cache.compiled(b, _build, 4)  # the budget is 3: evicts 2, the oldest
    assert CALLS == [1, 2, 3, 4]
    cache.compiled(a, _build, 1)
    cache.compiled(a, _build, 3)
    assert CALLS == [1, 2, 3, 4]
    cache.compiled(b, _build, 2)  # evicted, so rebuilt
    assert CALLS == [1, 2, 3, 4, 2]
    assert len(cache._RECENT) == 3


def test_a_dead_model_frees_its_entries_and_their_places(monkeypatch):
    monkeypatch.setenv("PDFBENCH_FUNCTIONS_MAX", "2")
    a, b = Owner(), Owner()
    cache.compiled(a, _build, 1)
    cache.compiled(b, _build, 2)
    del a
    gc.collect()
    assert len(cache._RECENT) == 1
    cache.compiled(b, _build, 3)  # room for it: b's first entry stays
    cache.compiled(b, _build, 2)
    assert CALLS == [1, 2, 3]


@pytest.mark.parametrize("text", ["0", "-4", "many", ""])
def test_a_bad_budget_falls_back_to_the_default(monkeypatch, text):
    monkeypatch.setenv("PDFBENCH_FUNCTIONS_MAX", text)
    assert cache._limit() == cache.FUNCTIONS_MAX
