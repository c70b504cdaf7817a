"""The documentation builds with no warning, and its gallery follows what exists."""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _gallery():
    spec = importlib.util.spec_from_file_location("docs_gallery", DOCS / "_gallery.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_gallery_lists_every_figure_and_animation(tmp_path):
    root, docs = tmp_path / "repo", tmp_path / "docs"
    (root / "results" / "figures").mkdir(parents=True)
    docs.mkdir()
    (root / "results" / "REPRODUCTION.md").write_text("# Report\n")
    for name in ("fig4_cartpole_beta.png", "cost_vs_shift.png"):
        (root / "results" / "figures" / name).write_bytes(b"png")
    page = _gallery().write_gallery(root, docs)
    text = page.read_text()
    assert "fig4_cartpole_beta.png" in text and "cost_vs_shift.png" in text
    assert "No animations were found" in text and "pdfbench animate --system segway" in text
    (root / "results" / "animations").mkdir()
    (root / "results" / "animations" / "segway.gif").write_bytes(b"gif")
    text = _gallery().write_gallery(root, docs).read_text()
    assert "/_generated/animations/segway.gif" in text and "No animations" not in text
    assert (docs / "_generated" / "animations" / "segway.gif").exists()
    assert "fig4_cartpole_beta" in (docs / "reproduction.md").read_text()


@pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in ("sphinx", "sphinxarg", "myst_parser")),
    reason="the docs dependencies are not installed (pip install '.[docs]')",
)
def test_docs_build_without_warnings(tmp_path):
    """What ``nox -s docs`` runs (about 7 s on two cores)."""
    if not (ROOT / "results" / "figures").is_dir():
        pytest.skip("no results/figures to build the gallery from")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-b",
            "html",
            "-W",
            "--keep-going",
            "-n",
            "-q",
            str(DOCS),
            str(tmp_path / "html"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "html" / "cli.html").exists()
    assert "--still" in (tmp_path / "html" / "cli.html").read_text()  # from the parser
    shutil.rmtree(tmp_path / "html")


def test_license_and_citation_match_the_package_metadata():
    import tomllib

    root = Path(__file__).resolve().parents[1]
    meta = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    assert meta["license"]["text"] == "MIT"
    assert (root / "LICENSE").read_text().startswith("MIT License")
    cff = (root / "CITATION.cff").read_text()
    assert "cff-version: 1.2.0" in cff and f'version: "{meta["version"]}"' in cff
    assert "license: MIT" in cff


def test_every_results_report_is_a_page_of_the_site(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    pages = _gallery().write_reports(ROOT, docs)
    reports = {p.name for p in (ROOT / "results").glob("*.md")} - {"REPRODUCTION.md"}
    assert {p.name for p in pages if p.suffix == ".md"} == reports
    assert len(reports) >= 10
    index = (docs / "results" / "index.rst").read_text()
    assert all(f"   {Path(r).stem}" in index for r in reports)
    scaling = (docs / "results" / "scaling.md").read_text()
    assert scaling == (ROOT / "results" / "scaling.md").read_text().replace(
        "](figures/", "](../_generated/figures/"
    )
