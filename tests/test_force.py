"""--force on sweep, study and reproduce: every case recomputed, its row replaced.

The runs are in-process with the code version pinned: a case's key holds the source
fingerprint, which an edit elsewhere in the checkout between two runs would change.
"""

import sqlite3
import textwrap

import pytest

from pdfbench import cli
from pdfbench.harness import sweep as sweep_mod
from pdfbench.harness.store import STORE_NAME
from pdfbench.studies import space
from tests.helpers import run

SWEEP = ["sweep", "--system", "cartpole", "--shifts", "0:1:2", "--planners", "beta"]
SWEEP += ["--repeat", "1", "--no-progress"]


def _rows(folder) -> dict[str, tuple[int, float]]:
    """key -> (n_computed, finished_at) of every stored case."""
    con = sqlite3.connect(folder / STORE_NAME)
    try:
        recs = con.execute("SELECT key, n_computed, finished_at FROM cases").fetchall()
        return {k: (n, t) for k, n, t in recs}
    finally:
        con.close()


@pytest.fixture
def cli_run(monkeypatch, capsys):
    """``pdfbench ARGS`` in this process: (exit status, stdout, stderr)."""
    monkeypatch.setattr(sweep_mod, "case_version", lambda: "pinned")
    monkeypatch.setattr(space, "case_version", lambda: "pinned")

    def go(*args):
        code = cli.main([str(a) for a in args])
        out, err = capsys.readouterr()
        return code, out, err

    return go


def _refused(r, *words) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_sweep_force_recomputes_and_replaces_resume_reuses(tmp_path, cli_run):
    out = tmp_path / "out"
    assert cli_run(*SWEEP, "--out", out)[0] == 0
    first = _rows(out)
    assert len(first) == 2 and all(n == 1 for n, _ in first.values())

    code, _, err = cli_run(*SWEEP, "--out", out, "--force")
    assert code == 0, err
    forced = _rows(out)
    assert forced.keys() == first.keys()  # the same cases, not duplicated
    for key, (n, t) in forced.items():
        assert n == 2 and t > first[key][1]  # computed again, its row replaced

    code, _, err = cli_run(*SWEEP, "--out", out, "--resume")
    assert code == 0, err
    assert _rows(out) == forced  # reused as stored


def test_study_force_recomputes_and_replaces_resume_reuses(tmp_path, cli_run):
    toml = tmp_path / "tiny.toml"
    toml.write_text(
        textwrap.dedent(
            """
            [study]
            kind = "planning"
            system = "cartpole"
            name = "tiny"
            [grid]
            shift = [1.0]
            planners = ["beta"]
            """
        )
    )
    out = tmp_path / "out"
    study = ["study", toml, "--out", out, "--no-figures", "--no-progress"]
    assert cli_run(*study)[0] == 0
    first = _rows(out)
    code, stdout, err = cli_run(*study, "--force")
    assert code == 0 and "1 computed" in stdout, (stdout, err)
    forced = _rows(out)
    assert forced.keys() == first.keys() and len(forced) == 1
    assert all(n == 2 and t > first[k][1] for k, (n, t) in forced.items())
    code, stdout, err = cli_run(*study, "--resume")
    assert code == 0 and "0 computed" in stdout, (stdout, err)
    assert _rows(out) == forced


@pytest.mark.parametrize(
    ("args", "other"),
    [
        ([*SWEEP, "--out", "{out}", "--force", "--resume"], "--resume"),
        (["study", "grid", "--out", "{out}", "--force", "--resume"], "--resume"),
        (["reproduce", "--out", "{out}", "--force", "--stale"], "--stale"),
    ],
    ids=["sweep", "study", "reproduce"],
)
def test_force_excludes_reuse(tmp_path, args, other):
    out = tmp_path / "out"
    r = run(*[a.format(out=out) for a in args], timeout=120)
    _refused(r, "--force", other)
    assert not out.exists()  # refused before anything was computed or written
