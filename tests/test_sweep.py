import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from pdfbench import models
from pdfbench.harness import sweep as sweep_mod
from pdfbench.harness.store import STORE_NAME, Store
from pdfbench.harness.sweep import COLUMNS, solve_row, sweep
from pdfbench.parsing import parse_shifts

if sys.platform == "win32":  # pragma: no cover
    pytest.skip("POSIX signals", allow_module_level=True)

PI = math.pi
EXE = [sys.executable, "-m", "pdfbench"]
REP = {"beta": 3, "ocp": 1}


def run(*args):
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=300)


def stored(folder) -> pd.DataFrame:
    with Store(folder / STORE_NAME) as s:
        return s.frame()


def sweep_csvs(folder, system: str) -> list:
    """The sweep CSVs of ``system`` in ``folder``: one per sweep configuration."""
    return sorted(folder.glob(f"sweep_{system}_*.csv"))


def count_rows(path) -> int:
    """Rows in a store another process is writing (0 while it does not exist yet)."""
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT count(*) FROM cases").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def wait_for_rows(path, n, proc, limit=120.0) -> None:
    deadline = time.time() + limit
    while count_rows(path) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "the sweep wrote no rows in time"
        time.sleep(0.01)


def test_parse_shifts():
    s = parse_shifts("0:20pi:41")
    assert s.size == 41 and s[0] == 0 and s[-1] == pytest.approx(20 * PI)
    assert np.allclose(parse_shifts("-2pi:2pi:3"), [-2 * PI, 0, 2 * PI])
    for bad in ("0:20pi", "0:x:4", "0:1:0", "0:1:2.5", "0:1:1"):
        with pytest.raises(ValueError):
            parse_shifts(bad)


def test_sweep_rows_and_failures_kept(tmp_path):
    # 700 m is beyond the Beta plan's reach (singular limit): the row is kept, marked failed.
    out = tmp_path / "s.csv"
    df = sweep(models.cartpole(), [0.0, 4 * PI, 700.0], out=out, repeat=REP, progress=False)
    assert list(df.columns) == list(COLUMNS)
    assert len(df) == 6
    beta = df[df.planner == "beta"].set_index("shift")
    assert bool(beta.loc[4 * PI, "success"]) and not bool(beta.loc[700.0, "success"])
    assert "not reachable" in beta.loc[700.0, "message"]
    assert (df["repeat"] == np.where(df.planner == "beta", 3, 1)).all()
    ok = df[df["shift"] == 4 * PI]
    assert ok["qb_diff_rad"].nunique() == 1 and ok["qb_diff_rad"].iloc[0] < 0.1
    on_disk = pd.read_csv(out)
    assert len(on_disk) == 6 and list(on_disk.columns) == list(COLUMNS)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([STORE_NAME, "s.csv"])
    # a failed case is a result: resuming keeps it instead of computing it again
    again = sweep(models.cartpole(), [0.0, 4 * PI, 700.0], out=out, repeat=REP, resume=True)
    pd.testing.assert_frame_equal(again, df)
    assert (stored(tmp_path)["n_computed"] == 1).all()


def test_sweep_matches_solve_row():
    # the store's view (q_b samples stored per case) gives solve_row's qb_diff_rad exactly
    m = models.cartpole()
    df = sweep(m, [2 * PI], planners=("ocp", "beta"), repeat=REP, progress=False)
    rows = {r["planner"]: r for r in solve_row(m, 2 * PI, 10.0, ("ocp", "beta"), REP)}
    for _, r in df.iterrows():
        assert r["J"] == rows[r["planner"]]["J"]
        assert r["qb_diff_rad"] == rows[r["planner"]]["qb_diff_rad"] > 0


def test_qb_diff_of_a_third_planner_is_its_own_difference_from_the_first():
    # each row's qb_diff_rad is its plan's max |q_b - q_b of the first planner| (the first's
    # row: from the second's), by hand from the plans' own trajectories on the sweep's grid
    m, shift, names = models.cartpole(), 2 * PI, ("beta", "ocp", "poly_test_shape")
    import casadi as ca

    from pdfbench import ShapeBasis, register_planner, run_planner

    odd = ShapeBasis(lambda s: ca.sin(PI * s) ** 2 * (1 - 2 * s), "poly_test_shape")
    register_planner("poly_test_shape", odd, replace=True)
    t = np.linspace(0.0, 10.0, 1001)
    qb = {n: run_planner(n, m, shift, 10.0).sample(t)[0][:, 2] for n in names}
    want = {
        "beta": np.max(np.abs(qb["beta"] - qb["ocp"])),
        "ocp": np.max(np.abs(qb["ocp"] - qb["beta"])),
        "poly_test_shape": np.max(np.abs(qb["poly_test_shape"] - qb["beta"])),
    }
    rows = {r["planner"]: r for r in solve_row(m, shift, 10.0, names, REP)}
    df = sweep(m, [shift], planners=names, repeat=REP, progress=False).set_index("planner")
    for n in names:
        assert rows[n]["qb_diff_rad"] == pytest.approx(want[n], rel=1e-6, abs=1e-12)
        assert df.loc[n, "qb_diff_rad"] == rows[n]["qb_diff_rad"]
    assert want["poly_test_shape"] > 10 * want["beta"]  # a different motion, not beta's diff


def test_sweep_keeps_going_past_an_exception(tmp_path, monkeypatch):
    real = sweep_mod.run_planner

    def flaky(name, model, shift, T, **kw):
        if shift == 2.0:
            raise RuntimeError("boom")
        return real(name, model, shift, T, **kw)

    monkeypatch.setattr(sweep_mod, "run_planner", flaky)
    df = sweep(models.cartpole(), [1.0, 2.0, 3.0], planners=("beta",), out=tmp_path / "e.csv")
    assert df["success"].tolist() == [True, False, True]
    assert df.loc[1, "status"] == "error" and "boom" in df.loc[1, "message"]
    assert len(stored(tmp_path)) == 3


def test_keyboard_interrupt_mid_case_stores_nothing_for_it(tmp_path, monkeypatch):
    real, calls = sweep_mod.run_planner, []

    def interrupted(name, model, shift, T, **kw):
        calls.append(shift)
        if len(calls) == 5:  # during the 2nd of 3 timed solves of the second case
            os.kill(os.getpid(), signal.SIGINT)
        return real(name, model, shift, T, **kw)

    monkeypatch.setattr(sweep_mod, "run_planner", interrupted)
    out, m, shifts = tmp_path / "k.csv", models.cartpole(), [1.0, 2.0, 3.0]
    with pytest.raises(KeyboardInterrupt):
        sweep(m, shifts, planners=("beta",), repeat=REP, out=out, progress=False)
    assert len(calls) == 5  # stopped after the solve in progress, not after the case
    s = stored(tmp_path)
    assert s["shift"].tolist() == [1.0] and s["success"].all()
    with Store(tmp_path / STORE_NAME) as st:
        assert st.claims() == []  # the interrupted case's claim was released
    assert not out.exists()
    monkeypatch.setattr(sweep_mod, "run_planner", real)
    df = sweep(m, shifts, planners=("beta",), repeat=REP, out=out, resume=True)
    assert df["success"].all() and (stored(tmp_path)["n_computed"] == 1).all()


def test_resume_with_changed_T_params_planners_and_grid(tmp_path):
    m, out = models.cartpole(), tmp_path / "c.csv"
    grid5, grid9 = parse_shifts("0:4pi:5"), parse_shifts("0:8pi:9")

    def go(model=m, shifts=grid5, **kw):
        return sweep(model, shifts, out=out, repeat=REP, resume=True, progress=False, **kw)

    a = go(planners=("beta",))
    b = go(planners=("beta",), T=5.0)
    assert (b["T"] == 5.0).all() and (b["J"].iloc[1:] > a["J"].iloc[1:]).all()
    assert (pd.read_csv(out)["T"] == 5.0).all()  # the CSV is this configuration's view
    c = go(model=m.with_params(l=0.2), planners=("beta",))
    assert (c["params"].map(json.loads).map(lambda p: p["l"]) == 0.2).all()
    assert not np.allclose(c["J"].iloc[1:], a["J"].iloc[1:])
    d = go(planners=("beta", "ocp"))
    assert len(d) == 10 and d.duplicated(["planner", "shift"]).sum() == 0
    beta = d[d.planner == "beta"].reset_index(drop=True)
    pd.testing.assert_series_equal(beta["solve_time_s"], a["solve_time_s"])  # not recomputed
    fresh = sweep(m, grid5, planners=("beta", "ocp"), repeat=REP, progress=False)
    assert np.array_equal(d["J"], fresh["J"])
    assert np.array_equal(d["qb_diff_rad"], fresh["qb_diff_rad"])
    e = go(shifts=grid9, planners=("beta",))
    assert len(e) == 9
    kept = e[e["shift"].isin(grid5)].reset_index(drop=True)
    pd.testing.assert_series_equal(kept["solve_time_s"], a["solve_time_s"])
    s = stored(tmp_path)
    assert len(s) == 5 + 5 + 5 + 5 + 4 and (s["n_computed"] == 1).all()
    assert s["key"].is_unique
    # the first grid is still there after the second: nothing discarded, nothing computed
    again = go(planners=("beta",))
    pd.testing.assert_frame_equal(again, a)
    assert len(stored(tmp_path)) == 24
    # without resume, this configuration is computed again and the rest is left alone
    sweep(m, grid5, planners=("beta",), out=out, repeat=REP, progress=False)
    s = stored(tmp_path).set_index("key")["n_computed"]
    assert sorted(s.value_counts().to_dict().items()) == [(1, 19), (2, 5)]


def test_sweep_bad_arguments(tmp_path):
    m = models.cartpole()
    with pytest.raises(ValueError, match="planner"):
        sweep(m, [1.0], planners=("beta", "rrt"))
    with pytest.raises(ValueError, match="twice"):
        sweep(m, [1.0], planners=("beta", "beta"))
    with pytest.raises(ValueError, match="workers"):
        sweep(m, [1.0], workers=0)
    with pytest.raises(ValueError, match="finite"):
        sweep(m, [1.0, float("nan")])
    with pytest.raises(ValueError, match="out"):
        sweep(m, [1.0], out="")
    with pytest.raises(ValueError, match="directory"):
        sweep(m, [1.0], out=tmp_path)
    with pytest.raises(ValueError, match="repeat"):
        sweep(m, [1.0], planners=("beta",), repeat={"beta": 0})
    (tmp_path / "old.partial.csv").write_text("system,planner,shift\n")
    with pytest.raises(ValueError, match="older pdfbench"):
        sweep(m, [1.0], out=tmp_path / "old.csv", resume=True)


def test_repeated_shifts_are_one_case():
    df = sweep(models.cartpole(), [1.0, 2.0, 1.0], planners=("beta",), repeat=REP)
    assert df["shift"].tolist() == [1.0, 2.0]


def test_cli_issue_resume_with_other_T_and_params(tmp_path):
    # issue 11: the T = 5, l = 0.2 resume used to return the T = 10, l = 0.1 rows
    base = ["sweep", "--system", "cartpole", "--shifts", "0:20pi:41", "--planners", "beta"]
    base += ["--out", str(tmp_path), "--no-progress", "--repeat", "3"]
    r = run(*base)
    assert r.returncode == 0, r.stderr
    (first_file,) = sweep_csvs(tmp_path, "cartpole")
    first = pd.read_csv(first_file)
    r = run(*base, "--resume", "--T", "5", "--param", "l=0.2")
    assert r.returncode == 0, r.stderr
    files = sweep_csvs(tmp_path, "cartpole")
    assert len(files) == 2 and first_file in files  # the other configuration's own file
    pd.testing.assert_frame_equal(pd.read_csv(first_file), first)  # left as it was
    second = pd.read_csv(next(f for f in files if f != first_file))
    assert len(second) == 41 and (second["T"] == 5).all()
    assert (second["params"].map(json.loads).map(lambda p: p["l"]) == 0.2).all()
    assert (second["J"].iloc[1:].to_numpy() != first["J"].iloc[1:].to_numpy()).all()
    s = stored(tmp_path)
    assert len(s) == 82 and sorted(s["T"].unique()) == [5.0, 10.0]


def test_cli_sigkill_mid_run_then_resume(tmp_path):
    args = ["sweep", "--system", "cartpole", "--shifts", "0:20pi:24", "--planners", "ocp"]
    args += ["--repeat", "1", "--out", str(tmp_path), "--no-progress"]
    path = tmp_path / STORE_NAME
    proc = subprocess.Popen([*EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    wait_for_rows(path, 1, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not sweep_csvs(tmp_path, "cartpole")
    before = stored(tmp_path)  # opens: the store is whole (quick_check) and in our format
    assert 1 <= len(before) < 24 and before["success"].all() and before["J"].notna().all()
    with Store(path) as s:  # at most the case in progress is left claimed, by the dead pid
        assert {c["pid"] for c in s.claims()} <= {proc.pid}
    r = run(*args, "--resume")
    assert r.returncode == 0, r.stderr
    after = stored(tmp_path)
    assert len(after) == 24 and after["key"].is_unique and after["success"].all()
    assert (after["n_computed"] == 1).all()  # the killed case was not stored, so once
    with Store(path) as s:
        assert s.claims() == []
    kept = before.merge(after, on="key", suffixes=("_b", "_a"))
    assert len(kept) == len(before)
    assert np.array_equal(kept["solve_time_s_b"], kept["solve_time_s_a"])  # not redone
    (only,) = sweep_csvs(tmp_path, "cartpole")
    csv = pd.read_csv(only)
    assert len(csv) == 24 and not csv.duplicated(["planner", "shift"]).any()
    fresh = sweep(
        models.cartpole(), parse_shifts("0:20pi:24"), planners=("ocp",), repeat={"ocp": 1}
    )
    assert np.array_equal(csv["shift"], fresh["shift"])
    assert np.array_equal(csv["J"], fresh["J"])
    assert np.array_equal(csv["iterations"], fresh["iterations"])


def test_cli_two_sweeps_at_once_share_the_work(tmp_path):
    args = ["sweep", "--system", "ballbot", "--shifts", "0:20pi:400", "--planners", "beta"]
    args += ["--repeat", "5", "--out", str(tmp_path), "--resume", "--no-progress"]
    procs = [
        subprocess.Popen([*EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    s = stored(tmp_path)
    assert len(s) == 400 and s["key"].is_unique and s["success"].all()
    assert (s["n_computed"] == 1).all()  # no case computed twice
    assert set(s["pid"]) == {p.pid for p in procs}  # both really worked, side by side
    assert outs[0][0] == outs[1][0]  # both print the same table: views of one store
    (only,) = sweep_csvs(tmp_path, "ballbot")
    csv = pd.read_csv(only)
    assert len(csv) == 400 and csv["success"].all()
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(STORE_NAME)) == [
        only.name,
        only.with_suffix(".json").name,
    ]  # no temporary file left over


def test_cli_sweep_interrupted_then_resumed(tmp_path):
    args = ["sweep", "--system", "cartpole", "--shifts", "0:20pi:16", "--out", str(tmp_path)]
    args += ["--repeat", "1", "--no-progress"]
    path = tmp_path / STORE_NAME
    proc = subprocess.Popen([*EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    wait_for_rows(path, 6, proc)
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    latency = time.perf_counter() - t0
    assert proc.returncode == 130
    assert latency < 10.0, latency
    assert not sweep_csvs(tmp_path, "cartpole")  # the final file is only ever written whole
    before = stored(tmp_path)
    assert 6 <= len(before) < 32 and before["success"].all()  # no "failed" interrupted row
    with Store(path) as s:
        assert s.claims() == []
    r = run(*args, "--resume")
    assert r.returncode == 0, r.stderr
    (final,) = sweep_csvs(tmp_path, "cartpole")
    after = pd.read_csv(final)
    assert len(after) == 32 and after["success"].all()
    s = stored(tmp_path)
    assert len(s) == 32 and (s["n_computed"] == 1).all()
    kept = before.merge(s, on="key", suffixes=("_b", "_a"))
    assert len(kept) == len(before)
    assert np.array_equal(kept["solve_time_s_b"], kept["solve_time_s_a"])


def test_cli_sweep_on_local_processes_interrupted_then_resumed(tmp_path):
    args = ["sweep", "--system", "cartpole", "--shifts", "0:20pi:40", "--out", str(tmp_path)]
    args += ["--planners", "ocp", "--repeat", "1", "--no-progress"]
    path = tmp_path / STORE_NAME
    proc = subprocess.Popen(
        [*EXE, *args, "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    wait_for_rows(path, 2, proc)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == 130
    before = stored(tmp_path)
    assert 2 <= len(before) < 40 and before["success"].all()
    with Store(path) as s:
        assert s.claims() == []
    r = run(*args, "--resume", "--workers", "2")
    assert r.returncode == 0, r.stderr
    s = stored(tmp_path)
    assert len(s) == 40 and (s["n_computed"] == 1).all()


@pytest.mark.parametrize(
    "args, word",
    [
        (["--shifts", "0:20pi"], "START:STOP:COUNT"),
        (["--shifts", "0:1:3", "--planners", "x"], "unknown planner"),
        (["--shifts", "0:1:3", "--planners", "beta,beta"], "twice"),
        (["--shifts", "0:1:3", "--planners", ","], "at least one planner"),
        (["--shifts", "0:1:3", "--out", ""], "--out"),
        (["--shifts", "0:1:3", "--resume"], "--resume needs --out"),
        (["--shifts", "0:1:3", "--workers", "0"], "--workers"),
    ],
)
def test_cli_sweep_bad_input(args, word):
    r = run("sweep", "--system", "cartpole", *args)
    assert r.returncode == 2 and word in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert r.stdout == ""


def test_cli_sweep_parallel_workers(tmp_path):
    args = ["sweep", "--system", "ballbot", "--shifts", "0:4pi:3", "--planners", "beta,ocp"]
    args += ["--workers", "2", "--repeat", "1", "--out", str(tmp_path), "--no-progress"]
    proc = subprocess.Popen([*EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    (only,) = sweep_csvs(tmp_path, "ballbot")
    df = pd.read_csv(only)
    assert len(df) == 6 and df["success"].all()
    s = stored(tmp_path)
    assert len(s) == 6 and (s["pid"] == proc.pid).all()  # the parent wrote every row
    serial = sweep(models.ballbot(), parse_shifts("0:4pi:3"), planners=("beta", "ocp"), repeat=REP)
    assert np.array_equal(df["J"], serial["J"])
