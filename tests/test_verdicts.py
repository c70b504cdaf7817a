"""Every verdict sentence of every report is computed: render the committed records with the
finding reversed and the sentence changes with it."""

import dataclasses
from pathlib import Path

import pandas as pd
import pytest

from pdfbench.harness.records import load
from pdfbench.reports import control, ocp, performance, remedies, reproduction, tables

RESULTS = Path(__file__).resolve().parents[1] / "results"


def _altered(rs, name, fn):
    frames = dict(rs.frames)
    frames[name] = fn(frames[name].copy())
    return dataclasses.replace(rs, frames=frames)


class _Lazy(dict):
    def __missing__(self, key):
        self[key] = load(RESULTS, key)
        return self[key]


@pytest.fixture(scope="module")
def rec():
    return _Lazy()


def _text(out):
    return "\n".join(out.values())


# ---------------------------------------------------------------- tables


def test_table_fidelity_sentence_follows_deviations(rec):
    t = rec["tables"]
    assert "Fidelity: every row within" in tables.render(t)["table1.md"]

    def worse(df):  # the primary quantity: the report computes the deviation from it
        i = df.index[-1]
        df.loc[i, "J_beta"] = df.loc[i, "J_beta_paper"] * (1 + 10 * t.config["fidelity_tol"])
        return df

    md = tables.render(_altered(t, "table1", worse))["table1.md"]
    assert "Fidelity: **1 of" in md and "every row within" not in md


def test_table_gap_claim_follows_gap(rec):
    t = rec["tables"]
    claim = t.config["claims"]["cartpole"]["gap_pct"]
    md = tables.render(t)["table1.md"]
    assert "more than the optimum: measured" in md and "**holds**" in md

    def bigger(df):  # the primary quantity: the report computes the gap from it
        df["J_beta"] = df["J_ocp"] * (1 + 2 * claim / 100)
        return df

    md2 = tables.render(_altered(t, "table1", bigger))["table1.md"]
    assert md2.count("**does not hold**") == 1


def test_table_qb_claim_follows_records(rec):
    t = rec["tables"]
    lim = t.config["claims"]["cartpole"]["qb_diff_rad"]

    def far(df):
        df["qb_diff_rad"] = 2 * lim
        return df

    md = tables.render(_altered(t, "table1", far))["table1.md"]
    assert "rad: **does not hold**" in md


def test_table_failed_rows_are_said(rec):
    def fail(df):
        df.loc[df.index[0], "success"] = False
        return df

    md = tables.render(_altered(rec["tables"], "table1", fail))["table1.md"]
    assert "**1 rows failed**" in md and "passed its independent check" not in md


# ---------------------------------------------------------------- ocp


def test_ocp_same_optimum_and_iterations_follow_records(rec):
    o = rec["ocp"]
    md = _text(ocp.render(o))
    assert "reach the same optimum" in md and "the Beta guess needs the fewest" in md

    def differ(df):
        df.loc[df["guess"] == "zero", "J"] *= 1 + 1e-6
        df.loc[df["guess"] == "beta", "iterations"] = 99
        return df

    md2 = _text(ocp.render(_altered(o, "ocp_guesses", differ)))
    assert "do **not** all reach the same optimum" in md2
    assert "does **not** save iterations" in md2


# ---------------------------------------------------------------- remedies


def test_remedies_reading_follows_records(rec):
    r = rec["remedies"]
    md = _text(remedies.render(r))

    def osc_ok(df):
        df.loc[df["kind"] == "oscillations", "success"] = True
        df.loc[df["kind"] == "single", "J_ocp"] = float("nan")
        return df

    md2 = _text(remedies.render(_altered(r, "remedies", osc_ok)))
    assert ("Oscillations relieve the bound less often" in md) != (
        "Oscillations relieve the bound less often" in md2
    )
    assert "(it flattens q_b against the bound)" not in md2
    assert "reaches the shift in the original T in 0 of" in md2


# ---------------------------------------------------------------- control


def test_mismatch_better_worse_follow_records(rec):
    c = rec["control"]
    md = _text(control.render(c))

    def swap(df):
        on, off = df["controller"] == "FAT", df["controller"] == "adaptation off"
        a, b = df.loc[on, "final_norm"].to_numpy(), df.loc[off, "final_norm"].to_numpy()
        df.loc[on, "final_norm"], df.loc[off, "final_norm"] = b, a
        return df

    md2 = _text(control.render(_altered(c, "control_mismatch", swap)))
    line = [ln for ln in md.splitlines() if ln.startswith("- cartpole: FAT ends closer")][0]
    line2 = [ln for ln in md2.splitlines() if ln.startswith("- cartpole: FAT ends closer")][0]
    better_before = line.split("adaptation for ")[1].split("; it does")[0].split(", ")
    worse_after = line2.split("does **not** for ")[1]
    assert better_before != ["no case"]
    assert all(case in worse_after for case in better_before)
    assert line != line2


def test_design_stability_follows_eigenvalues(rec):
    c = rec["control"]

    def flip(df):
        df["max_re_eig"] = -df["max_re_eig"].abs() - 1.0
        for j in range(4):  # every state on target: the report computes "converged" itself
            df[f"error_{j}"] = 0.0
        df["t_final"] = df["t_end"]
        return df

    md = _text(control.render(_altered(c, "control_design", flip)))
    assert "**unstable**" not in md and "none fails." in md

    def unstable(df):
        df["max_re_eig"] = df["max_re_eig"].abs() + 1.0
        return df

    md2 = _text(control.render(_altered(c, "control_design", unstable)))
    assert "loop is **unstable**" in md2


def _repro(rec):
    return {k: rec[k] for k in reproduction.NEEDS}


def test_figure_convergence_follows_records(rec):
    c = rec["control"]

    def diverge(df):
        df["error_0"] = 10.0  # the fiber far from its target: not converged, by the report
        return df

    md = _text(control.render(_altered(c, "control_figs", diverge)))
    assert "**does not converge**" in md
    rp = _repro(rec)
    rp["control"] = _altered(c, "control_figs", diverge)
    text = _text(reproduction.render(rp))
    assert "**not converged**" in text


def test_tracking_better_worse_follow_records(rec):
    c = rec["control"]

    def swap(df):
        fat, off = df["method"] == "FAT tracking", df["method"] == "tracking, adaptation off"
        for col in ("final_error_at_T", "final_error_after_settling"):
            a, b = df.loc[fat, col].to_numpy(), df.loc[off, col].to_numpy()
            df.loc[fat, col], df.loc[off, col] = b, a
        return df

    def verdicts(md):
        return [ln.split("At T FAT is ")[1] for ln in md.splitlines() if "At T FAT is " in ln]

    a = verdicts(_text(control.render(c)))
    b = verdicts(_text(control.render(_altered(c, "control_tracking", swap))))
    assert a and a != b


# ---------------------------------------------------------------- performance


def test_targets_follow_records(rec):
    b = rec["bench"]
    t0 = performance.target_table(b)

    def faster(df):
        df.loc[
            df["case"].isin(["ocp", "solve_bvp", "python-control collocation", "loop"]), "median_s"
        ] *= 1e6
        for t in b.config["limits"]:  # every time target: half its threshold
            sel = df["case"] == t["case"]
            per = df.loc[sel, "n"] if t["per_plan"] else 1.0
            df.loc[sel, "median_s"] = t["threshold_s"] / 2 * per
        # the verified Beta plan far below its own limit, so that its ratio to the OCP (now
        # at half of the OCP's limit) and to the residual floor hold too
        df.loc[df["case"] == "beta", "median_s"] = (
            df.loc[df["case"] == "residual_eval", "median_s"].min() / 1e3
        )
        return df

    t1 = performance.target_table(_altered(b, "bench", faster))
    assert t1["met"].all()
    md = performance.render(_altered(b, "bench", faster))["performance.md"]
    assert "**no**" not in md and "Where the time goes" not in md
    if not t0["met"].all():
        assert "Where the time goes" in performance.render(b)["performance.md"]


# ---------------------------------------------------------------- reproduction


def test_reproduction_table_verdicts_follow_records(rec):
    md = _text(reproduction.render(_repro(rec)))
    assert "## Table I (cart-pole): reproduced as printed" in md

    def off(df):
        df["dev_ocp"] = df["dev_ocp"] * 1e3
        return df

    rp = _repro(rec)
    rp["tables"] = _altered(rec["tables"], "table1", off)
    md2 = _text(reproduction.render(rp))
    assert "## Table I (cart-pole): **not** reproduced as printed" in md2

    def fixed_bad(df):
        v = df["variant"] != df["variant"].iloc[0]
        df.loc[v, "dev_beta"] = 0.5
        return df

    rp["tables"] = _altered(rec["tables"], "table2", fixed_bad)
    md3 = _text(reproduction.render(rp))
    assert "no single factor found" in md3 and "rows still deviate" in md3


def test_reproduction_claims_follow_records(rec):
    md = _text(reproduction.render(_repro(rec)))
    n_fail = md.count("| **does not hold** |")

    def gap0(df):
        df["gap"] = 0.0
        return df

    rp = _repro(rec)
    tabs = rec["tables"]
    for name in tabs.frames:
        tabs = _altered(tabs, name, gap0)
    rp["tables"] = tabs
    md2 = _text(reproduction.render(rp))
    assert md2.count("| **does not hold** |") == 0 and (n_fail > 0) == (md != md2)


@pytest.mark.fast
def test_cold_start_sentence_follows_records():
    b = pd.DataFrame(
        {"case": ["cold_cli", "cold_cli_sources", "cold_cli"], "median_s": [0.3, 0.45, 0.3]}
    )
    text = " ".join(performance._cold_start(b))
    assert "300.0 ms" in text and "450.0 ms" in text and "1.50 times" in text
    b.loc[1, "median_s"] = 0.9
    assert "3.00 times" in " ".join(performance._cold_start(b))
    assert performance._cold_start(b[b["case"] == "cold_cli"]) == []
