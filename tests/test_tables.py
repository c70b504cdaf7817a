"""`pdfbench tables` end to end, and the claims its committed records make."""

import json
from pathlib import Path

import pandas as pd
import pytest

from pdfbench.harness.records import load
from pdfbench.paper import CLAIMS, TABLE_I
from tests.helpers import run

RESULTS = Path(__file__).resolve().parents[1] / "results"
FIDELITY = 2e-4  # the reproduction target of results/table1.md and REPRODUCTION.md


@pytest.fixture(scope="module")
def cartpole_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    r = run("tables", "--system", "cartpole", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    return out, r


def test_tables_cli_writes_records_manifest_and_report(cartpole_table):
    out, r = cartpole_table
    t1 = pd.read_csv(out / "records" / "table1.csv")
    assert list(t1["shift_pi"]) == sorted(TABLE_I) and t1["success"].all()
    manifest = json.loads((out / "manifest.json").read_text())
    entry = manifest["tables"]
    assert entry["records"] == ["table1"] and entry["config"]["systems"] == ["cartpole"]
    assert entry["provenance"]["cores"] >= 1 and entry["provenance"]["source_fingerprint"]
    md = (out / "table1.md").read_text()
    assert md.startswith("# Table I")
    # a one-line summary per table, its verdicts and where it went (--verbose prints it)
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("table1 (cartpole)"))
    assert "fidelity ok" in line and str(out / "table1.md") in line
    assert not (out / "table2.md").exists()  # only what was asked for


def test_table_I_reproduces_within_the_target(cartpole_table):
    out, _ = cartpole_table
    t1 = pd.read_csv(out / "records" / "table1.csv")
    assert (t1["dev_ocp"].abs() < FIDELITY).all() and (t1["dev_beta"].abs() < FIDELITY).all()
    # The OCP plan itself lies below every Beta plan, and the claims hold as printed.
    assert (t1["J_ocp"] <= t1["J_beta"]).all()
    assert 100 * t1["gap"].max() <= CLAIMS["cartpole"]["gap_pct"]
    assert t1["qb_diff_rad"].max() < CLAIMS["cartpole"]["qb_diff_rad"]


def test_committed_table_II_needs_the_shell_hoop():
    t2 = load(RESULTS, "tables")["table2"]
    printed = t2[t2["variant"] == "as-printed"]
    shell = t2[t2["variant"] == "shell-hoop kc=5/3"]
    assert (printed["dev_beta"] < -0.4).all() and (printed["dev_ocp"] < -0.4).all()
    assert (shell["dev_beta"].abs() < FIDELITY).all() and (shell["dev_ocp"].abs() < FIDELITY).all()


def test_committed_tables_of_other_systems():
    rs = load(RESULTS, "tables")
    for name in ("table_hoop_pendulum", "table_segway"):
        t = rs[name]
        assert len(t) == 10 and t["success"].all()
        assert (t["J_ocp"] <= t["J_beta"]).all()
        assert t["J_ocp_paper"].isna().all()


def _md_tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    """Every Markdown table in ``text``: (headers, rows of cells)."""
    out, block = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            block.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif block:
            out.append((block[0], block[2:]))
            block = []
    return out


def _cell(column: str, value) -> str:
    from pdfbench.reports import markdown
    from pdfbench.reports.tables import _FORMATS

    f = _FORMATS.get(column, ".6g")
    return f(value) if callable(f) else markdown.num(value, f)


@pytest.mark.fast
@pytest.mark.parametrize("name", ["table1", "table2", "table_inverted_cartpole", "table_segway"])
def test_every_table_cell_is_its_own_record_field(name):
    """A column is identified by its record field, never by its header text (two are "dev")."""
    from pdfbench.reports.tables import _COLUMNS, _COLUMNS_NEW, derived

    rec = derived(load(RESULTS, "tables")[name])  # ratios are recomputed from J and times
    tables = _md_tables((RESULTS / f"{name}.md").read_text())
    main = [t for t in tables if t[0][0] == "shift [pi]"]
    assert len(main) == rec["variant"].nunique()
    for (headers, rows), (_, d) in zip(main, rec.groupby("variant", sort=False), strict=True):
        cols = _COLUMNS if headers == list(_COLUMNS.values()) else _COLUMNS_NEW
        assert headers == list(cols.values())
        assert len(rows) == len(d)
        for row, (_, r) in zip(rows, d.iterrows(), strict=True):
            assert row == [_cell(c, r[c]) for c in cols], (name, r["shift_pi"])


@pytest.mark.fast
def test_table_writer_keeps_columns_that_share_a_header():
    from pdfbench.reports.markdown import table

    df = pd.DataFrame({"a": [1.0, 2.0], "b": [3.0, 4.0]})
    ((headers, rows),) = _md_tables(table(df, {"a": "dev", "b": "dev"}))
    assert headers == ["dev", "dev"] and rows == [["1", "3"], ["2", "4"]]
