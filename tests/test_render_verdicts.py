"""Reports compute their verdicts from primary quantities at render time (issue 21)."""

import copy

import pytest

from pdfbench.harness.records import RecordSet, load
from pdfbench.paper import CLAIMS
from pdfbench.reports import known_answers as ka_report
from pdfbench.reports import tables as tables_report
from pdfbench.validation import InputError
from tests.test_tables import RESULTS, _md_tables


@pytest.fixture(scope="module")
def tables():
    return load(RESULTS, "tables")


def _row(md: str, shift: str) -> dict:
    (headers, rows), *_ = [t for t in _md_tables(md) if t[0][0] == "shift [pi]"]
    row = next(r for r in rows if r[0] == shift)
    return dict(zip(headers[::-1], row[::-1], strict=True))  # the last "dev" wins nothing


def test_a_forged_beta_cost_below_the_optimum_shows_and_is_flagged(tables):
    df = tables["table1"].copy()
    i = df.index[df["shift_pi"] == 20][0]
    df.loc[i, "J_beta"] = df.loc[i, "J_ocp"] * (1 - 1e-4)  # gap column left at +0.038 %
    md = tables_report.render_table("cartpole", df, tables.config)
    assert _row(md, "20")["gap %"].startswith("-0.0")
    assert "Inconsistent records" in md and "20pi" in md
    honest = tables_report.render_table("cartpole", tables["table1"], tables.config)
    assert "Inconsistent records" not in honest


def test_an_edited_claim_threshold_is_refused(tables):
    cfg = copy.deepcopy(dict(tables.config))
    assert cfg["claims"]["ballbot"]["gap_pct"] == CLAIMS["ballbot"]["gap_pct"]
    cfg["claims"]["ballbot"]["gap_pct"] = 0.002
    with pytest.raises(InputError, match="paper states"):
        tables_report.render_table("ballbot", tables["table2"], cfg)


def test_a_stored_summary_column_cannot_flip_a_verdict(tables):
    df = tables["table1"].copy()
    df["gap"] = 0.5  # a forged summary: the report recomputes it from J
    df["dev_ocp"] = 0.5
    md = tables_report.render_table("cartpole", df, tables.config)
    assert md == tables_report.render_table("cartpole", tables["table1"], tables.config)


def test_known_answers_compare_the_costs_they_print():
    rs = load(RESULTS, "known_answers")
    ka = rs["known_answers"].copy()
    ka["plan_vs_published"] = -1.0  # forged: ignored, recomputed from the costs
    forged = RecordSet(rs.study, {**rs.frames, "known_answers": ka}, rs.config, rs.provenance)
    assert ka_report.render(forged) == ka_report.render(rs)
