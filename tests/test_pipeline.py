"""results/ is a pure function of its records, and the records are current.

- the committed Markdown equals what the committed records render to;
- every record set carries the fingerprint of the current computing sources;
- no report renderer holds a numeric literal (numbers come from records);
- every verdict sentence flips when the records say the opposite.
"""

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pdfbench import pipeline
from pdfbench.harness.provenance import source_fingerprint
from pdfbench.harness.records import load_manifest
from pdfbench.reports import REPORTS

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
RENDERERS = sorted((ROOT / "pdfbench" / "reports").glob("*.py"))
#: Units, drawing and styling live in these; every other renderer must be literal-free.
UNIT_AND_STYLE = {"markdown.py", "figures.py", "animate.py", "__init__.py"}


def test_committed_reports_equal_their_records():
    assert pipeline.stale(RESULTS) == []


def test_every_report_is_rendered_from_committed_records():
    have = set(load_manifest(RESULTS))
    for name, rep in REPORTS.items():
        assert set(rep.needs) <= have, f"report {name} has no committed records"


@pytest.mark.parametrize("study", sorted(load_manifest(RESULTS)))
def test_records_carry_the_current_source_fingerprint(study):
    entry = load_manifest(RESULTS)[study]
    extra = [ROOT / e for e in entry.get("extra_sources", [])]
    assert entry["provenance"]["source_fingerprint"] == source_fingerprint(extra), (
        f"results/ records of {study!r} were computed by other code: run "
        f"`pdfbench reproduce --only {study}` (or `nox -s bench`)"
    )
    prov = entry["provenance"]
    for key in (
        "pdfbench",
        "commit",
        "dirty",
        "python",
        "casadi",
        "ipopt",
        "numpy",
        "scipy",
        "cpu",
        "cores",
        "date",
    ):
        assert key in prov, key
    assert entry["config"], "a record set without its configuration"


@pytest.mark.parametrize(
    "path", [p for p in RENDERERS if p.name not in UNIT_AND_STYLE], ids=lambda p: p.name
)
def test_renderers_hold_no_numeric_literals(path):
    literals = [
        (n.lineno, n.value)
        for n in ast.walk(ast.parse(path.read_text()))
        if isinstance(n, ast.Constant)
        and isinstance(n.value, (int, float, complex))
        and not isinstance(n.value, bool)
        and n.value not in (0, 1)
    ]
    assert not literals, f"numeric literals in {path.name}: {literals}"


@pytest.mark.fast
@pytest.mark.parametrize(
    "flags", [["--check"], ["--verify"], ["--no-figures"], ["--check", "--json"]]
)
def test_report_on_a_folder_without_records_is_bad_input(tmp_path, capsys, flags):
    # a typo in --out must not pass as "results are current" (or as 0 checked numbers)
    from pdfbench import cli

    for folder in (tmp_path / "typo", tmp_path):
        assert cli.main(["report", "--out", str(folder), *flags]) == 2
        out, err = capsys.readouterr()
        assert out == "" and "holds no records" in err and len(err.strip().splitlines()) == 1


def test_report_check_cli(tmp_path):
    from tests.helpers import run_all

    # Two copies, one as committed and one hand-edited: the two checks run at once.
    res, edited = tmp_path / "results", tmp_path / "edited"
    for folder in (res, edited):
        shutil.copytree(RESULTS, folder, ignore=shutil.ignore_patterns("figures"))
    (edited / "control.md").write_text("hand-edited\n")
    ok, bad = run_all(
        ("report", "--out", str(res), "--check"), ("report", "--out", str(edited), "--check"),
        timeout=120,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert bad.returncode == 1 and "control.md" in bad.stdout
    cmd = [sys.executable, "-m", "pdfbench", "report", "--out", str(edited)]
    fixed = subprocess.run([*cmd, "--no-figures"], capture_output=True, text=True, timeout=120)
    assert fixed.returncode == 0, fixed.stderr
    assert (edited / "control.md").read_text() == (RESULTS / "control.md").read_text()


def test_manifest_is_json_with_provenance():
    m = json.loads((RESULTS / "manifest.json").read_text())
    assert {"tables", "ocp", "remedies", "control", "planning", "reproduction", "bench"} <= set(m)


# -- the fingerprint counts what can change a number, nothing else -----------------------


def _package_copy(tmp_path, monkeypatch):
    """A copy of the package that the fingerprint reads, with two studies recorded from it."""
    import pandas as pd

    from pdfbench.harness import provenance, records

    root = tmp_path / "checkout"
    shutil.copytree(
        ROOT / "pdfbench", root / "pdfbench", ignore=shutil.ignore_patterns("__pycache__")
    )
    monkeypatch.setattr(provenance, "PACKAGE_ROOT", root / "pdfbench")
    monkeypatch.setattr(pipeline, "CHECKOUT_ROOT", root)
    monkeypatch.setattr(records, "CHECKOUT", root)
    out = tmp_path / "results"
    toml = root / "pdfbench" / "studies" / "files" / "gap_over_l_and_shift.toml"
    frame = pd.DataFrame({"x": [1.0]})
    records.save(out, "tables", {"t": frame}, {"a": 1})
    records.save(out, "space_gap", {"g": frame}, {"a": 1}, extra_sources=[toml])
    return root / "pdfbench", out


def _current(out) -> set:
    return {"tables", "space_gap"} - set(pipeline.outdated(out))


def test_a_docstring_comment_or_format_edit_stales_nothing(tmp_path, monkeypatch):
    pkg, out = _package_copy(tmp_path, monkeypatch)
    before = source_fingerprint()
    assert _current(out) == {"tables", "space_gap"}
    path = pkg / "planning" / "beta.py"
    text = path.read_text()
    edited = text.replace('"""The paper\'s Beta-function planner', '"""Edited.\n\nThe planner', 1)
    edited = edited.replace("\ndef plan_beta(", "\n# a new comment\n\n\ndef plan_beta(", 1)
    edited = edited.replace("_TABLE_POINTS = 256", "_TABLE_POINTS = (256)", 1)
    assert edited != text
    path.write_text(edited)
    assert source_fingerprint() == before
    assert _current(out) == {"tables", "space_gap"}
    path.write_text(text.replace("_TABLE_POINTS = 256", "_TABLE_POINTS = 255", 1))
    assert source_fingerprint() != before
    assert _current(out) == set()


def test_a_study_file_edit_stales_that_study_only(tmp_path, monkeypatch):
    pkg, out = _package_copy(tmp_path, monkeypatch)
    toml = pkg / "studies" / "files" / "gap_over_l_and_shift.toml"
    text = toml.read_text()
    toml.write_text("# only a comment\n" + text)
    assert _current(out) == {"tables", "space_gap"}
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.replace(" ", "").startswith("T="))
    lines[i] = "T = 7.5"
    toml.write_text("\n".join(lines) + "\n")
    assert _current(out) == {"tables"}


def test_a_plugin_code_change_is_a_new_case(tmp_path, monkeypatch):
    import importlib.util

    from pdfbench.fingerprint import code_fingerprint

    src = tmp_path / "myplugin_fp.py"
    body = '"""A plugin."""\n\n\ndef planner(model, shift, T, *, qb_bound=None, verbose=False):\n'
    src.write_text(body + "    return 1.0\n")
    spec = importlib.util.spec_from_file_location("myplugin_fp", src)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    first = code_fingerprint(mod.planner)
    src.write_text(body.replace("A plugin.", "A documented plugin.") + "    return 1.0\n")
    assert code_fingerprint(mod.planner) == first
    src.write_text(body + "    return 2.0\n")
    assert code_fingerprint(mod.planner) != first


def test_reproduce_stale_recomputes_nothing_when_current(tmp_path):
    out = tmp_path / "results"
    shutil.copytree(RESULTS, out, ignore=shutil.ignore_patterns("animations", "figures"))
    r = subprocess.run(
        [sys.executable, "-m", "pdfbench", "reproduce", "--stale", "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"written": []}
    assert "current" in r.stderr


def test_every_committed_record_is_verified_against_its_manifest():
    from pdfbench.harness.records import audit

    assert audit(RESULTS) == []


def test_report_verify_recomputes_a_sample_and_names_a_forgery(tmp_path):
    from pdfbench.harness.records import load, save

    out = tmp_path / "results"
    shutil.copytree(RESULTS, out, ignore=shutil.ignore_patterns("animations", "figures"))
    # A forged J, saved with a valid integrity record, is still caught by recomputing it.
    rs = load(out, "tables")
    forged = rs["table1"].copy()
    forged["J_beta"] = forged["J_beta"] * (1 - 1e-4)
    alone = tmp_path / "forged"
    save(alone, "tables", {"table1": forged}, rs.config)
    # The two runs read separate folders and are independent processes: run them at once
    # (each recomputes on one core) and check each one's own exit code and output.
    cmd = [sys.executable, "-m", "pdfbench", "report", "--verify", "--sample", "1"]
    pipe = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    whole = subprocess.Popen([*cmd, "--out", str(out), "--json"], **pipe)
    lone = subprocess.Popen([*cmd, "--out", str(alone)], **pipe)
    try:
        lone_out, lone_err = lone.communicate(timeout=600)
        whole_out, whole_err = whole.communicate(timeout=600)
    finally:
        for proc in (whole, lone):
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert whole.returncode == 0, whole_out + whole_err
    found = json.loads(whole_out)
    assert found["verified"] and found["checked"] >= 3 and "tables" not in found["unchecked"]
    assert lone.returncode == 1, lone_out + lone_err
    assert "mismatch: tables/table1" in lone_out and "J_beta" in lone_out


def test_the_commit_is_the_running_packages_own_checkout_or_unknown(tmp_path, monkeypatch):
    # found by a new user: an installed pdfbench recorded the HEAD of the folder it ran in
    from pdfbench.harness import provenance

    def git(cwd, *args):
        return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                              text=True).stdout.strip()  # fmt: skip

    repo = tmp_path / "other"
    (repo / "venv" / "site-packages").mkdir(parents=True)
    git(repo, "init", "-q")
    (repo / "a.txt").write_text("a")
    git(repo, "add", "a.txt")
    git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    installed = repo / "venv" / "site-packages" / "pdfbench"
    shutil.copytree(ROOT / "pdfbench", installed, ignore=shutil.ignore_patterns("__pycache__"))
    of_the_clone = provenance.source_fingerprint()
    monkeypatch.setattr(provenance, "PACKAGE_ROOT", installed)
    monkeypatch.chdir(repo)  # run from some clone, installed inside another's folder
    prov = provenance.provenance()
    assert prov["commit"] == "unknown" and prov["dirty"] is None
    assert prov["source_fingerprint"] == of_the_clone  # the same code, installed: the same
    if (ROOT / ".git").exists():  # a clone of its own (not an unpacked sdist)
        monkeypatch.setattr(provenance, "PACKAGE_ROOT", ROOT / "pdfbench")
        assert provenance.provenance()["commit"] == git(ROOT, "rev-parse", "HEAD")
