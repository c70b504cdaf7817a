"""Compiled-function cache, kept outside the immutable models, and the on-disk cache folder.

A compiled CasADi function depends on the model and on how it was built. The cache is
keyed by the model object (weakly: a model that is no longer used frees its functions),
the builder function itself and its hashable arguments, so two builders can never share
an entry by choosing the same string.

A system's NLPs are built per discretisation and solver setting, and each holds 10 to
50 MB, so a long-lived process that meets many of them (``pdfbench reproduce``, a study
worker) would grow without end. The cache therefore keeps at most
``$PDFBENCH_FUNCTIONS_MAX`` entries (default :data:`FUNCTIONS_MAX`) over all models and
evicts the least recently used; an evicted entry is rebuilt when it is next needed, and
callers that still hold it keep it alive.

The on-disk folder holds code this process will execute, so :func:`private_cache_dir`
creates it owner-only and refuses one another user could write to (see
:mod:`pdfbench.planning.native` for the whole trust model).
"""

from __future__ import annotations

import functools
import os
import stat
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import TypeVar

from .models.core import BUILD_LOCK, Bound

__all__ = [
    "compiled",
    "shared",
    "shared_function",
    "clear",
    "cache_dir",
    "private_cache_dir",
    "owner_only",
    "UntrustedCacheError",
    "shortcut",
    "FUNCTIONS_MAX",
]

R = TypeVar("R")

_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: Entries kept over all models when ``$PDFBENCH_FUNCTIONS_MAX`` is not set.
FUNCTIONS_MAX = 64

#: Recency of every entry: ``(id(owner), key) -> weakref(owner)``, oldest first.
_RECENT: OrderedDict = OrderedDict()


def _limit() -> int:
    """The entry budget: ``$PDFBENCH_FUNCTIONS_MAX`` if it is a positive integer."""
    text = os.environ.get("PDFBENCH_FUNCTIONS_MAX", "")
    return int(text) if text.isdigit() and int(text) > 0 else FUNCTIONS_MAX


def _evict(limit: int) -> None:
    """Drop the least recently used entries until at most ``limit`` remain."""
    while len(_RECENT) > limit:
        (_, key), ref = _RECENT.popitem(last=False)
        owner = ref()
        per_model = None if owner is None else _CACHE.get(owner)
        if per_model is not None:
            per_model.pop(key, None)


_MISSING = object()


def compiled(model: object, builder: Callable[..., R], *args: Hashable) -> R:
    """``builder(model, *args)``, computed once per (model, builder, args).

    Parameters
    ----------
    model : PDFModel
        The model the function is built for (any weakly referenceable object).
    builder : callable
        ``builder(model, *args)`` returns the compiled function.
    *args : hashable
        Build arguments; part of the key.

    Returns
    -------
    object
        What ``builder`` returned, from the cache after the first call.
    """
    per_model = _CACHE.get(model)
    if per_model is None:
        per_model = _CACHE[model] = {}
        # a model that dies takes its entries with it; forget their recency too
        weakref.finalize(model, _forget, id(model))
    key = (builder, args)
    try:
        out = per_model[key]
    except KeyError:
        with BUILD_LOCK:  # one build at a time (CasADi is not thread-safe), and one per key
            out = per_model.get(key, _MISSING)
            if out is _MISSING:
                out = per_model[key] = builder(model, *args)
                _RECENT[(id(model), key)] = weakref.ref(model)
                _evict(_limit())
            return out
    try:
        _RECENT.move_to_end((id(model), key))
    except KeyError:  # evicted by another thread since the lookup: used once more, kept
        pass
    return out


def _forget(owner_id: int) -> None:
    for entry in [e for e in _RECENT if e[0] == owner_id]:
        del _RECENT[entry]


def shared(model: object, builder: Callable[..., object], *args: Hashable):
    """``builder``'s function, built once per *system*, bound to ``model``'s parameters.

    ``builder(sym, *args)`` receives a model of ``model.system`` whose parameter vector
    ``sym.pvec`` is the CasADi symbol ``p`` and returns a ``casadi.Function`` whose last
    input is that symbol. It runs once per (system, builder, args); every parameter set of
    the system then shares the function (and its compiled code), which is what makes a new
    parameter set cost microseconds instead of a symbolic build.

    Parameters
    ----------
    model : PDFModel
        The model whose parameter values are bound.
    builder : callable
        ``builder(sym, *args) -> casadi.Function`` with ``p`` as its last input.
    *args : hashable
        Build arguments; part of the key.

    Returns
    -------
    pdfbench.models.Bound
        Callable like the function without its last input; ``.map(n)`` maps it.
    """
    return Bound(shared_function(model.system, builder, *args), model.pvec, model.system)


def shared_function(system: object, builder: Callable[..., object], *args: Hashable):
    """``builder``'s function of ``system`` with ``p`` as its last input, built once.

    What :func:`shared` binds, for callers that pass the parameter values themselves
    (the compiled planners, from ``model.values``).

    Parameters
    ----------
    system : pdfbench.models.System
        The system.
    builder : callable
        As for :func:`shared`.
    *args : hashable
        Build arguments; part of the key.

    Returns
    -------
    casadi.Function
    """
    return compiled(system, _build_shared, builder, args)


def _build_shared(system, builder, args):
    return builder(system.symbolic(), *args)


#: Lookup tables kept beside the cache for speed (e.g. plan_beta's model -> fast path);
#: :func:`clear` empties them too.
_SHORTCUTS: list = []


def shortcut(table: R) -> R:
    """Register a lookup table (any object with ``clear()``) that :func:`clear` empties too.

    Parameters
    ----------
    table : dict-like
        Holds entries derived from the cache.

    Returns
    -------
    dict-like
        ``table`` itself.
    """
    _SHORTCUTS.append(table)
    return table


def clear() -> None:
    """Drop every cached function (for tests and for long-lived processes).

    Returns
    -------
    None
    """
    _CACHE.clear()
    _RECENT.clear()
    for table in _SHORTCUTS:
        table.clear()


def cache_dir() -> Path:
    """The user cache folder of compiled code (see :func:`private_cache_dir` to use it).

    ``$PDFBENCH_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/pdfbench``, else
    ``~/.cache/pdfbench``.

    Returns
    -------
    pathlib.Path
        The folder.
    """
    env = os.environ
    return _cache_dir(env.get("PDFBENCH_CACHE_DIR"), env.get("XDG_CACHE_HOME"), env.get("HOME"))


@functools.lru_cache(maxsize=8)
def _cache_dir(own: str | None, xdg: str | None, home: str | None) -> Path:
    # Once per environment: each new parameter set asks, and the path operations cost a
    # fifth of a millisecond. HOME is part of the key since expanduser and home() read it.
    try:
        if own:
            return Path(own).expanduser()
        base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    except RuntimeError as e:  # "~nosuchuser/...", or no home folder to expand
        name = "PDFBENCH_CACHE_DIR" if own else "XDG_CACHE_HOME" if xdg else "HOME"
        raise UntrustedCacheError(f"the cache folder from {name} cannot be found: {e}") from None
    return base / "pdfbench"


class UntrustedCacheError(RuntimeError):
    """A cache folder or file another user could have written: never executed from."""


def owner_only(st: os.stat_result, path: str | os.PathLike) -> None:
    """Check that a file or folder is owned by this user and writable by nobody else.

    Parameters
    ----------
    st : os.stat_result
        Its status (from ``os.fstat`` of the open file where there is one, so that the
        file checked is the file read).
    path : path
        Its name, for the message.

    Raises
    ------
    UntrustedCacheError
        Owned by another user, or writable by its group or by others.
    """
    if not hasattr(os, "geteuid"):  # no POSIX owners (Windows): the content hash still holds
        return
    me = os.geteuid()
    if st.st_uid != me:
        raise UntrustedCacheError(f"{path} is owned by uid {st.st_uid}, not by you (uid {me})")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        mode = stat.filemode(st.st_mode)
        raise UntrustedCacheError(f"{path} is writable by group or others ({mode})")


def _safe_ancestor(folder: Path) -> None:
    """Refuse a parent in which another user could rename the cache folder away."""
    st = os.stat(folder)
    me = os.geteuid() if hasattr(os, "geteuid") else st.st_uid
    writable = st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
    if st.st_uid not in (me, 0):
        raise UntrustedCacheError(
            f"{folder} (above the cache) is owned by uid {st.st_uid}, not by you or root"
        )
    if writable and not st.st_mode & stat.S_ISVTX:  # sticky (/tmp): others cannot rename ours
        mode = stat.filemode(st.st_mode)
        raise UntrustedCacheError(
            f"{folder} (above the cache) is writable by group or others and not sticky ({mode})"
        )


def private_cache_dir() -> Path:
    """:func:`cache_dir`, created owner-only (0700 whatever the umask) and checked.

    Missing folders on the way are created 0700. The folder must be a directory owned by
    this user and writable by nobody else, and no folder above it may let another user
    rename it (owned by this user or root, and group/other-writable only if sticky).

    Returns
    -------
    pathlib.Path
        The folder, with symbolic links resolved (so that later steps use the folder that
        was checked).

    Raises
    ------
    UntrustedCacheError
        The folder, or one above it, fails these checks.
    OSError
        It cannot be created.
    """
    folder = cache_dir().absolute()
    missing = []
    for p in (folder, *folder.parents):  # up to the first folder that exists
        if p.exists():
            break
        missing.append(p)
    for p in reversed(missing):
        try:
            os.mkdir(p, 0o700)
        except FileExistsError:  # made meanwhile by another process: checked below
            continue
        os.chmod(p, 0o700)  # explicit: a umask such as 0o200 would otherwise take bits away
    folder = folder.resolve(strict=True)
    st = os.stat(folder)
    if not stat.S_ISDIR(st.st_mode):
        raise UntrustedCacheError(f"{folder} is not a directory")
    owner_only(st, folder)
    if hasattr(os, "geteuid"):
        for parent in folder.parents:
            _safe_ancestor(parent)
    return folder
