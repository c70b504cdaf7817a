"""Cases in chunks sized to the work, and studies that sample model parameters (issue 20)."""

import concurrent.futures as cf
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest

from pdfbench.harness.engine import (
    CHUNK_MAX,
    CHUNK_MIN_S,
    CHUNK_TARGET_S,
    _Chunker,
    compute_cases,
    run_chunk,
)
from pdfbench.harness.executors import SerialExecutor, WorkerDied
from pdfbench.harness.progress import counter
from pdfbench.harness.store import MEASURED, Store, case_key
from pdfbench.studies import space

pytestmark = pytest.mark.fast


@dataclass(frozen=True)
class _Case:
    config: dict
    key: str


def _cases(n: int) -> list[_Case]:
    out = []
    for i in range(n):
        config = {"system": "toy", "planner": "p", "shift": float(i), "T": 1.0, "version": 2}
        out.append(_Case(config, case_key(config)))
    return out


def _work(config: dict) -> dict:
    time.sleep(1e-4)
    return {**dict.fromkeys(MEASURED), "success": True, "J": config["shift"]}


class _Recorder(SerialExecutor):
    """Runs in this process and records what each task held; ``bad`` kills its task. It
    stands for a pool: the engine chunks its cases."""

    in_process = False

    def __init__(self, bad=None, timeout=None):
        super().__init__()
        self.sizes, self.bad, self.timeout = [], bad, timeout

    def run(self, cases):
        self.sizes.append(len(cases))
        fut = cf.Future()
        if self.bad is not None and any(c.config["shift"] == self.bad for c in cases):
            fut.set_exception(WorkerDied("worker died: SIGSEGV"))
        else:
            fut.set_result(run_chunk(_work, [c.config for c in cases]))
        return fut


def _run(st, todo, ex, **kw):
    return compute_cases(
        st,
        ex,
        todo,
        submit=lambda e, c: e.run([c]) if e.bad == c.config["shift"] else e.submit(_work, c.config),
        submit_many=lambda e, cs: e.run(cs),
        commit=lambda c, r: st.finish(c.key, c.config, r, None),
        fresh_after=None,
        in_flight=2,
        bar=counter(len(todo), "test", enabled=False),
        **kw,
    )


def test_chunks_grow_to_the_work_and_every_case_is_stored_once(tmp_path):
    todo, ex = _cases(400), _Recorder()
    with Store(tmp_path / "s.sqlite") as st:
        assert _run(st, todo, ex) == 400
        J = st.frame().sort_values("shift")["J"].to_numpy()
    np.testing.assert_array_equal(J, np.arange(400.0))
    assert ex.sizes[0] == 1 and max(ex.sizes) > 10  # measured first, then chunked
    assert sum(ex.sizes) == 400
    assert CHUNK_TARGET_S > 0


def test_chunk_sizes_balance_the_workers_down_to_a_least_work_per_task():
    ch = _Chunker(True)
    assert ch.size(600, 4) == 1  # nothing measured yet
    ch.measured(1, 0.01)  # 10 ms per case
    assert abs(ch.size(600, 4) - CHUNK_TARGET_S / 0.01) <= 1  # the target work per task
    # the last chunks shrink to an even share of what is left (pending / (2 in_flight)) ...
    assert ch.size(160, 4) == 20
    # ... but not below CHUNK_MIN_S of work: a task of one light case costs more than it
    assert abs(ch.size(8, 4) - CHUNK_MIN_S / 0.01) <= 1
    ch.per_case = 1e-6  # microsecond cases: the cap on cases per task
    assert ch.size(10**6, 2) == CHUNK_MAX
    assert _Chunker(False).size(600, 4) == 1  # per-case time limits: one case per task


def test_a_crashed_chunk_is_rerun_case_by_case_and_only_the_culprit_fails(tmp_path):
    todo, ex = _cases(200), _Recorder(bad=150.0)
    failed = []

    def on_failure(c, e):
        failed.append(c.config["shift"])
        return {**dict.fromkeys(MEASURED), "success": False, "message": str(e), "J": np.nan}

    with Store(tmp_path / "s.sqlite") as st:
        assert _run(st, todo, ex, on_failure=on_failure) == 200
        df = st.frame()
    assert failed == [150.0]
    assert len(df) == 200 and int(df["success"].sum()) == 199


def test_an_executor_with_a_time_limit_gets_one_case_per_task(tmp_path):
    todo, ex = _cases(50), _Recorder(timeout=5.0)
    calls = []
    with Store(tmp_path / "s.sqlite") as st:
        n = compute_cases(
            st,
            ex,
            todo,
            submit=lambda e, c: calls.append(1) or e.submit(_work, c.config),
            submit_many=lambda e, cs: pytest.fail("chunked despite a per-case time limit"),
            commit=lambda c, r: st.finish(c.key, c.config, r, None),
            fresh_after=None,
            in_flight=2,
            bar=counter(len(todo), "test", enabled=False),
        )
    assert n == 50 and len(calls) == 50


def _study(tmp_path, sample: str, grid: str = "") -> tuple[dict, pd.DataFrame]:
    path = tmp_path / "s.toml"
    path.write_text(
        '[study]\nkind = "planning"\nsystem = "cartpole"\n'
        f'[grid]\nT = 10.0\nshift = [3.0]\nplanners = ["beta"]\n{grid}'
        f"[sample]\nn = 30\nseed = 7\n{sample}"
    )
    cfg = space.load_study(path)
    return cfg, space.run(cfg, workers=1, resume=False, progress=False)


def test_study_draws_model_parameters_from_a_normal_distribution(tmp_path):
    cfg, df = _study(tmp_path, "params.l = { normal = [0.2, 0.03] }\n")
    rng = np.random.default_rng(7)
    want = rng.normal(0.2, 0.03, 30)
    np.testing.assert_allclose(sorted(df["params.l"]), sorted(want), rtol=1e-11)
    assert df["success"].all()  # every draw is positive here
    assert df["J"].nunique() == 30  # each case planned its own model


def test_a_drawn_parameter_out_of_range_fails_its_case_and_the_study_goes_on(tmp_path):
    cfg, df = _study(tmp_path, "params.mp = { normal = [0.3, 0.5] }\n")
    bad = df[df["params.mp"] <= 0]
    assert len(bad) > 0 and len(bad) < len(df)
    assert (bad["status"] == "invalid").all() and not bad["success"].any()
    assert bad["message"].str.contains("parameter 'mp' of cartpole must be positive").all()
    assert df[df["params.mp"] > 0]["success"].all()


def test_a_drawn_duration_out_of_range_is_an_invalid_case_too(tmp_path):
    # T is drawn as the masses are: a draw the planners refuse is the case's "invalid",
    # not an "error" (which --retry-failed would compute again)
    path = tmp_path / "s.toml"
    path.write_text(
        '[study]\nkind = "planning"\nsystem = "cartpole"\n'
        '[grid]\nshift = [3.0]\nplanners = ["beta"]\n'
        "[sample]\nn = 30\nseed = 7\nT = { normal = [1.0, 2.0] }\n"
    )
    df = space.run(space.load_study(path), workers=1, resume=False, progress=False)
    bad = df[df["T"] <= 0]
    assert len(bad) > 0 and (bad["status"] == "invalid").all() and not bad["success"].any()
    assert bad["message"].str.startswith("invalid drawn T: T = ").all()
    assert (df[df["T"] > 0]["status"] != "invalid").all()


def test_an_unknown_drawn_parameter_is_the_study_s_error(tmp_path):
    with pytest.raises(ValueError, match=r"\[sample\] params.foo: unknown parameter 'foo'"):
        _study(tmp_path, "params.foo = { uniform = [0.1, 0.2] }\n")


def test_a_grid_value_out_of_range_is_the_study_s_error(tmp_path):
    with pytest.raises(ValueError, match="must be positive"):
        _study(tmp_path, "params.mp = { uniform = [0.5, 1.5] }\n", "params.l = [-0.1]\n")


@pytest.mark.parametrize(
    "bad,match",
    [
        ("{ normal = [1.0] }", "normal needs"),
        ("{ normal = [1.0, -0.1] }", "std >= 0"),
        ("{ gamma = [1.0, 1.0] }", "a distribution is"),
    ],
)
def test_bad_distributions_are_refused_in_one_line(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match) as e:
        _study(tmp_path, f"params.mp = {bad}\n")
    assert "\n" not in str(e.value)


def test_a_study_with_invalid_draws_succeeds_in_its_exit_status_and_its_json(tmp_path, capsys):
    # failed cases are results: exit 0 and "success": true agree, "all_succeeded" says more
    import json

    from pdfbench.cli import main

    path = tmp_path / "s.toml"
    path.write_text(
        '[study]\nkind = "planning"\nsystem = "cartpole"\n'
        '[grid]\nT = 10.0\nshift = [3.0]\nplanners = ["beta"]\n'
        "[sample]\nn = 12\nseed = 7\nparams.mp = { normal = [0.3, 0.5] }\n"
    )
    args = ["study", str(path), "--out", str(tmp_path / "o"), "--json", "--no-progress"]
    assert main([*args, "--no-figures"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["success"] and not res["all_succeeded"] and 0 < res["succeeded"] < 12


_CRASH = """
import os, sys, time
sys.path.insert(0, {tests!r})
import test_chunks as t
from pdfbench.harness.executors import SerialExecutor
from pdfbench.harness.store import Store

def work(config):
    if config["shift"] == 12.0:
        os._exit(139)  # the process dies as a segfaulting planner would take it
    return t._work(config)

with Store({store!r}) as st:
    t.compute_cases(
        st, SerialExecutor(), t._cases(20),
        submit=lambda e, c: e.submit(work, c.config),
        submit_many=lambda e, cs: e.submit(t.run_chunk, work, [c.config for c in cs]),
        commit=lambda c, r: st.finish(c.key, c.config, r, None),
        fresh_after=None, in_flight=1, bar=t.counter(20, "crash", enabled=False),
    )
"""


def test_a_case_that_kills_the_process_loses_no_finished_case(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    store = tmp_path / "s.sqlite"
    code = _CRASH.format(tests=str(Path(__file__).parent), store=str(store))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 139, r.stderr
    with Store(store) as st:
        done = sorted(st.frame()["shift"].tolist())
    assert done == [float(i) for i in range(12)]  # every case before the crash, committed
