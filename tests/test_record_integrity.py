"""Records cannot be forged or lost (issue 21).

- every saved record carries its SHA-256, row count and columns in the manifest, and
  ``load`` (so ``pdfbench report --check``) refuses a file that differs from them: exit
  2, one line on stderr, nothing on stdout;
- a malformed manifest (not an object of objects, an entry without its records, a record
  name that is not a plain identifier) is refused the same way;
- entries saved before integrity was recorded still load, flagged as unverified;
- concurrent saves of different studies into one folder never lose an entry.
"""

import hashlib
import json
import multiprocessing
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from pdfbench import pipeline
from pdfbench.harness import files, records
from pdfbench.validation import InputError

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
EXE = [sys.executable, "-m", "pdfbench"]


def _frame(*values: float) -> pd.DataFrame:
    return pd.DataFrame({"x": list(values), "label": [f"v{i}" for i in range(len(values))]})


def _manifest(folder: Path) -> dict:
    return json.loads((folder / records.MANIFEST).read_text())


def _write_manifest(folder: Path, manifest: object) -> None:
    (folder / records.MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


# -- the committed results, re-saved with integrity, then damaged -------------------------


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory) -> Path:
    """A copy of results/ as it is now (it may be regenerated while the tests run)."""
    out = tmp_path_factory.mktemp("snapshot") / "results"
    shutil.copytree(RESULTS, out, ignore=shutil.ignore_patterns("figures", "animations"))
    return out


@pytest.fixture(scope="module")
def resaved(snapshot, tmp_path_factory) -> Path:
    """A copy of :func:`snapshot` whose records were saved again by this version's ``save``.

    The committed manifest predates integrity records; saving the same frames again adds
    them without changing a byte of the CSVs (floats round-trip exactly).
    """
    out = tmp_path_factory.mktemp("resaved") / "results"
    shutil.copytree(snapshot, out)
    for study, entry in records.load_manifest(out).items():
        frames = {n: pd.read_csv(out / records.RECORDS_DIR / f"{n}.csv") for n in entry["records"]}
        extra = [records.CHECKOUT / e for e in entry.get("extra_sources", [])]
        with pytest.MonkeyPatch.context() as mp:
            # Keep the committed provenance: performance.md and scaling.md print the
            # machine and date it records, and the copy must render exactly as results/.
            mp.setattr(records, "provenance", lambda extra=(), p=entry["provenance"]: p)
            records.save(out, study, frames, entry["config"], extra_sources=extra)
    return out


@pytest.fixture
def results(resaved, tmp_path) -> Path:
    """A fresh, damageable copy of :func:`resaved`."""
    out = tmp_path / "results"
    shutil.copytree(resaved, out)
    return out


def _check(folder: Path) -> subprocess.CompletedProcess:
    cmd = [*EXE, "report", "--check", "--out", str(folder)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _refused(folder: Path, *words: str) -> str:
    """Assert ``report --check`` refuses ``folder`` as bad input; return its message."""
    r = _check(folder)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stdout == ""
    assert len(lines) == 1 and lines[0].startswith("pdfbench: error: "), r.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _stale_names(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in pipeline.stale(folder))


def test_resaved_results_are_verified_and_current(resaved, snapshot):
    manifest = records.load_manifest(resaved)
    assert manifest and all(records.verified(e) for e in manifest.values())
    assert records.audit(resaved) == []
    for name in manifest["tables"]["records"]:  # the CSVs are the committed bytes
        path = Path(records.RECORDS_DIR) / f"{name}.csv"
        assert (resaved / path).read_bytes() == (snapshot / path).read_bytes()
    # Re-saving changed nothing a report reads: the copy is exactly as current as results/
    # (compared, not asserted empty, so that this holds while results/ is being redone).
    before = _stale_names(snapshot)
    assert _stale_names(resaved) == before
    r = _check(resaved)
    assert r.returncode == (1 if before else 0), r.stdout + r.stderr


def test_truncated_csv_is_refused(results):
    path = results / "records" / "table1.csv"
    path.write_bytes(path.read_bytes()[:300])
    msg = _refused(results, "records/table1.csv", "sha256", "edited or truncated")
    assert "pdfbench reproduce --only tables" in msg


def test_edited_number_is_refused(results):
    path = results / "records" / "table1.csv"
    lines = path.read_text().splitlines(keepends=True)
    head, row = lines[0], lines[1]
    i = len(row.split(",")[0]) + len(row.split(",")[1]) + 2  # first digit of shift_pi
    assert row[i].isdigit()
    lines[1] = row[:i] + str((int(row[i]) + 1) % 10) + row[i + 1 :]
    path.write_text(head + "".join(lines[1:]))
    _refused(results, "records/table1.csv", "edited or truncated")


def test_manifest_that_is_a_list_is_refused(results):
    _write_manifest(results, [1, 2])
    _refused(results, "manifest.json", "list", "not an object")


def test_manifest_entry_without_records_is_refused(results):
    manifest = _manifest(results)
    del manifest["ocp"]["records"]
    _write_manifest(results, manifest)
    _refused(results, "manifest.json", "'ocp'", "'records'")


def test_empty_csv_is_refused(results):
    (results / "records" / "remedies.csv").write_text("")
    _refused(results, "records/remedies.csv", "is empty")


def test_missing_csv_is_refused(results):
    (results / "records" / "pareto.csv").unlink()
    _refused(results, "records/pareto.csv", "is missing", "pdfbench reproduce --only pareto")


def test_audit_reaches_records_no_report_reads(results):
    # The planning records feed figures only, so rendering the reports never loads them.
    path = results / "records" / "surfaces.csv"
    path.write_bytes(path.read_bytes()[:-40])
    with pytest.raises(InputError, match=r"surfaces\.csv does not match"):
        records.audit(results)


# -- the manifest's shape -----------------------------------------------------------------


def _one_study(tmp_path: Path) -> Path:
    records.save(tmp_path, "s", {"r": _frame(1.0, 2.0)}, {"a": 1})
    return tmp_path


def _edit(key: str, value: object):
    def edit(entry: dict) -> None:
        if value is KeyError:
            del entry[key]
        else:
            entry[key] = value

    return edit


def _edit_file(key: str, value: object):
    def edit(entry: dict) -> None:
        entry["files"]["r"][key] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (_edit("records", KeyError), "has no 'records'"),
        (_edit("config", KeyError), "has no 'config'"),
        (_edit("provenance", KeyError), "has no 'provenance'"),
        (_edit("records", "r"), "not a list of record names"),
        (_edit("records", ["../../etc/passwd"]), "not a plain identifier"),
        (_edit("records", ["r", "r"]), "lists a record twice"),
        (_edit("config", [1]), "'config' that is not an object"),
        (_edit("files", {"other": {}}), "does not describe exactly its records"),
        (_edit_file("sha256", "abc"), "no valid sha256"),
        (_edit_file("rows", True), "no valid row count"),
        (_edit_file("columns", "x"), "no list of column names"),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_malformed_entries_are_refused(tmp_path, edit, words):
    folder = _one_study(tmp_path)
    manifest = _manifest(folder)
    edit(manifest["s"])
    _write_manifest(folder, manifest)
    with pytest.raises(InputError, match="entry of study 's'") as err:
        records.load(folder, "s")
    assert words in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("manifest", [[1, 2], {"s": [1]}, {"s": "x"}, "text", 3])
def test_a_manifest_that_is_not_an_object_of_objects_is_refused(tmp_path, manifest):
    _write_manifest(tmp_path, manifest)
    with pytest.raises(InputError, match="manifest.json"):
        records.load_manifest(tmp_path)


def test_two_studies_cannot_claim_one_record(tmp_path):
    folder = _one_study(tmp_path)
    with pytest.raises(InputError, match="already belongs to study 's'"):
        records.save(folder, "t", {"r": _frame(3.0)}, {})
    assert records.load(folder, "s")["r"]["x"].tolist() == [1.0, 2.0]  # untouched
    manifest = _manifest(folder)
    manifest["t"] = {**manifest["s"]}
    _write_manifest(folder, manifest)
    with pytest.raises(InputError, match="both claim 'r'"):
        records.load_manifest(folder)


def test_an_edited_row_count_is_refused(tmp_path):
    folder = _one_study(tmp_path)
    manifest = _manifest(folder)
    manifest["s"]["files"]["r"]["rows"] = 3
    _write_manifest(folder, manifest)
    with pytest.raises(InputError, match="holds 2 rows"):
        records.load(folder, "s")


@pytest.mark.parametrize(
    ("frames", "words"),
    [
        ({"../escape": _frame(1.0)}, "not a plain identifier"),
        ({"a/b": _frame(1.0)}, "not a plain identifier"),
        ({"r": [1, 2]}, "not a table"),
        ({"r": pd.DataFrame()}, "has no columns"),
        ({"r": pd.DataFrame([[1, 2]], columns=["a", "a"])}, "duplicate column names"),
        ({}, "must map record names"),
    ],
    ids=["traversal", "slash", "not-a-frame", "no-columns", "duplicate-columns", "none"],
)
def test_save_refuses_what_cannot_be_read_back(tmp_path, frames, words):
    folder = tmp_path / "results"
    with pytest.raises(InputError, match=words):
        records.save(folder, "s", frames, {})
    assert not folder.exists() and not (tmp_path / "escape.csv").exists()


def test_save_refuses_a_configuration_that_is_not_a_mapping(tmp_path):
    with pytest.raises(InputError, match="config must be a mapping"):
        records.save(tmp_path, "s", {"r": _frame(1.0)}, [1, 2])
    assert not (tmp_path / records.MANIFEST).exists()


def test_save_records_hash_rows_and_columns(tmp_path):
    rs = records.save(tmp_path, "s", {"r": _frame(1.5, 2.5, 3.5)}, {"a": (1, 2)})
    meta = _manifest(tmp_path)["s"]["files"]["r"]
    data = (tmp_path / "records" / "r.csv").read_bytes()
    assert meta == {
        "sha256": hashlib.sha256(data).hexdigest(),
        "rows": 3,
        "columns": ["x", "label"],
    }
    assert rs.verified and rs.config == {"a": [1, 2]} and len(rs["r"]) == 3


def test_entries_without_integrity_load_but_are_unverified(tmp_path):
    folder = _one_study(tmp_path)
    manifest = _manifest(folder)
    del manifest["s"]["files"]  # as written before integrity was recorded
    _write_manifest(folder, manifest)
    assert not records.verified(records.load_manifest(folder)["s"])
    rs = records.load(folder, "s")
    assert not rs.verified and rs["r"]["x"].tolist() == [1.0, 2.0]
    assert records.audit(folder) == ["s"]
    (folder / "records" / "r.csv").write_text("")  # still refused: empty, not EmptyDataError
    with pytest.raises(InputError, match="is empty"):
        records.load(folder, "s")


def test_committed_results_load(tmp_path):
    # Until results/ is regenerated its entries have no integrity: they must still load.
    manifest = records.load_manifest(RESULTS)
    assert manifest
    rs = records.load(RESULTS, "remedies")
    assert rs.verified == records.verified(manifest["remedies"])


# -- atomic, durable writes ---------------------------------------------------------------


def test_write_atomic_syncs_before_the_rename(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = files.os.fsync, files.os.replace
    monkeypatch.setattr(files.os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd)))
    monkeypatch.setattr(
        files.os, "replace", lambda a, b: (calls.append("replace"), real_replace(a, b))
    )
    path = files.write_atomic(tmp_path / "f.txt", "hello\n")
    assert path.read_text() == "hello\n"
    assert calls[:2] == ["fsync", "replace"]  # data on disk first, then the name
    assert calls[2:] == ["fsync"]  # then the folder entry
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]  # no temporary file left


# -- concurrent saves ---------------------------------------------------------------------

WORKERS, STUDIES_EACH, ROUNDS = 4, 5, 5


def _save_many(folder: str, worker: int, barrier) -> None:
    """One process saving its studies into the shared folder as fast as it can."""
    # The real provenance fingerprints the sources (~0.3 s a save): a stub keeps the test
    # fast and makes the saves collide far more often.
    records.provenance = lambda extra=(): {"stub": True}
    barrier.wait(timeout=30)
    for k in range(STUDIES_EACH):
        name = f"w{worker}_s{k}"
        records.save(folder, name, {f"r_{name}": _frame(worker, k)}, {"worker": worker})


def test_concurrent_saves_lose_no_entry(tmp_path):
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    expected = {f"w{w}_s{k}" for w in range(WORKERS) for k in range(STUDIES_EACH)}
    start = time.monotonic()
    for round_ in range(ROUNDS):
        folder = tmp_path / f"round{round_}"
        barrier = ctx.Barrier(WORKERS)
        procs = [
            ctx.Process(target=_save_many, args=(str(folder), w, barrier)) for w in range(WORKERS)
        ]
        for p in procs:
            p.start()
        for p in procs:
            p.join(timeout=60)
        assert [p.exitcode for p in procs] == [0] * WORKERS
        assert set(records.load_manifest(folder)) == expected, f"round {round_}"
        assert records.audit(folder) == []  # every file matches its entry
    assert time.monotonic() - start < 10
