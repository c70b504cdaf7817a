"""Where a record set came from: code, source fingerprint, versions, machine, date.

The source fingerprint covers the files that can change a computed number (every module
of the package except the report renderers and the command line); a report renderer
changes only how numbers are written, and the rendered reports are checked against
their records separately.
"""

from __future__ import annotations

import datetime as _dt
import glob
import os
import platform
import subprocess
from collections.abc import Iterable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import casadi

from ..fingerprint import digest

__all__ = [
    "PACKAGE_ROOT",
    "CHECKOUT_ROOT",
    "source_files",
    "source_fingerprint",
    "provenance",
    "ipopt_version",
]

#: The installed (or checked-out) package folder.
PACKAGE_ROOT = Path(__file__).resolve().parents[1]

#: The folder holding the package (a checkout's root); manifests name sources from here.
CHECKOUT_ROOT = PACKAGE_ROOT.parent

#: Parts of the package that format or parse but never compute a recorded number.
_NOT_COMPUTING = ("reports", "cli.py", "__main__.py")

#: Packages whose versions are recorded.
_VERSIONED = ("casadi", "numpy", "scipy", "pandas", "matplotlib")


def source_files(extra: Iterable[str | os.PathLike] = ()) -> list[Path]:
    """The source files whose content can change a computed number, sorted.

    Parameters
    ----------
    extra : iterable of path
        More files or folders (e.g. the benchmark suite) to include.

    Returns
    -------
    list of Path
        Every ``*.py`` file of the package outside the report renderers and the CLI, and
        every ``*.py`` file under ``extra``.
    """
    files = [
        p
        for p in PACKAGE_ROOT.rglob("*.py")
        if p.relative_to(PACKAGE_ROOT).parts[0] not in _NOT_COMPUTING
    ]
    for e in extra:
        e = Path(e).resolve()
        files += sorted(e.rglob("*.py")) if e.is_dir() else [e]
    return sorted(set(files))


def source_fingerprint(extra: Iterable[str | os.PathLike] = ()) -> str:
    """Digest of what :func:`source_files` (and ``extra``) execute.

    Python files count by their syntax tree without docstrings, TOML files by their parsed
    content (``pdfbench.fingerprint.normalised``): a docstring, comment or formatting
    edit changes nothing, an edit that can move a number changes the fingerprint.

    Parameters
    ----------
    extra : iterable of path
        As in :func:`source_files` (e.g. a study's TOML file); names of files outside the
        package are hashed relative to their own folder's parent.

    Returns
    -------
    str
        Hex digest (first 16 characters).
    """
    named = []
    for p in source_files(extra):
        try:
            name = p.relative_to(PACKAGE_ROOT.parent)
        except ValueError:
            name = Path(p.parent.name) / p.name
        named.append((name.as_posix(), p))
    return digest(named)


def _git(*args: str) -> str | None:
    """``git ARGS`` in the checkout the running package was imported from, else None.

    Only a package that is the top level of its work tree (a clone, installed editable or
    run in place) has a commit: an installed copy (site-packages, even inside some clone,
    such as a virtual environment in one) and the folder a command runs from are not
    the code that ran, so they are never asked; ``source_fingerprint`` names the code.
    """
    root = PACKAGE_ROOT.parent
    top = _run_git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != root.resolve():
        return None
    return _run_git(root, *args)


def _run_git(cwd: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def ipopt_version() -> str:
    """Version of the IPOPT library shipped with CasADi, read off its file name.

    Returns
    -------
    str
        E.g. ``"3.14.19"``, or ``"unknown"``.
    """
    folder = os.path.dirname(casadi.__file__)
    names = glob.glob(os.path.join(folder, "libipopt.so.*.*.*")) + glob.glob(
        os.path.join(folder, "libipopt.*.dylib")
    )
    vers = [n.split("libipopt.so.")[-1] for n in names if "libipopt.so." in n]
    return max(vers, key=lambda v: [int(x) for x in v.split(".") if x.isdigit()], default="unknown")


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(pkg: str) -> str:
    try:
        return version(pkg)
    except PackageNotFoundError:
        return "not installed"


def provenance(extra: Iterable[str | os.PathLike] = ()) -> dict:
    """Facts about the code and machine that produced a record set.

    Parameters
    ----------
    extra : iterable of path
        More source files that the records depend on (see :func:`source_files`).

    Returns
    -------
    dict
        ``pdfbench``, ``commit`` (of the clone the package runs from; ``"unknown"`` for
        an installed copy), ``dirty`` (the computing sources differ from the commit; None
        without one), ``source_fingerprint`` (of the code that ran, installed or not),
        ``python``, one entry per recorded package, ``ipopt``, ``cpu``, ``cores``,
        ``date`` (UTC, ISO 8601).
    """
    extra = list(extra)
    commit = _git("rev-parse", "HEAD")
    rel = [str(p.relative_to(PACKAGE_ROOT.parent)) for p in source_files()]
    rel += [Path(e).name for e in extra]
    status = _git("status", "--porcelain", "--", *rel) if commit else None
    return {
        "pdfbench": _version("pdfbench"),
        "commit": commit or "unknown",
        "dirty": None if status is None else bool(status),
        "source_fingerprint": source_fingerprint(extra),
        "python": platform.python_version(),
        **{pkg: _version(pkg) for pkg in _VERSIONED},
        "ipopt": ipopt_version(),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "date": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
    }
