"""The compiled-code cache is bounded, least recently used first, and shown by ``pdfbench cache``.

After a process installs a library, the libraries beyond ``$PDFBENCH_CACHE_MAX_MB`` go,
least recently used first (a load counts as a use), never the one just installed, each
sidecar before its library; a load never evicts. An evicted library that a later process
needs is rebuilt, and plans as the reference path does. Two processes that need the same
missing library compile it once. ``pdfbench cache info`` reports what is on disk and
``pdfbench cache clear`` empties it, under the cache's lock.

The libraries are built once per module in a subprocess and copied into each test's own
folder, with their sidecars' mtimes (the LRU order) set by the test.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import pytest

from pdfbench import cache, models, plan_beta
from pdfbench.planning import beta, native

ROOT = Path(__file__).resolve().parents[1]
PI = math.pi
MB = 2**20
SYSTEMS = ("cartpole", "ballbot", "segway")

BUILD = """
import json, sys
from pdfbench import models
from pdfbench.planning import beta
paths = {}
for name in sys.argv[1:]:
    fast = beta.fast_path(models.SYSTEMS[name]())
    assert not isinstance(fast, str), fast
    paths[name] = str(fast.path)
print(json.dumps(paths))
"""

#: Plans one system (argv[1]) at 6 pi, after waiting until the time argv[2] (so that two
#: processes reach the cache at once).
PROBE = """
import json, math, sys, time
from pdfbench import models, plan_beta
from pdfbench.planning import beta
m = models.SYSTEMS[sys.argv[1]]()
time.sleep(max(0.0, float(sys.argv[2]) - time.time()))
f = beta.fast_path(m)
p = plan_beta(m, 6 * math.pi)
print(json.dumps({"backend": beta.fast_backend(m), "now": getattr(f, "compiled_now", None),
                  "q_max": p.q_max, "J": p.J, "ok": p.success}))
"""


def _env(folder: Path, limit: str | None = None) -> dict:
    drop = ("PDFBENCH_NO_COMPILE", "PDFBENCH_CACHE_MAX_MB")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update(PYTHONPATH=str(ROOT), PDFBENCH_CACHE_DIR=str(folder))
    if limit is not None:
        env["PDFBENCH_CACHE_MAX_MB"] = limit
    return env


def _probe(folder: Path, system: str, limit: str | None = None) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, system, "0"],
        env=_env(folder, limit),
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _cli(folder: Path, *args: str, limit: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pdfbench", "cache", *args],
        env=_env(folder, limit),
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    """The three systems' libraries, built once: name -> library path."""
    if native.compiler()[0] is None:
        pytest.skip(f"no compiled fast path here: {native.compiler()[1]}")
    folder = tmp_path_factory.mktemp("built")
    out = subprocess.run(
        [sys.executable, "-c", BUILD, *SYSTEMS],
        env=_env(folder),
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return {k: Path(v) for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items()}


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """A cache folder of the test's own (not yet created), and no in-process caches."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("PDFBENCH_CACHE_DIR", str(folder))
    monkeypatch.delenv("PDFBENCH_NO_COMPILE", raising=False)
    monkeypatch.delenv("PDFBENCH_CACHE_MAX_MB", raising=False)
    cache.clear()
    yield folder
    cache.clear()


def _copy(built: dict[str, Path], folder: Path, *names: str, age_s: float = 100.0) -> None:
    """Copy the named libraries and sidecars; the first named is the least recently used."""
    folder.mkdir(mode=0o700, exist_ok=True)
    now = time.time_ns()
    for i, name in enumerate(names):
        lib = built[name]
        for f in (lib, lib.with_suffix(".json")):
            shutil.copy2(f, folder / f.name)
        t = now - int((len(names) - i) * age_s * 1e9)
        os.utime(folder / lib.with_suffix(".json").name, ns=(t, t))


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _of(built: dict[str, Path], *names: str) -> list[str]:
    """The file names (library and sidecar) of the named systems."""
    return sorted(n for s in names for n in (built[s].name, built[s].with_suffix(".json").name))


def _size(built: dict[str, Path], name: str) -> int:
    """Bytes of a library with its sidecar."""
    return built[name].stat().st_size + built[name].with_suffix(".json").stat().st_size


def _used(folder: Path, built: dict[str, Path], name: str) -> int:
    return (folder / built[name].with_suffix(".json").name).stat().st_mtime_ns


def _reference(monkeypatch, factory, shift: float) -> tuple[float, float]:
    """(q_max, J) of the reference CasADi path."""
    monkeypatch.setenv("PDFBENCH_NO_COMPILE", "1")
    try:
        ref = factory()
        assert beta.fast_backend(ref) == "casadi: PDFBENCH_NO_COMPILE is set"
        p = plan_beta(ref, shift)
        return p.q_max, p.J
    finally:
        monkeypatch.delenv("PDFBENCH_NO_COMPILE")


# ---------------------------------------------------------------- eviction


def test_limit_evicts_the_least_recently_used_and_keeps_the_newest(fresh, built, monkeypatch):
    _copy(built, fresh, "cartpole", "ballbot")  # cart-pole installed first...
    fast = beta.fast_path(models.cartpole())  # ...but loaded since: the most recently used
    assert not isinstance(fast, str) and not fast.compiled_now
    assert _used(fresh, built, "cartpole") > _used(fresh, built, "ballbot")
    cache.clear()
    # room for two of the three libraries, not for all three
    limit = _size(built, "cartpole") + _size(built, "segway") + _size(built, "ballbot") // 2
    monkeypatch.setenv("PDFBENCH_CACHE_MAX_MB", repr(limit / MB))
    fast = beta.fast_path(models.segway())
    assert not isinstance(fast, str) and fast.compiled_now
    assert _files(fresh) == _of(built, "cartpole", "segway")  # ball-bot's went, no lock file
    assert plan_beta(models.segway(), 6 * PI).success


def test_tiny_limit_keeps_only_the_newest_and_a_later_process_rebuilds(fresh, built, monkeypatch):
    _copy(built, fresh, "cartpole", "ballbot")
    got = _probe(fresh, "segway", limit="0.0001")  # about 100 bytes: below any library
    assert got["now"] is True and got["ok"]
    assert _files(fresh) == _of(built, "segway")  # the newest stays, even above the limit
    got = _probe(fresh, "cartpole", limit="0.0001")  # evicted above, needed now
    assert (
        got["now"] is True and got["ok"] and got["backend"] == beta.fast_backend(models.cartpole())
    )
    q_max, J = _reference(monkeypatch, models.cartpole, 6 * PI)
    assert got["q_max"] == pytest.approx(q_max, rel=1e-12, abs=0)
    assert got["J"] == pytest.approx(J, rel=1e-12, abs=0)
    assert _files(fresh) == _of(built, "cartpole")


def test_loading_records_the_use_and_never_evicts(fresh, built, monkeypatch):
    _copy(built, fresh, "cartpole", "ballbot", "segway")
    monkeypatch.setenv("PDFBENCH_CACHE_MAX_MB", "0.0001")
    before = _used(fresh, built, "ballbot")
    fast = beta.fast_path(models.ballbot())
    assert not isinstance(fast, str) and not fast.compiled_now
    assert _files(fresh) == _of(built, *SYSTEMS)
    after = {s: _used(fresh, built, s) for s in SYSTEMS}
    assert after["ballbot"] > before and after["ballbot"] == max(after.values())


def test_eviction_removes_each_sidecar_before_its_library(fresh, built, monkeypatch):
    _copy(built, fresh, "cartpole", "ballbot", "segway")
    removed, unlink = [], os.unlink

    def recording(path, *args, **kwargs):
        removed.append(Path(path).name)
        return unlink(path, *args, **kwargs)

    monkeypatch.setattr(native.os, "unlink", recording)
    keep = built["cartpole"].stem.removeprefix("beta-")  # the oldest, but just installed
    got = native.evict(fresh.resolve(), keep=keep, limit=_size(built, "cartpole") - 1)
    assert got == [built["ballbot"].name, built["segway"].name]  # least recently used first
    both = [built[s].with_suffix(x).name for s in ("ballbot", "segway") for x in (".json", ".so")]
    assert [n for n in removed if n != ".lock"] == both
    assert _files(fresh) == _of(built, "cartpole")
    assert native.evict(fresh.resolve(), limit=_size(built, "cartpole")) == []  # within it
    removed.clear()
    assert native.evict(fresh.resolve(), limit=1) == [built["cartpole"].name]
    lib = built["cartpole"]
    assert [n for n in removed if n != ".lock"] == [lib.with_suffix(".json").name, lib.name]
    assert _files(fresh) == []


def test_a_library_evicted_between_check_and_load_is_rebuilt(fresh, built, monkeypatch):
    _copy(built, fresh, "cartpole")
    real, calls = native._verified, []

    def evicted_meanwhile(lib, meta, key):
        ok = real(lib, meta, key)
        calls.append(ok)
        if len(calls) == 1:  # checked, then removed by another process's eviction
            native._remove(lib.parent, key)
        return ok

    monkeypatch.setattr(native, "_verified", evicted_meanwhile)
    fast = beta.fast_path(models.cartpole())
    assert calls[0] is True
    assert not isinstance(fast, str), fast
    assert fast.compiled_now and _files(fresh) == _of(built, "cartpole")
    assert plan_beta(models.cartpole(), 6 * PI).success


def test_two_processes_building_one_key_compile_once(tmp_path, built):
    folder = tmp_path / "cache"
    start = repr(time.time() + 4.0)  # after both have imported: they ask at once
    env = _env(folder)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", PROBE, "cartpole", start],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr[-2000:]
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    assert sorted(o["now"] for o in outs) == [False, True], outs  # one compiled, one loaded
    assert all(o["ok"] for o in outs) and outs[0]["q_max"] == outs[1]["q_max"]
    assert _files(folder) == _of(built, "cartpole")  # and no lock file or build folder left


# ---------------------------------------------------------------- the limit


@pytest.mark.parametrize("value", ["abc", "0", "-3", "nan", "inf", "1e400", "12 MB"])
def test_bad_limit_warns_in_one_line_and_uses_the_default(monkeypatch, value):
    monkeypatch.setenv("PDFBENCH_CACHE_MAX_MB", value)
    with pytest.warns(RuntimeWarning, match="PDFBENCH_CACHE_MAX_MB must be a positive") as rec:
        assert native.cache_limit() == 256 * MB
    assert len(rec) == 1 and "\n" not in str(rec[0].message)
    assert repr(value) in str(rec[0].message)


@pytest.mark.parametrize(("value", "expected"), [("0.5", MB // 2), (" 3 ", 3 * MB), ("", 256 * MB)])
def test_good_limit_values(monkeypatch, recwarn, value, expected):
    monkeypatch.setenv("PDFBENCH_CACHE_MAX_MB", value)
    assert native.cache_limit() == expected
    monkeypatch.delenv("PDFBENCH_CACHE_MAX_MB")
    assert native.cache_limit() == 256 * MB
    assert not [w for w in recwarn if "PDFBENCH_CACHE_MAX_MB" in str(w.message)]


# ---------------------------------------------------------------- pdfbench cache


def test_cache_info_reports_what_is_on_disk(tmp_path, built):
    folder = tmp_path / "cache"
    _copy(built, folder, "cartpole", "ballbot")
    r = _cli(folder, "info", "--json", limit="1.5")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    info = json.loads(r.stdout)  # the whole of stdout: one JSON object
    assert info["folder"] == str(folder.resolve())
    assert info["libraries"] == 2 and info["limit_bytes"] == int(1.5 * MB)
    on_disk = {p.name: p.stat() for p in folder.iterdir()}
    assert info["bytes"] == sum(st.st_size for st in on_disk.values())
    assert [e["name"] for e in info["entries"]] == [built["ballbot"].name, built["cartpole"].name]
    assert [e["system"] for e in info["entries"]] == ["ballbot", "cartpole"]  # from sidecars
    for e in info["entries"]:
        lib = folder / e["name"]
        assert e["bytes"] == lib.stat().st_size + lib.with_suffix(".json").stat().st_size
        mtime = lib.with_suffix(".json").stat().st_mtime
        assert e["last_used"] == datetime.fromtimestamp(mtime, UTC).isoformat(timespec="seconds")
    text = _cli(folder, "info")
    assert text.returncode == 0 and str(folder.resolve()) in text.stdout
    assert "libraries: 2" in text.stdout and f"{built['cartpole'].name}  cartpole" in text.stdout
    assert "1.5 MB limit" in _cli(folder, "info", limit="1.5").stdout


def test_cache_info_of_a_missing_folder_is_empty_and_creates_nothing(tmp_path):
    folder = tmp_path / "nowhere" / "cache"
    r = _cli(folder, "info", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert (info["libraries"], info["bytes"], info["entries"]) == (0, 0, [])
    assert info["folder"] == str(folder) and info["limit_bytes"] == 256 * MB
    assert "libraries: 0" in _cli(folder, "info").stdout
    assert not (tmp_path / "nowhere").exists()


def test_cache_clear_empties_the_folder(tmp_path, built):
    folder = tmp_path / "cache"
    _copy(built, folder, "cartpole", "ballbot")
    (folder / ".lock-0123abcd").touch(mode=0o600)  # left by a process that died
    size = sum(p.stat().st_size for p in folder.iterdir())
    r = _cli(folder, "clear", "--json")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert json.loads(r.stdout) == {"folder": str(folder.resolve()), "removed": 2, "bytes": size}
    assert _files(folder) == []
    assert json.loads(_cli(folder, "info", "--json").stdout)["libraries"] == 0
    again = _cli(folder, "clear")
    assert again.returncode == 0 and again.stdout.startswith("nothing to remove in ")
    missing = tmp_path / "nowhere"
    r = _cli(missing, "clear", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["removed"] == 0 and not missing.exists()


def test_cache_clear_text_says_how_many_and_how_much(tmp_path, built):
    folder = tmp_path / "cache"
    _copy(built, folder, "cartpole")
    r = _cli(folder, "clear")
    kb = _size(built, "cartpole") / 1024
    assert r.returncode == 0 and r.stdout.startswith(f"removed 1 library ({kb:.1f} KB) from ")


def test_cache_clear_waits_for_the_lock(tmp_path, built):
    folder = tmp_path / "cache"
    _copy(built, folder, "cartpole")
    with native._flock(folder.resolve() / ".lock", 0.0) as held:
        assert held
        proc = subprocess.Popen(
            [sys.executable, "-m", "pdfbench", "cache", "clear", "--json"],
            env=_env(folder),
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            time.sleep(3.0)  # long past its start-up: it waits on the lock
            assert proc.poll() is None
            assert _files(folder) == sorted([*_of(built, "cartpole"), ".lock"])
        except BaseException:
            proc.kill()
            proc.communicate()
            raise
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0 and json.loads(out)["removed"] == 1
    assert _files(folder) == []


def test_bad_limit_on_the_command_line_is_one_warning_line(tmp_path):
    r = _cli(tmp_path / "cache", "info", "--json", limit="lots")
    assert r.returncode == 0
    assert json.loads(r.stdout)["limit_bytes"] == 256 * MB
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pdfbench: warning: PDFBENCH_CACHE_MAX_MB")


@pytest.mark.parametrize("action", ["info", "clear"])
@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_untrusted_folder_is_one_line_exit_2(tmp_path, built, action, json_flag):
    folder = tmp_path / "cache"
    _copy(built, folder, "cartpole")
    folder.chmod(0o770)
    r = _cli(folder, action, *json_flag)
    assert r.returncode == 2 and r.stdout == "", (r.returncode, r.stdout)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("pdfbench: error: refused the compiled-code cache: ")
    assert "writable by group or others" in lines[0]
    assert _files(folder) == _of(built, "cartpole")  # nothing removed


def test_cache_clear_leaves_what_is_not_a_file_and_removes_the_rest(tmp_path, built):
    # a folder with a library's name is not pdfbench's: clear goes on past it
    folder = tmp_path / "cache"
    _copy(built, folder, "cartpole")
    (folder / "beta-0123456789abcdef.so").mkdir()
    r = _cli(folder, "clear", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["removed"] == 1, r.stderr
    assert _files(folder) == ["beta-0123456789abcdef.so"]


def test_a_cache_folder_that_cannot_be_named_falls_back_in_one_line(tmp_path):
    env = {**_env(tmp_path), "PDFBENCH_CACHE_DIR": "~nosuchuser_pdfbench/x"}
    for args in (["cache", "info"], ["cache", "info", "--json"]):
        r = subprocess.run([sys.executable, "-m", "pdfbench", *args], env=env,
                           capture_output=True, text=True, timeout=300)  # fmt: skip
        assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr
        assert "cache folder from PDFBENCH_CACHE_DIR cannot be found" in r.stderr
    code = (
        "import pdfbench; from pdfbench import models; "
        "print(pdfbench.plan_beta(models.cartpole(), 1.0, 3.0).success)"
    )
    r = subprocess.run([sys.executable, "-W", "ignore", "-c", code], env=env,
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0 and r.stdout.strip() == "True", r.stderr


def test_cache_info_reads_only_small_plain_sidecars(tmp_path, built):
    # the listing names a system only from a small regular file holding printable text
    folder = tmp_path / "cache"
    _copy(built, folder, "cartpole", "ballbot")
    side = {n: folder / built[n].with_suffix(".json").name for n in ("cartpole", "ballbot")}
    side["cartpole"].write_text('{"system": "x\\u001b[31mRED\\nline2"}')
    side["ballbot"].write_text("[" * 200000 + "]" * 200000)
    for s in side.values():
        s.chmod(0o600)
    r = _cli(folder, "info", "--json")
    assert r.returncode == 0, r.stderr
    assert [e["system"] for e in json.loads(r.stdout)["entries"]] == ["", ""]
