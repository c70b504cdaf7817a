"""Issue 22 cases not covered elsewhere: each one asserts the exact contract.

CLI: exit 0 success, 1 a computed failure, 2 bad input with exactly one stderr line
``pdfbench: error: ...`` and nothing on stdout. API: InputError (a ValueError) or
InputTypeError (also a TypeError) with a one-line message.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import pytest

import pdfbench
from pdfbench import cli, models, plan_ocp, plan_transfer, verify_plan
from pdfbench.validation import InputError, InputTypeError
from tests.helpers import EXE

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ["sweep", "--system", "cartpole", "--shifts", "0:1:2", "--planners", "beta"]
SWEEP += ["--repeat", "1", "--no-progress"]


def _main(capsys, *argv) -> tuple[int, str, str]:
    rc = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _refused(rc, out, err, *words) -> str:
    assert rc == 2, (rc, out, err)
    assert out == "", out
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pdfbench: error: "), err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _one_line(e: BaseException) -> None:
    assert str(e).strip() and "\n" not in str(e), repr(str(e))


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PDFBENCH_DEBUG"}
    path = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return {**env, "PYTHONPATH": path, **extra}


def _tiny_toml(folder: Path, name="tiny", study="", grid='shift = [1.0]\nplanners = ["beta"]'):
    p = folder / f"{name}.toml"
    body = f"""
        [study]
        kind = "planning"
        system = "cartpole"
        name = "{name}"
        {study}
        [grid]
        {grid}
        """
    p.write_text(textwrap.dedent(body))
    return p


# ------------------------------------------------------------------ CLI contract


def test_study_exits_0_when_a_case_succeeds(tmp_path, capsys):
    toml = _tiny_toml(tmp_path, "onegood", grid='shift = [1.0, 1000.0]\nplanners = ["beta"]')
    args = ["study", toml, "--out", tmp_path / "out", "--no-progress", "--no-figures"]
    rc, out, err = _main(capsys, *args, "--json")
    assert rc == 0, err
    assert json.loads(out)["cases"] == 2


def test_segway_mb_1e300_is_refused_as_overflow(capsys):
    line = _refused(
        *_main(capsys, "plan", "--system", "segway", "--shift", "1", "--param", "mb=1e300")
    )
    assert "mb" in line and "overflow" in line
    with pytest.raises(InputError, match="mb") as e:
        models.make("segway", mb=1e300)
    _one_line(e.value)


def test_hoop_pendulum_huge_mass_names_overflow_not_a_singular_matrix(capsys):
    line = _refused(
        *_main(capsys, "plan", "--system", "hoop_pendulum", "--shift", "1", "--param", "M=1e300")
    )
    assert "overflow" in line and "singular" not in line


@pytest.fixture
def planner_files(tmp_path, monkeypatch):
    (tmp_path / "exiter.py").write_text(
        "import sys\n\n\ndef exiter(model, shift, T, *, qb_bound=None, verbose=False):\n"
        "    sys.exit(0)\n\n\ndef exit3(model, shift, T, *, qb_bound=None, verbose=False):\n"
        "    sys.exit(3)\n"
    )
    (tmp_path / "hang.py").write_text(
        "import time\n\n\ndef hang(model, shift, T, *, qb_bound=None, verbose=False):\n"
        "    time.sleep(600)\n"
    )
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_a_planner_exit_in_sweep_is_a_failed_row(planner_files, capsys):
    argv = [a if a != "beta" else "exiter.py:exiter" for a in SWEEP]
    rc, out, err = _main(capsys, *argv, "--json")
    assert rc == 1, (rc, out, err)
    rows = json.loads(out)["rows"]
    assert rows and all(r["message"] == "planner called sys.exit(0)" for r in rows)


def test_ctrl_c_stops_a_hanging_serial_sweep_within_2_s(planner_files):
    argv = [a if a != "beta" else "hang.py:hang" for a in SWEEP]
    p = subprocess.Popen(
        [*EXE, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=planner_files,
        start_new_session=True,
    )
    try:
        time.sleep(6)  # imported, planning started, inside the hanging planner
        assert p.poll() is None, p.communicate()
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
        assert time.monotonic() - t0 < 2.5
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130 and err.strip() == "pdfbench: interrupted", (p.returncode, err)
    assert out == ""


def test_a_lost_executor_is_one_line_exit_1(capsys, monkeypatch):
    from pdfbench.harness import sweep as sweep_mod
    from pdfbench.harness.executors import ExecutorLost

    def lost(*a, **k):
        raise ExecutorLost("lost the Dask scheduler at tcp://host:8786")

    monkeypatch.setattr(sweep_mod, "sweep", lost)
    rc, out, err = _main(capsys, *SWEEP)
    assert rc == 1 and out == "" and err.count("\n") == 1, (rc, out, err)
    assert "tcp://host:8786" in err and "Traceback" not in err and "internal" not in err


def test_study_resume_into_read_only_records_is_refused_before_computing(tmp_path, capsys):
    out = tmp_path / "out"
    toml = _tiny_toml(tmp_path)
    rc, _, err = _main(capsys, "study", toml, "--out", out, "--no-progress", "--no-figures")
    assert rc == 0, err
    records = out / "records"
    records.chmod(0o555)
    _chattr = subprocess.run(["chattr", "+i", str(records)], capture_output=True)
    try:
        if os.access(records, os.W_OK):
            pytest.skip("cannot make records/ read-only here")
        toml2 = _tiny_toml(tmp_path, grid='shift = [1.0, 2.0]\nplanners = ["beta"]')
        argv = ["study", toml2, "--out", out, "--no-progress", "--no-figures", "--resume"]
        _refused(*_main(capsys, *argv), "records")
    finally:
        if _chattr.returncode == 0:
            subprocess.run(["chattr", "-i", str(records)], check=True)
        records.chmod(0o755)


def test_a_read_only_store_leaves_nothing_behind_and_recovers(tmp_path, capsys):
    from pdfbench.harness.store import STORE_NAME

    out = tmp_path / "out"
    rc, _, err = _main(capsys, *SWEEP, "--out", out)
    assert rc == 0, err
    store = out / STORE_NAME
    before = sorted(p.name for p in out.iterdir())
    store.chmod(0o444)
    immutable = subprocess.run(["chattr", "+i", str(store)], capture_output=True).returncode == 0
    try:
        if os.access(store, os.W_OK):
            pytest.skip("cannot make the store read-only here")
        _refused(*_main(capsys, *SWEEP, "--out", out, "--resume"), "read-only")
        assert sorted(p.name for p in out.iterdir()) == before  # no -shm, no -wal
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(store)], check=True)
        store.chmod(0o644)
    rc, _, err = _main(capsys, *SWEEP, "--out", out, "--resume")
    assert rc == 0, err


# ------------------------------------------------------------------ API contract


CP = models.cartpole()


@pytest.mark.parametrize("bounds", [{-1, 1}, {"lo": -1, "hi": 1}], ids=["set", "dict"])
def test_input_bounds_are_exactly_a_pair(bounds):
    with pytest.raises(InputTypeError, match="pair") as e:
        plan_ocp(CP, 1.0, input_bounds=bounds)
    _one_line(e.value)
    with pytest.raises(InputTypeError, match="pair") as e:
        plan_transfer(CP, (0, 0, 0, 0), (1, 0, 0, 0), 3.0, input_bounds=bounds)
    _one_line(e.value)


@pytest.mark.parametrize(
    "call",
    [
        lambda: CP.with_params(l=10**400),
        lambda: models.make("hoop_pendulum", l=10**309),
        lambda: models.make("cartpole", mp=-(10**400)),
    ],
    ids=["with_params", "make", "negative"],
)
def test_huge_integer_parameters_are_input_errors(call):
    with pytest.raises(InputError) as e:
        call()
    _one_line(e.value)


@pytest.mark.parametrize("plan", [3.0, None, "plan", {"success": True}])
def test_verify_plan_of_a_non_plan_is_an_input_type_error(plan):
    with pytest.raises(InputTypeError) as e:
        verify_plan(CP, plan)
    assert isinstance(e.value, TypeError)
    _one_line(e.value)


def test_min_duration_unreachable_is_a_result():
    from pdfbench.planning import Plan, min_duration

    T, plan = min_duration(CP, 1e6, 0.3, T_max=10.0)
    assert isinstance(plan, Plan) and plan.success is False
    assert "not reachable" in plan.message and "\n" not in plan.message


@pytest.mark.parametrize("T", [1e-5, 5e5])
def test_plan_transfer_accepts_the_documented_duration_range(T):
    from pdfbench.planning.limits import T_RANGE

    assert T_RANGE[0] <= T <= T_RANGE[1]
    p = plan_transfer(CP, (0, 0, 0, 0), (1e-9, 0, 0, 0), T, N=4, refine=0, max_iter=5)
    assert isinstance(p.success, bool) and "\n" not in p.message


@pytest.mark.parametrize("T", [1e-7, 2e6])
def test_plan_transfer_refuses_durations_outside_the_range(T):
    with pytest.raises(InputError, match="T must be") as e:
        plan_transfer(CP, (0, 0, 0, 0), (1, 0, 0, 0), T)
    _one_line(e.value)


def _lagrangian():
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T = 0.5 * 2 * dq[0] ** 2 - 0.1 * ca.cos(q[1]) * dq[0] * dq[1] + 0.5 * 0.0133 * dq[1] ** 2
    return T, -0.98 * ca.cos(q[1]), q, dq


FROM_LAGRANGIAN_BAD = {
    "list-q": lambda q, dq: {"q": [q[0], q[1]]},
    "swapped": lambda q, dq: {"q": dq, "dq": q},
    "2q": lambda q, dq: {"q": 2 * q},
    "B-text": lambda q, dq: {"B": "ab"},
    "B-complex": lambda q, dq: {"B": (1, 1j)},
    "name-path": lambda q, dq: {"name": "../x"},
    "name-none": lambda q, dq: {"name": None},
    "coords-one": lambda q, dq: {"coords": ("a",)},
    "coords-three": lambda q, dq: {"coords": ("a", "b", "c")},
    "coords-duplicate": lambda q, dq: {"coords": ("a", "a")},
    "coords-ints": lambda q, dq: {"coords": (1, 2)},
    "params-text": lambda q, dq: {"params": {"m": "heavy"}},
    "factory-int": lambda q, dq: {"factory": 5},
}


@pytest.mark.parametrize("case", sorted(FROM_LAGRANGIAN_BAD))
def test_from_lagrangian_refuses_bad_arguments_in_one_line(case):
    T, V, q, dq = _lagrangian()
    args = {"name": "cp", "T_kin": T, "V": V, "q": q, "dq": dq, "B": (1.0, 0.0)}
    args.update(FROM_LAGRANGIAN_BAD[case](q, dq))
    with pytest.raises(InputError) as e:
        models.from_lagrangian(**args)
    _one_line(e.value)


def test_from_lagrangian_good_arguments_still_build():
    T, V, q, dq = _lagrangian()
    m = models.from_lagrangian("cp", T, V, q, dq, (1.0, 0.0), coords=("s", "theta"))
    assert pdfbench.plan_beta(m, 1.0).success


def test_a_lagrangian_system_named_none_sweeps_without_a_damaged_store(tmp_path):
    from pdfbench.harness import sweep as sweep_mod

    T, V, q, dq = _lagrangian()
    try:
        m = models.from_lagrangian(None, T, V, q, dq, (1.0, 0.0))
    except InputError:
        return  # refused up front: what the issue asks
    df = sweep_mod.sweep(
        m, [1.0], planners=("beta",), repeat={"beta": 1}, progress=False, store=tmp_path / "s"
    )
    assert df["success"].all()


# ------------------------------------------------------------------ store: registry names

ADV_SRC = """
import casadi as ca
from pdfbench import models


def adv(**params):
    # a system registered as 'advname' whose model calls itself 'cartpole'
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    l, mp, m = 3.0, 1.0, 1.0
    T = (
        0.5 * (m + mp) * dq[0] ** 2
        - mp * l * ca.cos(q[1]) * dq[0] * dq[1]
        + 0.5 * (4 / 3 * mp * l**2) * dq[1] ** 2
    )
    return models.from_lagrangian("cartpole", T, -mp * 9.8 * l * ca.cos(q[1]), q, dq, (1.0, 0.0))
"""


@pytest.fixture
def advname(tmp_path, monkeypatch):
    (tmp_path / "advsys.py").write_text(ADV_SRC)
    dist = tmp_path / "advsys-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: advsys\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[pdfbench.systems]\nadvname = advsys:adv\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    old = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(tmp_path), old) if p))
    sys.modules.pop("advsys", None)
    import advsys

    pdfbench.register_system("advname", advsys.adv, replace=True)
    yield models.make("advname")
    sys.modules.pop("advsys", None)


BETA1 = {"T": 3.0, "planners": ("beta",), "repeat": {"beta": 1}, "progress": False}


def test_a_registered_system_named_like_a_builtin_reads_back_its_own_rows(advname, tmp_path):
    from pdfbench.harness import sweep as sweep_mod

    own = sweep_mod.sweep(advname, [6.0], **BETA1)["J"].iloc[0]
    builtin = sweep_mod.sweep(models.cartpole(), [6.0], **BETA1)["J"].iloc[0]
    assert abs(own / builtin - 1) > 0.5  # really another system (15.3 against 7.8)
    store = tmp_path / "s.sqlite"
    sweep_mod.sweep(models.cartpole(), [6.0], store=store, **BETA1)
    back = sweep_mod.sweep(advname, [6.0], store=store, resume=True, **BETA1)
    assert back["J"].iloc[0] == pytest.approx(own, rel=1e-12)


def test_workers_rebuild_the_registered_system_not_the_builtin_of_its_name(advname):
    from pdfbench.harness import sweep as sweep_mod

    own = sweep_mod.sweep(advname, [6.0], **BETA1)["J"].iloc[0]
    par = sweep_mod.sweep(advname, [6.0], workers=2, **BETA1)["J"].iloc[0]
    assert par == pytest.approx(own, rel=1e-9)


# ------------------------------------------------------------------ compiled cache: sweep


def test_truncated_library_is_rebuilt_by_a_sweep(tmp_path):
    """The issue's truncated library crashed ``sweep`` too (bus error, exit 135)."""
    from pdfbench.planning import native

    if native.compiler()[0] is None:
        pytest.skip(native.compiler()[1])
    folder = tmp_path / "cache"
    env = {k: v for k, v in _env(PDFBENCH_CACHE_DIR=str(folder)).items()}
    env.pop("PDFBENCH_NO_COMPILE", None)
    build = "from pdfbench import models; from pdfbench.planning import beta\n"
    build += "print(beta.fast_path(models.cartpole()).path)"
    r = subprocess.run([sys.executable, "-c", build], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lib = Path(r.stdout.strip().splitlines()[-1])
    with open(lib, "r+b") as f:
        f.truncate(1000)
    r = subprocess.run(
        [*EXE, *SWEEP, "--json"], env=env, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    obj = json.loads(r.stdout)
    assert isinstance(obj, dict) and all(row["success"] for row in obj["rows"])
    assert lib.stat().st_size > 1000  # rebuilt in place


def test_unwritable_cache_folder_does_not_break_plan(tmp_path):
    folder = tmp_path / "cache"
    folder.mkdir(mode=0o777)
    folder.chmod(0o777)
    r = subprocess.run(
        [*EXE, "plan", "--system", "cartpole", "--shift", "1", "--json"],
        env=_env(PDFBENCH_CACHE_DIR=str(folder)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["success"] is True
    warn = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(warn) <= 1 and "Traceback" not in r.stderr, r.stderr
    assert not list(folder.iterdir())
    assert math.isfinite(json.loads(r.stdout)["J"])


# -- fixed after this suite found them (issue 22) ----------------------------------

_ALLFAIL_GRID = 'shift = [1000.0]\nplanners = ["beta"]'


@pytest.mark.parametrize("content", ["garbage{", "{}"], ids=["garbage", "empty-object"])
@pytest.mark.parametrize("command", ["sweep", "study"])
def test_scheduler_file_that_is_not_a_scheduler_is_exit_2(tmp_path, capsys, content, command):
    sched = tmp_path / "sched.json"
    sched.write_text(content)
    if command == "sweep":
        argv = [*SWEEP, "--scheduler", sched]
    else:
        argv = ["study", _tiny_toml(tmp_path), "--out", tmp_path / "out", "--no-progress"]
        argv += ["--scheduler", sched]
    _refused(*_main(capsys, *argv), "scheduler")


@pytest.mark.parametrize("out", ["/sys/kernel/x", "/proc/x"])
@pytest.mark.parametrize("command", ["sweep", "study"])
def test_out_on_a_kernel_filesystem_is_exit_2(tmp_path, capsys, out, command):
    if not Path(out).parent.is_dir():
        pytest.skip(f"no {Path(out).parent} here")
    if command == "sweep":
        argv = [*SWEEP, "--out", out]
    else:
        argv = ["study", _tiny_toml(tmp_path), "--out", out, "--no-progress"]
    _refused(*_main(capsys, *argv), out)


def test_figures_out_on_a_kernel_filesystem_is_refused_before_computing(capsys):
    if not Path("/proc").is_dir():
        pytest.skip("no /proc here")
    start = time.monotonic()
    _refused(*_main(capsys, "figures", "--out", "/proc/x", "--no-progress"), "/proc/x")
    assert time.monotonic() - start < 10  # the planning sweeps take about 40 s


def test_study_exits_1_when_every_case_fails(tmp_path, capsys):
    toml = _tiny_toml(tmp_path, "allfail", study="qb_bound = 0.05", grid=_ALLFAIL_GRID)
    rc, out, err = _main(capsys, "study", toml, "--out", tmp_path / "out", "--no-progress")
    assert "Traceback" not in err and "internal error" not in err, err
    assert rc == 1, (rc, out, err)
    assert (tmp_path / "out" / "records" / "allfail.csv").exists()  # the rows are kept


def test_study_list_json_is_one_object(capsys):
    rc, out, err = _main(capsys, "study", "--list", "--json")
    assert rc == 0, err
    obj = json.loads(out)
    assert isinstance(obj, dict)


@pytest.mark.parametrize("func", ["exiter", "exit3"])
def test_a_planner_exit_in_plan_is_a_failed_case(planner_files, capsys, func):
    argv = ["plan", "--system", "cartpole", "--shift", "1", "--planner", f"exiter.py:{func}"]
    rc, out, err = _main(capsys, *argv, "--json")
    assert rc == 1, (rc, out, err)
    obj = json.loads(out)
    assert isinstance(obj, dict) and obj["success"] is False
    assert "sys.exit" in obj["message"]


def test_timeout_with_a_planner_file_is_refused_like_workers(planner_files, capsys):
    """--timeout runs cases in worker processes (its help says so); a planner loaded from
    a file exists in this process only, exactly as with --workers 2 (refused, exit 2)."""
    argv = [a if a != "beta" else "hang.py:hang" for a in SWEEP]
    _refused(*_main(capsys, *argv, "--workers", "2"), "hang", "--workers 1")
    _refused(*_main(capsys, *argv, "--timeout", "3"), "hang")
