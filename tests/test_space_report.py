"""The planning-study report for any planners (issue 23, task 3): success rate of each
planner, its gap to the best successful planner's J per case (median, max), a figure."""

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pdfbench.harness.records import RecordSet
from pdfbench.planning import register_planner
from pdfbench.reports import space as report
from pdfbench.reports.markdown import num, pct
from pdfbench.studies import space as study

POLY_SRC = Path(__file__).resolve().parents[1] / "examples" / "pdfbench-polyplanner" / "src"

STUDY = {
    "study": {"name": "two", "kind": "planning", "system": "cartpole"},
    "grid": {
        "params": {"l": [0.1]},
        "T": 10.0,
        "shift": ["pi", "6pi", 300.0, 700.0],  # 700: beyond both planners' reach
        "planners": ["beta", "poly2"],
    },
}


def _records(df: pd.DataFrame, name: str = "syn") -> RecordSet:
    cfg = {"name": name, "kind": "planning", "system": "cartpole"}
    return RecordSet(name, {name: df}, cfg, {})


def _synthetic(planners=("a", "b")) -> pd.DataFrame:
    """Three cases: a beats nobody, b fails once, both fail on the last."""
    a, b = planners
    rows = [
        (a, 1.0, True, 2.0),
        (b, 1.0, True, 1.0),
        (a, 2.0, True, 3.0),
        (b, 2.0, False, 0.5),  # a failed plan's J never counts as the best
        (a, 3.0, False, np.nan),
        (b, 3.0, False, np.nan),
    ]
    df = pd.DataFrame(rows, columns=["planner", "shift", "success", "J"])
    df.insert(0, "system", "cartpole")
    df.insert(1, "params.l", 0.1)
    df.insert(2, "T", 10.0)
    return df


@pytest.fixture(scope="module")
def two():
    # poly2 from the example plugin's source, registered here: the test needs no install
    # (the registry is restored after the first test; the study runs in this process).
    sys.path.insert(0, str(POLY_SRC))
    try:
        from pdfbench_polyplanner import poly2
    finally:
        sys.path.remove(str(POLY_SRC))
    register_planner("poly2", poly2, replace=True)
    cfg = study.config_of(STUDY, "two")
    df = study.run(cfg, progress=False)
    return _records(df, "two")


def test_gaps_to_the_best_successful_planner():
    g = report.best_gap_frame(_synthetic())
    assert g["J_best"].tolist()[:4] == [1.0, 1.0, 3.0, 3.0]
    assert math.isnan(g["J_best"].iloc[4]) and math.isnan(g["J_best"].iloc[5])
    assert g["gap"].tolist()[:3] == [1.0, 0.0, 0.0]
    assert g["gap"].iloc[3:].isna().all()  # failed: no gap
    s = report.planner_summary(_synthetic()).set_index("planner")
    assert s.loc["a", ["cases", "solved", "compared", "best"]].tolist() == [3, 2, 2, 1]
    assert s.loc["b", ["cases", "solved", "compared", "best"]].tolist() == [3, 1, 1, 1]
    assert s.loc["a", "rate"] == pytest.approx(2 / 3) and s.loc["b", "rate"] == 1 / 3
    assert s.loc["a", "median"] == 0.5 and s.loc["a", "max"] == 1.0
    assert s.loc["a", "argmax"] == 1.0
    assert s.loc["b", "median"] == 0.0 and s.loc["b", "max"] == 0.0
    assert math.isnan(s.loc["b", "argmax"])  # the best wherever compared: no shift to name


def test_report_formats_every_number_from_the_records(tmp_path):
    recs = _records(_synthetic())
    text = report.render(recs)["syn.md"]
    s = report.planner_summary(recs["syn"])
    for _, r in s.iterrows():
        row = next(line for line in text.splitlines() if line.startswith(f"| {r['planner']} "))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells == [
            r["planner"],
            num(r["cases"], "d"),
            num(r["solved"], "d"),
            pct(r["rate"], ".3g"),
            num(r["best"], "d"),
            pct(r["median"], ".3g"),
            pct(r["max"], ".3g"),
            num(r["argmax"], ".3g"),
        ]
    assert "At least one planner solved 2 of the 3 cases" in text
    assert f"Highest success rate: a, {pct(2 / 3, '.3g')} %." in text
    paths = report.space_figures(recs, tmp_path)
    assert [p.name for p in paths] == ["syn_planners.png"] and paths[0].stat().st_size > 0


def test_real_study_of_two_planners(two, tmp_path):
    df = two["two"]
    text = report.render(two)["two.md"]
    s = report.planner_summary(df).set_index("planner")
    assert list(s.index) == ["beta", "poly2"]
    for name, g in df.groupby("planner"):
        assert s.loc[name, "solved"] == g["success"].sum()
        assert s.loc[name, "cases"] == len(g) == 4
        assert f"| {name} " in text
    ok = df[df["success"]]
    best = ok.groupby("shift")["J"].min()
    for name in ("beta", "poly2"):  # the gaps, recomputed from the records here
        mine = ok[ok["planner"] == name].set_index("shift")["J"]
        gap = mine / best.loc[mine.index] - 1
        assert s.loc[name, "max"] == pytest.approx(gap.max(), rel=1e-12, abs=1e-15)
        assert s.loc[name, "median"] == pytest.approx(gap.median(), rel=1e-12, abs=1e-15)
    assert not df.loc[df["shift"] == 700.0, "success"].any()
    assert "Relative gap of the Beta planner" not in text  # no optimum: not that section
    paths = report.space_figures(two, tmp_path)
    assert [p.name for p in paths] == ["two_planners.png"] and paths[0].stat().st_size > 0


def test_beta_and_optimum_keep_their_report(tmp_path):
    pair = _synthetic(("beta", "optimum"))
    text = report.render(_records(pair))["syn.md"]
    assert "Relative gap of the Beta planner" in text and "best on" not in text
    assert [p.name for p in report.space_figures(_records(pair), tmp_path)] == ["syn_gap.png"]
    more = pd.concat([pair, _synthetic(("ocp", "poly2")).iloc[:2]], ignore_index=True)
    text = report.render(_records(more))["syn.md"]
    assert "Relative gap of the Beta planner" in text and "best on" in text
    names = [p.name for p in report.space_figures(_records(more), tmp_path)]
    assert names == ["syn_planners.png", "syn_gap.png"]


def test_sampled_study_reports_the_gap_distribution_and_its_worst_draw(tmp_path):
    """A [sample] study: gap quantiles over the drawn sets, the worst set named, a figure."""
    path = tmp_path / "s.toml"
    path.write_text(
        '[study]\nname = "smp"\nkind = "planning"\nsystem = "ballbot"\n'
        '[grid]\nT = 10.0\nshift = [6.0, 30.0]\nplanners = ["beta", "ocp"]\n'
        "[sample]\nn = 10\nseed = 4\nparams.l = { uniform = [0.1, 0.6] }\n"
        "params.mp = { normal = [0.2, 0.4] }\n"
    )
    cfg = study.load_study(path)
    df = study.run(cfg, progress=False)
    recs = RecordSet("smp", {"smp": df}, cfg, {})
    text = report.render(recs)["smp.md"]
    s = report.sample_summary(df).set_index("planner")
    gaps = report.best_gap_frame(df)
    beta = gaps[(gaps["planner"] == "beta")].dropna(subset=["gap"])
    assert s.loc["beta", "max"] == beta["gap"].max()
    assert s.loc["beta", "q90"] == beta["gap"].quantile(0.9)
    beta_rows = df[df["planner"] == "beta"]
    out = beta_rows["status"] == "invalid"
    # the draws out of range, not their cases (two shifts each: found by a new user)
    assert s.loc["beta", "invalid"] == beta_rows.loc[out, "sample"].nunique() > 0
    assert s.loc["beta", "invalid"] < int(out.sum())
    ps = report.planner_summary(df).set_index("planner")
    assert ps.loc["beta", "invalid"] == int(out.sum())
    assert ps.loc["beta", "rate"] == beta_rows.loc[~out, "success"].mean()  # valid cases
    assert ps.loc["beta", "rate"] == s.loc["beta", "rate"]  # one rate in both tables
    assert "success over valid cases [%]" in text and "at shift [rad]" in text  # ballbot
    assert pct(s.loc["beta", "q99"], ".3g") in text
    worst = int(s.loc["beta", "worst"])
    at = df[df["sample"] == worst].iloc[0]
    sentence = next(line for line in text.splitlines() if line.startswith("The largest gap"))
    assert f"at sample {worst}: " in sentence
    for p in ("l", "mp"):
        assert f"{p} = {num(at[f'params.{p}'], '.3g')}" in sentence
    names = [p.name for p in report.space_figures(recs, tmp_path)]
    assert "smp_sample.png" in names


def test_control_study_convergence_is_recomputed_from_the_final_errors():
    """The verdict comes from the per-state final errors and the stated tolerance, never
    from the stored ``converged`` column (issue 21): forging it changes nothing."""
    data = {
        "study": {"name": "ctl", "kind": "control", "system": "cartpole", "t_end": 8.0},
        "grid": {"adaptation": [True, False]},
        "sample": {"n": 2, "seed": 7, "mass_factor": {"uniform": [0.9, 1.1]}},
    }
    cfg = study.config_of(data, "ctl")
    df = study.run(cfg, progress=False)
    recs = RecordSet("ctl", {"ctl": df}, cfg, {})
    text = report.render(recs)["ctl.md"]
    assert "|q_b| <= 0.01 rad" in text  # the tolerance is stated, in units
    forged = df.assign(converged=~df["converged"].astype(bool))
    assert report.render(RecordSet("ctl", {"ctl": forged}, cfg, {}))["ctl.md"] == text
    errors = [f"error_{j}" for j in range(4)]
    exact = df.assign(converged=False, t_final=df["t_end"], **dict.fromkeys(errors, 0.0))
    exact_text = report.render(RecordSet("ctl", {"ctl": exact}, cfg, {}))["ctl.md"]
    rows = [line for line in exact_text.splitlines() if line.startswith("| FAT")]
    assert rows and "| 100 " in rows[0]
    short = exact.assign(t_final=exact["t_end"] / 2)  # stopped early: never converged
    short_text = report.render(RecordSet("ctl", {"ctl": short}, cfg, {}))["ctl.md"]
    rows = [line for line in short_text.splitlines() if line.startswith("| FAT")]
    assert rows and "| 0 " in rows[0]


def test_the_shift_is_labelled_in_the_system_s_fiber_unit():
    # the cart-pole's fiber is the cart position: metres, not radians (found by a new user)
    text = report.render(_records(_synthetic(("beta", "ocp"))))["syn.md"]
    assert "at shift [m]" in text and "shift [rad]" not in text


def test_a_study_whose_every_draw_is_invalid_still_renders(tmp_path):
    # no valid case leaves no success rate to rank: the report says so (found in review:
    # the ranking raised on the all-NaN rates)
    path = tmp_path / "s.toml"
    path.write_text(
        '[study]\nname = "none"\nkind = "planning"\nsystem = "cartpole"\n'
        '[grid]\nshift = [1.0]\nplanners = ["beta", "ocp"]\n'
        "[sample]\nn = 2\nseed = 5\nT = { normal = [1e-5, 100.0] }\n"  # both draws negative
    )
    cfg = study.load_study(path)
    df = study.run(cfg, progress=False)
    assert (df["status"] == "invalid").all()
    text = report.render(RecordSet("none", {"none": df}, cfg, {}))["none.md"]
    assert "No case is valid" in text


def _gap_study(gaps_by_mp: dict) -> pd.DataFrame:
    rows = []
    for mp, gap in gaps_by_mp.items():
        for planner, J in (("beta", 2.0 * (1.0 + gap)), ("optimum", 2.0)):
            rows.append({"system": "cartpole", "planner": planner, "params.mp": mp, "T": 10.0,
                         "shift": 1.0, "J": J, "success": True, "status": "ok"})  # fmt: skip
    return pd.DataFrame(rows)


@pytest.mark.fast
def test_the_gap_trend_verdict_tells_a_flat_gap_from_rounding():
    # found by a new user: a gap constant to 1e-15 was called "not monotone in params.mp"
    from pdfbench.reports.space import _beta_lines

    def text(gaps, resolution=study.GAP_RESOLUTION):
        return " ".join(_beta_lines(_gap_study(gaps), resolution))

    flat = text({0.5: 3.7e-4, 1.0: 3.7e-4 + 2e-16, 2.0: 3.7e-4 - 1e-16})
    assert "does not change with params.mp" in flat and "not monotone" not in flat
    assert "grows with params.mp" in text({0.5: 1e-4, 1.0: 2e-4, 2.0: 3e-4})
    assert "falls as params.mp grows" in text({0.5: 3e-4, 1.0: 2e-4, 2.0: 1e-4})
    assert "not monotone in params.mp" in text({0.5: 1e-4, 1.0: 3e-4, 2.0: 2e-4})
    # records of an older study carry no resolution: the verdict is the monotone one
    assert "not monotone" in text({0.5: 3.7e-4, 1.0: 3.7e-4 + 2e-16, 2.0: 3.7e-4 - 1e-16}, None)
    cfg = study.config_of({"study": {"kind": "planning", "system": "cartpole"},
                           "grid": {"shift": 1.0, "planners": ["beta"]}}, "x")  # fmt: skip
    assert cfg["gap_resolution"] == study.GAP_RESOLUTION


def test_report_renders_and_checks_a_users_own_study(tmp_path, capsys):
    # found by a new user: `pdfbench report` rendered 0 files for their study's folder and
    # --check called a deleted report current
    from pdfbench.cli import main

    f = tmp_path / "mine.toml"
    f.write_text(
        '[study]\nkind = "planning"\nsystem = "cartpole"\n[grid]\nshift = "pi:2pi:2"\n'
        'planners = ["beta"]\n'
    )
    out = tmp_path / "o"
    assert main(["study", str(f), "--out", str(out), "--no-progress"]) == 0
    text = (out / "mine.md").read_text()
    (out / "mine.md").unlink()
    capsys.readouterr()
    assert main(["report", "--check", "--out", str(out)]) == 1
    assert "mine.md" in capsys.readouterr().out
    assert main(["report", "--out", str(out), "--no-figures"]) == 0
    assert (out / "mine.md").read_text() == text
    assert main(["report", "--check", "--out", str(out)]) == 0


def test_a_study_whose_beta_plans_all_fail_draws_no_empty_heatmap(tmp_path):
    # found in review: an empty gap grid leaked matplotlib warnings onto stderr
    import warnings

    from pdfbench.reports.space import space_figures

    df = _gap_study({0.5: 1e-4})
    df.loc[df["planner"] == "beta", ["J", "success"]] = [float("nan"), False]
    cfg = {"name": "x", "kind": "planning"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = space_figures(RecordSet("x", {"x": df}, cfg, {}), tmp_path)
    assert not any(p.name == "x_gap.png" for p in paths)


def test_a_users_study_never_replaces_a_shipped_report_or_record(tmp_path, capsys):
    # found in review: a study named 'performance' overwrote performance.md at every report
    import shutil

    from pdfbench import pipeline
    from pdfbench.cli import main

    root = Path(__file__).resolve().parents[1] / "results"
    out = tmp_path / "r"
    shutil.copytree(root, out, ignore=shutil.ignore_patterns("figures", "animations"))
    for name in ("performance", "table1"):
        f = tmp_path / f"{name}.toml"
        f.write_text(
            f'[study]\nname = "{name}"\nkind = "planning"\nsystem = "cartpole"\n'
            '[grid]\nshift = 1.0\nplanners = ["beta"]\n'
        )
        assert main(["study", str(f), "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "give the study another [study] name" in err and "\n" not in err.strip()
    # a record set a report does not know, named as a shipped page: the page stays shipped
    f = tmp_path / "mine.toml"
    f.write_text(
        '[study]\nname = "performance"\nkind = "planning"\nsystem = "cartpole"\n'
        '[grid]\nshift = 1.0\nplanners = ["beta"]\n'
    )
    other = tmp_path / "o"
    assert main(["study", str(f), "--out", str(other), "--no-progress", "--no-figures"]) == 0
    shutil.copy(other / "records" / "performance.csv", out / "records" / "performance.csv")
    import json

    manifest = json.loads((out / "manifest.json").read_text())
    manifest["performance"] = json.loads((other / "manifest.json").read_text())["performance"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    pages = pipeline.rendered(out)
    assert pages[out / "performance.md"] == (root / "performance.md").read_text()
