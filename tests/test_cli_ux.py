"""The command line's start-up, help, plugin files, listings and log progress (issue 23)."""

import argparse
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from pdfbench import cli
from tests.helpers import run_all

EXE = [sys.executable, "-m", "pdfbench"]
PKG = Path(cli.__file__).resolve().parent
HEAVY = ("casadi", "numpy", "scipy", "pandas", "matplotlib", "tqdm")
OURS = ("pdfbench.models", "pdfbench.planning", "pdfbench.studies", "pdfbench.plugins")


def run(*args, cwd=None):
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def one_error_line(r, *words):
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], lines[0]


# 1. Building the parser and printing every help imports nothing heavy --------------------

_LIGHT = textwrap.dedent(
    """
    import contextlib, io, json, sys, types
    # pdfbench/__init__.py imports the models and CasADi; load pdfbench.cli without it to
    # see what the CLI itself costs.
    pkg = types.ModuleType("pdfbench")
    pkg.__path__ = [sys.argv[1]]
    sys.modules["pdfbench"] = pkg
    import pdfbench.cli as cli
    codes = []
    for argv in ([], ["--version"], *[[c] for c in sys.argv[2:]]):
        with contextlib.redirect_stdout(io.StringIO()):
            codes.append(cli.main([*argv, "--help"] if argv != ["--version"] else argv))
    heavy = sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY} or m in {OURS})
    print(json.dumps({{"codes": codes, "heavy": heavy}}))
    """
)


def test_help_and_version_import_no_heavy_module():
    script = _LIGHT.format(HEAVY=set(HEAVY), OURS=set(OURS))
    commands = list(cli._COMMANDS)
    r = subprocess.run(
        [sys.executable, "-c", script, str(PKG), *commands],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["codes"] == [0] * (2 + len(commands))
    assert out["heavy"] == []


def test_importtime_of_cli_itself_names_no_heavy_module():
    # python -X importtime lists every module imported; none of the heavy ones may appear.
    code = (
        "import sys, types; pkg = types.ModuleType('pdfbench'); "
        f"pkg.__path__ = [{str(PKG)!r}]; sys.modules['pdfbench'] = pkg; "
        "import pdfbench.cli as c; c._build_parser().format_help()"
    )
    r = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    names = {line.rsplit("|", 1)[-1].strip() for line in r.stderr.splitlines() if "|" in line}
    assert not {n for n in names if n.split(".")[0] in HEAVY or n in OURS}


def test_light_name_lists_match_the_registries():
    from pdfbench.models import SYSTEMS
    from pdfbench.plugins import PLANNERS, planner_source
    from pdfbench.studies import STUDIES
    from pdfbench.studies.space import FILES

    assert cli.SYSTEM_NAMES == tuple(SYSTEMS)
    assert cli.PLANNER_NAMES == tuple(p for p in PLANNERS if planner_source(p) == "pdfbench")
    assert cli.STUDY_NAMES == tuple(STUDIES)
    assert cli.STUDY_FILES == tuple(FILES)


def test_version_and_help_exit_0():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("pdfbench ")
    r = run("control", "--help")
    assert r.returncode == 0 and "--track-shift" in r.stdout


# 2. Every default is shown ---------------------------------------------------------------


def _subparsers():
    p = cli._build_parser()
    (sub,) = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices


@pytest.mark.parametrize("command", list(cli._COMMANDS))
def test_every_default_is_in_the_help(command):
    sp = _subparsers()[command]
    fmt = sp._get_formatter()
    for action in sp._actions:
        if action.default in (None, False, argparse.SUPPRESS) or not action.option_strings:
            continue
        assert "default" in fmt._get_help_string(action), (command, action.option_strings)
    text = sp.format_help()
    assert "(default" in text or command in ("figures", "report")


def test_control_help_shows_defaults():
    text = _subparsers()["control"].format_help()
    for shown in ("(default lqr)", "(default poly)", "(default 0,0)", "(default 1)"):
        assert shown in " ".join(text.split()), shown


# 3. --system FILE.py:FACTORY and --planner FILE.py:FUNC everywhere ----------------------


@pytest.fixture
def files(tmp_path):
    (tmp_path / "mysys.py").write_text(
        "from pdfbench.models import cartpole\n\n\ndef factory(**p):\n    return cartpole(**p)\n"
    )
    (tmp_path / "myplan.py").write_text(
        "from pdfbench import plan_beta\n\n\n"
        "def my_beta(model, shift, T, *, qb_bound=None, verbose=False):\n"
        "    return plan_beta(model, shift, T, qb_bound=qb_bound, verbose=verbose)\n"
    )
    (tmp_path / "raises.py").write_text("raise RuntimeError('boom')\n")
    (tmp_path / "exits.py").write_text("import sys\nsys.exit(3)\n")
    return tmp_path


def test_system_and_planner_files_on_plan(files):
    r = run(
        "plan", "--system", "mysys.py:factory", "--planner", "myplan.py:my_beta",
        "--shift", "6pi", "--json", cwd=files,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    ref = run("plan", "--system", "cartpole", "--shift", "6pi", "--json", cwd=files)
    assert json.loads(r.stdout)["J"] == json.loads(ref.stdout)["J"]


def test_a_method_object_in_a_file_is_a_planner(files):
    # the docs say a Method registers as it is: so does one named on the command line
    (files / "myshape.py").write_text(
        "from pdfbench.planning import ShapeBasis\n\n"
        "poly = ShapeBasis(lambda s: s**2 * (1 - s) ** 2 * (2 * s - 1), name='poly')\n"
        "number = 3\n"
    )
    r = run("plan", "--system", "cartpole", "--shift", "1", "--planner", "myshape.py:poly",
            "--json", cwd=files)  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["planner"] == "poly" and out["success"]
    text = run("plan", "--system", "cartpole", "--shift", "1", "--planner", "myshape.py:poly",
               cwd=files).stdout  # fmt: skip
    assert "amplitude of the first shape" in text and "q_max" not in text
    bad = run("plan", "--system", "cartpole", "--shift", "1", "--planner", "myshape.py:number",
              cwd=files)  # fmt: skip
    assert bad.returncode == 2 and "neither a planner function nor a method" in bad.stderr


def test_system_and_planner_files_on_sweep_any_order(files):
    r = run(
        "sweep", "--system", "mysys.py:factory", "--shifts", "0:2pi:3",
        "--planners", "myplan.py:my_beta,beta", "--no-progress", "--json", cwd=files,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)["rows"]
    assert {row["planner"] for row in rows} == {"my_beta", "beta"}
    r = run(
        "sweep", "--system", "cartpole", "--shifts", "0:2pi:3", "--workers", "2",
        "--planners", "myplan.py:my_beta", cwd=files,
    )  # fmt: skip
    one_error_line(r, "my_beta", "--workers 1")


def test_system_file_on_control(files):
    r = run("control", "--system", "mysys.py:factory", "--json", cwd=files)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["converged"]


@pytest.mark.parametrize("bad, word", [("raises.py", "boom"), ("exits.py", "sys.exit(3)")])
@pytest.mark.parametrize("command", ["plan", "sweep", "control", "animate", "tables"])
def test_a_file_that_raises_or_exits_is_one_line_exit_2(files, bad, word, command):
    extra = {
        "plan": ["--shift", "1"],
        "sweep": ["--shifts", "0:1:2"],
        "control": [],
        "animate": ["--shift", "1"],
        "tables": ["--out", str(files / "out")],
    }[command]
    r = run(command, "--system", f"{bad}:factory", *extra, cwd=files)
    one_error_line(r, bad, word)


@pytest.mark.parametrize("option, command", [("--planner", "plan"), ("--planners", "sweep")])
def test_a_planner_file_that_raises_is_one_line_exit_2(files, option, command):
    extra = ["--shift", "1"] if command == "plan" else ["--shifts", "0:1:2"]
    r = run(command, "--system", "cartpole", option, "raises.py:f", *extra, cwd=files)
    one_error_line(r, "raises.py", "boom")


def test_a_planner_file_may_not_replace_a_built_in(files):
    (files / "beta_again.py").write_text((files / "myplan.py").read_text() + "beta = my_beta\n")
    r = run(
        "plan", "--system", "cartpole", "--planner", "beta_again.py:beta", "--shift", "1",
        cwd=files,
    )  # fmt: skip
    one_error_line(r, "built-in planner")


# 4. tables --planners in any order ---------------------------------------------------------


def _tables_args(planners):
    return argparse.Namespace(planners=planners, system=None)


def test_tables_planners_any_order():
    from pdfbench.studies import STUDIES

    base = dict(STUDIES["tables"].config)
    swapped = cli._table_config(dict(base), _tables_args("ocp,beta"))
    assert swapped == cli._table_config(dict(base), _tables_args("beta,ocp"))
    assert swapped.get("extra_planners") == base.get("extra_planners")
    with pytest.raises(cli.UsageError, match="must include beta and ocp"):
        cli._table_config(dict(base), _tables_args("beta"))


# 5. tables prints a summary ---------------------------------------------------------------


def test_table_verdicts_summary():
    text = "\n".join(
        [
            "Fidelity: every row within 0.0002 of the printed values (largest deviation 1e-4).",
            "Claim, one: **holds**.",
            "Claim, two: **does not hold**.",
            "Every plan in this table passed its independent check.",
        ]
    )
    assert cli._table_verdicts(text) == "every plan checked, fidelity ok, claims 1/2 hold"


def test_tables_prints_one_line_per_table(tmp_path, monkeypatch, capsys):
    md = tmp_path / "table1.md"
    md.write_text("# Table I\nEvery plan in this table passed its independent check.\n")

    class Study:
        config = {"systems": ["cartpole"], "records": {"cartpole": "table1"}}

        def compute(self, config, progress):
            return {"table1": None}

    class Pipeline:
        def render(self, out, touched, figures):
            return [md]

    monkeypatch.setattr(cli, "_studies", lambda: (Pipeline(), lambda *a: None, {"tables": Study()}))
    monkeypatch.setattr(cli, "_table_config", lambda config, args: config)
    args = argparse.Namespace(out=str(tmp_path), no_progress=True, json=False, verbose=False)
    assert cli._cmd_tables(args) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("table1 (cartpole): every plan checked -> ")
    assert str(md) in lines[0] and "table1.csv" in lines[0]
    args.verbose = True
    cli._cmd_tables(args)
    assert "# Table I" in capsys.readouterr().out


# 6. study NAME and study --list ------------------------------------------------------------


def test_study_list_and_names():
    from pdfbench.studies.space import FILES

    r, no_out, nosuch = run_all(("study", "--list"), ("study", "space_gap"),
                                ("study", "nosuch", "--out", "x"), timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    for name, path in FILES.items():
        assert f"{name}  {path}" in r.stdout
    one_error_line(no_out, "--out")
    one_error_line(nosuch, "no study 'nosuch'", "space_gap")


def test_study_by_name_finds_the_shipped_file(monkeypatch, tmp_path):
    from pdfbench.studies import space

    seen = []

    def load_study(path):
        seen.append(path)
        raise cli.UsageError("stop here")

    monkeypatch.setattr(space, "load_study", load_study)
    assert cli.main(["study", "space_gap", "--out", str(tmp_path)]) == 2
    assert seen == [str(space.FILES["space_gap"])]


# 7. Progress in logs ---------------------------------------------------------------------


def test_progress_off_a_tty_logs_plain_lines(tmp_path):
    log = tmp_path / "run.log"
    code = (
        "from pdfbench.harness.progress import progress, counter\n"
        "for _ in progress(range(600), 'steps'):\n    pass\n"
        "bar = counter(600, 'counted')\n"
        "for _ in range(600):\n    bar.update()\n"
        "bar.close()\n"
    )
    with log.open("w") as f:
        subprocess.run([sys.executable, "-c", code], stderr=f, check=True, timeout=60)
    text = log.read_text()
    assert "\r" not in text
    for desc in ("steps", "counted"):
        lines = [ln for ln in text.splitlines() if ln.startswith(f"{desc}: ")]
        assert len([ln for ln in lines if "/600" in ln]) >= 10, lines
        assert lines[0] == f"{desc}: 600 steps"
        assert "600/600 (100%)" in lines[-1] and "/s" in lines[-1]
        assert any("ETA" in ln for ln in lines)


def test_progress_every_30_s_between_the_tenths(monkeypatch, capsys):
    from pdfbench.harness import progress as prog

    now = [0.0]
    bar = prog._Lines(1000, "slow", True, clock=lambda: now[0])
    for _ in range(50):  # 5 %: no tenth reached, but 31 s passed
        now[0] += 31.0 / 50
        bar.update()
    bar.close()
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0] == "slow: 1000 steps"
    assert any(ln.startswith("slow: ") and "ETA" in ln for ln in lines[1:-1])


@pytest.mark.fast
def test_plan_json_without_the_trajectory(capsys):
    assert (
        cli.main(["plan", "--system", "cartpole", "--shift", "6pi", "--json", "--points", "0"]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["success"] is True and out["t"] == [] and out["x"] == [] and out["J"] > 0
    assert cli.main(["plan", "--system", "cartpole", "--shift", "6pi", "--points", "5"]) == 2
    assert "must be 0 (no trajectory) or in 201..100001" in capsys.readouterr().err
