"""nox sessions: tests, lint, bench, tables, figures."""

import nox

nox.options.sessions = ["lint", "tests"]
nox.options.reuse_existing_virtualenvs = True


@nox.session
def tests(session):
    """The default test suite (what CI runs)."""
    session.install(".[test]")
    session.run("pytest", *session.posargs)


@nox.session
def lint(session):
    """ruff lint and format check."""
    session.install("ruff")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")


@nox.session
def bench(session):
    """The pytest-benchmark suite; JSON to results/bench.json, summary in results/performance.md."""
    session.install(".[bench]")
    session.run(
        "pytest",
        "benchmarks",
        "--benchmark-only",
        "--benchmark-json=results/bench.json",
        "-p",
        "no:cacheprovider",
        *session.posargs,
    )
    session.run("python", "benchmarks/summarize.py", "results/bench.json", "results")


@nox.session
def tables(session):
    """Regenerate results/table1.* and results/table2.* from scratch."""
    session.install(".")
    session.run("pdfbench", "tables", "--out", "results", "--no-progress")


@nox.session
def figures(session):
    """Regenerate results/figures (Figs. 4, 5, 8, 9, J and runtime versus shift)."""
    session.install(".")
    session.run("pdfbench", "figures", "--out", "results/figures", "--no-progress")
