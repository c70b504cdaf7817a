"""Fingerprints that change exactly when code or configuration can change a number.

A fingerprint hashes *what executes*, not how it is written: a Python file counts by its
abstract syntax tree with docstrings removed (comments, formatting and documentation do
not count), a TOML file by its parsed content in canonical JSON. Everything else counts
byte for byte (line endings normalised).
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import json
import os
import tomllib
from collections.abc import Iterable
from importlib.metadata import packages_distributions, version
from pathlib import Path

__all__ = ["normalised", "digest", "code_fingerprint"]

_DOC_HOLDERS = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, _DOC_HOLDERS) and node.body:
            first = node.body[0]
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                node.body = node.body[1:]
    return tree


def normalised(path: str | os.PathLike) -> bytes:
    """The part of a file that can change what it computes.

    Parameters
    ----------
    path : path
        A ``.py``, ``.toml`` or any other file.

    Returns
    -------
    bytes
        ``.py``: the dump of its syntax tree without docstrings or positions; ``.toml``:
        its parsed content as canonical JSON; otherwise the bytes with ``\\r\\n`` as ``\\n``.
        A file that does not parse counts by its bytes.
    """
    p = Path(path)
    raw = p.read_bytes().replace(b"\r\n", b"\n")
    try:
        if p.suffix == ".py":
            tree = _strip_docstrings(ast.parse(raw, filename=str(p)))
            return ast.dump(tree, include_attributes=False).encode()
        if p.suffix == ".toml":
            data = tomllib.loads(raw.decode("utf-8"))
            return json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
    except (SyntaxError, ValueError, UnicodeDecodeError):
        pass
    return raw


def digest(files: Iterable[tuple[str, str | os.PathLike]]) -> str:
    """SHA-256 over named files' :func:`normalised` contents.

    Parameters
    ----------
    files : iterable of (name, path)
        The name under which each file is hashed (so a renamed file counts) and its path.

    Returns
    -------
    str
        Hex digest (first 16 characters).
    """
    h = hashlib.sha256()
    for name, path in files:
        h.update(name.encode())
        h.update(b"\0")
        h.update(normalised(path))
        h.update(b"\0")
    return h.hexdigest()[:16]


def code_fingerprint(obj: object) -> str:
    """The code behind a plugin object: its distribution's version and its module's digest.

    Parameters
    ----------
    obj : object
        A function or class (a plugin planner or system factory).

    Returns
    -------
    str
        ``"<distribution>==<version>:<digest>"`` (``"-"`` for no distribution); the digest
        covers the source file that defines ``obj`` (``"unknown"`` when there is none).
    """
    target = inspect.unwrap(obj) if callable(obj) else obj
    module = getattr(target, "__module__", None) or ""
    try:
        src = inspect.getsourcefile(target)
    except TypeError:
        src = None
    code = digest([(Path(src).name, src)]) if src and Path(src).is_file() else "unknown"
    top = module.split(".")[0]
    dists = packages_distributions().get(top, [])
    dist = f"{dists[0]}=={version(dists[0])}" if dists else "-"
    return f"{dist}:{code}"
