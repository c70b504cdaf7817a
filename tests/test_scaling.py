"""The executor throughput study and its report: efficiency, overhead and the same-numbers
verdict are computed from the records.

The arithmetic is checked on synthetic wall times (``_timed`` replaced) whose efficiencies
are derived by hand, not with the formula the study uses; the real executors are run once,
for the same numbers."""

import math

import pandas as pd
import pytest

from pdfbench.harness.records import RecordSet
from pdfbench.reports.scaling import overhead, render
from pdfbench.studies import scaling
from pdfbench.validation import InputError


def _small(executors) -> dict:
    study = scaling.CONFIG["studies"][0]
    grid = {**study["grid"], "shift": "pi:4pi:4", "planners": ("beta",)}
    return {
        **scaling.CONFIG,
        "studies": ({**study, "grid": grid},),
        "executors": executors,
        "repeat": 1,
    }


def test_every_executor_gives_the_serial_numbers():
    df = scaling.compute(_small((("serial", 1), ("processes", 1), ("processes", 2))), False)
    s = df["scaling"]
    assert s["kind"].tolist() == ["serial", "processes", "processes"]
    assert (s["study"] == scaling.CONFIG["studies"][0]["name"]).all()
    assert s["same_numbers"].all() and (s["cases"] == 4).all()
    assert math.isnan(s["efficiency"].iloc[0]) and s["efficiency"].iloc[1] == 1.0


@pytest.mark.fast
def test_unknown_executor_kind_is_refused():
    with pytest.raises(InputError, match="unknown executor kind 'mpi'"):
        scaling.compute(_small((("mpi", 2),)), False)


@pytest.mark.fast
def test_an_executor_listed_twice_is_refused():
    with pytest.raises(InputError, match=r"executor \('processes', 2\) is listed twice"):
        scaling.compute(_small((("processes", 2), ("processes", 2))), False)


@pytest.mark.fast
def test_executors_started_before_one_that_fails_are_stopped(monkeypatch):
    stopped = []

    class _Ex:
        def shutdown(self):
            stopped.append(self)

    def start(kind, n, dask_config=None):
        if n == 2:
            raise RuntimeError("no cluster")
        return _Ex(), None

    monkeypatch.setattr(scaling, "_start", start)
    with pytest.raises(RuntimeError, match="no cluster"):
        scaling._timed({}, "processes", (1, 2), 1)
    assert len(stopped) == 1


#: Synthetic wall times [s] of each round per (study, kind, workers), and the cases per
#: study. The 2-worker pool is listed before its 1-worker baseline: the order must not
#: matter. The rounds drift (the machine slows down and speeds up): the efficiency pairs
#: the runs of a round, which the ratio of the medians would not.
WALLS = {
    ("ocp_plans", "serial", 1): [10.0, 10.0, 10.0],
    ("ocp_plans", "processes", 2): [6.0, 12.0, 3.0],
    ("ocp_plans", "processes", 1): [10.0, 20.0, 5.0],
    ("ocp_plans", "dask", 1): [12.0, 12.0, 12.0],
    ("ocp_plans", "dask", 2): [7.5, 7.5, 7.5],
    ("optima", "serial", 1): [4.0, 4.0, 4.0],
    ("optima", "processes", 2): [2.5, 2.5, 2.5],
    ("optima", "processes", 1): [4.0, 4.0, 4.0],
    ("optima", "dask", 1): [5.0, 10.0, 2.0],
    ("optima", "dask", 2): [2.5, 4.0, 2.0],
}
MEDIAN = {key: sorted(w)[1] for key, w in WALLS.items()}
CASES = {"ocp_plans": 600, "optima": 16}
#: Derived by hand: the median over the rounds of T(1 worker of the kind) / (n T(n workers))
#: in the same round; NaN for serial.
EFFICIENCY = {
    ("ocp_plans", "processes", 2): 10.0 / (2 * 6.0),  # every round 0.8333
    ("ocp_plans", "dask", 2): 12.0 / (2 * 7.5),  # 0.8
    ("optima", "processes", 2): 4.0 / (2 * 2.5),  # 0.8
    # rounds 1.0, 1.25, 0.5: median 1.0 (the medians' ratio, 5 / (2 x 2.5), is also 1.0)
    ("optima", "dask", 2): 1.0,
}


def _synthetic(monkeypatch, differ=()) -> RecordSet:
    """scaling.compute over the full CONFIG with ``_timed`` returning the synthetic walls (and
    a CPU time of a tenth of the wall), then the records as the study writes them."""
    calls = []

    def timed(study, kind, counts, repeat, dask_config=None):
        out = {}
        for workers in counts:
            key = (study["name"], kind, workers)
            calls.append((key, repeat))
            n = CASES[study["name"]]
            J = [0.5 + i + (1e-15 if key in differ else 0.0) for i in range(n)]
            df = pd.DataFrame({"J": J, "success": [True] * n, "other": [float(len(calls))] * n})
            out[workers] = df, WALLS[key], [w / 10 for w in WALLS[key]]
        return out

    monkeypatch.setattr(scaling, "_timed", timed)
    executors = (("serial", 1), ("processes", 2), ("processes", 1), ("dask", 1), ("dask", 2))
    cfg = {**scaling.CONFIG, "executors": executors}
    out = scaling.compute(cfg, False)
    assert sorted(k for k, _ in calls) == sorted(WALLS)
    assert {r for _, r in calls} == {scaling.CONFIG["repeat"]}
    return RecordSet("scaling", out, cfg, {"cpu": "x", "cores": 2})


@pytest.mark.fast
def test_efficiency_throughput_and_overhead_from_synthetic_walls(monkeypatch):
    s = _synthetic(monkeypatch)["scaling"]
    by = s.set_index(["study", "kind", "workers"])
    for key, wall in MEDIAN.items():
        row = by.loc[key]
        assert row["wall_s"] == wall and row["cases"] == CASES[key[0]]
        assert row["client_cpu_s"] == pytest.approx(wall / 10)
        assert row["same_numbers"]  # "other" differs between runs: only J, success compared
        if key[1] == "serial":
            assert math.isnan(row["efficiency"])
        else:
            assert row["efficiency"] == pytest.approx(EFFICIENCY.get(key, 1.0), rel=1e-12)
    assert by.loc[("ocp_plans", "processes", 2), "throughput"] == pytest.approx(100.0)
    assert by.loc[("ocp_plans", "dask", 2), "per_case_s"] == pytest.approx(7.5 / 600)
    # the ratio of the medians would be 10 / (2 x 6) as well; a drifting pair shows the rule
    ov = overhead(s[s["study"] == "ocp_plans"])
    assert ov["workers"].tolist() == [1, 2]
    assert ov["overhead_s"].tolist() == pytest.approx([2.0 / 600, 1.5 / 600])  # dask - pool


@pytest.mark.fast
def test_efficiency_pairs_the_runs_of_a_round():
    # a baseline measured slow in one round and fast in another: the medians' ratio is
    # 20 / (2 x 6) = 1.67 (more than linear), each round's own ratio 0.8
    walls = {1: [8.0, 20.0, 40.0], 2: [5.0, 6.0, 25.0]}
    assert scaling._efficiency("processes", 2, walls) == pytest.approx(0.8)
    assert scaling._efficiency("processes", 1, walls) == 1.0
    assert math.isnan(scaling._efficiency("serial", 1, walls))
    assert math.isnan(scaling._efficiency("dask", 2, {2: [1.0]}))


@pytest.mark.fast
def test_report_verdicts_flip_at_the_target(monkeypatch):
    records = _synthetic(monkeypatch)

    def md(goal):
        targets = {"efficiency": goal, "efficiency_workers": 2}
        cfg = {**records.config, "parametric": {"targets": targets}}
        return render(RecordSet("scaling", records.frames, cfg, records.provenance))["scaling.md"]

    # lowest 2-worker efficiency on ocp_plans: dask, 12 / (2 x 7.5) = 0.8 exactly
    ok = "On `ocp_plans` with 2 workers both executors reach a parallel efficiency of at least"
    assert f"{ok} 0.8 (lowest: dask, 0.80)." in md(0.8)
    assert f"{ok} 0.75 (lowest: dask, 0.80)." in md(0.75)
    low = "On `ocp_plans` with 2 workers the parallel efficiency of dask is 0.80, below the"
    assert f"{low} 0.81 target." in md(0.81) and ok not in md(0.81)
    assert "the same J, success for every case" in md(0.8) and "Dask overhead per case" in md(0.8)


@pytest.mark.fast
def test_report_says_when_an_executor_changed_a_number(monkeypatch):
    records = _synthetic(monkeypatch, differ={("optima", "dask", 2)})
    s = records["scaling"].set_index(["study", "kind", "workers"])["same_numbers"]
    assert not s[("optima", "dask", 2)] and s.drop(("optima", "dask", 2)).all()
    md = render(records)["scaling.md"]
    assert "**different** J, success" in md and "the same J, success" not in md
