"""The cost of a new parameter set and the large study, as results/scaling.md renders them:
every verdict follows the records against the configured targets (issue 20)."""

import math

import pandas as pd
import pytest

from pdfbench.harness.records import RecordSet
from pdfbench.reports.markdown import ms, num
from pdfbench.reports.scaling import new_set_costs, render, worker_memory
from pdfbench.studies import parametric, scaling

pytestmark = pytest.mark.fast


def _times(beta_new=1e-3, ocp_new=0.012) -> pd.DataFrame:
    rows = []
    for system in ("cartpole", "ballbot"):
        for planner, warm, new, baked in (
            ("beta", 30e-6, beta_new, 0.6),
            ("ocp", 8e-3, ocp_new, 1.2),
        ):
            for way, t, n, libs in (
                ("warm", warm, 200, 1),
                ("new set", new, 20, 1),
                ("baked", baked, 3, 3),
            ):
                rows.append({"system": system, "planner": planner, "way": way, "n": n,
                             "median_s": t, "max_s": 2 * t, "libraries": libs})  # fmt: skip
    return pd.DataFrame(rows)


def _records(beta_new=1e-3, ocp_new=0.012, mb=0.01, wall=140.0, grow=1.0) -> RecordSet:
    memory = pd.DataFrame(
        [{"system": s, "way": w, "sets": n, "mb_per_set": v}
         for s in ("cartpole", "ballbot")
         for w, n, v in (("shared", 200, mb), ("baked", 3, 25.0))]
    )  # fmt: skip
    samples = pd.DataFrame(
        [(t, 100 * t, pid, 150.0 * (1 + (grow - 1) * t / 9)) for t in range(10) for pid in (11, 12)]
        + [(t, 100 * t, 13, 30.0) for t in range(10)],  # a small helper process
        columns=["t_s", "done", "pid", "rss_mb"],
    )
    study = pd.DataFrame(
        [{"study": "space_random", "cases": 20000, "solved": 19700, "workers": 2, "wall_s": wall}]
    )
    s = pd.DataFrame(
        {"study": [scaling.CONFIG["studies"][0]["name"]] * 3,
         "kind": ["serial", "processes", "dask"],
         "workers": [1, 2, 2], "cases": [600] * 3, "wall_s": [6.0, 3.2, 3.4],
         "same_numbers": [True] * 3, "per_case_s": [0.01] * 3, "throughput": [100.0] * 3,
         "efficiency": [math.nan, 0.94, 0.91]}
    )  # fmt: skip
    frames = {"scaling": s, "params_time": _times(beta_new, ocp_new), "params_memory": memory,
              "large_study": study, "large_memory": samples}  # fmt: skip
    cfg = {**scaling.CONFIG, "parametric": parametric.CONFIG}
    return RecordSet("scaling", frames, cfg, {"cpu": "x", "cores": 2})


def test_new_set_costs_are_ratios_of_the_records():
    c = new_set_costs(_times()).set_index(["system", "planner"])
    assert c.loc[("ballbot", "ocp"), "new_over_warm"] == pytest.approx(0.012 / 8e-3)
    assert c.loc[("cartpole", "beta"), "baked_over_new"] == pytest.approx(0.6 / 1e-3)


def test_worker_memory_keeps_the_largest_processes_and_their_growth():
    w = worker_memory(_records(grow=1.5)["large_memory"], 2, 0.25)
    assert sorted(w["pid"]) == [11, 12]
    assert w["peak_mb"].max() == pytest.approx(225.0)
    assert (w["growth"] > 1.3).all()


def test_report_states_each_target_as_the_records_say():
    text = render(_records())["scaling.md"]
    assert "takes " + ms(1e-3, ".3g") + " ms at most" in text  # 1 ms, past the 50 us target
    assert "Not every first plan on a new set is within 2 times a warm plan" in text
    assert f"A shared parameter set costs at most {num(0.01, '.3g')} MB" in text
    assert "Within the 300 s target." in text
    assert "flat over the run" in text
    assert "both executors reach a parallel efficiency of at least 0.9" in text
    good = render(_records(beta_new=40e-6, ocp_new=0.015))["scaling.md"]
    assert "takes at most 0.05 ms" in good
    assert "costs at most 2 times a warm plan" in good


def test_report_says_when_a_target_is_missed():
    text = render(_records(mb=3.0, wall=400.0, grow=1.5))["scaling.md"]
    assert "more than the 1 MB target" in text
    assert "Slower than the 300 s target." in text
    assert "Worker memory misses its target" in text
