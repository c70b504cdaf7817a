"""Argument checks shared by every public entry point (API and CLI).

Each check raises :class:`InputError`, a :class:`ValueError` (or :class:`InputTypeError`,
both a ValueError and a :class:`TypeError`, for a value of the wrong type) with one line
that names the argument, so that a bad call never reaches a solver and the CLI can report
it as bad input (exit status 2). The CLI treats *only* these as the user's fault: any other
exception is an internal error.
"""

from __future__ import annotations

import math
import os
import secrets
import tempfile
from collections.abc import Mapping
from numbers import Integral, Real
from pathlib import Path
from typing import TypeVar

import numpy as np

__all__ = [
    "InputError",
    "InputTypeError",
    "lookup",
    "real",
    "positive",
    "bounded",
    "non_negative",
    "optional_positive",
    "integer",
    "boolean",
    "vector",
    "matrix",
    "ndim",
    "instance",
    "output_folder",
    "replaceable_file",
    "temporary_beside",
    "creation_refused",
]

V = TypeVar("V")


class InputError(ValueError):
    """A bad argument: the caller's fault, reported in one line (exit status 2 on the CLI)."""


class InputTypeError(InputError, TypeError):
    """An argument of the wrong type (a ValueError and a TypeError at once)."""


def lookup(registry: Mapping[str, V], name: object, what: str) -> V:
    """Return ``registry[name]`` or raise one line naming the known keys.

    Parameters
    ----------
    registry : Mapping[str, V]
        A module-level registry (systems, planners, bases, ...).
    name : object
        The key asked for.
    what : str
        What the key names, for the message (``"planner"``, ``"system"``).

    Returns
    -------
    V
        The registered value.

    Raises
    ------
    ValueError
        ``name`` is not a key of ``registry``.
    """
    try:
        return registry[name]  # type: ignore[index]
    except (KeyError, TypeError):
        known = ", ".join(registry)
        raise InputError(f"unknown {what} {_show(name)} (known: {known})") from None


def real(value: object, name: str, *, finite: bool = True) -> float:
    """``value`` as a float; bools, strings and non-numbers are refused.

    Parameters
    ----------
    value : object
        Python or numpy real number.
    name : str
        Argument name, for the message.
    finite : bool, default True
        Also refuse NaN and infinities.

    Returns
    -------
    float
        The value.

    Raises
    ------
    TypeError
        Not a real number (bools included).
    ValueError
        Not finite while ``finite`` is set.
    """
    if type(value) is float:  # the common case, without the abstract-base-class checks
        out = value
    elif isinstance(value, bool) or not isinstance(value, Real):
        raise InputTypeError(f"{name} must be a real number, got {_show(value)}")
    else:
        try:
            out = float(value)
        except OverflowError:  # an int beyond the float range
            out = math.inf if value > 0 else -math.inf
    if finite and not math.isfinite(out):
        raise InputError(f"{name} must be finite, got {out!r}")
    return out


def positive(value: object, name: str) -> float:
    """``value`` as a positive finite float.

    Parameters
    ----------
    value : object
        Python or numpy real number.
    name : str
        Argument name, for the message.

    Returns
    -------
    float
        The value.

    Raises
    ------
    TypeError
        Not a real number.
    ValueError
        Not positive and finite.
    """
    out = real(value, name, finite=False)
    if not (math.isfinite(out) and out > 0.0):
        raise InputError(f"{name} must be positive and finite, got {out!r}")
    return out


def integer(value: object, name: str, lo: int, hi: int | None = None) -> int:
    """``value`` as an int in ``[lo, hi]``.

    Parameters
    ----------
    value : object
        Python or numpy integer (not a bool, not a float).
    name : str
        Argument name, for the message.
    lo : int
        Smallest value allowed.
    hi : int, optional
        Largest value allowed.

    Returns
    -------
    int
        The value.

    Raises
    ------
    TypeError
        Not an integer.
    ValueError
        Outside ``[lo, hi]``.
    """
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise InputTypeError(f"{name} must be an integer, got {_show(value)}")
    out = int(value)
    if out < lo or (hi is not None and out > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise InputError(f"{name} must be an integer {rng}, got {out}")
    return out


def _show(value: object, width: int = 60) -> str:
    """A one-line, bounded repr of ``value`` for messages."""
    try:
        text = " ".join(repr(value).split())
    except Exception:  # a broken __repr__ must not hide the real problem
        text = f"<{type(value).__name__}>"
    return text if len(text) <= width else text[: width - 3] + "..."


def _range_text(low: float | None, high: float | None) -> str:
    if low is None:
        return f"at most {high:g}"
    if high is None:
        return f"at least {low:g}"
    return f"in [{low:g}, {high:g}]"


def boolean(value: object, name: str) -> bool:
    """``value`` as a bool; only ``True``/``False`` (Python or numpy) are accepted.

    Parameters
    ----------
    value : object
        A Python or numpy bool.
    name : str
        Argument name, for the message.

    Returns
    -------
    bool
        The value.

    Raises
    ------
    InputTypeError
        Anything else (``0``, ``1``, ``"no"``, None).
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise InputTypeError(f"{name} must be True or False, got {_show(value)}")


def bounded(value: object, name: str, low: float | None, high: float | None) -> float:
    """``value`` as a finite float in ``[low, high]`` (either end may be None).

    Parameters
    ----------
    value : object
        Python or numpy real number.
    name : str
        Argument name, for the message.
    low, high : float or None
        Inclusive bounds; None leaves that side open.

    Returns
    -------
    float
        The value.

    Raises
    ------
    InputTypeError
        Not a real number.
    InputError
        Not finite, or outside the bounds.
    """
    out = real(value, name)
    if (low is not None and out < low) or (high is not None and out > high):
        raise InputError(f"{name} must be {_range_text(low, high)}, got {out:g}")
    return out


def non_negative(value: object, name: str) -> float:
    """``value`` as a finite float ``>= 0``.

    Parameters
    ----------
    value : object
        Python or numpy real number.
    name : str
        Argument name, for the message.

    Returns
    -------
    float
        The value.

    Raises
    ------
    InputTypeError
        Not a real number.
    InputError
        Negative or not finite.
    """
    out = real(value, name)
    if out < 0.0:
        raise InputError(f"{name} must be non-negative, got {out:g}")
    return out


def optional_positive(value: object, name: str) -> float | None:
    """None, or ``value`` as a positive finite float (see :func:`positive`).

    Parameters
    ----------
    value : object
        None or a Python or numpy real number.
    name : str
        Argument name, for the message.

    Returns
    -------
    float or None
        The value.

    Raises
    ------
    InputTypeError
        Neither None nor a real number.
    InputError
        Not positive and finite.
    """
    return None if value is None else positive(value, name)


def vector(
    value: object,
    name: str,
    n: int | None = None,
    *,
    positive: bool = False,
    non_negative: bool = False,
    max_abs: float | None = None,
    allow_scalar: bool = False,
) -> np.ndarray:
    """``value`` as a 1-D array of finite floats.

    Parameters
    ----------
    value : object
        A sequence or 1-D array of Python or numpy real numbers.
    name : str
        Argument name, for the message.
    n : int, optional
        Required length; None requires at least one entry.
    positive, non_negative : bool, default False
        Also require every entry ``> 0`` (``>= 0``).
    max_abs : float, optional
        Largest magnitude allowed.
    allow_scalar : bool, default False
        Read a single number as a vector of length 1.

    Returns
    -------
    ndarray, shape (n,)
        A new float array.

    Raises
    ------
    InputTypeError
        A string, None, a mapping, or entries that are not real numbers.
    InputError
        Wrong shape or length, or entries out of range.
    """
    if value is None or isinstance(value, (str, bytes, Mapping)):
        raise InputTypeError(f"{name} must be a sequence of numbers, got {_show(value)}")
    try:
        a = np.asarray(value)
    except Exception:  # ragged nesting, broken __array__ ...
        raise InputTypeError(f"{name} must be a sequence of numbers, got {_show(value)}") from None
    if a.dtype.kind not in "iuf":  # bools, strings, objects, complex numbers
        raise InputTypeError(f"{name} must hold real numbers, got {_show(value)}")
    if a.ndim == 0 and allow_scalar:
        a = a.reshape(1)
    what = f"{n} numbers" if n is not None else "numbers"
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D sequence of {what}, got shape {a.shape}")
    if n is not None and a.size != n:
        raise InputError(f"{name} must hold {n} numbers, got {a.size}")
    if n is None and a.size == 0:
        raise InputError(f"{name} must hold at least one number")
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must hold finite numbers, got {_show(value)}")
    if positive and np.any(a <= 0.0):
        raise InputError(f"{name} must hold positive numbers, got {_show(value)}")
    if non_negative and np.any(a < 0.0):
        raise InputError(f"{name} must hold non-negative numbers, got {_show(value)}")
    if max_abs is not None and np.any(np.abs(a) > max_abs):
        raise InputError(f"{name} must hold numbers of magnitude at most {max_abs:g}")
    return a


def ndim(value: object) -> int:
    """Nesting depth of ``value`` as numpy sees it (ragged nesting counts as 1); 0 on failure.

    Parameters
    ----------
    value : object
        Anything.

    Returns
    -------
    int
        ``numpy.ndim`` of ``value`` read as an object array.
    """
    if isinstance(value, np.ndarray):
        return value.ndim
    try:
        return int(np.asarray(value, dtype=object).ndim)
    except Exception:
        return 0


def matrix(value: object, name: str, shape: tuple[int, int]) -> np.ndarray:
    """``value`` as a float array of exactly ``shape``, all finite.

    Parameters
    ----------
    value : object
        Nested sequences or an array of real numbers.
    name : str
        Argument name, for the message.
    shape : tuple of int
        Required shape.

    Returns
    -------
    ndarray
        A new float array.

    Raises
    ------
    InputTypeError
        Entries that are not real numbers.
    InputError
        Wrong shape or non-finite entries.
    """
    if value is None or isinstance(value, (str, bytes, Mapping)):
        raise InputTypeError(f"{name} must be a {shape[0]}x{shape[1]} matrix, got {_show(value)}")
    try:
        a = np.asarray(value)
    except Exception:
        raise InputTypeError(
            f"{name} must be a {shape[0]}x{shape[1]} matrix, got {_show(value)}"
        ) from None
    if a.dtype.kind not in "iuf":
        raise InputTypeError(f"{name} must hold real numbers, got {_show(value)}")
    if a.shape != tuple(shape):
        raise InputError(f"{name} must have shape {tuple(shape)}, got {a.shape}")
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must hold finite numbers")
    return a


def instance(value: object, name: str, cls: type | tuple[type, ...], what: str) -> object:
    """``value`` itself if it is an instance of ``cls``.

    Parameters
    ----------
    value : object
        The argument.
    name : str
        Argument name, for the message.
    cls : type or tuple of types
        Accepted types.
    what : str
        What is expected, for the message (``"a PDFModel"``).

    Returns
    -------
    object
        ``value``.

    Raises
    ------
    InputTypeError
        ``value`` is not an instance of ``cls``.
    """
    if not isinstance(value, cls):
        raise InputTypeError(
            f"{name} must be {what}, got {type(value).__name__} {_show(value, 40)}"
        )
    return value


def output_folder(path: object, name: str = "--out") -> Path:
    """Check, before any work, that ``path`` is a folder that exists or can be created, and
    that files can be written in it. Nothing is created.

    Parameters
    ----------
    path : str or os.PathLike
        The output folder.
    name : str, default "--out"
        Option or argument name, for the message.

    Returns
    -------
    pathlib.Path
        ``path`` as a Path.

    Raises
    ------
    InputTypeError
        Not a str or path-like.
    InputError
        Empty; an existing file that is not a folder; a folder that cannot be written; or
        a missing folder whose nearest existing ancestor is not a writable folder.
    """
    if not isinstance(path, (str, os.PathLike)) or isinstance(path, bytes):
        raise InputTypeError(f"{name} must be a folder path, got {_show(path)}")
    text = os.fspath(path)
    if not text.strip() or "\0" in text:
        raise InputError(f"{name} must be a folder path, got {_show(text)}")
    out = Path(text).expanduser()
    probe = out
    while not probe.exists():  # nearest existing ancestor
        if probe.is_symlink():
            raise InputError(f"{name}: {str(probe)!r} is a broken symbolic link")
        parent = probe.parent
        if parent == probe:
            break
        probe = parent
    if not probe.is_dir():
        what = "is not a folder" if probe == out else f"cannot be created: {str(probe)!r} is a file"
        raise InputError(f"{name}: {str(out)!r} {what}")
    refused = creation_refused(probe)
    if refused is not None:
        what = "is not writable" if probe == out else f"cannot be created in {str(probe)!r}"
        raise InputError(f"{name}: {str(out)!r} {what} ({refused})")
    return out


def creation_refused(folder: Path) -> str | None:
    """Why nothing can be created in an existing folder, or None if something can.

    ``os.access`` answers from the permission bits, which root passes everywhere and
    which kernel file systems (``/sys``, ``/proc``) do not apply: so a folder is tried,
    by creating and removing an empty subfolder.

    Parameters
    ----------
    folder : pathlib.Path
        An existing folder.

    Returns
    -------
    str or None
        The reason ("permission denied", or the system's message), or None.
    """
    if not os.access(folder, os.W_OK | os.X_OK):
        return "permission denied"
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".pdfbench-probe-", dir=folder))
    except OSError as e:
        return e.strerror or type(e).__name__
    return None


def replaceable_file(path: Path, name: str = "path") -> Path:
    """Check that a file written to ``path`` by a rename may replace what is there.

    Parameters
    ----------
    path : pathlib.Path
        The destination.
    name : str, default "path"
        Argument name, for the message.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    InputError
        ``path`` names a folder (``.``, ``/``, an existing folder) or an existing entry
        that is not a regular file (a device such as ``/dev/null``, a pipe, a socket),
        which a rename would replace by a file.
    """
    if not path.name or path.name in (".", "..") or path.is_dir():
        raise InputError(f"{name}: {str(path)!r} names a folder, not a file")
    if path.exists() and not path.is_file():
        raise InputError(f"{name}: {str(path)!r} is not a regular file; refusing to replace it")
    return path


def temporary_beside(path: Path, suffix: str = ".tmp") -> Path:
    """A new, empty, uniquely and shortly named file in ``path``'s folder (for an atomic
    write: a name built from a long file name would pass the system's limit).

    Parameters
    ----------
    path : pathlib.Path
        The destination the temporary file will be renamed to.
    suffix : str, default ".tmp"
        The temporary file's suffix (a writer that reads the format from it needs it).

    Returns
    -------
    pathlib.Path
    """
    # Created here with mode 0666 for the kernel to apply the umask (mkstemp's 0600 would
    # need umask(0) to undo: a race with every thread, and every process started meanwhile).
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    for _ in range(100):
        tmp = path.parent / f".pdfbench-{secrets.token_hex(8)}{suffix}"
        try:
            os.close(os.open(tmp, flags, 0o666))
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(f"no free temporary name in {str(path.parent)!r}")
