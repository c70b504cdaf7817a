"""Crash isolation and time limits of sweeps and studies (issue 22).

The test planners live in a module written into ``tmp_path``; spawned worker processes
find them through an entry point of a ``.dist-info`` beside it (on ``PYTHONPATH``), this
process through :func:`pdfbench.register_planner`.
"""

from __future__ import annotations

import importlib
import sys
import time

import pytest

import pdfbench
from pdfbench.harness import sweep as sweep_mod
from pdfbench.harness.executors import CaseTimeout, IsolatedPool, WorkerDied
from pdfbench.models import make

PLANNERS_SRC = """
import ctypes
import os
import sys
import time

from pdfbench.planning import plan_beta


def hang(model, shift, T, *, qb_bound=None, verbose=False):
    time.sleep(600)


def crashy(model, shift, T, *, qb_bound=None, verbose=False):
    ctypes.string_at(0)


def exiter(model, shift, T, *, qb_bound=None, verbose=False):
    sys.exit(0)


def interrupter(model, shift, T, *, qb_bound=None, verbose=False):
    raise KeyboardInterrupt


def flaky(model, shift, T, *, qb_bound=None, verbose=False):
    if os.path.exists(os.environ["ISO_BROKEN"]):
        raise RuntimeError("not fixed yet")
    return plan_beta(model, shift, T, qb_bound=qb_bound)
"""

NAMES = ("hang", "crashy", "exiter", "interrupter", "flaky")


@pytest.fixture
def planners(tmp_path, monkeypatch):
    list(pdfbench.PLANNERS)  # installed plugins loaded here first: ours are registered below
    (tmp_path / "isoplanners.py").write_text(PLANNERS_SRC)
    dist = tmp_path / "iso_planners-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: iso-planners\nVersion: 1.0\n")
    eps = "".join(f"{n} = isoplanners:{n}\n" for n in NAMES)
    (dist / "entry_points.txt").write_text("[pdfbench.planners]\n" + eps)
    monkeypatch.syspath_prepend(str(tmp_path))
    old = [p for p in (sys.modules.get("os").environ.get("PYTHONPATH"),) if p]
    monkeypatch.setenv("PYTHONPATH", ":".join([str(tmp_path), *old]))
    monkeypatch.setenv("ISO_BROKEN", str(tmp_path / "broken"))
    sys.modules.pop("isoplanners", None)
    mod = importlib.import_module("isoplanners")
    for n in NAMES:
        pdfbench.register_planner(n, getattr(mod, n), replace=True)
    yield mod
    sys.modules.pop("isoplanners", None)


def _row(df, planner):
    rows = df[df["planner"] == planner]
    assert len(rows) == 1, df
    return rows.iloc[0]


def test_hanging_planner_times_out(planners):
    model = make("cartpole")
    t0 = time.monotonic()
    df = sweep_mod.sweep(
        model,
        [1.0],
        planners=("beta", "hang"),
        repeat={"beta": 1},
        timeout=2,
        progress=False,
    )
    assert time.monotonic() - t0 < 30
    r = _row(df, "hang")
    assert not r["success"] and r["status"] == "timeout"
    assert r["message"] == "timed out after 2 s"
    assert _row(df, "beta")["status"] != "crashed"  # computed beside it (2 s: not timed)


def test_segfault_is_a_failed_row_and_the_others_are_kept(planners):
    model = make("cartpole")
    shifts = [1.0, 2.0, 3.0]
    df = sweep_mod.sweep(
        model,
        shifts,
        planners=("beta", "crashy"),
        repeat={"beta": 1},
        workers=2,
        progress=False,
    )
    assert len(df) == 6
    crashed = df[df["planner"] == "crashy"]
    assert (crashed["status"] == "crashed").all() and not crashed["success"].any()
    msg = crashed[crashed["shift"] == 1.0]["message"].iloc[0]
    assert msg == "worker died: SIGSEGV while computing planner crashy at shift 1"
    assert df[df["planner"] == "beta"]["success"].all()
    # the numbers do not depend on the isolation
    alone = sweep_mod.sweep(model, shifts, planners=("beta",), repeat={"beta": 1}, progress=False)
    assert list(df[df["planner"] == "beta"]["J"]) == list(alone["J"])


def test_sys_exit_and_keyboard_interrupt_in_a_planner_are_failed_rows(planners):
    model = make("cartpole")
    df = sweep_mod.sweep(
        model,
        [1.0],
        planners=("beta", "exiter", "interrupter"),
        repeat={"beta": 1},
        progress=False,
    )
    assert _row(df, "exiter")["message"] == "planner called sys.exit(0)"
    assert not _row(df, "exiter")["success"]
    assert _row(df, "interrupter")["message"] == "planner raised KeyboardInterrupt"
    assert _row(df, "beta")["success"]


def test_retry_failed_recomputes_a_failed_row(planners, tmp_path):
    model = make("cartpole")
    (tmp_path / "broken").write_text("")
    args = dict(planners=("beta", "flaky"), repeat={"beta": 1}, progress=False)
    store = tmp_path / "s.sqlite"
    df = sweep_mod.sweep(model, [1.0], store=store, **args)
    assert _row(df, "flaky")["status"] == "error"
    (tmp_path / "broken").unlink()
    again = sweep_mod.sweep(model, [1.0], store=store, resume=True, **args)
    assert _row(again, "flaky")["status"] == "error"  # resume keeps failed rows
    fixed = sweep_mod.sweep(model, [1.0], store=store, resume=True, retry_failed=True, **args)
    assert _row(fixed, "flaky")["success"]
    assert _row(fixed, "beta")["J"] == _row(df, "beta")["J"]  # not recomputed


def _sleep(s):
    time.sleep(s)
    return s


def _segv():
    import ctypes

    ctypes.string_at(0)


def test_isolated_pool_survives_timeouts_and_crashes():
    with IsolatedPool(2, timeout=3) as pool:
        slow, crash, quick = pool.submit(_sleep, 60), pool.submit(_segv), pool.submit(_sleep, 0)
        with pytest.raises(WorkerDied, match="SIGSEGV"):
            crash.result(30)
        assert quick.result(30) == 0
        with pytest.raises(CaseTimeout, match="timed out after 3 s"):
            slow.result(30)
        assert pool.submit(_sleep, 0.1).result(30) == 0.1


def test_study_keeps_every_row_past_a_crash_and_a_hang(planners):
    from pdfbench.studies import space

    cfg = space.config_of(
        {
            "study": {"name": "iso", "kind": "planning", "system": "cartpole"},
            "grid": {"shift": [1.0, 2.0], "planners": ["beta", "crashy", "hang"]},
        },
        "iso",
    )
    df = space.run(cfg, workers=2, timeout=5, progress=False)
    assert len(df) == 6
    by = df.set_index(["planner", "shift"])
    assert by.loc[("beta", 1.0), "success"], by.loc[("beta", 1.0), "message"]
    assert by.loc[("beta", 2.0), "success"], by.loc[("beta", 2.0), "message"]
    assert by.loc[("crashy", 2.0), "message"] == (
        "worker died: SIGSEGV while computing planner crashy at shift 2"
    )
    assert by.loc[("hang", 1.0), "message"] == "timed out after 5 s"
    assert by.loc[("hang", 1.0), "status"] == "timeout"


def test_a_broken_plugin_warns_once_and_only_when_used(tmp_path):
    import os
    import subprocess

    dist = tmp_path / "broken_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[pdfbench.planners]\nbroken = no_such_module_xyz:plan\n"
        "nope = no_such_module_xyz:nope\n"
        "[pdfbench.systems]\nghost = no_such_module_xyz:ghost\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.getcwd()]))

    def stderr(code):
        out = subprocess.run(
            [sys.executable, "-c", "import pdfbench\n" + code],
            capture_output=True,
            text=True,
            env=env,
        )
        return [ln for ln in out.stderr.splitlines() if ln.strip()]

    assert stderr("pdfbench.PLANNERS['beta']; pdfbench.models.make('cartpole')") == []
    lines = stderr("list(pdfbench.PLANNERS); list(pdfbench.PLANNERS)")
    assert len(lines) == 1 and "'broken'" in lines[0] and "'nope'" in lines[0], lines
    lines = stderr("'broken' in pdfbench.PLANNERS")
    assert len(lines) == 1 and "'broken'" in lines[0] and "'nope'" not in lines[0], lines
    lines = stderr("'ghost' in pdfbench.SYSTEMS")
    assert len(lines) == 1 and "'ghost'" in lines[0] and "broken-plugin" in lines[0], lines


def test_a_lost_dask_scheduler_is_one_line_and_keeps_the_store(tmp_path):
    import concurrent.futures as cf
    import types

    from pdfbench.harness.executors import DaskExecutor, ExecutorLost
    from pdfbench.harness.store import Store

    class Gone(cf.Executor):  # a scheduler that was killed: every future is cancelled
        def __init__(self, **options):  # Client.get_executor's options (pure=...)
            pass

        def submit(self, fn, /, *args, **kwargs):
            fut = cf.Future()
            fut.cancel()
            return fut

    client = types.SimpleNamespace(
        status="closed",
        scheduler=types.SimpleNamespace(address="tcp://host:8786"),
        get_executor=Gone,
        nthreads=lambda: {"w": 1},
    )
    model, store = make("cartpole"), tmp_path / "s.sqlite"
    sweep_mod.sweep(
        model, [1.0], planners=("beta",), repeat={"beta": 1}, store=store, progress=False
    )
    with pytest.raises(ExecutorLost) as err:
        sweep_mod.sweep(
            model,
            [1.0, 2.0],
            planners=("beta",),
            repeat={"beta": 1},
            store=store,
            resume=True,
            executor=DaskExecutor(client),
            progress=False,
        )
    assert "\n" not in str(err.value) and "tcp://host:8786" in str(err.value)
    with Store(store) as st:
        assert len(st.frame()) == 1 and st.claims() == []
