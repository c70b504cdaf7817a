"""The CLI contract on hostile input: exit 2, one stderr line, empty stdout, nothing computed."""

import subprocess
import sys
import textwrap

import pytest

from tests.helpers import EXE, run


def _refused(r):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pdfbench: error: "), r.stderr
    return lines[0]


@pytest.mark.parametrize(
    "args",
    [
        ["sweep", "--system", "cartpole", "--shifts", "0:1:2", "--workers", "99999999999"],
        ["sweep", "--system", "cartpole", "--shifts", "0:1:2", "--repeat", "9" * 23],
        ["reproduce", "--only", ""],
        ["plan", "--system", "cartpole", "--shift", "1", "--param", "mp=1e308"],
        ["plan", "--system", "hoop_pendulum", "--shift", "1", "--param", "M=1e300"],
        ["reproduce", "--only", ",,"],
    ],
    ids=["huge-workers", "huge-repeat", "only-empty", "mp-1e308", "M-1e300", "only-commas"],
)
def test_out_of_range_arguments_are_refused(args):
    _refused(run(*args, timeout=120))


def _study(tmp_path, study: str, grid: str, kind="planning") -> str:
    p = tmp_path / "s.toml"
    body = f"""
        [study]
        kind = "{kind}"
        system = "cartpole"
        {study}
        [grid]
        {grid}
        """
    p.write_text(textwrap.dedent(body))
    return str(p)


@pytest.mark.parametrize(
    ("study", "grid", "kind", "says"),
    [
        ('name = "../../escaped"', 'shift = [1.0]\nplanners = ["beta"]', "planning", "plain"),
        ('name = "a/b"', 'shift = [1.0]\nplanners = ["beta"]', "planning", "plain"),
        ("", 'shift = [1.0]\nplanners = ["beta"]\nT = -1', "planning", "T = -1"),
        ("qb_bound = -1", 'shift = [1.0]\nplanners = ["beta"]', "planning", "qb_bound"),
        ("", 'shift = [1e15]\nplanners = ["beta"]', "planning", "shift"),
        ("t_end = -5", "mass_factor = [1.0]", "control", "t_end"),
    ],
    ids=["traversal", "slash", "T", "qb_bound", "shift", "t_end"],
)
def test_bad_study_values_are_refused_before_computing(tmp_path, study, grid, kind, says):
    out = tmp_path / "out"
    line = _refused(run("study", _study(tmp_path, study, grid, kind), "--out", str(out)))
    assert says in line
    assert not (out / "records").exists()
    assert not (tmp_path.parent / "escaped.csv").exists()


def test_a_closed_stdout_is_an_error():
    r = subprocess.run(
        [*EXE, "plan", "--system", "cartpole", "--shift", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
        close_fds=True,
        preexec_fn=lambda: __import__("os").close(1),
    )
    assert r.returncode == 2 and "standard output is closed" in r.stderr


def test_the_sigint_ignored_suite_case_runs_under_nohup_semantics():
    # A child started with SIGINT ignored (nohup, a background job) must keep it ignored
    # through an InterruptFlag and get back exactly what it had.
    code = (
        "import signal\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "from pdfbench.harness.engine import InterruptFlag\n"
        "with InterruptFlag():\n"
        "    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN\n"
        "assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
