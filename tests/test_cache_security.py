"""The compiled-code cache loads only what pdfbench built (issue 22).

An audit found that the fast path's cache (``pdfbench.planning.native``) loaded a library
another local user planted, loaded another model's library under the wrong key, and
crashed every run on a damaged library. Here: the folder and files are owner-only whatever
the umask; a folder or file another user owns or can write is refused (a one-line
warning, the CasADi path runs) and a planted library's constructor never runs; a wrong,
truncated or byte-flipped library is rebuilt, never loaded.

The libraries are built once per module, in a subprocess (so this process never has them
loaded under a name a test reuses), and copied into each test's own cache folder.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pwd
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from pdfbench import cache, models, plan_beta
from pdfbench.planning import beta, native

ROOT = Path(__file__).resolve().parents[1]
PI = math.pi
AUDIT_USER = "pdfbench-audit"  # created only where no unprivileged account exists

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


def _env(folder: Path, **extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PDFBENCH_NO_COMPILE"}
    return {**env, "PYTHONPATH": str(ROOT), "PDFBENCH_CACHE_DIR": str(folder), **extra}


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    """Cart-pole's and hoop-pendulum's libraries, built once: name -> library path."""
    if native.compiler()[0] is None:
        pytest.skip(f"no compiled fast path here: {native.compiler()[1]}")
    folder = tmp_path_factory.mktemp("built")
    out = subprocess.run(
        [sys.executable, "-c", BUILD, "cartpole", "hoop_pendulum"],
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
    cache.clear()  # the fast paths of earlier tests (and beta._FAST) are dropped
    yield folder
    cache.clear()


def _copy(built: dict[str, Path], folder: Path) -> None:
    """The prebuilt libraries and sidecars, copied into ``folder`` (created 0700)."""
    folder.mkdir(mode=0o700, exist_ok=True)
    for lib in built.values():
        for f in (lib, lib.with_suffix(".json")):
            shutil.copy2(f, folder / f.name)


def _names(model, folder: Path) -> tuple[Path, Path]:
    """The library and sidecar ``model``'s fast path uses in ``folder``."""
    src = native.identity(model, beta.residual_function(model, native.FAST_NODES))
    key = native.cache_key(src, native.compiler()[0])
    return folder / f"beta-{key}.so", folder / f"beta-{key}.json"


def _matches(lib: Path, meta: Path) -> bool:
    rec = json.loads(meta.read_text())
    return rec["sha256"] == hashlib.sha256(lib.read_bytes()).hexdigest()


def _sidecar_for(lib: Path, meta: Path, key: str) -> None:
    """A sidecar that records ``lib`` exactly, so that only the ownership checks stop it."""
    data = lib.read_bytes()
    rec = {"format": native.CACHE_FORMAT, "key": key, "size": len(data)}
    rec["sha256"] = hashlib.sha256(data).hexdigest()
    meta.write_text(json.dumps(rec))
    meta.chmod(0o600)


def _planted_library(path: Path, marker: Path) -> None:
    """A shared library whose constructor writes ``marker``: proof that it was loaded."""
    c = path.with_suffix(".c")
    c.write_text(
        "#include <stdio.h>\n"
        "__attribute__((constructor)) static void planted(void) {\n"
        f'  FILE* f = fopen("{marker}", "w"); if (f) {{ fputs("ran", f); fclose(f); }}\n'
        "}\n"
    )
    subprocess.run([native.compiler()[0], "-shared", "-fPIC", "-o", str(path), str(c)], check=True)
    c.unlink()


def _expect_refused(model, match: str) -> str:
    """fast_backend(model) refuses the cache with one warning line; planning still works."""
    with pytest.warns(RuntimeWarning, match="refused the compiled-code cache") as rec:
        why = beta.fast_backend(model)
    assert why.startswith("casadi: refused the compiled-code cache: ") and match in why, why
    msgs = [str(w.message) for w in rec]
    assert len(msgs) == 1 and "\n" not in msgs[0], msgs
    p = plan_beta(model, 2 * PI)
    assert p.success and p.message.startswith("converged; rest-to-rest verified")
    return why


@pytest.fixture(scope="module")
def other_user() -> tuple[int, int]:
    """(uid, gid) of an unprivileged account, created with useradd if there is none."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("needs root to own files as another user")
    for name in ("nobody", AUDIT_USER):
        try:
            pw = pwd.getpwnam(name)
            if pw.pw_uid != 0:
                return pw.pw_uid, pw.pw_gid
        except KeyError:
            pass
    useradd = shutil.which("useradd")
    if useradd is None:
        pytest.skip("no unprivileged account and no useradd to create one")
    cmd = [useradd, "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", AUDIT_USER]
    if subprocess.run(cmd, capture_output=True).returncode != 0:
        pytest.skip(f"useradd could not create {AUDIT_USER}")
    pw = pwd.getpwnam(AUDIT_USER)
    return pw.pw_uid, pw.pw_gid


# ---------------------------------------------------------------- permissions


def test_cache_folder_and_files_are_owner_only_under_umask_0(monkeypatch, tmp_path, fresh):
    folder = tmp_path / "deep" / "cache"  # the folder above is missing too
    monkeypatch.setenv("PDFBENCH_CACHE_DIR", str(folder))
    old = os.umask(0)
    try:
        fast = beta.fast_path(models.cartpole())
    finally:
        os.umask(old)
    if isinstance(fast, str):
        pytest.skip(fast)
    assert fast.compiled_now
    for f in (folder, folder.parent):
        assert stat.S_IMODE(f.stat().st_mode) == 0o700, f
    lib, meta = fast.path, fast.path.with_suffix(".json")
    assert stat.S_IMODE(lib.stat().st_mode) & 0o077 == 0
    assert stat.S_IMODE(meta.stat().st_mode) == 0o600
    assert _matches(lib, meta)
    assert sorted(p.name for p in folder.iterdir()) == sorted([lib.name, meta.name])


@pytest.mark.parametrize("mode", [0o770, 0o707, 0o777])
def test_group_or_other_writable_cache_folder_is_refused(fresh, mode):
    fresh.mkdir()
    fresh.chmod(mode)
    _expect_refused(models.cartpole(), "writable by group or others")
    assert not list(fresh.iterdir())  # nothing was built into it either


def test_folder_above_the_cache_writable_by_others_is_refused(fresh):
    fresh.parent.chmod(0o777)  # not sticky: anyone could rename the cache folder away
    try:
        _expect_refused(models.cartpole(), "above the cache")
    finally:
        fresh.parent.chmod(0o700)


def test_cache_folder_owned_by_another_user_is_refused(fresh, other_user):
    fresh.mkdir(mode=0o700)
    os.chown(fresh, *other_user)
    _expect_refused(models.cartpole(), f"owned by uid {other_user[0]}")


# ---------------------------------------------------------------- planted libraries


def test_planted_library_in_another_users_folder_never_runs(monkeypatch, tmp_path, other_user):
    """The audit's case: the other user made $PDFBENCH_CACHE_DIR in a sticky shared folder."""
    cache.clear()
    monkeypatch.delenv("PDFBENCH_NO_COMPILE", raising=False)
    if native.compiler()[0] is None:
        pytest.skip(native.compiler()[1])
    shared = Path(tempfile.mkdtemp(prefix="pdfbench-shared-"))  # a /tmp-like folder
    try:
        shared.chmod(0o1777)
        folder = shared / "cache"
        monkeypatch.setenv("PDFBENCH_CACHE_DIR", str(folder))
        m = models.cartpole()
        lib, meta = _names(m, folder)
        marker = tmp_path / "marker"
        staged = shared / "staged.so"
        _planted_library(staged, marker)
        _sidecar_for(staged, shared / "staged.json", lib.stem.removeprefix("beta-"))
        for f in (staged, shared / "staged.json"):
            f.chmod(0o644)
        # the other user plants them, as it would: its own folder, its own files
        plant = f"mkdir -m 755 {folder} && cp {staged} {lib} && cp {shared}/staged.json {meta}"
        uid, gid = other_user
        subprocess.run(["sh", "-c", plant], user=uid, group=gid, check=True)
        assert lib.stat().st_uid == uid
        _expect_refused(m, f"owned by uid {uid}")
        assert not marker.exists(), "the planted library was loaded"
    finally:
        shutil.rmtree(shared)
        cache.clear()


FOREIGN = ["library-owner", "library-mode", "library-symlink", "sidecar-owner", "sidecar-mode"]


@pytest.mark.parametrize("case", FOREIGN)
def test_foreign_or_writable_file_under_the_key_never_runs(fresh, tmp_path, case, request):
    """A library under the expected key, recorded by a matching sidecar, but not this
    user's own owner-only file: refused, whatever its hash."""
    if native.compiler()[0] is None:
        pytest.skip(native.compiler()[1])
    uid = request.getfixturevalue("other_user") if case.endswith("owner") else None
    fresh.mkdir(mode=0o700)
    m = models.cartpole()
    lib, meta = _names(m, fresh)
    marker = tmp_path / "marker"
    planted = tmp_path / "planted.so" if case == "library-symlink" else lib
    _planted_library(planted, marker)
    if case == "library-symlink":
        lib.symlink_to(planted)
    _sidecar_for(planted, meta, lib.stem.removeprefix("beta-"))
    target = lib if case.startswith("library") else meta
    if uid is not None:
        os.chown(target, *uid)
    elif case.endswith("mode"):
        target.chmod(0o666)
    match = {"owner": "owned by uid", "mode": "writable by group", "symlink": "symbolic link"}
    _expect_refused(m, match[case.split("-")[1]])
    assert not marker.exists(), "the planted library was loaded"


# ---------------------------------------------------------------- wrong and damaged libraries


def _reference_J(monkeypatch, shift: float, T: float) -> float:
    monkeypatch.setenv("PDFBENCH_NO_COMPILE", "1")
    try:
        ref = models.cartpole()
        assert beta.fast_backend(ref) == "casadi: PDFBENCH_NO_COMPILE is set"
        return plan_beta(ref, shift, T).J
    finally:
        monkeypatch.delenv("PDFBENCH_NO_COMPILE")


def test_wrong_library_under_the_key_is_rebuilt(fresh, built, monkeypatch):
    _copy(built, fresh)
    lib = fresh / built["cartpole"].name
    meta = lib.with_suffix(".json")
    hoop = built["hoop_pendulum"].read_bytes()
    lib.write_bytes(hoop)  # hoop-pendulum's library, cart-pole's name and sidecar
    ref = _reference_J(monkeypatch, 3.0, 6.0)
    m = models.cartpole()
    fast = beta.fast_path(m)
    assert not isinstance(fast, str) and fast.compiled_now and fast.path == lib
    p = plan_beta(m, 3.0, 6.0)
    assert p.success and p.J == pytest.approx(ref, rel=1e-12, abs=0)
    assert lib.read_bytes() != hoop and _matches(lib, meta)


def _truncate(lib: Path) -> None:
    with open(lib, "r+b") as f:
        f.truncate(1000)


def _flip(lib: Path) -> None:
    data = bytearray(lib.read_bytes())
    for i in range(1000, len(data) - 1000, (len(data) - 2000) // 39)[:39]:
        data[i] ^= 0xFF
    lib.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", [_truncate, _flip], ids=["truncated", "byte-flipped"])
def test_damaged_library_is_rebuilt_not_loaded(tmp_path, built, damage):
    folder = tmp_path / "cache"
    _copy(built, folder)
    lib = folder / built["cartpole"].name
    meta = lib.with_suffix(".json")
    damage(lib)
    assert not _matches(lib, meta)
    cmd = [sys.executable, "-m", "pdfbench", "plan", "--system", "cartpole"]
    cmd += ["--shift", "3", "--T", "6", "--json"]
    out = subprocess.run(cmd, env=_env(folder), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    plan = json.loads(out.stdout)  # exactly one JSON object
    assert isinstance(plan, dict) and plan["success"] is True
    assert _matches(lib, meta) and lib.stat().st_size > 1000  # rebuilt in place
