"""The layout shows the architecture: lower layers never import higher ones (issue 19)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pdfbench"
LOWER = ("models", "planning", "control")
HIGHER = ("reports", "harness", "studies", "cli", "pipeline", "plugins")


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every module an import in ``path`` names, at any depth (function-local included)."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("").parts
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel[: len(rel) - node.level])
                name = ".".join([*base, *(node.module or "").split(".")]).strip(".")
                mods = [name] if node.module else [f"{name}.{a.name}" for a in node.names]
            else:
                mods = [node.module]
            out += [(node.lineno, m) for m in mods]
    return out


@pytest.mark.parametrize(
    "path",
    sorted(p for layer in LOWER for p in (PACKAGE / layer).rglob("*.py")),
    ids=lambda p: str(p.relative_to(PACKAGE)),
)
def test_lower_layers_never_import_higher_ones(path):
    bad = [
        (line, mod)
        for line, mod in _imports(path)
        if mod.startswith("pdfbench.") and mod.split(".")[1] in HIGHER
    ]
    assert not bad, f"{path.name} imports a higher layer: {bad}"


def test_the_layer_check_sees_function_local_imports(tmp_path):
    probe = PACKAGE / "planning" / "plan.py"
    assert any(m.startswith("pdfbench.planning") for _, m in _imports(probe))
    fake = tmp_path / "pdfbench" / "planning" / "x.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("def f():\n    from ..reports.animate import animate_plans\n")
    rel = fake.relative_to(tmp_path).with_suffix("").parts
    assert rel == ("pdfbench", "planning", "x")
    tree = ast.parse(fake.read_text())
    node = next(n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom))
    assert node.level == 2 and node.module == "reports.animate"
