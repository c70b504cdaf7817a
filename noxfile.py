"""nox sessions: lint, tests, docs, reproduce, report, tables, figures, bench."""

import nox

nox.options.sessions = ["lint", "tests"]
nox.options.reuse_existing_virtualenvs = True


@nox.session
def tests(session):
    """The default test suite (what CI runs)."""
    session.install(".[test]")
    session.run("pytest", *session.posargs)


@nox.session
def slow(session):
    """The long end-to-end tests kept out of the default run (tests/conftest.py SLOW_TESTS)."""
    session.install(".[test]")
    session.run("pytest", "-m", "slow", *session.posargs)


@nox.session
def lint(session):
    """ruff lint and format check."""
    session.install("ruff")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")


@nox.session
def docs(session):
    """The documentation site: warnings are errors, every internal reference must resolve."""
    session.install("-e", ".[docs]")
    session.run(
        "sphinx-build",
        "-b",
        "html",
        "-W",
        "--keep-going",
        "-n",
        "docs",
        "build/docs",
        *session.posargs,
    )


@nox.session
def reproduce(session):
    """Every study from scratch: records, reports and figures under results/."""
    session.install(".")
    session.run("pdfbench", "reproduce", "--out", "results", *session.posargs)


@nox.session
def report(session):
    """Re-render every report and figure from the committed records (seconds)."""
    session.install(".")
    session.run("pdfbench", "report", "--out", "results", *session.posargs)


@nox.session
def tables(session):
    """Recompute Tables I and II and the other systems' tables."""
    session.install(".")
    session.run("pdfbench", "tables", "--out", "results", *session.posargs)


@nox.session
def figures(session):
    """Recompute the planning sweeps and surfaces and draw every figure."""
    session.install(".")
    session.run("pdfbench", "figures", "--out", "results", *session.posargs)


ANIMATIONS = [
    ("cartpole", "6pi", []),
    ("ballbot", "6pi", []),
    ("hoop_pendulum", "6pi", []),
    ("segway", "6pi", []),
    ("inverted_cartpole", "6pi", []),
    ("upright_ballbot", "6pi", []),
    ("rolling_pendulum", "4pi", ["--T", "8"]),  # the example system plugin
]


@nox.session
def animations(session):
    """One animation per system (both planners side by side) into results/animations."""
    session.install(".", "./examples/pdfbench-rollingpendulum")
    for system, shift, extra in ANIMATIONS:
        session.run(
            "pdfbench",
            "animate",
            "--system",
            system,
            "--shift",
            shift,
            *extra,
            "--planner",
            "beta,ocp",
            "--out",
            f"results/animations/{system}.gif",
        )


@nox.session
def bench(session):
    """The pytest-benchmark suite, the planners' Pareto front and the executors'
    throughput: their records, results/performance.md, pareto.md and scaling.md."""
    session.install(".[bench]")
    session.run(
        "pytest",
        "benchmarks",
        "--benchmark-only",
        "--benchmark-json=build/bench.json",
        "-p",
        "no:cacheprovider",
        *session.posargs,
    )
    session.run("python", "benchmarks/summarize.py", "build/bench.json", "results")
    session.install("./examples/pdfbench-polyplanner")
    session.run("python", "benchmarks/pareto.py", "results")
    session.install(".[dask]")
    session.run("python", "benchmarks/scaling.py", "results")
