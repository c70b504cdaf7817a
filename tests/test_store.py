import math
import os
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pdfbench import models
from pdfbench.harness import store as store_mod
from pdfbench.harness.store import (
    APPLICATION_ID,
    SCHEMA_VERSION,
    STORE_NAME,
    Store,
    canonical_json,
    case_key,
)
from pdfbench.harness.sweep import case_config, planner_options, sweep

EXE = [sys.executable, "-m", "pdfbench"]

_floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _config(**over):
    base = {
        "system": "cartpole",
        "planner": "beta",
        "shift": 1.5,
        "T": 10.0,
        "version": "x",
        "params": {"l": 0.1, "m": 1.0},
    }
    return {**base, **over}


def _row(**over):
    row = dict.fromkeys(store_mod.MEASURED, math.nan)
    row.update(success=True, message="ok", status="converged", J=1.25, repeat=3)
    row.update(iterations=4, n_grid=32, params="{}")
    return {**row, **over}


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=5), _floats, min_size=1, max_size=6))
def test_case_key_ignores_key_order_and_sees_every_value(params):
    a = _config(params=params)
    b = _config(params=dict(reversed(list(params.items()))))
    assert case_key(a) == case_key(b) and canonical_json(a) == canonical_json(b)
    for name, value in params.items():  # a different float in any place: another case
        other = value + 1.0 if abs(value) < 1e15 else value / 2
        assert case_key(_config(params={**params, name: other})) != case_key(a)
    # floats are written exactly: the JSON reads back to the same numbers
    assert store_mod.json.loads(canonical_json(a))["params"] == params


def test_case_key_rejects_non_finite():
    with pytest.raises(ValueError, match="canonical"):
        case_key(_config(T=math.nan))


def test_case_config_covers_the_whole_configuration(monkeypatch):
    m = models.cartpole()
    base = case_key(case_config(m, "ocp", 2.0, 10.0, 3))
    variants = [
        case_config(m, "ocp", 2.0, 5.0, 3),  # T
        case_config(m.with_params(l=0.2), "ocp", 2.0, 10.0, 3),  # a parameter
        case_config(m, "beta", 2.0, 10.0, 3),  # planner
        case_config(m, "ocp", 2.0, 10.0, 1),  # timed repetitions
        case_config(m, "ocp", 2.0, 10.0, 3, qb_bound=0.5),  # bound
        case_config(m, "ocp", 2.5, 10.0, 3),  # shift
        case_config(models.ballbot(), "ocp", 2.0, 10.0, 3),  # system
    ]
    keys = {case_key(c) for c in variants}
    assert len(keys) == len(variants) and base not in keys
    monkeypatch.setattr(store_mod, "__version__", "9.9.9")
    assert case_key(case_config(m, "ocp", 2.0, 10.0, 3)) != base
    # the planners' grids and tolerances are part of the key
    assert {"N", "substeps", "tol", "qb_bound"} <= set(planner_options("ocp"))
    assert {"nodes", "check_steps"} <= set(planner_options("beta"))
    # the same point of two grids computed differently is one case
    assert case_key(case_config(m, "beta", 0.1 + 0.2, 10.0, 3)) == case_key(
        case_config(m, "beta", 0.3, 10.0, 3)
    )


def test_store_round_trip_and_schema(tmp_path):
    path = tmp_path / "sub" / STORE_NAME
    with Store(path) as s:
        cfg = _config()
        key = case_key(cfg)
        assert s.claim(key) == "claimed"
        qb = np.linspace(-1.0, 1.0, 1001) ** 3
        s.finish(key, cfg, _row(q_max=math.nan, residual_norm=3e-9), qb)
        assert s.claim(key) == "done" and s.claims() == []
        r = s.results([key, "missing"])
    assert list(r) == [key]
    got = r[key]
    assert got["J"] == 1.25 and math.isnan(got["q_max"]) and got["residual_norm"] == 3e-9
    assert got["success"] is True and got["n_computed"] == 1 and got["config"] == cfg
    assert np.array_equal(got["qb_samples"], qb)
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert con.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_a_multi_line_message_is_stored_on_one_line(tmp_path):
    # a plugin's exception text spanning lines split the CSV records of a study
    with Store(tmp_path / STORE_NAME) as s:
        cfg = _config()
        key = case_key(cfg)
        s.finish(key, cfg, _row(message="error: ValueError: first\n  second\r\nthird"), None)
        got = s.results([key])[key]
        frame = s.frame()
    assert got["message"] == "error: ValueError: first second third"
    assert frame["message"].tolist() == [got["message"]]


def test_claims_block_live_processes_and_are_taken_over(tmp_path):
    path = tmp_path / STORE_NAME
    key = case_key(_config())
    a, b = Store(path), Store(path)
    assert a.claim(key) == "claimed"
    assert b.claim(key) == "busy"  # same host, live pid (ours), other token
    a.release([key])
    assert b.claim(key) == "claimed"
    b.close()
    # a claim left by a process that no longer exists is taken over at once
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    con = sqlite3.connect(path)
    con.execute("UPDATE claims SET pid = ?, token = 'gone'", (dead.pid,))
    con.commit()
    assert a.claim(key) == "claimed"
    # an old claim of a live process is taken over after claim_timeout
    con.execute("UPDATE claims SET token = 'old', pid = ?, claimed_at = ?", (os.getpid(), 0.0))
    con.commit()
    con.close()
    assert Store(path, claim_timeout=1e12).claim(key) == "busy"
    assert Store(path, claim_timeout=60.0).claim(key) == "claimed"
    a.close()


def test_recomputing_counts_and_fresh_after(tmp_path):
    with Store(tmp_path / STORE_NAME) as s:
        cfg = _config()
        key = case_key(cfg)
        s.claim(key)
        s.finish(key, cfg, _row(J=1.0), None)
        later = time.time() + 1.0
        assert s.claim(key) == "done"
        assert s.claim(key, fresh_after=later) == "claimed"  # older result: recompute
        s.finish(key, cfg, _row(J=2.0), None)
        got = s.results([key])[key]
    assert got["J"] == 2.0 and got["n_computed"] == 2 and got["qb_samples"] is None


def _other_db(path):
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()


def _format(version):
    def make(path):
        with Store(path):
            pass
        con = sqlite3.connect(path)
        con.execute(f"PRAGMA user_version = {version}")
        con.commit()
        con.close()

    return make


def _truncated(path):
    with Store(path) as s:  # enough rows to span many pages
        for i in range(40):
            cfg = _config(shift=float(i))
            s.claim(case_key(cfg))
            s.finish(case_key(cfg), cfg, _row(), np.zeros(1001))
    with open(path, "r+b") as f:  # WAL checkpointed on close: cut the main file in half
        f.truncate(os.path.getsize(path) // 2)


def _scribbled(path):
    _truncated(path)
    with open(path, "r+b") as f:
        f.seek(4096 + 100)
        f.write(os.urandom(3000))


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda p: p.write_bytes(os.urandom(8192)), "not a pdfbench store"),
        (lambda p: p.write_text("planner,shift\nbeta,1.0\n"), "not a pdfbench store"),
        (_other_db, "another program"),
        (_format(0), "older pdfbench"),
        (_format(SCHEMA_VERSION + 1), "newer pdfbench"),
        (_truncated, "damaged"),
        (_scribbled, "damaged"),
    ],
    ids=["random", "csv", "other-db", "older", "newer", "truncated", "scribbled"],
)
def test_bad_store_is_one_line_error_naming_the_file(tmp_path, damage, words):
    path = tmp_path / STORE_NAME
    damage(path)
    with pytest.raises(ValueError, match=words) as e:
        Store(path).results([case_key(_config(shift=1.0))])
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ValueError, match=words):
        sweep(models.cartpole(), [1.0], planners=("beta",), out=tmp_path / "s.csv")
    r = subprocess.run(
        [*EXE, "sweep", "--system", "cartpole", "--shifts", "0:1:2", "--planners", "beta"]
        + ["--out", str(tmp_path), "--resume", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("pdfbench: error: ") and str(path) in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not list(tmp_path.glob("sweep_cartpole*.csv"))


def test_a_batch_commits_once_and_keeps_finished_cases_when_interrupted(tmp_path):
    """Store.batch: one transaction for a chunk; a Ctrl-C inside it loses no finished case."""
    path = tmp_path / STORE_NAME
    cfgs = [_config(shift=float(i)) for i in range(4)]
    keys = [case_key(c) for c in cfgs]
    with Store(path) as s:
        with s.batch():
            assert [s.claim(k) for k in keys] == ["claimed"] * 4
            other = sqlite3.connect(path, timeout=0.05)
            with pytest.raises(sqlite3.OperationalError, match="locked"):
                other.execute("BEGIN IMMEDIATE")  # one write transaction holds the batch
            other.close()
        with pytest.raises(KeyboardInterrupt), s.batch():
            s.finish(keys[0], cfgs[0], _row(), None)
            s.finish(keys[1], cfgs[1], _row(), None)
            raise KeyboardInterrupt
        assert sorted(s.results(keys)) == sorted(keys[:2])
        assert [s.claim(k) for k in keys[:2]] == ["done", "done"]
