"""The README's examples are code users copy: run them."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_has_examples():
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("i", range(len(BLOCKS)))
def test_readme_example_runs(i, capsys):
    env: dict = {}
    for block in BLOCKS[: i + 1]:  # later blocks may use names from earlier ones
        exec(compile(block, f"README block {i}", "exec"), env)


def test_quick_start_is_first_and_two_commands():
    text = README.read_text()
    first = re.search(r"```bash\n(.*?)```", text, re.S).group(1).strip().splitlines()
    assert first == [
        "python -m pip install . && pdfbench tables",
        'python -m pip install ".[test]" && python -m pytest',
    ]
    ci = (README.parent / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == first[1]
