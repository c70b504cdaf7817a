"""The known_answers study and its report: registered, computed from CONFIG, verdicts flip."""

import dataclasses
import json

import pytest

from pdfbench.harness.records import RecordSet
from pdfbench.reports import REPORTS
from pdfbench.reports import known_answers as report
from pdfbench.studies import STUDIES
from pdfbench.studies import known_answers as study


@pytest.fixture(scope="module")
def records():
    """The study on its two fast problems (the cart-pole rows are covered by test_transfer)."""
    cfg = dict(study.CONFIG)
    cfg["problems"] = [p for p in study.CONFIG["problems"] if p["model"] == "slider_on_cart"]
    cfg["active_limit"] = {**study.CONFIG["active_limit"], "grids": [50, 100, 200]}
    frames = study.compute(cfg, show_progress=False)
    return RecordSet("known_answers", frames, cfg, {})


def test_registered():
    assert STUDIES["known_answers"].compute is study.compute
    assert REPORTS["known_answers"].needs == ("known_answers",)


def test_config_is_json_and_cites_every_published_value():
    json.dumps(study.CONFIG["problems"], allow_nan=False)
    names = [p["name"] for p in study.CONFIG["problems"]]
    assert len(set(names)) == len(names) >= 3
    for p in study.CONFIG["problems"]:
        assert p["source"] and p["published"] > 0 and p["published_cost"]
        study.problem_model(p)  # every model builds from its Lagrangian


def test_closed_forms_are_reproduced(records):
    ka = records["known_answers"].set_index("problem")
    assert bool(ka.loc["block_move", "plan_success"])
    assert ka.loc["block_move", "plan_cost"] == pytest.approx(12.0, rel=1e-10)
    assert ka.loc["bryson_denham", "plan_cost"] == pytest.approx(4.0, rel=1e-8)
    assert ka["published_exact"].all()
    # junctions off the mesh cost accuracy: the aligned meshes are closer to 4
    ref = records["known_answers_refinement"]
    err = ref.assign(e=(ref["J"] - 4.0).abs()).groupby("problem")["e"].max()
    assert err["bryson_denham"] < err["bryson_denham_unaligned"]


def test_report_states_agreement_and_flips(records):
    md = report.render(records)["known_answers.md"]
    assert "**block_move**: verified plan" in md
    assert "agrees with the published 4 (its exact value)" in md

    def off(rs):
        frames = dict(rs.frames)
        df = frames["known_answers"].copy()
        # the report recomputes the comparison from the costs: move the plan's cost
        df["plan_cost"] = df["published"] * (1 + 10 * df["compare_rtol"])
        df["plan_success"] = False
        frames["known_answers"] = df
        return dataclasses.replace(rs, frames=frames)

    md2 = report.render(off(records))["known_answers.md"]
    assert "does **not** agree with the published 4" in md2
    assert "the plan **failed**" in md2


def test_closer_verdict_follows_the_numbers(records):
    row = records["known_answers"].iloc[0].copy()
    assert "the published value is the exact optimum" in report._closer(row, records.config)
    row["published_exact"] = False
    row["estimate"], row["estimate_uncertainty"], row["finest_cost"] = 10.0, 1e-9, 10.0
    row["published"] = 10.1
    assert "pdfbench's finest grid" in report._closer(row, records.config)
    row["finest_cost"] = 10.5
    assert "the published value is **closer**" in report._closer(row, records.config)
    row["published"] = 10.0 + 1e-12
    assert "cannot rank them" in report._closer(row, records.config)


def test_active_limit_section(records):
    act = records["known_answers_active"]
    assert set(act["mesh"]) == {"uniform", "switch-aligned"}
    md = report.render(records)["known_answers.md"]
    assert "## An active motor limit (no published value)" in md
    assert "Observed order on the finest grids" in md
