"""Store safety (issue 22): read-only output refused before computing, stale -wal/-shm
files survived, option values without a reproducible key refused."""

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from pdfbench import cli, pipeline
from pdfbench.harness import sweep as sweep_mod
from pdfbench.harness.records import check_writable
from pdfbench.harness.store import STORE_NAME, Store, case_key
from pdfbench.validation import InputError

SWEEP = ["sweep", "--system", "cartpole", "--shifts", "0:1:2", "--planners", "beta"]
SWEEP += ["--repeat", "1", "--no-progress"]


def _config(shift: float = 1.0, **options) -> dict:
    return {
        "system": "cartpole",
        "planner": "beta",
        "shift": shift,
        "T": 10.0,
        "version": "v",
        "options": options,
    }


def _cli(capsys, *args) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _refused(result, *words) -> str:
    code, out, err = result
    assert code == 2, (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pdfbench: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# -- (a) a read-only output folder or records/ is refused before anything is computed ----


@contextlib.contextmanager
def _read_only(path: Path):
    """Make ``path`` unwritable: its mode, or (as root, whom modes do not stop) the
    immutable attribute; skip the test where neither works."""
    mode = path.stat().st_mode
    path.chmod(0o555 if path.is_dir() else 0o444)
    immutable = False
    if os.access(path, os.W_OK):
        immutable = subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0
    try:
        if os.access(path, os.W_OK):
            pytest.skip("cannot make a path read-only here (root without chattr)")
        yield path
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        path.chmod(mode)


@pytest.fixture(autouse=True)
def _no_computing(monkeypatch):
    """Any case that reaches a planner fails the test: refusals come first."""
    calls = []
    real = sweep_mod._safe_case

    def counted(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(sweep_mod, "_safe_case", counted)
    return calls


def test_sweep_into_read_only_folder_is_refused_before_computing(tmp_path, capsys, _no_computing):
    out = tmp_path / "out"
    out.mkdir()
    with _read_only(out):
        line = _refused(_cli(capsys, *SWEEP, "--out", out), str(out))
    assert "writ" in line or "read-only" in line
    assert _no_computing == [] and not (out / STORE_NAME).exists()


@pytest.mark.parametrize("name", [STORE_NAME, f"{STORE_NAME}-wal", f"{STORE_NAME}-shm"])
def test_read_only_store_files_are_refused_on_opening(tmp_path, capsys, name):
    out = tmp_path / "out"
    Store(out / STORE_NAME).close()
    (out / name).touch()
    with _read_only(out / name):
        with pytest.raises(InputError, match="read-only"):
            Store(out / STORE_NAME)
        _refused(_cli(capsys, *SWEEP, "--out", out), name, "read-only")


def _tiny_study(tmp_path: Path) -> Path:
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
    return toml


@pytest.mark.parametrize("sub", ["records", "figures", "."])
def test_study_into_read_only_records_is_refused_before_computing(tmp_path, capsys, sub):
    out = tmp_path / "out"
    (out / sub).mkdir(parents=True, exist_ok=True)
    study = ["study", _tiny_study(tmp_path), "--out", out, "--no-progress"]
    with _read_only(out / sub):
        _refused(_cli(capsys, *study), "permission denied")
        assert not (out / STORE_NAME).exists()  # the study never opened its store
        if sub == "figures":  # a Markdown-only study writes no figures
            code, _, err = _cli(capsys, *study, "--no-figures")
            assert code == 0, err


def test_reproduce_into_read_only_records_is_refused_before_computing(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "records").mkdir(parents=True)
    with _read_only(out / "records"):
        start = time.perf_counter()
        _refused(_cli(capsys, "reproduce", "--only", "planning", "--out", out), "records")
        with pytest.raises(InputError, match="read-only folder"):
            pipeline.reproduce(out, ["planning"], show_progress=False)
        assert time.perf_counter() - start < 30  # the planning study takes minutes
    assert not (out / "manifest.json").exists()


def test_check_writable_creates_nothing(tmp_path):
    assert check_writable(tmp_path / "a" / "b", figures=True) == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError, match="not a folder"):
        check_writable(tmp_path / "f")
    with pytest.raises(InputError, match="not a folder"):
        Store(tmp_path / "f" / STORE_NAME)


# -- (b) -wal and -shm left by a killed process do not break the next run -----------------

_WRITER = """
import sys
import numpy as np
from pdfbench.harness.store import Store, case_key
store = Store(sys.argv[1])
i = 0
while True:
    c = {"system": "cartpole", "planner": "beta", "shift": float(i), "T": 10.0,
         "version": "v", "options": {}}
    store.claim(case_key(c))
    if i == 20:
        print("writing", flush=True)
    store.finish(case_key(c), c, {"success": True, "J": float(i)}, np.zeros(1001))
    i += 1
"""


def _killed_writer(path: Path) -> None:
    """A process writing cases into ``path`` as fast as it can, killed (SIGKILL) mid-way."""
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE)
    try:
        assert p.stdout.readline().strip() == b"writing"
        time.sleep(0.5)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
        p.stdout.close()


def test_store_killed_mid_write_reopens_whole(tmp_path):
    path = tmp_path / STORE_NAME
    _killed_writer(path)
    assert Path(f"{path}-wal").exists() and Path(f"{path}-shm").exists()
    with Store(path) as st:  # its quick_check passes, or opening raises
        df = st.frame()
        assert len(df) >= 20
        assert (df["J"] == df["shift"]).all()  # no torn row
        for c in st.claims():  # a dead process's claim is taken over
            assert st.claim(c["key"]) == "claimed"
        cfg = _config(shift=-1.0)
        assert st.claim(case_key(cfg)) == "claimed"
        st.finish(case_key(cfg), cfg, {"success": True, "J": 1.0}, None)
    with Store(path) as st:
        assert len(st.frame()) == len(df) + 1


@pytest.mark.parametrize("damage", ["garbage-shm", "garbage-wal", "orphans"])
def test_stale_wal_and_shm_do_not_break_the_next_sweep(tmp_path, capsys, monkeypatch, damage):
    monkeypatch.setattr(sweep_mod, "case_version", lambda: "pinned")  # one key both runs
    out = tmp_path / "out"
    out.mkdir()
    path = out / STORE_NAME
    _killed_writer(path)
    with Store(path) as st:
        n = len(st.frame())
    rng = np.random.default_rng(0)
    if damage == "garbage-shm":
        Path(f"{path}-shm").write_bytes(rng.bytes(32768))
    elif damage == "garbage-wal":
        Path(f"{path}-wal").write_bytes(rng.bytes(65536))
    else:  # the store deleted without its -wal and -shm (another store's files left over)
        other = tmp_path / "other"
        other.mkdir()
        _killed_writer(other / STORE_NAME)
        path.unlink()
        for ext in ("-wal", "-shm"):
            shutil.copyfile(f"{other / STORE_NAME}{ext}", f"{path}{ext}")
        n = 0
    code, _, err = _cli(capsys, *SWEEP, "--out", out)
    assert code == 0, err
    code, _, err = _cli(capsys, *SWEEP, "--out", out, "--resume")
    assert code == 0, err
    with Store(path) as st:
        assert len(st.frame()) == n + 2


# -- (c) a value whose repr holds a memory address cannot key a case ----------------------


@pytest.mark.parametrize(
    "value",
    [
        repr(object()),
        repr(lambda: 0),
        [1, repr(np.linspace)],
        {"inner": repr(object().__str__)},
    ],
    ids=["object", "function", "in-list", "bound-method"],
)
def test_case_key_refuses_memory_addresses(value):
    with pytest.raises(InputError, match=r"options\.hint.*memory address") as e:
        case_key(_config(hint=value))
    assert "\n" not in str(e.value)


def test_case_key_keeps_ordinary_text():
    for text in ("at 0x10", "<tag at 0x1f", "beta", "(1, 2)", "<Cost.EFFORT: 'effort'>"):
        assert len(case_key(_config(hint=text))) == 64
    assert case_key(_config(hint="beta")) == case_key(_config(hint="beta"))


def test_planner_option_default_without_reproducible_key_is_refused(tmp_path, capsys):
    (tmp_path / "objplan.py").write_text(
        "from pdfbench import plan_beta\n\n_HINT = object()\n\n\n"
        "def objplan(model, shift, T, *, qb_bound=None, hint=_HINT, verbose=False):\n"
        "    return plan_beta(model, shift, T, qb_bound=qb_bound, verbose=verbose)\n"
    )
    args = [a if a != "beta" else f"{tmp_path / 'objplan.py'}:objplan" for a in SWEEP]
    _refused(
        _cli(capsys, *args, "--out", tmp_path / "out"), "options.objplan.hint", "memory address"
    )
    assert not (tmp_path / "out" / STORE_NAME).exists()


# -- (d) an option value whose repr depends on the process keys the same everywhere ------

_SET_PLANNER = """
import json, sys
from pdfbench import plan_beta
from pdfbench.harness.sweep import planner_options
from pdfbench.harness.store import case_key
from pdfbench.planning import register_planner

def setplan(model, shift, T, *, qb_bound=None, tags=frozenset({"alpha", "beta", "gamma",
            "delta", "epsilon", "zeta"}), pair=(1.0, float("inf")), verbose=False):
    return plan_beta(model, shift, T, qb_bound=qb_bound, verbose=verbose)

register_planner("setplan", setplan)
opts = planner_options("setplan")
print(json.dumps([opts["tags"], opts["pair"], case_key({"options": opts})]))
"""


def test_set_valued_option_keys_the_same_in_every_process(tmp_path):
    """A set's repr follows the process's string hash seed; the key must not (issue 22)."""
    script = tmp_path / "setplan.py"
    script.write_text(_SET_PLANNER)
    outs = set()
    for seed in ("1", "2", "3", "4"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        run = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, env=env, check=True
        )
        outs.add(run.stdout)
    assert len(outs) == 1, outs
    tags, pair, _ = json.loads(outs.pop())
    assert tags == sorted(tags) and len(tags) == 6
    assert pair == [1.0, "inf"]
