"""Every Python block of every tutorial, and of every other page of the documentation,
runs as written, in order, in a scratch folder."""

import contextlib
import io
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("*.rst"))
#: Every page with a Python block: the tutorials and the rest of the documentation.
PAGES = TUTORIALS + sorted((ROOT / "docs").glob("*.rst"))
#: Tutorials that need the committed results/ beside them, or an example package on the path.
NEEDS_RESULTS = {"study.rst"}
EXAMPLES = {"own_system.rst": ROOT / "examples" / "pdfbench-rollingpendulum" / "src"}


def blocks(path: Path) -> list[str]:
    """The ``.. code-block:: python`` blocks of a reST file, dedented."""
    out, cur, inside = [], [], False
    for line in [*path.read_text().splitlines(), "END"]:
        if line.strip() == ".. code-block:: python":
            inside, cur = True, []
            continue
        if inside:
            if line and not line.startswith((" ", "\t")):
                out.append("\n".join(ln[3:] for ln in cur).strip() + "\n")
                inside = False
            else:
                cur.append(line)
    return out


@pytest.mark.parametrize("path", PAGES, ids=lambda p: p.name)
def test_tutorial_runs_as_written(path, tmp_path, monkeypatch):
    code = blocks(path)
    if not code:
        pytest.skip(f"{path.name} has no Python block")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    if path.name in NEEDS_RESULTS:
        shutil.copytree(ROOT / "results", tmp_path / "results")
    if path.name in EXAMPLES:
        monkeypatch.syspath_prepend(str(EXAMPLES[path.name]))
    env: dict = {"__name__": "tutorial"}
    for i, block in enumerate(code):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(block, f"{path.name} block {i}", "exec"), env)
    # What the tutorials say they produce, they produce.
    if path.name == "plan.rst":
        assert (tmp_path / "cartpole.gif").exists() and (tmp_path / "cartpole.png").exists()
    if path.name == "own_planner.rst":
        assert env["mine"].success and env["plan"].success and env["mine"].J > env["best"].J
    if path.name == "study.rst":
        assert out.getvalue().strip().splitlines()[-1] == "[]"
    if path.name == "save_load.rst":  # (run here only, not again in test_io.py)
        assert len(code) == 4
        assert (tmp_path / "plan.png").stat().st_size > 0
        assert (tmp_path / "run.png").stat().st_size > 0
        assert env["back"].summary() == env["plan"].summary()
        import matplotlib.pyplot as plt

        plt.close("all")


def test_every_tutorial_is_in_the_index():
    index = (ROOT / "docs" / "tutorials" / "index.rst").read_text()
    for path in TUTORIALS:
        if path.name != "index.rst":
            assert path.stem in index, path.name


def test_block_extraction_keeps_indented_code():
    sample = ROOT / "docs" / "tutorials" / "own_planner.rst"
    code = blocks(sample)
    assert len(code) == 4 and "class Replay" in code[1] and "    name = " in code[1]
