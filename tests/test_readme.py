"""The README's examples are code users copy: run them and check what they print; its
claims are checked against the committed records, with the numbers it states."""

import contextlib
import io
import re
from pathlib import Path

import pytest

from pdfbench.harness.records import load
from pdfbench.planning import PLANNERS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", TEXT, re.S)


def test_readme_has_examples():
    assert len(BLOCKS) >= 3


@pytest.fixture(scope="module")
def outputs():
    """Each block's printed output, run in order in one namespace (as a reader would)."""
    env: dict = {}
    out, envs = [], []
    for i, block in enumerate(BLOCKS):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile(block, f"README block {i}", "exec"), env)
        out.append(buf.getvalue())
        envs.append(dict(env))
    return out, envs


def test_first_example_plans_verified_and_costs_more_than_the_optimum(outputs):
    out, envs = outputs
    env = envs[0]
    assert out[0].splitlines()[0].startswith("True converged")
    plan, opt = env["plan"], env["opt"]
    assert plan.success and opt.success and 0 < plan.J / opt.J - 1 < 0.00038 * 1.01


def test_control_example_converges(outputs):
    out, envs = outputs
    env = envs[1]
    assert (env["ctrl"].eigs.real < 0).all()
    assert env["res"].final_norm < 1e-3
    assert env["trk"].final_error.shape == (4,)
    # The README's tracking example says whether it converged, by the stated tolerance.
    trk = env["trk"]
    assert trk.converged == bool((abs(trk.final_error) <= trk.tol).all())
    assert out[1].splitlines()[-1].startswith(f"{trk.converged} ")


def test_own_system_example_plans_and_stabilises(outputs):
    out, envs = outputs
    env = envs[2]
    assert env["plan"].success and env["opt"].success
    assert env["res"].final_norm < 1e-2
    # symbols= keeps the parameters inputs: the heavier robot shares the system
    assert env["heavier"].system is env["robot"].system
    assert env["heavier"].params["mb"] == 2.0 and env["robot"].params["mb"] == 1.5
    assert out[2].startswith("0.") or "e-" in out[2]


def test_readme_ocp_accuracy_claim_holds_in_the_records():
    """README: 'at every shift of the tables its J is within 1e-9 relative of the
    continuous optimum, cross-checked against Richardson-extrapolated shooting'."""
    assert "within 1e-9 relative of the continuous optimum" in re.sub(r"\s+", " ", TEXT)
    tables = load(ROOT / "results", "tables")
    for name in tables.config["records"].values():
        assert (tables[name]["crosscheck"].abs() <= 1e-9).all(), name


def test_readme_links_resolve_inside_the_repository():
    for target in re.findall(r"`((?:results|pdfbench|benchmarks|tests)/[^`\s]*)`", TEXT):
        if "*" in target:
            continue
        assert (ROOT / target).exists(), target
    assert "../shared" not in TEXT


def test_quick_start_is_first_and_two_commands():
    first = re.search(r"```bash\n(.*?)```", TEXT, re.S).group(1).strip().splitlines()
    assert first == [
        "python -m pip install . && pdfbench tables",
        'python -m pip install ".[test]" && python -m pytest',
    ]
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == first[1]


def test_own_planner_example_is_registered_and_verified(outputs):
    out, _ = outputs
    name, success = out[3].split()[:2]
    assert (name, success) == ("mine", "True") and "mine" in PLANNERS


def test_core_example_plans_a_new_shape_and_a_transfer(outputs):
    out, envs = outputs
    env = envs[4]
    first, second, third = out[4].splitlines()
    assert first.split()[0] == "True" and float(first.split()[1]) > 0
    assert second == "True" and third == "True"  # the transfer; the registered method
    assert env["mine"].planner == "sine3" and env["best"].success
    assert "sine3" in PLANNERS


def test_readme_beta_speed_claim_holds_in_the_bench_records():
    """README: 'tens of microseconds per verified plan' -- the benchmark's medians of a
    verified plan_beta call on every system and shift are 10 to 100 us."""
    assert "tens of microseconds per verified plan" in re.sub(r"\s+", " ", TEXT)
    bench = load(ROOT / "results", "bench")["bench"]
    beta = bench[bench["name"].str.startswith("test_beta[")]
    assert len(beta) >= 6
    assert beta["median_s"].between(10e-6, 100e-6).all(), beta[["name", "median_s"]]


def test_readme_gap_comment_is_the_recorded_gap_at_20pi():
    """README's first example: '# Beta costs 0.038 % more at 20pi' -- the tables' record."""
    said = re.search(r"Beta costs ([0-9.]+) % more at 20pi", TEXT)
    assert said is not None
    t1 = load(ROOT / "results", "tables")["table1"]
    row = t1[
        (t1["system"] == "cartpole") & (t1["variant"] == "as-printed") & (t1["shift_pi"] == 20)
    ]
    assert len(row) == 1
    gap = float(row["J_beta"].iloc[0] / row["J_ocp"].iloc[0] - 1) * 100
    assert f"{gap:.3f}" == said.group(1)
