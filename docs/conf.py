"""Sphinx configuration of the pdfbench documentation (``nox -s docs``)."""

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS))

from _gallery import write_gallery  # noqa: E402

project = "pdfbench"
author = "pdfbench contributors"
copyright = "pdfbench contributors"
try:
    from importlib.metadata import version as _version

    release = _version("pdfbench")
except Exception:  # pragma: no cover - a source tree that is not installed
    release = "0+unknown"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
    "numpydoc",
    "sphinxarg.ext",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "examples"]
html_theme = "pydata_sphinx_theme"
html_title = "pdfbench"
html_theme_options = {"navigation_with_keys": False, "secondary_sidebar_items": ["page-toc"]}

autosummary_generate = False
autodoc_default_options = {}
autodoc_typehints = "none"  # numpydoc's Parameters sections say the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
myst_heading_anchors = 3
# No network in the build: intersphinx inventories are not fetched, and references to other
# projects' objects (ndarray, casadi.Function, ...) are left as plain text.
intersphinx_mapping = {}
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|casadi|ca|pandas|pd|matplotlib|collections|typing|pathlib)\..*"),
    (r"py:.*", r"(concurrent|dask)\..*"),
    (r"py:.*", r"(ndarray|array_like|callable|optional|PDFModel|Plan|RecordSet|Path)"),
    (r"py:.*", r"(V|Geometry|Trajectory|Mapping|Sequence|Callable|Iterable|Iterator)"),
    (r"py:.*", r"pdfbench\..*\.(V|Geometry)"),
]
suppress_warnings = ["myst.header"]
# References in the package's docstrings to objects this reference does not document (the
# submodules behind each package, module-level registries that autodoc cannot see through
# a package's re-export, and two stale names). Each is listed by name, so a new broken
# reference still fails the build; fixing a docstring should remove its entry here.
_UNDOCUMENTED = {
    "py:mod": [
        "pdfbench.harness",
        "pdfbench.studies",
        "pdfbench.reports",
        "pdfbench.cli",
        "fat",
        "simulate",
        "core",
        "lagrangian",
        "systems",
        "drawing",
        "plan",
        "limits",
        "check",
        "shape",
        "beta",
        "batch",
        "ocp",
        "remedies",
        "registry",
    ],
    "py:data": [
        "PLANNERS",
        "pdfbench.PLANNERS",
        "SYSTEMS",
        "BASES",
        "REMEDIES",
        "pdfbench.studies.STUDIES",
    ],
    "py:attr": ["residual", "PDFModel.qb_singular"],
    "py:func": ["pdfbench.harness.provenance.provenance"],
    "py:class": ["pdfbench.plan.Plan"],
}
nitpick_ignore = [(kind, name) for kind, names in _UNDOCUMENTED.items() for name in names]
# Docstrings write absolute values as |q_b| (plain text, not reST substitutions).
rst_epilog = "\n".join(
    rf".. |{name}| replace:: \|{name}\|"
    for name in (
        "q_b",
        "q_f",
        "u",
        "f",
        "tau",
        "x",
        "shift",
        "physical input",
        "q_b(t)",
        "x_j - x_ref,j",
        "dhat",
    )
)


def setup(app):
    """Write the gallery page from what exists under results/ before reading the sources."""
    app.connect("builder-inited", lambda app: write_gallery(ROOT, DOCS))
