"""REPRODUCTION.md's rounding-aware comparison with the printed digits, and its verdicts
computed from primary quantities (synthetic records, no study run)."""

import dataclasses

import pandas as pd
import pytest

from pdfbench.harness.records import RecordSet
from pdfbench.paper import PAPER_TABLES
from pdfbench.reports import reproduction as rep_report
from pdfbench.studies.reproduction import (
    CONFIG,
    compare_to_printed,
    printed_digits,
    printed_literals,
)

pytestmark = pytest.mark.fast


def test_printed_digits_keep_trailing_zeros():
    assert printed_digits("0.0720210") == (6, pytest.approx(5e-8))
    assert printed_digits("0.00029573") == (5, pytest.approx(5e-9))
    assert printed_digits("0.124697") == (6, pytest.approx(5e-7))


def test_compare_to_printed_is_rounding_aware():
    c = compare_to_printed("0.0326325", 0.03263339)
    assert c["sig_digits"] == 6 and not c["matches"]
    assert c["residual_units"] == pytest.approx((0.03263339 - 0.0326325) / 5e-8)
    assert compare_to_printed("0.0326325", 0.03263254)["matches"]
    assert not compare_to_printed("0.0326325", 0.03263256)["matches"]
    assert compare_to_printed("0.0720210", 0.07202099)["matches"]
    assert compare_to_printed("0.0720210", 0.0720209)["residual_units"] == pytest.approx(-2)


def test_printed_literals_are_the_paper_values():
    lit = printed_literals()
    assert lit["cartpole"][12] == ("0.0720210", "0.0720247")
    for system, tab in PAPER_TABLES.items():
        assert {k: tuple(map(float, v)) for k, v in lit[system].items()} == dict(tab)


def _printed():
    rows = []
    for system, tab in printed_literals().items():
        for k, texts in tab.items():
            for col, t in zip(("ocp", "beta"), texts, strict=True):
                d, h = printed_digits(t)
                rows.append(
                    {
                        "system": system,
                        "shift_pi": k,
                        "column": col,
                        "printed": float(t),
                        "sig_digits": d,
                        "half_unit": h,
                    }
                )
    return pd.DataFrame(rows)


def test_residual_units_matches_compare_to_printed():
    p = _printed()
    d = pd.DataFrame({"shift_pi": [8, 8], "column": ["ocp", "beta"], "J": [0.03263339] * 2})
    r = rep_report.residual_units(d, p, "cartpole")
    for row in r.itertuples():
        text = printed_literals()["cartpole"][8][0 if row.column == "ocp" else 1]
        c = compare_to_printed(text, row.J)
        assert row.units == pytest.approx(c["residual_units"])
        assert bool(row.matches) == c["matches"]


def _rs(frames, config=None):
    return RecordSet(
        study="reproduction", frames=frames, config=config or dict(CONFIG), provenance={}
    )


def _bodies(offset_units):
    """Synthetic body records: the shell off the printed rows by ``offset_units``."""
    p = _printed()
    p = p[p["system"] == "ballbot"]
    rows = []
    for body, kc, m, off in (
        ("thin spherical shell", 5 / 3, 2.0, offset_units),
        ("thin ring / hoop", 2.0, 2.0, 1e4),
    ):
        for r in p.itertuples():
            rows.append(
                {
                    "body": body,
                    "kc": kc,
                    "m": m,
                    "shift_pi": r.shift_pi,
                    "column": r.column,
                    "J": r.printed + off * r.half_unit,
                }
            )
    return pd.DataFrame(rows)


def test_body_verdict_follows_the_residuals():
    frames = {"reproduction_printed": _printed(), "reproduction_bodies": _bodies(0.5)}
    md = "\n".join(rep_report._bodies(_rs(frames)))
    assert "The closest is **thin spherical shell**" in md
    assert "matches every printed digit" in md
    assert "20 of 20" in md

    frames["reproduction_bodies"] = _bodies(7.0)
    md2 = "\n".join(rep_report._bodies(_rs(frames)))
    assert "matches every printed digit" not in md2
    assert "still misses rows by up to 7 rounding units" in md2
    assert "0 of 20" in md2


def test_mismatch_verdict_follows_final_errors():
    def mism(worse):
        rows = []
        for plant in ("nominal", "mp x1.3"):
            for ctl, err in (("FAT", 1e-3 if worse else 1e-6), ("adaptation off", 1e-4)):
                rows.append(
                    {
                        "system": "cartpole",
                        "plant": plant,
                        "controller": ctl,
                        "converged": True,
                        "final_norm": err,
                    }
                )
        return pd.DataFrame(rows)

    design = pd.DataFrame(
        [
            {
                "study": "basis",
                "system": "ballbot",
                "variant": f"poly N={n}",
                "converged": c,
                "final_norm": e,
            }
            for n, c, e in ((0, True, 1e-3), (1, False, 50.0), (2, True, 1e-3))
        ]
    )
    ctl = dataclasses.replace(
        _rs({"control_mismatch": mism(False), "control_design": design}), study="control"
    )
    md = "\n".join(rep_report._fat(ctl))
    assert "in 0 of 2 plants" in md and "**does not hold**" not in md.split("\n")[4]
    assert "converges in 1 of 2 cases (final errors 50)" in md

    ctl2 = dataclasses.replace(ctl, frames={**ctl.frames, "control_mismatch": mism(True)})
    md2 = "\n".join(rep_report._fat(ctl2))
    assert "in 2 of 2 plants" in md2 and "**does not hold**" in md2


def _tables(beta_units):
    """Synthetic tables records: OCP column 10 units above the printed rows, Beta column
    ``beta_units`` above."""
    from pdfbench.studies.reproduction import printed_literals

    frames, records = {}, {}
    for system, name in (("cartpole", "table1"), ("ballbot", "table2")):
        rows = []
        for k, (to, tb) in printed_literals()[system].items():
            ho, hb = printed_digits(to)[1], printed_digits(tb)[1]
            rows.append(
                {
                    "variant": "v",
                    "shift_pi": k,
                    "J_ocp": float(to) + 10 * ho,
                    "J_beta": float(tb) + beta_units * hb,
                }
            )
        frames[name] = pd.DataFrame(rows)
        records[system] = name
    return RecordSet(study="tables", frames=frames, config={"records": records}, provenance={})


def test_shared_pipeline_verdict_follows_the_columns():
    hyp = pd.DataFrame(columns=["table", "hypothesis", "shift_pi", "column", "J"])
    rep = _rs({"reproduction_printed": _printed(), "reproduction_hypotheses": hyp})
    cfg = dict(CONFIG, hypotheses={"cartpole": [], "ballbot": []})
    rep = dataclasses.replace(rep, config=cfg)
    md = "\n".join(rep_report._digits(_tables(10.0), rep))
    assert md.count("the two columns err alike") == 2
    assert "0 of 10 rows match" in md and "Equal residuals in both columns" in md
    md2 = "\n".join(rep_report._digits(_tables(-10.0), rep))
    assert md2.count("the two columns err differently") == 2
    assert "Equal residuals in both columns" not in md2
